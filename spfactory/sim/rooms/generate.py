"""Procedural rooms, regenerated from a scene id and a seed: room types, furniture, objects, clutter.

World frame: z up, the floor is z = 0 and the room's interior is [0, width] x [0, depth].

A room type (ROOM_TYPES: living room, bedroom, kitchen, dining room, office, bathroom) has a
size range and a furniture program: groups of furniture placed as units (a bed with its
nightstands, a couch with its coffee table and armchairs, a table with its chairs, a run of
kitchen counters), each against a wall, in a corner or free-standing. Layout rules:
- one or two doors (a closed leaf in a frame) whose swing zone, DOOR_SWING deep in front of
  the door, stays free; windows on free stretches of wall above whatever stands below them,
  some with a sill (a receptacle);
- pieces of different groups stay WALKING_CLEARANCE apart; inside a group, gaps are either
  small (nightstand beside the bed) or walkable, so no pocket of floor is cut off;
- the free floor (floor minus furniture footprints grown by ROBOT_RADIUS, on a RASTER grid)
  is one connected region: every placement that would split it is refused.
Non-receptacle furniture (chairs, TV, wardrobe, fridge, toilet, bathtub, rugs, ...) and the
distractors on surfaces are static bodies labelled LABEL_CLUTTER. Objects of the recipe's
categories go on free spots of valid receptacles (catalog.VALID_RECEPTACLES) up to
MAX_PLACEMENT_HEIGHT; trash cans stand on the floor, only in the rooms appendix Table 6
names (catalog.TRASH_CAN_ROOMS). A bathroom vanity is a kitchen counter (its "vanity"
variant): HSSD calls both "counter" and the paper's tables know no other counter.

Where each part lives in `spfactory.sim.rooms`: `types` (room types, programs), `groups`
(furniture groups), `walls` (doors, windows), `floor` (bounds, the free floor), `furnish`
(`furnish_room` furnishes a given rectangle with given doors and doorways by a room type's
program), `objects` (objects and clutter on surfaces), `lighting`; here, `furnished_scene` turns
furnished rooms (one, or a home's: `homes`) into a SceneSpec: objects shared out over the rooms,
clutter, walls with their openings, lighting.

Everything is drawn from one generator seeded by (scene id, seed), in a fixed order, so the
same (scene id, seed, categories, room type) gives the same scene. Plain python/numpy:
`spfactory.sim.render.world` turns the SceneSpec into a SAPIEN scene.
"""

from __future__ import annotations

import dataclasses
import logging
from collections.abc import Mapping, Sequence

import numpy as np

from spfactory.sim.catalog import FLOOR, OBJECT_CATEGORIES, VALID_RECEPTACLES
from spfactory.sim.meshes.models import jitter_color
from spfactory.sim.rooms.floor import as_bounds
from spfactory.sim.rooms.furnish import RoomLayout, furnish_new_room
from spfactory.sim.rooms.groups import program_receptacles
from spfactory.sim.rooms.lighting import random_lighting
from spfactory.sim.rooms.objects import desk_monitors, place_clutter, place_room_objects
from spfactory.sim.rooms.types import ROOM_TYPES, RoomType, belongs
from spfactory.sim.rooms.walls import RoomFinish, room_shell
from spfactory.sim.scene import (
    LABEL_CLUTTER,
    Body,
    Doorway,
    ObjectSpec,
    ReceptacleSpec,
    Room,
    RoomArea,
    SceneSpec,
    scene_rng,
)

log = logging.getLogger(__name__)


def room_types_for(categories: Sequence[str], weights: Mapping[str, float] | None = None) -> dict[str, float]:
    """Room types (with their weights) where at least one of the categories is always placeable:
    the category belongs in the room and a valid receptacle is always there (or the floor)."""
    weights = {n: t.weight for n, t in ROOM_TYPES.items()} if weights is None else dict(weights)
    unknown = sorted(set(weights) - set(ROOM_TYPES))
    if unknown:
        raise ValueError(f"unknown room types {unknown}; choose from {sorted(ROOM_TYPES)}")
    return {n: w for n, w in weights.items() if w > 0 and _holds(ROOM_TYPES[n], categories)}


