"""Scene sources of render-sim: where SceneSpecs come from.

A scene source lists scene ids with their split and builds the SceneSpec of an id. One task =
one scene, so a scene's views never straddle splits or tasks, and the render stage builds and
settles each scene once. `procedural_rooms` is here; the loaders of user scenes (HSSD / Habitat,
GLB/OBJ + JSON) are in `spfactory.sim.loader`.
"""

from __future__ import annotations

from functools import partial

from pydantic import Field, model_validator

from spfactory.core import registry
from spfactory.core.components import Source, Task
from spfactory.core.recipe import Params, RecipeError
from spfactory.core.registry import register
from spfactory.sim.catalog import OBJECT_CATEGORIES
from spfactory.sim.homes import MAX_ROOMS, generate_home
from spfactory.sim.layout import ROOM_TYPES, generate_scene
from spfactory.sim.scene import SceneSpec, scene_rng


class SceneLoadError(ValueError):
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
