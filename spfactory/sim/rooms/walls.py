"""Walls, doors and windows of a room: the shell's bodies and the zones kept free in front of doors."""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import trimesh

from spfactory.sim.meshes.models import jitter_color
from spfactory.sim.rooms.floor import PLACEMENT_TRIES, as_bounds, rects_overlap
from spfactory.sim.rooms.types import RoomType
from spfactory.sim.scene import (
    LABEL_CEILING,
    LABEL_FLOOR,
    LABEL_WALL,
    Body,
    Color,
    Opening,
    Part,
    ReadyParts,
    Rect,
    Room,
    parts_bounds,
)

WALL_THICKNESS = 0.1
DOOR_SWING = 0.9  # depth of the zone kept free in front of a door
DOOR_MARGIN = 0.1  # the zone is this much wider than the door on each side


# wall -> (yaw that turns a piece's back (+y) to it, axis it runs along, whether it is at the
# far end of the other axis)
WALLS: dict[str, tuple[int, int, bool]] = {
    "north": (0, 0, True),
    "south": (180, 0, False),
    "east": (270, 1, True),
    "west": (90, 1, False),
}
OPPOSITE = {"north": "south", "south": "north", "east": "west", "west": "east"}


def wall_length(room: Room, wall: str) -> float:
    return room.width if WALLS[wall][1] == 0 else room.depth


def wall_face(room: Room, wall: str) -> float:
    """The coordinate (y for north/south walls, x for east/west) of a wall's inner face."""
    _, along, at_max = WALLS[wall]
    if along == 0:
        return room.y1 if at_max else room.y0
    return room.x1 if at_max else room.x0


