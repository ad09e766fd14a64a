"""Placing a room program's furniture groups against walls, in corners or free-standing."""

from __future__ import annotations

import logging
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from spfactory.sim.catalog import RECEPTACLE_CATEGORIES
from spfactory.sim.meshes.models import sample_colors
from spfactory.sim.rooms.floor import (
    PLACEMENT_TRIES,
    blocks_robot,
    box_gap,
    floor_regions,
    footprint_box,
    free_floor,
    rects_overlap,
    yawed_bounds,
)
from spfactory.sim.rooms.groups import GROUPS, Context, Group, Piece, sized
from spfactory.sim.rooms.types import RoomType
from spfactory.sim.rooms.walls import WALLS, place_doors, wall_face, wall_length
from spfactory.sim.scene import Opening, Rect, Room, parts_bounds, pose_matrix, rotate_xy

log = logging.getLogger(__name__)


WALKING_CLEARANCE = 0.6  # between pieces of different furniture groups
WALL_GAP = 0.01  # pieces against a wall stand this far from it
LAYOUT_ATTEMPTS = 12


@dataclass
class _Placed:
    piece: Piece
    group: int
    yaw: float  # world
    position: tuple[float, float, float]
    bounds: np.ndarray  # (2, 3) world

    @property
    def footprint(self) -> np.ndarray:
        return footprint_box(self.bounds)

    @property
    def blocks(self) -> bool:
        return blocks_robot(self.bounds)

    @property
    def pose(self) -> np.ndarray:
        return pose_matrix(self.position, self.yaw)


def _piece_bounds(piece: Piece, yaw: float) -> np.ndarray:
    return yawed_bounds(parts_bounds(piece.parts), yaw)


