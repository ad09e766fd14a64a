"""Recipes: YAML files that say what to make, validated before any work starts.

The recipe model is assembled from the registered sources and stages (each brings its own
typed parameters), so `schemas/recipe.schema.json` is generated from the same classes that
validate. Errors name the file, the key path and what was expected."""

from __future__ import annotations

import functools
import hashlib
import json
from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar, Union

import yaml
from pydantic import BaseModel, ConfigDict, Discriminator, Field, Tag, ValidationError, create_model

from spfactory.core import registry
from spfactory.core.errors import UserError

M = TypeVar("M", bound=BaseModel)


class RecipeError(UserError, ValueError):
    """A recipe that cannot be run; the message says where and what to change."""


class Params(BaseModel):
    """Base of every component's parameters: unknown keys are errors, not silently ignored."""

    model_config = ConfigDict(extra="forbid")


class ShardsConfig(Params):
    max_samples: int = Field(1000, ge=1, description="samples per shard before a new part starts")
    max_megabytes: float = Field(1024, gt=0, description="shard size before a new part starts")


class ExecutorConfig(Params):
    kind: Literal["local", "ray"] = Field(
        "local", description="where tasks run: local (this machine, a process pool) or ray (a Ray cluster)"
    )
    workers: int = Field(1, ge=1, description="local: processes (1 = this process); ray: pipeline actors")
    address: str | None = Field(
        None, description="ray: the cluster address ('auto' = the running cluster); default: start a local Ray"
    )
    model_actors: int = Field(1, ge=1, description="ray: actors per model stage (each loads the model once)")
    task_attempts: int = Field(
        3,
        ge=1,
        description="tries of a task whose worker process dies (a crash in a native library, the OOM killer), "
        "each in a fresh worker; then the task is recorded as failed and the run goes on (workers > 1 or ray)",
    )
    tasks_per_worker: int = Field(
        1,
        ge=1,
        le=64,
        description="tasks each worker runs at the same time, in threads: above 1, a worker starts its next "
        "downloads while a task waits out its slowest URLs; stages that are not thread-safe (models, the "
        "simulator) still take one batch at a time",
    )


def component_union(kinds: str | tuple[str, ...], key: str, only: frozenset[str] | None = None):
    """A tagged union of the parameter models of every registered component of `kinds`, keyed by `key`;
    with `only`, of those tags alone (importing only their modules)."""
    kinds = (kinds,) if isinstance(kinds, str) else kinds

    def registered(names: set[str] | None = None) -> list[tuple[str, type]]:
        return [item for kind in kinds for item in registry.components(kind, names).items()]

    if only is None:
        selected = registered()
    else:
        selected = [item for item in registered({registry.untag(t)[0] for t in only}) if item[0] in only]
        if len(selected) < len(only) or not only:  # a tag not found under its name: look in every module
            selected = [item for item in registered() if item[0] in only] or registered()  # none: errors list all
    members = []
    for tag_name, cls in selected:
        backend = registry.untag(tag_name)[1]
        fields: dict[str, Any] = {key: (Literal[cls.name], ...)}
        if backend:
            fields["backend"] = (Literal[backend], ...)
        params, name, doc = cls.Params, cls.__name__, cls.__doc__
        if getattr(cls, "backend_kind", None):  # one stage class, a member per registered backend
            backend_class = registry.lookup(cls.backend_kind, backend)
            params, name = cls.params_for(backend_class), f"{name}{backend_class.__name__}"
            summary = (backend_class.__doc__ or backend).split("\n\n")[0]  # the docstring's first paragraph
            doc = f"{doc} Backend {backend}: {summary}"
        model = create_model(f"{name}Config", __base__=params, __doc__=doc, **fields)
        members.append(Annotated[model, Tag(tag_name)])

    def discriminate(value: Any) -> str | None:
        if isinstance(value, dict):
            name, backend = value.get(key), value.get("backend")
            if not isinstance(name, str) or not isinstance(backend, str | None):
                return None  # reported as "missing key" with the path, not a crash
            return registry.tag(name, backend)
        if isinstance(value, BaseModel):
            return registry.tag(getattr(value, key), getattr(value, "backend", None))
        return None

    return Annotated[Union[tuple(members)], Discriminator(discriminate)]  # noqa: UP007 (built at run time)


