"""Scene sources of render-sim: where SceneSpecs come from.

A scene source lists scene ids with their split and builds the SceneSpec of an id. One task =
one scene, so a scene's views never straddle splits or tasks, and the render stage builds and
settles each scene once. Every source is here: `sim_rooms` (procedural rooms and homes,
`spfactory.sim.rooms`), `habitat_scenes` (HSSD / Habitat, `spfactory.sim.scenes.habitat`) and
`mesh_scenes` (GLB/OBJ + JSON, `spfactory.sim.scenes.plain`). The registry imports this module to
list the sources, so the scene builders (trimesh, scipy) are imported where a scene is built.
"""

from __future__ import annotations

import fnmatch
import json
from collections.abc import Sequence
from functools import partial
from pathlib import Path
from typing import TYPE_CHECKING

import yaml
from pydantic import Field, model_validator

from spfactory.core import registry
from spfactory.core.components import Source, Task
from spfactory.core.errors import UserError
from spfactory.core.recipe import Params, RecipeError
from spfactory.core.registry import register
from spfactory.sim.catalog import OBJECT_CATEGORIES
from spfactory.sim.rooms.types import MAX_ROOMS, ROOM_TYPES
from spfactory.sim.scene import SceneSpec, scene_rng
from spfactory.sim.scenes.categories import check_category_map

if TYPE_CHECKING:
    from spfactory.sim.scenes.assemble import LoadedScene
    from spfactory.sim.scenes.habitat import HabitatDataset


class SceneLoadError(UserError, ValueError):
    """A scene could not be built (a broken mesh file, no floor, ...): its items become rejects."""


class SceneSource(Source):
    """Base of every render-sim source: `scene_ids()` plans, `scene(scene_id)` builds."""

    simulator = True

    def scene_ids(self) -> list[tuple[str, str]]:
        """(scene id, split) of every scene, in a fixed order."""
        raise NotImplementedError

    def scene(self, scene_id: str) -> SceneSpec:
        """The SceneSpec of one id; raises SceneLoadError with the reason when it cannot."""
        raise NotImplementedError

    def problems(self, scene_id: str) -> list[tuple[str, str]]:
        """(key, reason) of the scene's items that cannot become samples (an object on no valid
        receptacle, a mesh that did not load): written as rejects. Call after `scene()`."""
        return []

    def check_categories(self) -> None:
        unknown = sorted(set(self.recipe.categories) - set(OBJECT_CATEGORIES))
        if unknown:
            raise RecipeError(
                f"categories: the simulator has no object category {', '.join(unknown)}; "
                f"it has: {', '.join(OBJECT_CATEGORIES)}"
            )

    def plan(self) -> list[Task]:
        self.check_categories()
        tasks, counters = [], {"train": 0, "val": 0}
        for scene_id, split in self.scene_ids():
            tasks.append(Task(f"{split}-{counters[split]:06d}", split, [{"key": scene_id, "scene": scene_id}]))
            counters[split] += 1
        return tasks


def scene_source(recipe) -> SceneSource:
    """The recipe's scene source, built the way the engine builds it."""
    source = registry.lookup("source", recipe.source.kind)(recipe.source, recipe)
    if not isinstance(source, SceneSource):
        raise RecipeError(f"source.kind: {recipe.source.kind!r} is not a simulator scene source")
    return source


class RoomsParams(Params):
    scenes: int = Field(4, ge=1, description="how many rooms to generate")
    val_scenes: int = Field(1, ge=0, description="how many of them (the last ones) form the val split")
    objects_per_scene: int = Field(6, ge=1, le=60, description="objects placed in each scene (over all its rooms)")
    rooms: int | tuple[int, int] = Field(
        1,
        description=f"rooms per scene: 1 = a single room; n (2 to {MAX_ROOMS}) = a home of n rooms joined by "
        "doorways (living room, kitchen, bedroom, bathroom, then drawn by room_types); [min, max] = drawn per scene",
    )
    scene_prefix: str = Field("room", pattern=r"^[A-Za-z0-9_]+$", description="scene ids are <prefix>-0000, ...")
    room_types: dict[str, float] = Field(
        {name: t.weight for name, t in ROOM_TYPES.items()},
        description=f"room types to draw from with their relative weights; choose from {', '.join(ROOM_TYPES)}",
    )
    clutter: float = Field(
        1.0, ge=0, le=5, description="distractor items (mugs, bowls, ...) per receptacle, on average"
    )

    @model_validator(mode="after")
    def _some_train(self):
        if self.val_scenes >= self.scenes:
            raise ValueError(f"val_scenes ({self.val_scenes}) must be smaller than scenes ({self.scenes})")
        return self

    @model_validator(mode="after")
    def _room_counts(self):
        low, high = (self.rooms, self.rooms) if isinstance(self.rooms, int) else self.rooms
        if not 1 <= low <= high <= MAX_ROOMS:
            raise ValueError(f"rooms: need 1 <= min <= max <= {MAX_ROOMS}, got {self.rooms}")
        return self

    @model_validator(mode="after")
    def _known_room_types(self):
        unknown = sorted(set(self.room_types) - set(ROOM_TYPES))
        if unknown:
            raise ValueError(f"room_types: unknown {', '.join(unknown)}; choose from {', '.join(ROOM_TYPES)}")
        if any(w < 0 for w in self.room_types.values()) or not any(w > 0 for w in self.room_types.values()):
            raise ValueError(f"room_types: weights must be >= 0 and one of them > 0, got {self.room_types}")
        return self