class RoomLayout:
    """A room being furnished: what stands where, and what must stay free. `doors` are its doors
    and doorways; windows go in `window_walls` only (a home's outer walls)."""

    def __init__(
        self,
        room: Room,
        room_type: RoomType,
        doors: Sequence[Opening],
        rng: np.random.Generator,
        window_walls: Sequence[str] = tuple(WALLS),
    ) -> None:
        self.room, self.room_type, self.doors, self.rng = room, room_type, list(doors), rng
        self.window_walls = tuple(window_walls)
        self.windows: list[Opening] = []
        self.placed: list[_Placed] = []
        self.groups = 0

    def place(self, group: Group) -> str | None:
        """Place a group somewhere it fits; returns the wall its back is at ("" when free-standing),
        or None when it fits nowhere."""
        for attempt in range(PLACEMENT_TRIES):
            if group.mode == "free":
                wall = ""
            elif group.walls and attempt < PLACEMENT_TRIES // 2:
                wall = group.walls[int(self.rng.integers(len(group.walls)))]
            else:
                wall = str(self.rng.choice(list(WALLS)))
            mirrored = group.mode != "free" and self.rng.random() < 0.5
            candidate = self._candidate(group, wall, mirrored)
            if candidate is not None and self.fits(candidate):
                self.placed += candidate
                self.groups += 1
                return wall
        return None

    def _candidate(self, group: Group, wall: str, mirrored: bool) -> list[_Placed] | None:
        sign = -1.0 if mirrored else 1.0
        local = [((sign * p.x, p.y), (-p.yaw if mirrored else p.yaw) % 360) for p in group.pieces]
        room, rng = self.room, self.rng
        group_yaw = int(rng.integers(4)) * 90 if wall == "" else WALLS[wall][0]
        rel = []
        for p, (xy, yaw) in zip(group.pieces, local, strict=True):
            offset = rotate_xy(np.array([xy]), group_yaw)[0]
            rel.append(_piece_bounds(p, group_yaw + yaw) + [offset[0], offset[1], p.z])
        lo_rel = np.min([b[0] for b in rel], axis=0)
        hi_rel = np.max([b[1] for b in rel], axis=0)
        extent = np.array([room.width, room.depth])
        if wall == "":
            lo = WALKING_CLEARANCE - lo_rel[:2]
            hi = extent - WALKING_CLEARANCE - hi_rel[:2]
            if np.any(hi < lo):
                return None
            t = rng.uniform(lo, hi)
        else:
            _, along, at_max = WALLS[wall]
            across = 1 - along
            lo, hi = WALL_GAP - lo_rel[along], extent[along] - WALL_GAP - hi_rel[along]
            if hi < lo:
                return None
            t = np.zeros(2)
            if group.mode == "corner":  # the end of the wall that the group's left side (-x) faces
                left = rotate_xy(np.array([[-sign, 0.0]]), group_yaw)[0][along]
                t[along] = lo if left < 0 else hi
            else:
                t[along] = rng.uniform(lo, hi)
            t[across] = extent[across] - WALL_GAP - hi_rel[across] if at_max else WALL_GAP - lo_rel[across]
        t += [room.x0, room.y0]
        placed = []
        for p, (xy, yaw), bounds in zip(group.pieces, local, rel, strict=True):
            offset = rotate_xy(np.array([xy]), group_yaw)[0]
            position = (float(t[0] + offset[0]), float(t[1] + offset[1]), p.z)
            world = bounds + [t[0], t[1], 0.0]
            placed.append(_Placed(p, self.groups, float((group_yaw + yaw) % 360), position, world))
        return placed

    def fits(self, candidate: list[_Placed]) -> bool:
        room = self.room
        for c in candidate:
            (x0, y0, _), (x1, y1, z1) = c.bounds
            if x0 < room.x0 - 1e-6 or y0 < room.y0 - 1e-6 or x1 > room.x1 + 1e-6 or y1 > room.y1 + 1e-6:
                return False
            if z1 > room.wall_height - 0.05:
                return False
            box = Rect(x0, y0, x1, y1, 0.0)
            if any(rects_overlap(box, d.keep_clear) for d in self.doors):
                return False
            if any(self._blocks_window(c, w) for w in self.windows):
                return False
            for other in self.placed:
                if c.blocks and other.blocks:
                    if box_gap(c.footprint, other.footprint) < WALKING_CLEARANCE - 1e-9:
                        return False
                elif box_gap(c.footprint, other.footprint) < 0 and _z_overlap(c.bounds, other.bounds):
                    return False
        footprints = [p.footprint for p in (*self.placed, *candidate) if p.blocks]
        return floor_regions(free_floor(room, footprints)) == 1

    def _blocks_window(self, item: _Placed, window: Opening) -> bool:
        """Whether something stands in front of a window, higher than its bottom."""
        _, along, at_max = WALLS[window.wall]
        across, face = 1 - along, wall_face(self.room, window.wall)
        lo, hi = item.bounds
        near = (face - hi[across] < 0.45) if at_max else (lo[across] - face < 0.45)
        overlaps = lo[along] < window.end + 0.05 and hi[along] > window.start - 0.05
        return bool(near and overlaps and hi[2] > window.bottom - 0.03 and lo[2] < window.top + 0.05)

    def add_windows(self, rt: RoomType, ctx: Context) -> None:
        """Windows on free stretches of wall, some with a sill (a receptacle) under them."""
        rng = self.rng
        count = int(rng.integers(rt.windows[0], rt.windows[1] + 1))
        for _ in range(count if self.window_walls else 0):
            with_sill = rng.random() < rt.sill_probability
            for _ in range(PLACEMENT_TRIES):
                window = self._window(rt, rng)
                if window is None:
                    continue
                sill = self._sill(window, ctx) if with_sill else []
                if with_sill and not sill:
                    continue
                self.windows.append(window)
                if sill:
                    self.placed += sill
                    self.groups += 1
                break

    def _window(self, rt: RoomType, rng: np.random.Generator) -> Opening | None:
        wall = str(rng.choice(list(self.window_walls)))
        length = wall_length(self.room, wall)
        width = float(min(rng.uniform(*rt.window_width), length - 0.8))
        if width < 0.5:
            return None
        a0 = self.room.x0 if WALLS[wall][1] == 0 else self.room.y0
        start = a0 + float(rng.uniform(0.35, length - 0.35 - width))
        bottom = float(rng.uniform(*rt.window_bottom))
        top = float(min(self.room.wall_height - 0.25, bottom + rng.uniform(1.0, 1.4)))
        window = Opening("window", wall, start, start + width, bottom, top)
        for o in (*self.doors, *self.windows):
            if o.wall == wall and o.start < window.end + 0.4 and o.end > window.start - 0.4:
                return None
        if any(self._blocks_window(p, window) for p in self.placed):
            return None
        return window

    def _sill(self, window: Opening, ctx: Context) -> list[_Placed]:
        """A sill a little wider than the window, flush with the wall under it (if it fits)."""
        width = window.end - window.start + 0.1
        lo, hi = RECEPTACLE_CATEGORIES["window sill"].width
        if not lo <= width <= hi:
            return []
        variant, (_, depth, _) = sized("window sill", ctx)
        sill = Piece("window sill", (width, depth, window.bottom), sample_colors("window sill", ctx.rng), variant)
        yaw, along, at_max = WALLS[window.wall]
        across = 1 - along
        centre = np.zeros(2)
        centre[along] = (window.start + window.end) / 2
        face = wall_face(self.room, window.wall)
        centre[across] = face - depth / 2 if at_max else face + depth / 2
        bounds = _piece_bounds(sill, yaw) + [centre[0], centre[1], 0.0]
        placed = [_Placed(sill, self.groups, float(yaw), (float(centre[0]), float(centre[1]), 0.0), bounds)]
        return placed if self.fits(placed) else []


