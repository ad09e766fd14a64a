"""Stages that fail the way real work does, for the engine's fault tests.

The tests load them through the `spfactory.components` entry point of a small distribution they
write (the `fault_stages` fixture in tests/conftest.py), as any other package's stages are loaded,
so pool workers, Ray workers and `spfactory build` subprocesses find them too."""

from __future__ import annotations

import os
import signal
import time
from pathlib import Path

from pydantic import Field

from spfactory.core.components import Stage
from spfactory.core.recipe import Params
from spfactory.core.registry import register


class CrashParams(Params):
    segfault: list[str] = Field([], description="tasks whose worker dies of a segfault at every attempt")
    exit_once: dict[str, str] = Field(
        {},
        description="task -> a file: its worker exits at once (os._exit) the "
        "first time, making the file; later attempts run",
    )


@register("stage")
class CrashForTest(Stage):
    """Ends its worker process as a crashing native library does: no exception, no cleanup."""

    name = "crash_for_test"
    Params = CrashParams

    def process(self, batch, task):
        if task.id in self.params.segfault:
            os.kill(os.getpid(), signal.SIGSEGV)
        flag = self.params.exit_once.get(task.id)
        if flag and not Path(flag).exists():
            Path(flag).touch()
            os._exit(3)
        yield from batch


class GateParams(Params):
    reached: str = Field(description="a file made when the run gets here")
    opens: str = Field(description="the run waits here until this file exists (at most a minute in all)")


@register("stage")
class GateForTest(Stage):
    """Holds a run in the middle of its first task until the test lets it go on."""

    name = "gate_for_test"
    Params = GateParams

    def __init__(self, params, recipe):
        super().__init__(params, recipe)
        self.deadline = time.monotonic() + 60  # the whole run waits at most this long

    def process(self, batch, task):
        Path(self.params.reached).touch()
        while not Path(self.params.opens).exists() and time.monotonic() < self.deadline:
            time.sleep(0.02)
        yield from batch
