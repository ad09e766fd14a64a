"""The one base class of the errors a user can fix (a bad recipe, a missing model, an output
folder that is not ours): the CLI shows their message with exit code 2, never a traceback."""


class UserError(Exception):
    """An error whose message says what happened and what to do."""