def _z_overlap(a: np.ndarray, b: np.ndarray) -> bool:
    return bool(a[0][2] < b[1][2] and b[0][2] < a[1][2])


def furnish_new_room(rt: RoomType, rng: np.random.Generator, wall_height: float) -> RoomLayout:
    """A room of this type with its program placed, then its windows; tries new room sizes
    (and doors) until the whole program fits."""
    for attempt in range(LAYOUT_ATTEMPTS):
        room = Room(0.0, 0.0, float(rng.uniform(*rt.width)), float(rng.uniform(*rt.depth)), wall_height)
        last = attempt == LAYOUT_ATTEMPTS - 1  # keeps what fitted
        layout = furnish_room(rt, room, place_doors(room, rt, rng), rng, attempts=1, partial=last)
        if layout is not None:
            break
    return layout


def furnish_room(
    rt: RoomType,
    room: Room,
    doors: Sequence[Opening],
    rng: np.random.Generator,
    window_walls: Sequence[str] = tuple(WALLS),
    attempts: int = LAYOUT_ATTEMPTS,
    partial: bool = False,
) -> RoomLayout | None:
    """A given rectangle with given doors and doorways furnished by the room type's program,
    then its windows (in `window_walls`); None when a required group fitted in none of the
    `attempts` (with `partial`, the last try is kept as it is)."""
    for attempt in range(attempts):
        layout = RoomLayout(room, rt, doors, rng, window_walls)
        ctx = Context(rng, room, sample_colors("table", rng), {})
        complete = _place_program(rt, layout, ctx)
        if complete or (partial and attempt == attempts - 1):
            if not complete:
                log.warning("%s: the furniture program did not fit in %.1f x %.1f m", rt.name, room.width, room.depth)
            layout.add_windows(rt, ctx)
            return layout
    return None


def _place_program(rt: RoomType, layout: RoomLayout, ctx: Context) -> bool:
    """Place the program's groups in order; False as soon as a required one fits nowhere."""
    for entry in rt.program:
        if ctx.rng.random() >= entry.probability:
            continue
        for _ in range(int(ctx.rng.integers(entry.count[0], entry.count[1] + 1))):
            group = GROUPS[entry.group].build(ctx)
            wall = layout.place(group)
            if wall is not None:
                ctx.group_walls[group.name] = wall
            elif entry.probability >= 1.0:
                return False
    return True
