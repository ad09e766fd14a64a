"""Every pluggable component by kind and name, so recipes can pick them.

Kinds: `source` and `stage` (the pipeline), `detector`, `segmenter` and `inpainter` (model
backends), `method` and `metric` (evaluation), `predictor` (embodied placement). A component is
a class with a `name` (and for some kinds a `backend`) that registers itself with
`@register(kind)` when its module is imported. A stage with a `backend_kind` (detect: "detector")
has every registered component of that kind as a backend: one stage class, one entry per backend.

Modules are found through entry points, so the core never imports the layers above it and other
packages can add their own components the same way: group `spfactory.<kind>` lists the modules
that register that kind, each under the name of every component it registers, so that a lookup
or a recipe's validation imports the modules of the components it names only (and the whole
group when a name is not found that way); group `spfactory.components` lists modules of any
kind, imported with the first kind. Component modules keep their heavy imports (torch, models, the
simulator) inside the functions that use them, so listing and validating components stays fast."""

from __future__ import annotations

from collections.abc import Collection
from importlib.metadata import EntryPoints, entry_points
from typing import TypeVar

from spfactory.core.errors import UserError

T = TypeVar("T", bound=type)

KINDS = ("source", "stage", "detector", "segmenter", "inpainter", "method", "metric", "predictor")
ANY_KIND_GROUP = "spfactory.components"
_registry: dict[str, dict[str, type]] = {kind: {} for kind in KINDS}
_loaded = False  # the installed entry points are read and ANY_KIND_GROUP imported (False again: read them anew)
_loaded_kinds: set[str] = set()  # whose own groups are imported
_entry_points = EntryPoints()


class UnknownComponent(UserError, LookupError):
    """A recipe named a stage, backend or source that is not registered."""


def tag(name: str, backend: str | None) -> str:
    return f"{name}:{backend}" if backend else name


def untag(key: str) -> tuple[str, str | None]:
    """`tag`'s name and backend back."""
    name, _, backend = key.partition(":")
    return name, backend or None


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


def load_components(kind: str, names: Collection[str] | None = None) -> None:
    """Import the modules listed for `kind` (see the module docstring): all of them, or those listed
    under `names`."""
    global _loaded, _entry_points
    if not _loaded:
        _entry_points = entry_points()  # one scan of the installed packages for every group
        _loaded_kinds.clear()
        for entry in _entry_points.select(group=ANY_KIND_GROUP):
            entry.load()
        _loaded = True
    if kind not in _loaded_kinds:
        for entry in _entry_points.select(group=f"spfactory.{kind}"):
            if names is None or entry.name in names:
                entry.load()
        if names is None:
            _loaded_kinds.add(kind)


def components(kind: str, names: Collection[str] | None = None) -> dict[str, type]:
    """Every `kind` by its tag (name, or name:backend), or those named `names` (importing only their
    modules); a stage with a `backend_kind` once per backend."""
    load_components(kind, names)
    found: dict[str, type] = {}
    for registered, cls in _registry[kind].items():
        if names is not None and cls.name not in names:
            continue
        backend_kind = getattr(cls, "backend_kind", None)
        keys = [tag(cls.name, backend) for backend in components(backend_kind)] if backend_kind else [registered]
        for key in keys:
            if found.setdefault(key, cls) is not cls:
                raise ValueError(f"two {kind}s registered as {key!r}: {found[key].__module__} and {cls.__module__}")
    return dict(sorted(found.items()))


def lookup(kind: str, name: str, backend: str | None = None) -> type:
    """The class registered for `name` (and `backend`), or an error listing the valid ones."""
    key = tag(name, backend)
    named = components(kind, {name})
    if key in named:
        return named[key]
    known = components(kind)  # a module listed under another name may register it
    if key in known:
        return known[key]
    backends = sorted(b for n, b in map(untag, known) if n == name and b)
    if backends:
        problem = f"has no backend {backend!r}" if backend else "needs a `backend`"
        raise UnknownComponent(f"{kind} {name!r} {problem}; valid backends: {', '.join(backends)}")
    names = sorted({untag(k)[0] for k in known})
    raise UnknownComponent(f"unknown {kind} {name!r}; valid {kind}s: {', '.join(names)}")