def _holds(rt: RoomType, categories: Sequence[str]) -> bool:
    always, _ = program_receptacles(rt.name)
    for c in (c for c in categories if belongs(c, rt.name)):
        if VALID_RECEPTACLES[c] == (FLOOR,) or always & set(VALID_RECEPTACLES[c]):
            return True
    return False


def generate_scene(
    scene_id: str,
    seed: int,
    num_objects: int = 6,
    categories: Sequence[str] | None = None,
    room_type: str | None = None,
    clutter: float = 1.0,
    room_type_weights: Mapping[str, float] | None = None,
) -> SceneSpec:
    """A furnished room with up to `num_objects` objects on valid receptacles.

    `categories` limits the object categories (default: all of OBJECT_CATEGORIES); `room_type`
    picks the room type (default: drawn from the scene id and seed, by `room_type_weights`, among
    the types that always hold one of the categories); `clutter` is the mean number of
    distractors per receptacle. Fewer objects are placed (with a warning) only when no free
    valid spot is left.
    """
    categories = checked_categories(categories, clutter)
    rng = scene_rng(scene_id, seed)
    rt = _room_type(room_type, categories, room_type_weights, rng)
    layout = furnish_new_room(rt, rng, float(rng.uniform(2.4, 2.7)))
    return furnished_scene(scene_id, seed, layout.room, [layout], rng, categories, num_objects, clutter, rt.name)


def checked_categories(categories: Sequence[str] | None, clutter: float) -> list[str]:
    """The object categories to place, sorted (default: all); ValueError for bad ones or clutter."""
    categories = sorted(OBJECT_CATEGORIES) if categories is None else sorted(set(categories))
    unknown = set(categories) - set(OBJECT_CATEGORIES)
    if unknown or not categories:
        raise ValueError(
            f"object categories must be a non-empty subset of {sorted(OBJECT_CATEGORIES)}, got {categories}"
        )
    if clutter < 0:
        raise ValueError(f"clutter must be >= 0 (distractors per receptacle), got {clutter}")
    return categories


def furnished_scene(
    scene_id: str,
    seed: int,
    extent: Room,
    layouts: Sequence[RoomLayout],
    rng: np.random.Generator,
    categories: Sequence[str],
    num_objects: int,
    clutter: float,
    room_type: str,
    doorways: Sequence[Doorway] = (),
) -> SceneSpec:
    """The SceneSpec of furnished rooms inside `extent` (one room, or the rooms of a home): their
    receptacles, up to `num_objects` objects shared out over the rooms they belong in, clutter,
    walls with the rooms' doors, doorways and windows, and lighting."""
    receptacles: list[ReceptacleSpec] = []
    furniture: list[Body] = []
    per_room: list[list[ReceptacleSpec]] = []
    for index, layout in enumerate(layouts):
        first = len(receptacles)
        _specs(layout, receptacles, furniture, group_offset=sum(other.groups for other in layouts[:index]))
        per_room.append(receptacles[first:])
    occupied: dict[tuple[int, int], list[np.ndarray]] = {}
    clutter_bodies: list[Body] = []
    for layout, mine in zip(layouts, per_room, strict=True):
        clutter_bodies += desk_monitors(mine, occupied, layout.room_type, rng, start=len(clutter_bodies))
    objects = _share_objects(layouts, per_room, categories, num_objects, occupied, rng)
    if len(objects) < num_objects:
        log.warning("scene %s seed %d: placed %d of %d objects", scene_id, seed, len(objects), num_objects)
    for layout, mine in zip(layouts, per_room, strict=True):
        clutter_bodies += place_clutter(mine, occupied, layout.room_type, clutter, rng, start=len(clutter_bodies))
    finishes = []
    for layout in layouts:
        rt = layout.room_type
        floor_color = jitter_color(rt.floor_colors[rng.integers(len(rt.floor_colors))], rng, 0.08)
        wall_color = jitter_color(rt.wall_colors[rng.integers(len(rt.wall_colors))], rng, 0.04)
        floor_roughness = float(rng.uniform(0.35, 0.75))  # polished tiles to matt wood
        openings = (*layout.doors, *layout.windows)
        finishes.append(RoomFinish(layout.room, floor_color, wall_color, floor_roughness, openings))
    shell = room_shell(extent, finishes, rng)
    tall = [p.footprint for layout in layouts for p in layout.placed if p.bounds[1][2] > 1.6]
    return SceneSpec(
        scene_id,
        seed,
        extent,
        shell + tuple(furniture) + tuple(clutter_bodies),
        tuple(receptacles),
        tuple(objects),
        lighting=random_lighting(extent, rng, tall, [layout.room for layout in layouts]),
        room_type=room_type,
        doors=tuple(d for layout in layouts for d in layout.doors if d.kind == "door"),
        windows=tuple(w for layout in layouts for w in layout.windows),
        rooms=tuple(
            RoomArea(lay.room_type.name, lay.room.x0, lay.room.y0, lay.room.x1, lay.room.y1) for lay in layouts
        ),
        doorways=tuple(doorways),
    )