@register("source")
class Rooms(SceneSource):
    """Procedural rooms (floor, walls, furniture from appendix Table 5, objects resting on it)."""

    name = "sim_rooms"
    Params = RoomsParams

    def scene_ids(self) -> list[tuple[str, str]]:
        p = self.params
        return [
            (f"{p.scene_prefix}-{index:04d}", "val" if index >= p.scenes - p.val_scenes else "train")
            for index in range(p.scenes)
        ]

    def scene(self, scene_id: str) -> SceneSpec:
        """Regenerated from the id, the recipe seed, its categories, room types and room count."""
        from spfactory.sim.rooms.generate import generate_scene
        from spfactory.sim.rooms.homes import generate_home

        p, seed = self.params, self.recipe.seed
        if isinstance(p.rooms, int):
            rooms = p.rooms
        else:  # stream 2: independent of the layout (stream 0) and the render stage's (stream 1)
            rooms = int(scene_rng(scene_id, seed, stream=2).integers(p.rooms[0], p.rooms[1] + 1))
        generate = generate_scene if rooms == 1 else partial(generate_home, rooms=rooms)
        try:
            return generate(
                scene_id,
                seed,
                num_objects=p.objects_per_scene,
                categories=tuple(self.recipe.categories),
                clutter=p.clutter,
                room_type_weights=p.room_types,
            )
        except ValueError as err:  # e.g. none of the room types has a place for the categories
            raise SceneLoadError(f"scene {scene_id}: {err}") from err


# ---------------------------------------------------------------------------------------------
# Sources of user scenes.


def _matches(name: str, patterns: Sequence[str]) -> bool:
    return any(fnmatch.fnmatchcase(name, p) for p in patterns)


class _LoadedSource(SceneSource):
    """Loads each scene once per source instance and keeps its problems for `problems()`."""

    def __init__(self, params, recipe):
        super().__init__(params, recipe)
        self._problems: dict[str, tuple[tuple[str, str], ...]] = {}

    def _load(self, scene_id: str) -> LoadedScene:
        raise NotImplementedError

    def scene(self, scene_id: str) -> SceneSpec:
        loaded = self._load(scene_id)
        self._problems[scene_id] = loaded.problems
        return loaded.spec

    def problems(self, scene_id: str) -> list[tuple[str, str]]:
        if scene_id not in self._problems:
            self.scene(scene_id)
        return list(self._problems[scene_id])

    def _splits(self, names: list[str], val: set[str]) -> list[tuple[str, str]]:
        return [(n, "val" if n in val else "train") for n in names]


class HabitatParams(Params):
    root: str = Field(description="the scene dataset folder (holding scenes/, stages/, objects/), e.g. data/hssd-hab")
    scene_dir: str = Field("scenes", description="folder of <name>.scene_instance.json files, relative to root")
    scenes: list[str] = Field(["*"], min_length=1, description="scene names or glob patterns to render")
    val_scenes: list[str] = Field([], description="names or glob patterns of the scenes that form the val split")
    val_last: int = Field(0, ge=0, description="or: this many of the last scenes (sorted by name) form the val split")
    splits_file: str | None = Field(
        None,
        description="or: a YAML file with a `val:` list of scene names (HSSD's scene_splits.yaml), relative to root",
    )
    metadata_csv: str | None = Field(
        None, description="CSV of template id -> category, relative to root; default: semantics/objects.csv if present"
    )
    id_column: str = Field("id", description="the metadata CSV's template id column")
    category_column: str = Field("main_category", description="the metadata CSV's category column")
    category_map: dict[str, str] = Field(
        {}, description="template name or dataset category -> spfactory category (or 'clutter'), before the aliases"
    )

    @model_validator(mode="after")
    def _check(self):
        chosen = [name for name in ("val_scenes", "val_last", "splits_file") if getattr(self, name)]
        if len(chosen) > 1:
            raise ValueError(f"choose one way to pick val scenes, got {' and '.join(chosen)}")
        check_category_map(self.category_map)
        return self


