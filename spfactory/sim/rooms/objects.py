"""Objects and clutter on the free spots of receptacle surfaces (and trash cans on the floor)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from spfactory.sim.catalog import FLOOR, OBJECT_CATEGORIES, SURFACE_CLUTTER, VALID_RECEPTACLES
from spfactory.sim.meshes.models import ProceduralShape, sample_colors, sample_size, sample_variant
from spfactory.sim.meshes.objects import build_object
from spfactory.sim.rooms.floor import (
    PLACEMENT_TRIES,
    ROBOT_BAND,
    as_bounds,
    box_gap,
    floor_regions,
    footprint_box,
    free_floor,
    rects_overlap,
    yawed_bounds,
)
from spfactory.sim.rooms.furnish import RoomLayout
from spfactory.sim.rooms.types import RoomType, belongs
from spfactory.sim.rooms.walls import WALLS
from spfactory.sim.scene import (
    FLOOR_ID,
    LABEL_CLUTTER,
    Body,
    ObjectSpec,
    ReceptacleSpec,
    Rect,
    parts_bounds,
    pose_matrix,
    rotate_xy,
)

OBJECT_GAP = 0.02  # between objects (and clutter) on the same surface
CLUTTER_GAP = 0.03  # between a distractor and an object
SURFACE_MARGIN = 0.01  # objects stay this far inside their surface's edges
HEADROOM = 0.02  # objects under a board stay this far below it
MAX_PLACEMENT_HEIGHT = 1.8  # no objects or clutter on surfaces higher than this (pantry tops)
MAX_TRASH_CANS = 1


@dataclass(frozen=True)
class _Slot:
    receptacle_id: int
    surface_index: int
    rect: Rect
    receptacle_yaw: float


def _slots(valid: Sequence[str], receptacles: list[ReceptacleSpec], height: float) -> list[_Slot]:
    """Surfaces of valid receptacles, not too high, with room for something this tall."""
    return [
        _Slot(r.id, i, s, r.yaw_deg)
        for r in receptacles
        if r.category in valid
        for i, s in enumerate(r.surfaces)
        if s.z <= MAX_PLACEMENT_HEIGHT and (s.clearance is None or s.clearance >= height + HEADROOM)
    ]


def _spot(
    slots: list[_Slot], local: np.ndarray, occupied: dict, gap: float, rng: np.random.Generator, yaw_jitter: float
) -> tuple[_Slot, float, np.ndarray, np.ndarray] | None:
    """A free spot for a footprint on one of the slots: (slot, yaw, xy, world bounds)."""
    areas = np.array([(s.rect.x1 - s.rect.x0) * (s.rect.y1 - s.rect.y0) for s in slots])
    for _ in range(PLACEMENT_TRIES // 3):
        slot = slots[rng.choice(len(slots), p=areas / areas.sum())]
        yaw = float(slot.receptacle_yaw + rng.uniform(-yaw_jitter, yaw_jitter))
        rel = yawed_bounds(local, yaw)
        r = slot.rect
        lo = np.array([r.x0, r.y0]) + SURFACE_MARGIN - rel[0, :2]
        hi = np.array([r.x1, r.y1]) - SURFACE_MARGIN - rel[1, :2]
        if np.any(hi < lo):
            continue
        xy = rng.uniform(lo, hi)
        world = rel + np.array([xy[0], xy[1], r.z])
        taken = occupied.get((slot.receptacle_id, slot.surface_index), [])
        if all(box_gap(footprint_box(world), box) >= gap for box in taken):
            return slot, yaw, xy, world
    return None


def _occupy(occupied: dict, slot: _Slot, world: np.ndarray) -> None:
    occupied.setdefault((slot.receptacle_id, slot.surface_index), []).append(footprint_box(world))


def place_room_objects(
    layout: RoomLayout,
    receptacles: list[ReceptacleSpec],
    categories: Sequence[str],
    count: int,
    occupied: dict,
    rng: np.random.Generator,
    placed: list[ObjectSpec],
) -> None:
    """Add up to `count` objects (ids go on from `placed`) of the categories that belong in the
    room, on its valid receptacles or its floor."""
    present = {r.category for r in receptacles} | {FLOOR}
    available = [c for c in categories if belongs(c, layout.room_type.name) and present & set(VALID_RECEPTACLES[c])]
    target = len(placed) + count
    for _ in range(count * 4 if available else 0):  # a few spare draws for categories that find no room
        if len(placed) == target:
            break
        name = available[rng.integers(len(available))]
        category = OBJECT_CATEGORIES[name]
        variant = sample_variant(category, rng)
        size, colors = sample_size(category, rng, variant), sample_colors(name, rng)
        shape = ProceduralShape(name, size, colors, variant)
        local = parts_bounds([p for p in build_object(name, size, colors, variant) if p.collide])
        oid = len(placed) + 1
        mass = float(rng.uniform(*category.mass_kg))
        if VALID_RECEPTACLES[name] == (FLOOR,):
            room = layout.room
            if sum(o.receptacle_id == FLOOR_ID and room.floor.contains(*o.position[:2]) for o in placed) >= (
                MAX_TRASH_CANS
            ):
                continue
            spot = _floor_spot(layout, placed, local, rng)
            if spot is not None:
                yaw, xy, world = spot
                pose = pose_matrix((float(xy[0]), float(xy[1]), 0.0), yaw)
                placed.append(ObjectSpec(oid, name, FLOOR_ID, 0, shape, size, pose, as_bounds(world), mass))
            continue
        slots = _slots(VALID_RECEPTACLES[name], receptacles, float(local[1, 2]))
        found = _spot(slots, local, occupied, OBJECT_GAP, rng, 20.0) if slots else None
        if found is not None:
            slot, yaw, xy, world = found
            _occupy(occupied, slot, world)
            pose = pose_matrix((float(xy[0]), float(xy[1]), slot.rect.z), yaw)
            placed.append(
                ObjectSpec(oid, name, slot.receptacle_id, slot.surface_index, shape, size, pose, as_bounds(world), mass)
            )


def _floor_spot(
    layout: RoomLayout, placed: list[ObjectSpec], local: np.ndarray, rng: np.random.Generator
) -> tuple[float, np.ndarray, np.ndarray] | None:
    """A spot against a wall, clear of furniture, rugs, doors and other floor objects, that keeps
    the free floor in one piece."""
    room = layout.room
    furniture = [p.footprint for p in layout.placed if p.bounds[0][2] < ROBOT_BAND[1]]
    floor_objects = [footprint_box(o.bounds) for o in placed if o.receptacle_id == FLOOR_ID]
    for _ in range(PLACEMENT_TRIES):
        wall = str(rng.choice(list(WALLS)))
        yaw0, along, at_max = WALLS[wall]
        yaw = float(yaw0 + rng.uniform(-5.0, 5.0))
        rel = yawed_bounds(local, yaw)
        lo, hi = np.array([room.x0, room.y0]), np.array([room.x1, room.y1])
        xy = np.zeros(2)
        xy[along] = rng.uniform(lo[along] + 0.02 - rel[0, along], hi[along] - 0.02 - rel[1, along])
        across, gap = 1 - along, float(rng.uniform(0.02, 0.06))
        xy[across] = hi[across] - gap - rel[1, across] if at_max else lo[across] + gap - rel[0, across]
        world = rel + np.array([xy[0], xy[1], 0.0])
        box = footprint_box(world)
        if box[0] < room.x0 or box[1] < room.y0 or box[2] > room.x1 or box[3] > room.y1:
            continue
        if any(box_gap(box, f) < OBJECT_GAP for f in (*furniture, *floor_objects)):
            continue
        if any(rects_overlap(Rect(*box, 0.0), d.keep_clear) for d in layout.doors):
            continue
        blockers = [p.footprint for p in layout.placed if p.blocks] + floor_objects + [box]
        if floor_regions(free_floor(room, blockers)) == 1:
            return yaw, xy, world
    return None


def _clutter_body(kind: str, name: str, rng: np.random.Generator, slots: list[_Slot], occupied: dict) -> Body | None:
    size, colors = sample_size(SURFACE_CLUTTER[kind], rng), sample_colors(kind, rng)
    shape = ProceduralShape(kind, size, colors)
    local = parts_bounds(shape.parts())
    slots = [s for s in slots if s.rect.clearance is None or s.rect.clearance >= size[2] + HEADROOM]
    found = _spot(slots, local, occupied, CLUTTER_GAP, rng, 25.0) if slots else None
    if found is None:
        return None
    slot, yaw, xy, world = found
    _occupy(occupied, slot, world)
    return Body(
        name, LABEL_CLUTTER, shape, pose_matrix((float(xy[0]), float(xy[1]), slot.rect.z), yaw), as_bounds(world)
    )


def desk_monitors(
    receptacles: list[ReceptacleSpec], occupied: dict, rt: RoomType, rng: np.random.Generator, start: int
) -> list[Body]:
    """A computer monitor at the back of office desks, placed before the objects."""
    bodies = []
    for r in receptacles:
        if r.category == "desk" and rt.name == "office" and rng.random() < 0.7:
            kind = "monitor"
            size, colors = sample_size(SURFACE_CLUTTER[kind], rng), sample_colors(kind, rng)
            shape = ProceduralShape(kind, size, colors)
            top = r.surfaces[0]
            # The back of the desk is its local +y, in the world the direction its yaw turns +y to.
            back = rotate_xy(np.array([[0.0, 1.0]]), r.yaw_deg)[0]
            centre = np.array([(top.x0 + top.x1) / 2, (top.y0 + top.y1) / 2])
            half_depth = abs(back[0]) * (top.x1 - top.x0) / 2 + abs(back[1]) * (top.y1 - top.y0) / 2
            xy = centre + back * (half_depth - size[1] / 2 - 0.04)
            world = yawed_bounds(parts_bounds(shape.parts()), r.yaw_deg) + [xy[0], xy[1], top.z]
            occupied.setdefault((r.id, 0), []).append(footprint_box(world))
            pose = pose_matrix((float(xy[0]), float(xy[1]), top.z), r.yaw_deg)
            bodies.append(Body(f"monitor-{start + len(bodies)}", LABEL_CLUTTER, shape, pose, as_bounds(world)))
    return bodies


def place_clutter(
    receptacles: list[ReceptacleSpec], occupied: dict, rt: RoomType, amount: float, rng: np.random.Generator, start: int
) -> list[Body]:
    """Distractors on free spots of every receptacle: `amount` per receptacle on average."""
    bodies: list[Body] = []
    if amount <= 0:
        return bodies
    for r in receptacles:
        slots = _slots((r.category,), [r], 0.0)
        for _ in range(int(rng.poisson(amount))):
            kind = rt.clutter[rng.integers(len(rt.clutter))]
            body = _clutter_body(kind, f"clutter-{start + len(bodies)}", rng, slots, occupied)
            if body is not None:
                bodies.append(body)
    return bodies