def _share_objects(
    layouts: Sequence[RoomLayout],
    per_room: Sequence[list[ReceptacleSpec]],
    categories: Sequence[str],
    num_objects: int,
    occupied: dict,
    rng: np.random.Generator,
) -> list[ObjectSpec]:
    """Objects shared out over the rooms they belong in, by floor area; what a room has no
    free spot for goes to the others."""
    placed: list[ObjectSpec] = []
    holders = [i for i, layout in enumerate(layouts) if any(belongs(c, layout.room_type.name) for c in categories)]
    if not holders:
        return placed
    areas = np.array([layouts[i].room.width * layouts[i].room.depth for i in holders])
    quota = rng.multinomial(num_objects, areas / areas.sum())
    for i, count in zip(holders, quota, strict=True):
        place_room_objects(layouts[i], per_room[i], categories, int(count), occupied, rng, placed)
    for i in rng.permutation(holders) if len(placed) < num_objects and len(holders) > 1 else ():
        place_room_objects(layouts[i], per_room[i], categories, num_objects - len(placed), occupied, rng, placed)
    return placed


def _room_type(
    name: str | None, categories: Sequence[str], weights: Mapping[str, float] | None, rng: np.random.Generator
) -> RoomType:
    if name is not None:
        if name not in ROOM_TYPES:
            raise ValueError(f"unknown room type {name!r}; choose from {sorted(ROOM_TYPES)}")
        if not _holds(ROOM_TYPES[name], categories):
            raise ValueError(
                f"a {name} has no place for any of {list(categories)}; it holds {list(ROOM_TYPES[name].objects)}"
            )
        return ROOM_TYPES[name]
    candidates = room_types_for(categories, weights)
    if not candidates:
        raise ValueError(f"no room type (of {sorted(weights or ROOM_TYPES)}) has a place for any of {list(categories)}")
    names = sorted(candidates)
    p = np.array([candidates[n] for n in names])
    return ROOM_TYPES[names[rng.choice(len(names), p=p / p.sum())]]


def _specs(layout: RoomLayout, receptacles: list[ReceptacleSpec], furniture: list[Body], group_offset: int) -> None:
    """Add a layout's receptacle specs (ids go on 1, 2, ... in placement order) and furniture bodies."""
    for p in layout.placed:
        piece, (px, py, _) = p.piece, p.position
        if piece.receptacle:
            surfaces = []
            for s in piece.surfaces:
                world = s.rotated_translated(round(p.yaw), px, py)
                if piece.clearance is not None:
                    clearance = piece.clearance if world.clearance is None else min(world.clearance, piece.clearance)
                    world = dataclasses.replace(world, clearance=clearance)
                surfaces.append(world)
            rid = len(receptacles) + 1
            group = group_offset + p.group
            spec = ReceptacleSpec(rid, piece.category, piece.shape, p.pose, tuple(surfaces), as_bounds(p.bounds), group)
            receptacles.append(spec)
        else:
            name = f"{piece.category}-{len(furniture)}"
            furniture.append(Body(name, LABEL_CLUTTER, piece.shape, p.pose, as_bounds(p.bounds)))