@register("source")
class HabitatScenes(_LoadedSource):
    """Scenes of a Habitat scene dataset (HSSD): scene instances of GLB objects with categories."""

    name = "habitat_scenes"
    Params = HabitatParams

    @property
    def dataset(self) -> HabitatDataset:
        from spfactory.sim.scenes.habitat import HabitatDataset

        p = self.params
        root = Path(p.root)
        return HabitatDataset(
            root,
            p.scene_dir,
            root / p.metadata_csv if p.metadata_csv else None,
            p.id_column,
            p.category_column,
            p.category_map,
        )

    def scene_ids(self) -> list[tuple[str, str]]:
        p, dataset = self.params, self.dataset
        folder = dataset.root / p.scene_dir
        if not folder.is_dir():
            raise RecipeError(f"source.root: no folder {folder} (expected <root>/{p.scene_dir}/*.scene_instance.json)")
        if p.metadata_csv and not (dataset.root / p.metadata_csv).is_file():
            raise RecipeError(f"source.metadata_csv: no file {dataset.root / p.metadata_csv}")
        dataset.categories()  # a CSV without the columns fails here, before any work
        names = [n for n in dataset.scene_names() if _matches(n, p.scenes)]
        if not names:
            raise RecipeError(f"source.scenes: no scene in {folder} matches {p.scenes}")
        if p.splits_file:
            splits = yaml.safe_load((dataset.root / p.splits_file).read_text()) or {}
            val = {str(n) for n in splits.get("val", [])}
        elif p.val_last:
            val = set(names[len(names) - p.val_last :])
        else:
            val = {n for n in names if _matches(n, p.val_scenes)}
        return self._splits(names, val)

    def _load(self, scene_id: str) -> LoadedScene:
        return self.dataset.load(scene_id, seed=self.recipe.seed, categories=self.recipe.categories)


def _declared_scene_id(path: Path) -> str | None:
    """The scene_id a plain scene file declares; None when it declares none or does not parse
    (loading it then says what is wrong, as a reject of that scene)."""
    try:
        scene_id = json.loads(path.read_text()).get("scene_id")
    except (ValueError, UnicodeDecodeError, AttributeError):
        return None
    return scene_id if isinstance(scene_id, str) else None


class MeshScenesParams(Params):
    folder: str = Field(description="folder of plain-format scene JSON files (see spfactory.sim.scenes.plain)")
    pattern: str = Field("*.json", description="which files in the folder are scenes")
    val_scenes: list[str] = Field([], description="scene ids (or glob patterns) that form the val split")


@register("source")
class MeshScenes(_LoadedSource):
    """Scenes written as GLB/OBJ meshes listed in a JSON file per scene (the plain format)."""

    name = "mesh_scenes"
    Params = MeshScenesParams

    def _files(self) -> dict[str, Path]:
        folder = Path(self.params.folder)
        if not folder.is_dir():
            raise RecipeError(f"source.folder: no folder {folder}")
        files = {}
        for path in sorted(folder.glob(self.params.pattern)):
            scene_id = _declared_scene_id(path) or path.name.removesuffix(".json")
            if scene_id in files:
                raise RecipeError(
                    f"source.folder: two scene files with scene id {scene_id!r}: {files[scene_id]} and {path}"
                )
            files[scene_id] = path
        if not files:
            raise RecipeError(f"source.folder: no file in {folder} matches {self.params.pattern!r}")
        return files

    def scene_ids(self) -> list[tuple[str, str]]:
        names = list(self._files())
        return self._splits(names, {n for n in names if _matches(n, self.params.val_scenes)})

    def _load(self, scene_id: str) -> LoadedScene:
        named = Path(self.params.folder) / f"{scene_id}.json"  # the usual case: no need to read every file
        path = (
            named if named.is_file() and _declared_scene_id(named) in (None, scene_id) else self._files().get(scene_id)
        )
        if path is None:
            raise SceneLoadError(f"no scene file with scene id {scene_id!r} in {self.params.folder}")
        from spfactory.sim.scenes.plain import load_plain_scene

        return load_plain_scene(path, seed=self.recipe.seed, categories=self.recipe.categories)
