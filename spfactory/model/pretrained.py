"""Loading pretrained parts (CLIP, MiniLM) from a local folder or a hub id, with errors a user can act on."""

from __future__ import annotations

import contextlib
from pathlib import Path
from typing import Any

from spfactory.core.errors import UserError
from spfactory.vision.hub import looks_like_a_path


class ModelError(UserError, ValueError):
    """A model or checkpoint that cannot be built or loaded; the message says what to change."""


def resolve(model: str, key: str) -> str:
    """A local folder (checked) or a hub id (passed on)."""
    path = Path(model).expanduser()
    if path.exists():
        if not path.is_dir():
            raise ModelError(f"{key}: {model!r} is a file; pass a folder written by save_pretrained, or a hub id")
        return str(path)
    if looks_like_a_path(model):
        raise ModelError(f"{key}: the folder {model!r} does not exist")
    return model


@contextlib.contextmanager
def quiet_transformers():
    """No load reports or progress bars: loading one tower of a full CLIP folder lists every key
    of the other tower as unexpected, which is expected here."""
    from transformers.utils import logging

    verbosity = logging.get_verbosity()
    logging.set_verbosity_error()
    logging.disable_progress_bar()
    try:
        yield
    finally:
        logging.set_verbosity(verbosity)
        logging.enable_progress_bar()


def load_transformers(cls: type, model: str, key: str, **kwargs: Any) -> Any:
    """`cls.from_pretrained(model)`; a failure names the recipe key and what to pass instead."""
    location = resolve(model, key)
    try:
        with quiet_transformers():
            return cls.from_pretrained(location, **kwargs)
    except (OSError, ValueError, KeyError, RuntimeError) as error:
        raise ModelError(
            f"{key}: cannot load {cls.__name__} from {model!r} ({type(error).__name__}: {error}). "
            "Without the model hub, pass a folder written by save_pretrained."
        ) from None