@functools.cache
def recipe_model(sources: frozenset[str] | None = None, stages: frozenset[str] | None = None) -> type[BaseModel]:
    """The dataset recipe model. Given the tags of the `sources` and `stages` a recipe names, its unions
    hold only those: validating a recipe builds (and imports) what it names, not every registered one."""
    return create_model(
        "Recipe",
        __base__=Params,
        __doc__="An spfactory recipe (docs/recipes.md: Recipe reference).",
        name=(str, Field(description="recipe name, recorded in every sample's provenance")),
        description=(str, ""),
        seed=(int, Field(0, description="all randomness derives from this")),
        output=(str, Field(description="output folder (relative to the working directory)")),
        shards=(ShardsConfig, ShardsConfig()),
        executor=(ExecutorConfig, ExecutorConfig()),
        categories=(list[str], Field(min_length=1, description="object categories to produce")),
        source=(component_union("source", "kind", sources), Field(description="where items come from")),
        stages=(list[component_union("stage", "stage", stages)], Field(description="steps applied in order")),
    )


def recipe_schema() -> dict:
    schema = recipe_model().model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema


def apply_override(raw: dict, assignment: str) -> None:
    """Apply one `--set a.b.c=value` (value parsed as YAML) to a raw recipe dict in place.

    List items are addressed by index or by name: a stage's `stage`, an eval method's `method`."""
    if "=" not in assignment:
        raise RecipeError(f"--set {assignment!r}: expected KEY.PATH=VALUE, e.g. --set seed=3")
    path, text = assignment.split("=", 1)
    try:
        value = yaml.safe_load(text)
    except yaml.YAMLError as error:
        raise RecipeError(f"--set {path}: the value {text!r} is not valid YAML: {error}") from None
    keys = path.strip().split(".")
    node: Any = raw
    for i, key in enumerate(keys):
        last = i == len(keys) - 1
        if isinstance(node, list):
            index = _list_index(node, key, path, ".".join(keys[:i]))
            if last:
                node[index] = value
            node = node[index]
        elif isinstance(node, dict):
            if last:
                node[key] = value
            else:
                node = node.setdefault(key, {})
        else:
            raise RecipeError(f"--set {path}: {'.'.join(keys[:i])} is a value, not a section")


# The key that names a list item for `--set`: a dataset recipe's stages, an eval recipe's methods.
ITEM_NAME_KEYS = ("stage", "method")


def _list_index(items: list, key: str, path: str, list_path: str) -> int:
    if key.lstrip("-").isdigit():
        if not -len(items) <= int(key) < len(items):
            raise RecipeError(f"--set {path}: index {key} is out of range: the list has {len(items)} items")
        return int(key)
    if not items:
        raise RecipeError(f"--set {path}: {list_path} is an empty list")
    names = [_item_name(item) for item in items]
    if not any(names):
        raise RecipeError(
            f"--set {path}: {list_path} is a list whose items have no names; address them by index (0-{len(items) - 1})"
        )
    named = [i for i, name in enumerate(names) if name == key]
    if not named:
        raise RecipeError(
            f"--set {path}: {list_path} has no item named {key!r}; its items: {', '.join(map(str, names))} "
            f"(or use an index, 0-{len(items) - 1})"
        )
    if len(named) > 1:
        raise RecipeError(
            f"--set {path}: {len(named)} items of {list_path} are named {key!r} (indexes "
            f"{', '.join(map(str, named))}); use the index of the one you mean"
        )
    return named[0]


def _item_name(item: Any) -> str | None:
    if isinstance(item, dict):
        return next((item[k] for k in ITEM_NAME_KEYS if isinstance(item.get(k), str)), None)
    return None


def read_recipe_yaml(path: str | Path, overrides: tuple[str, ...] | list[str] = ()) -> dict:
    """The YAML mapping in a recipe file, merged over its `base` recipe if it names one, with `--set`
    overrides applied; errors name the file. Every kind of recipe (dataset, train, eval) is read this way."""
    raw = _read_with_bases(Path(path), ())
    for assignment in overrides:
        apply_override(raw, assignment)
    return raw


def _read_with_bases(path: Path, chain: tuple[Path, ...]) -> dict:
    """`base: OTHER.yaml` (relative to this file) makes a recipe a variant: its keys are merged over
    OTHER's, mappings key by key, anything else (values, lists) replaced whole."""
    raw = _read_mapping(path)
    base = raw.pop("base", None)
    if base is None:
        return raw
    if not isinstance(base, str):
        raise RecipeError(f"{path}: base: expected the path of the recipe this one varies, got {base!r}")
    base_path = path.parent / base
    seen = (*chain, path.resolve())
    if base_path.resolve() in seen:
        loop = " -> ".join(str(p.name) for p in (*seen, base_path))
        raise RecipeError(f"{path}: base: the recipes name each other in a loop ({loop}); break it")
    if not base_path.is_file():
        raise RecipeError(f"{path}: base: {base_path} is not a recipe file (the path is relative to {path.parent})")
    return _merged(_read_with_bases(base_path, seen), raw)


def _merged(base: dict, variant: dict) -> dict:
    merged = dict(base)
    for key, value in variant.items():
        both_mappings = isinstance(value, dict) and isinstance(base.get(key), dict)
        merged[key] = _merged(base[key], value) if both_mappings else value
    return merged