def _wall_box(
    room: Room, wall: str, a0: float, a1: float, z0: float, z1: float, n0: float, n1: float
) -> trimesh.Trimesh:
    """A box spanning [a0, a1] along a wall, [z0, z1] in height and [n0, n1] along the wall's
    inward normal, measured from the wall's inner face (negative: inside the wall)."""
    _, axis, at_max = WALLS[wall]
    face = wall_face(room, wall)
    c0, c1 = (face - n1, face - n0) if at_max else (face + n0, face + n1)
    lo = [a0, c0] if axis == 0 else [c0, a0]
    hi = [a1, c1] if axis == 0 else [c1, a1]
    extents = (hi[0] - lo[0], hi[1] - lo[1], z1 - z0)
    centre = ((lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, (z0 + z1) / 2)
    return trimesh.creation.box(extents, trimesh.transformations.translation_matrix(centre))


def keep_clear_zone(room: Room, wall: str, start: float, end: float) -> Rect:
    """The floor in front of a door or doorway that stays free."""
    box = _wall_box(room, wall, start - DOOR_MARGIN, end + DOOR_MARGIN, 0.0, 0.01, 0.0, DOOR_SWING)
    (x0, y0, _), (x1, y1, _) = box.bounds
    return Rect(float(x0), float(y0), float(x1), float(y1), 0.0)


def place_doors(
    room: Room,
    rt: RoomType,
    rng: np.random.Generator,
    count: int | None = None,
    walls: Sequence[str] = tuple(WALLS),
    existing: Sequence[Opening] = (),
) -> list[Opening]:
    """Closed doors (`count` of them, default drawn from the room type's range) in the given
    walls, their swing zones apart from each other's and from the `existing` openings'."""
    doors: list[Opening] = []
    if count is None:
        count = int(rng.integers(rt.doors[0], rt.doors[1] + 1))
    for _ in range(count if walls else 0):
        for _ in range(PLACEMENT_TRIES):
            wall = str(rng.choice(list(walls)))
            width = float(rng.uniform(*rt.door_width))
            length = wall_length(room, wall)
            if length < width + 0.5:
                continue
            start = float(rng.uniform(0.15, length - 0.15 - width))
            a0 = room.x0 if WALLS[wall][1] == 0 else room.y0
            door = Opening("door", wall, a0 + start, a0 + start + width, 0.0, float(rng.uniform(2.0, 2.1)))
            door = dataclasses.replace(door, keep_clear=keep_clear_zone(room, wall, door.start, door.end))
            if not any(rects_overlap(door.keep_clear, d.keep_clear, 0.3) for d in (*existing, *doors)):
                doors.append(door)
                break
    return doors


@dataclass(frozen=True)
class RoomFinish:
    """How one room of a shell looks, and the openings in its walls."""

    room: Room
    floor_color: Color
    wall_color: Color
    floor_roughness: float
    openings: tuple[Opening, ...]  # its doors, doorways and windows


def room_shell(extent: Room, rooms: Sequence[RoomFinish], rng: np.random.Generator) -> tuple[Body, ...]:
    """The floor ("floor": a slab per room, under the room and its part of the walls), the
    ceiling, every room's four walls ("wall-<room>-<side>": WALL_THICKNESS thick where they are
    outer walls of the extent, half that on inner sides, where the neighbour's half makes up the
    rest) with their openings cut out, and the closed doors ("door-<i>", in room order) and
    window panes ("window-<i>"). Wall, door and window bodies carry their world box."""
    h, t = extent.wall_height, WALL_THICKNESS
    floors, walls, doors, windows = [], [], [], []
    for index, finish in enumerate(rooms):
        room = finish.room
        depth = {w: t if abs(wall_face(room, w) - wall_face(extent, w)) < 1e-6 else t / 2 for w in WALLS}
        x0, x1 = room.x0 - depth["west"], room.x1 + depth["east"]
        y0, y1 = room.y0 - depth["south"], room.y1 + depth["north"]
        floors.append(_slab((x0, y0, -t), (x1, y1, 0.0), finish.floor_color, finish.floor_roughness))
        walls += _room_walls(f"wall-{index}", room, finish.wall_color, finish.openings, depth)
        doors += [(room, o) for o in finish.openings if o.kind == "door"]
        windows += [(room, o) for o in finish.openings if o.kind == "window"]
    bodies = [
        Body("floor", LABEL_FLOOR, ReadyParts(tuple(floors))),
        Body(
            "ceiling",
            LABEL_CEILING,
            ReadyParts(
                (_slab((extent.x0 - t, extent.y0 - t, h), (extent.x1 + t, extent.y1 + t, h + t), (0.92, 0.92, 0.90)),)
            ),
        ),
        *walls,
    ]
    leaf_color = jitter_color([(0.93, 0.93, 0.91), (0.55, 0.38, 0.22), (0.72, 0.56, 0.38)][rng.integers(3)], rng, 0.05)
    for i, (room, door) in enumerate(doors):
        bodies.append(_bounded(f"door-{i}", _door_parts(room, door, leaf_color, bool(rng.random() < 0.5))))
    for i, (room, window) in enumerate(windows):
        bodies.append(_bounded(f"window-{i}", _window_parts(room, window)))
    return tuple(bodies)


def _slab(lo: tuple[float, float, float], hi: tuple[float, float, float], color: Color, rough: float = 0.8) -> Part:
    box = trimesh.creation.box(np.subtract(hi, lo), trimesh.transformations.translation_matrix(np.add(lo, hi) / 2))
    return Part(box, color, roughness=rough)


def _bounded(name: str, parts: Sequence[Part]) -> Body:
    """A wall-labelled static body that knows its world box (its parts are in world coordinates)."""
    return Body(name, LABEL_WALL, ReadyParts(tuple(parts)), bounds=as_bounds(parts_bounds(parts)))


def _room_walls(
    prefix: str, room: Room, color: Color, openings: Sequence[Opening], depth: Mapping[str, float]
) -> list[Body]:
    """A body per side of a room: `depth[side]` thick behind the inner face, running
    WALL_THICKNESS past both ends (closing the corners), with the side's openings cut out."""
    bodies = []
    for wall, (_, axis, _) in WALLS.items():
        a0, a1 = (room.x0, room.x1) if axis == 0 else (room.y0, room.y1)
        a0, a1, n0, h = a0 - WALL_THICKNESS, a1 + WALL_THICKNESS, -depth[wall], room.wall_height
        parts = []
        for o in sorted((o for o in openings if o.wall == wall), key=lambda o: o.start):
            parts.append(Part(_wall_box(room, wall, a0, o.start, 0.0, h, n0, 0.0), color))
            if o.bottom > 0:
                parts.append(Part(_wall_box(room, wall, o.start, o.end, 0.0, o.bottom, n0, 0.0), color))
            parts.append(Part(_wall_box(room, wall, o.start, o.end, o.top, h, n0, 0.0), color))
            a0 = o.end
        parts.append(Part(_wall_box(room, wall, a0, a1, 0.0, h, n0, 0.0), color))
        bodies.append(_bounded(f"{prefix}-{wall}", parts))
    return bodies


_TRIM: Color = (0.94, 0.94, 0.92)
_HANDLE: Color = (0.62, 0.63, 0.65)
_SKY: Color = (0.86, 0.93, 1.0)


def _door_parts(room: Room, door: Opening, leaf_color: Color, latch_at_end: bool) -> list[Part]:
    """A closed leaf 1 cm behind the wall face, a frame proud of the wall, a lever handle."""
    s, e, top = door.start, door.end, door.top
    trim = 0.07
    latch = e - 0.07 if latch_at_end else s + 0.07
    lever = (latch - 0.12, latch) if latch_at_end else (latch, latch + 0.12)

    def box(a0: float, a1: float, z0: float, z1: float, n0: float, n1: float) -> trimesh.Trimesh:
        return _wall_box(room, door.wall, a0, a1, z0, z1, n0, n1)

    return [
        Part(box(s, e, 0.0, top, -0.05, -0.01), leaf_color, roughness=0.6),
        Part(box(s - trim, s, 0.0, top + trim, 0.0, 0.015), _TRIM, roughness=0.5),
        Part(box(e, e + trim, 0.0, top + trim, 0.0, 0.015), _TRIM, roughness=0.5),
        Part(box(s, e, top, top + trim, 0.0, 0.015), _TRIM, roughness=0.5),
        Part(box(latch - 0.02, latch + 0.02, 0.95, 1.08, -0.01, 0.0), _HANDLE, False, 0.3, 0.5),
        Part(box(latch - 0.01, latch + 0.01, 1.0, 1.025, -0.01, 0.05), _HANDLE, False, 0.3, 0.5),
        Part(box(*lever, 1.0, 1.025, 0.035, 0.055), _HANDLE, False, 0.3, 0.5),
    ]


def _window_parts(room: Room, window: Opening) -> list[Part]:
    """A pane of sky 6 cm inside the wall, in a white frame with a middle bar on wide windows."""
    s, e, b, top = window.start, window.end, window.bottom, window.top
    f = 0.05

    def box(a0: float, a1: float, z0: float, z1: float, n0: float, n1: float) -> trimesh.Trimesh:
        return _wall_box(room, window.wall, a0, a1, z0, z1, n0, n1)

    parts = [
        Part(box(s, e, b, top, -0.07, -0.06), _SKY, roughness=0.1),
        Part(box(s, e, b, b + f, -0.06, -0.03), _TRIM, roughness=0.5),
        Part(box(s, e, top - f, top, -0.06, -0.03), _TRIM, roughness=0.5),
        Part(box(s, s + f, b, top, -0.06, -0.03), _TRIM, roughness=0.5),
        Part(box(e - f, e, b, top, -0.06, -0.03), _TRIM, roughness=0.5),
    ]
    if e - s > 1.0:
        mid = (s + e) / 2
        parts.append(Part(box(mid - 0.025, mid + 0.025, b, top, -0.06, -0.035), _TRIM, roughness=0.5))
    return parts
