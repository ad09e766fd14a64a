"""Every pluggable component by kind and name, so recipes can pick them.

Kinds: `source` and `stage` (the pipeline), `detector`, `segmenter` and `inpainter` (model
backends), `method` and `metric` (evaluation), `predictor` (embodied placement). A component is
a class with a `name` (and for some kinds a `backend`) that registers itself with
`@register(kind)` when its module is imported. Built-in modules are found through the
`spfactory.components` entry point group in pyproject.toml, so the core never imports the layers
above it, and other packages can add their own components the same way. Component modules keep
their heavy imports (torch, models, the simulator) inside the functions that use them, so
listing and validating components stays fast."""

from __future__ import annotations

from importlib.metadata import entry_points
from typing import TypeVar

from spfactory.core.errors import UserError

T = TypeVar("T", bound=type)

KINDS = ("source", "stage", "detector", "segmenter", "inpainter", "method", "metric", "predictor")
_registry: dict[str, dict[str, type]] = {kind: {} for kind in KINDS}
_loaded = False


class UnknownComponent(UserError, LookupError):
    """A recipe named a stage, backend or source that is not registered."""


def tag(name: str, backend: str | None) -> str:
    return f"{name}:{backend}" if backend else name


def register(kind: str):
    """Class decorator: make `cls` the `kind` named `cls.name` (and `cls.backend`, if it has one)."""
    if kind not in _registry:
        raise ValueError(f"unknown component kind {kind!r}; kinds: {', '.join(KINDS)}")

    def decorator(cls: T) -> T:
        key = tag(cls.name, getattr(cls, "backend", None))
        existing = _registry[kind].get(key)
        if existing is not None and existing is not cls:
            raise ValueError(f"two {kind}s registered as {key!r}: {existing.__module__} and {cls.__module__}")
        _registry[kind][key] = cls
        return cls

    return decorator


def load_components() -> None:
    """Import every module listed under the `spfactory.components` entry point group."""
    global _loaded
    if not _loaded:
        for entry in entry_points(group="spfactory.components"):
            entry.load()
        _loaded = True


def components(kind: str) -> dict[str, type]:
    load_components()
    return dict(sorted(_registry[kind].items()))


def lookup(kind: str, name: str, backend: str | None = None) -> type:
    """The class registered for `name` (and `backend`), or an error listing the valid ones."""
    known = components(kind)
    key = tag(name, backend)
    if key in known:
        return known[key]
    backends = sorted(k.split(":", 1)[1] for k in known if k.startswith(name + ":"))
    if backends:
        problem = f"has no backend {backend!r}" if backend else "needs a `backend`"
        raise UnknownComponent(f"{kind} {name!r} {problem}; valid backends: {', '.join(backends)}")
    names = sorted({k.split(":", 1)[0] for k in known})
    raise UnknownComponent(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(names)}")