def _read_mapping(path: Path) -> dict:
    try:
        with open(path) as stream:  # from a stream, YAML errors name the file
            raw = yaml.safe_load(stream)
    except FileNotFoundError:
        raise RecipeError(f"{path}: no such recipe file") from None
    except IsADirectoryError:
        raise RecipeError(f"{path} is a folder; give a recipe file, e.g. recipes/sim-demo.yaml") from None
    except OSError as error:
        raise RecipeError(f"{path}: cannot read the recipe: {error.strerror}") from None
    except UnicodeDecodeError:
        raise RecipeError(f"{path}: not a text file (a recipe is UTF-8 YAML)") from None
    except yaml.YAMLError as error:
        raise RecipeError(f"{path}: not valid YAML: {error}") from None
    if not isinstance(raw, dict):
        raise RecipeError(f"{path}: a recipe is a YAML mapping (key: value lines), got {type(raw).__name__}")
    return raw


def load_recipe(path: str | Path, overrides: tuple[str, ...] | list[str] = ()):
    return validate_recipe(read_recipe_yaml(path, overrides), origin=str(path))


def validate_recipe(raw: dict, origin: str = "<recipe>"):
    return validate_model(recipe_model(*named_components(raw)), raw, origin)


def named_components(raw: dict) -> tuple[frozenset[str], frozenset[str]]:
    """The tags (name or name:backend) of the source and of the stages a raw recipe names."""
    stages = raw.get("stages") if isinstance(raw.get("stages"), list) else []
    return _tags_of([raw.get("source")], "kind"), _tags_of(stages, "stage")


def _tags_of(entries: list, key: str) -> frozenset[str]:
    return frozenset(
        registry.tag(entry[key], entry.get("backend"))
        for entry in entries
        if isinstance(entry, dict) and isinstance(entry.get(key), str) and isinstance(entry.get("backend"), str | None)
    )


def validate_model(model: type[M], raw: dict, origin: str, tags: frozenset[str] = frozenset()) -> M:
    """`model` validated from `raw`, every problem named by its key path: dataset, train, eval
    and embodied recipes alike. `tags`: names of tagged-union members of the model, which
    pydantic puts in the path but the YAML has not (the registered components' are known)."""
    try:
        return model.model_validate(raw)
    except ValidationError as error:
        problems = [
            {**e, "loc": tuple(part for part in e["loc"] if part not in tags)} for e in error.errors(include_url=False)
        ]
        lines = [describe_error(origin, e, raw) for e in problems]
        count = f"{len(lines)} problems" if len(lines) > 1 else "1 problem"
        raise RecipeError(f"{origin}: invalid recipe ({count}):\n  " + "\n  ".join(lines)) from None


def describe_error(origin: str, error: dict, raw: dict) -> str:
    loc = [part for part in error["loc"] if not (isinstance(part, str) and part in _tags())]
    where = "".join(f"[{p}]" if isinstance(p, int) else f".{p}" for p in loc).lstrip(".") or "(top level)"
    kind = error["type"]
    top_level = loc == ["source"] or (len(loc) == 2 and loc[0] == "stages")  # a source or a stage itself
    if kind == "union_tag_invalid" and top_level:
        value = _at(raw, loc)
        key = "stage" if loc and loc[0] == "stages" else "kind"
        what = "stage" if key == "stage" else loc[0]
        try:
            registry.lookup("stage" if key == "stage" else "source", value.get(key), value.get("backend"))
        except registry.UnknownComponent as unknown:
            return f"{where}.{key}: {unknown}"
        return f"{where}: not a valid {what}"
    if kind == "union_tag_not_found" and top_level:
        key = "stage" if loc and loc[0] == "stages" else "kind"
        return f"{where}: expected a mapping with a {key!r} key naming the {key}, e.g. {{{key}: NAME, ...}}"
    if kind == "missing":
        return f"{where}: missing required key"
    if kind == "extra_forbidden":
        return f"{where}: unknown key (check its spelling; schemas/recipe.schema.json lists the valid keys)"
    if kind == "value_error":  # our own validators: their message says it all
        return f"{where}: {error['msg'].removeprefix('Value error, ')}"
    return f"{where}: {error['msg'].lower()}, got {error.get('input')!r}"


@functools.cache
def _tags() -> frozenset[str]:
    return frozenset(registry.components("source")) | frozenset(registry.components("stage"))


def _at(raw: Any, loc: list) -> Any:
    for part in loc:
        raw = raw[part]
    return raw


def recipe_hash(recipe) -> str:
    """What the samples depend on: everything but where they go, what runs them, the description."""
    data = recipe.model_dump(mode="json", exclude={"output", "executor", "description"})
    return hashlib.sha256(json.dumps(data, sort_keys=True).encode()).hexdigest()[:16]
