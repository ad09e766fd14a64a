"""Furniture groups: pieces in a group frame whose back (+y) is the wall."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np

from spfactory.sim.catalog import FURNITURE, RECEPTACLE_CATEGORIES, ClutterCategory, Range
from spfactory.sim.meshes.models import ProceduralShape, category_of, sample_colors, sample_size, sample_variant
from spfactory.sim.meshes.receptacles import build_receptacle
from spfactory.sim.rooms.types import ROOM_TYPES
from spfactory.sim.rooms.walls import OPPOSITE
from spfactory.sim.scene import Colors, Part, Rect, Room, Size, rotate_xy


@dataclass
class Piece:
    """One piece of furniture (a receptacle when its category is one) placed in its group's frame."""

    category: str
    size: Size
    colors: Colors
    variant: int = 0
    x: float = 0.0
    y: float = 0.0
    yaw: int = 0
    z: float = 0.0  # lifted off the floor: wall cabinets, a TV on its stand
    clearance: float | None = None  # free height over its surfaces (wall cabinets above a counter)
    parts: list[Part] = field(init=False)
    surfaces: list[Rect] = field(init=False)

    def __post_init__(self) -> None:
        if self.receptacle:
            model = build_receptacle(self.category, self.size, self.colors, self.variant)
            self.parts, self.surfaces = model.parts, model.surfaces
        else:
            self.parts, self.surfaces = ProceduralShape(self.category, self.size, self.colors).parts(), []

    @property
    def receptacle(self) -> bool:
        return self.category in RECEPTACLE_CATEGORIES

    @property
    def shape(self) -> ProceduralShape:
        return ProceduralShape(self.category, self.size, self.colors, self.variant)


@dataclass
class Group:
    name: str
    pieces: list[Piece]
    mode: str  # "wall": back to a wall; "corner": back to a wall, left side (-x) to the next; "free"
    walls: tuple[str, ...] = ()  # walls to try first


@dataclass
class Context:
    rng: np.random.Generator
    room: Room
    wood: Colors  # the room's furniture wood, shared by pieces that belong together
    group_walls: dict[str, str]  # wall each placed group's back is at


def sized(category: str, ctx: Context, variant: int | None = None, **limits: Range) -> tuple[int, Size]:
    """A variant and a size of a category, the size optionally limited (e.g. width=(1.0, 1.4))."""
    cat = category_of(category)
    if variant is None:
        variant = 0 if isinstance(cat, ClutterCategory) else sample_variant(cat, ctx.rng)
    size = list(sample_size(cat, ctx.rng, variant))
    for axis, (lo, hi) in limits.items():
        i = ("width", "depth", "height").index(axis)
        size[i] = float(np.clip(size[i], lo, hi))
    if not isinstance(cat, ClutterCategory) and cat.variants[variant].square_footprint:
        size[1] = size[0]
    return variant, tuple(size)


def _piece(
    category: str, ctx: Context, colors: Colors | None = None, variant: int | None = None, **limits: Range
) -> Piece:
    variant, size = sized(category, ctx, variant, **limits)
    return Piece(category, size, colors or sample_colors(category, ctx.rng), variant)


def _single(category: str, **limits: Range) -> Callable[[Context], Group]:
    """A group of one piece against a wall."""

    def build(ctx: Context) -> Group:
        colors = ctx.wood if category in ("chest of drawers", "bookshelf", "shelf") and ctx.rng.random() < 0.5 else None
        return Group(category, [_piece(category, ctx, colors, **limits)], "wall")

    return build


def _bed_group(ctx: Context) -> Group:
    rng = ctx.rng
    short = min(ctx.room.width, ctx.room.depth)
    bed = _piece("bed", ctx, (ctx.wood[0], sample_colors("bed", rng)[1]), width=(0.95, 1.95 if short > 3.6 else 1.5))
    w, d, _ = bed.size
    pieces = [bed]
    stand_variant, stand_size = sized("nightstand", ctx)
    sides = [-1, 1] if rng.random() < 0.65 else [int(rng.choice([-1, 1]))]
    for sx in sides:
        gap = float(rng.uniform(0.03, 0.08))
        stand = Piece("nightstand", stand_size, ctx.wood, stand_variant)
        stand.x, stand.y = sx * (w / 2 + gap + stand_size[0] / 2), d / 2 - stand_size[1] / 2
        pieces.append(stand)
    if rng.random() < 0.3:
        bench = _piece("bench", ctx, width=(0.9, min(1.5, w)))
        bench.y = -d / 2 - float(rng.uniform(0.08, 0.2)) - bench.size[1] / 2
        pieces.append(bench)
    return Group("bed", pieces, "wall")


def _seating_group(ctx: Context) -> Group:
    """A couch facing a coffee table, maybe an end table beside it and armchairs at the table."""
    rng = ctx.rng
    couch = _piece("couch", ctx)
    cw, cd, _ = couch.size
    table = _piece("coffee table", ctx, ctx.wood, width=(0.7, min(1.3, cw - 0.3)))
    tw, td, _ = table.size
    table.y = -cd / 2 - float(rng.uniform(0.28, 0.33)) - td / 2
    pieces = [couch, table]
    if rng.random() < 0.5:
        pieces.append(_rug(ctx, (0.0, table.y), (cw + 0.2, td + 1.0)))
    if rng.random() < 0.5:
        end = _piece("end table", ctx, ctx.wood)
        end.x = float(rng.choice([-1, 1])) * (cw / 2 + float(rng.uniform(0.03, 0.08)) + end.size[0] / 2)
        end.y = cd / 2 - end.size[1] / 2
        pieces.append(end)
    chairs = int(rng.choice([0, 1, 2], p=[0.45, 0.4, 0.15]))
    if chairs:
        variant, size = sized("armchair", ctx)
        colors = sample_colors("armchair", rng)
        free_sides = [s for s in (-1, 1) if not any(p.category == "end table" and np.sign(p.x) == s for p in pieces)]
        sides = free_sides[:chairs] if chairs < 2 else [-1, 1]
        for sx in sides:
            chair = Piece("armchair", size, colors, variant)
            chair.x = sx * (tw / 2 + float(rng.uniform(0.28, 0.33)) + size[1] / 2)
            chair.y = table.y
            chair.yaw = 90 if sx < 0 else 270  # facing the table
            pieces.append(chair)
    mode = "wall" if rng.random() < 0.8 else "free"
    return Group("seating", pieces, mode)


def _small_couch_group(ctx: Context) -> Group:
    return Group("small couch", [_piece("couch", ctx, width=(1.4, 1.7))], "wall")


def _rug(ctx: Context, centre: tuple[float, float], size: tuple[float, float]) -> Piece:
    w = float(np.clip(size[0], *FURNITURE["rug"].width))
    d = float(np.clip(size[1], *FURNITURE["rug"].depth))
    rug = Piece("rug", (w, d, FURNITURE["rug"].height[0]), sample_colors("rug", ctx.rng))
    rug.x, rug.y = centre
    return rug


def _tv_group(ctx: Context) -> Group:
    stand = _piece("tv stand", ctx)
    tv = _piece("tv", ctx, width=(0.9, min(1.45, stand.size[0] - 0.1)))
    tv.z = stand.size[2]
    tv.y = stand.size[1] / 2 - tv.size[1] / 2 - 0.03
    seating = ctx.group_walls.get("seating")
    return Group("tv", [stand, tv], "wall", (OPPOSITE[seating],) if seating else ())


def _reading_corner(ctx: Context) -> Group:
    chair = _piece("armchair", ctx)
    pieces = [chair]
    if ctx.rng.random() < 0.7:
        end = _piece("end table", ctx, ctx.wood)
        end.x = float(ctx.rng.choice([-1, 1])) * (
            chair.size[0] / 2 + float(ctx.rng.uniform(0.04, 0.1)) + end.size[0] / 2
        )
        end.y = chair.size[1] / 2 - end.size[1] / 2
        pieces.append(end)
    return Group("reading corner", pieces, "corner" if ctx.rng.random() < 0.6 else "wall")


def _desk_group(ctx: Context) -> Group:
    desk = _piece("desk", ctx, ctx.wood if ctx.rng.random() < 0.5 else None)
    chair_kind = "office chair" if ctx.rng.random() < 0.7 else "dining chair"
    chair = _piece(chair_kind, ctx)
    chair.yaw = 180  # facing the desk
    chair.y = -desk.size[1] / 2 - float(ctx.rng.uniform(0.0, 0.06)) - chair.size[1] / 2
    return Group("desk", [desk, chair], "wall")


def _table_group(ctx: Context, kitchen: bool) -> Group:
    """A table with chairs around it (and sometimes a bench on one side)."""
    rng = ctx.rng
    short = min(ctx.room.width, ctx.room.depth)
    width = (0.8, 1.3) if kitchen else (1.2, min(2.0, short - 1.6))
    table = _piece("table", ctx, ctx.wood, width=width, depth=(0.75, 0.9 if kitchen else 1.0))
    tw, td, _ = table.size
    against_wall = kitchen and rng.random() < 0.4
    variant, chair_size = sized("dining chair", ctx)
    chair_colors = (ctx.wood[0], sample_colors("dining chair", rng)[1])
    cw, cd, _ = chair_size
    pieces = [table]
    sides = [-1] if against_wall else [-1, 1]
    bench_side = int(rng.choice(sides)) if not kitchen and rng.random() < 0.3 else 0
    for sy in sides:
        gap = float(rng.uniform(0.0, 0.05))
        if sy == bench_side:
            bench = _piece("bench", ctx, ctx.wood, width=(0.9, min(1.5, tw - 0.1)))
            bench.y = sy * (td / 2 + gap + bench.size[1] / 2)
            pieces.append(bench)
            continue
        for x in _chair_positions(tw, cw):
            chair = Piece("dining chair", chair_size, chair_colors, variant)
            chair.x, chair.y = x, sy * (td / 2 + gap + cd / 2)
            chair.yaw = 180 if sy < 0 else 0  # facing the table
            pieces.append(chair)
    if tw >= 1.4 and td >= 0.8 and rng.random() < 0.5:
        for sx in (-1, 1):
            chair = Piece("dining chair", chair_size, chair_colors, variant)
            chair.x, chair.yaw = sx * (tw / 2 + 0.03 + cd / 2), 270 if sx > 0 else 90
            pieces.append(chair)
    if not kitchen and rng.random() < 0.3:
        pieces.append(_rug(ctx, (0.0, 0.0), (tw + 1.3, td + 1.3)))
    if against_wall:  # the table's back edge is the group's back
        return Group("kitchen table", pieces, "wall")
    return Group("kitchen table" if kitchen else "dining table", pieces, "free")


def _chair_positions(table_width: float, chair_width: float) -> list[float]:
    """Chair centres along a table side, at most 0.3 m apart (no walkable pocket between them)."""
    span = table_width - chair_width
    n = max(1, int(np.ceil(span / (chair_width + 0.3))) + 1)
    while n > 1 and span / (n - 1) < chair_width:
        n -= 1
    return [0.0] if n == 1 else [float(x) for x in np.linspace(-span / 2, span / 2, n)]


def _counters_group(ctx: Context) -> Group:
    """Kitchen counters along one wall or two (an L in a corner), a fridge, wall cabinets."""
    rng = ctx.rng
    short = min(ctx.room.width, ctx.room.depth)
    fronts, worktop = sample_colors("kitchen counter", rng)
    colors = (fronts, worktop)
    depth = float(rng.uniform(0.6, 0.65))
    height = float(rng.uniform(0.88, 0.93))
    corner = rng.random() < 0.5
    run = float(rng.uniform(1.8, max(1.9, min(3.2, short - 0.3))))
    pieces: list[Piece] = []
    if corner:
        # One leg along the back wall from the corner, the other along the left wall.
        a = Piece("kitchen counter", (run, depth, height), colors, 1)
        a.x, a.y = run / 2, -depth / 2
        leg = float(rng.uniform(1.2, max(1.3, min(2.4, short - depth - 1.2))))
        b = Piece("kitchen counter", (leg, depth, height), colors, int(rng.choice([0, 2])))
        b.x, b.y, b.yaw = depth / 2, -depth - leg / 2, 90
        pieces += [a, b]
    elif run < 2.2:  # one counter with the sink
        a = Piece("kitchen counter", (run, depth, height), colors, 1)
        a.x, a.y = run / 2, -depth / 2
        pieces.append(a)
    else:  # a counter with the sink, then one with the hob (or plain cabinets)
        first = float(rng.uniform(1.2, run - 1.0))
        a = Piece("kitchen counter", (first, depth, height), colors, 1)
        b = Piece("kitchen counter", (run - first, depth, height), colors, 2 if run - first >= 1.2 else 0)
        a.x, a.y = first / 2, -depth / 2
        b.x, b.y = first + (run - first) / 2, -depth / 2
        pieces += [a, b]
    if rng.random() < 0.7:
        fridge = _piece("fridge", ctx)
        fridge.x, fridge.y = run + 0.02 + fridge.size[0] / 2, -fridge.size[1] / 2
        pieces.append(fridge)
    if rng.random() < 0.6:
        bottom = height + float(rng.uniform(0.52, 0.6))
        cab_h = float(min(0.72, ctx.room.wall_height - 0.12 - bottom))
        for counter in [p for p in pieces if p.category == "kitchen counter"]:
            cab = Piece("upper cabinet", (counter.size[0], 0.33, cab_h), (fronts, fronts))
            cab.yaw, cab.z = counter.yaw, bottom
            offset = rotate_xy(np.array([[0.0, (depth - 0.33) / 2]]), counter.yaw)[0]
            cab.x, cab.y = counter.x + float(offset[0]), counter.y + float(offset[1])
            counter.clearance = bottom - height
            pieces.append(cab)
    return Group("counters", pieces, "corner" if corner else "wall")


def _vanity_group(ctx: Context) -> Group:
    """A vanity (a kitchen counter with a basin) under a mirror, the toilet beside it."""
    vanity = _piece("kitchen counter", ctx, variant=3)
    w, d, h = vanity.size
    mirror = _piece("mirror", ctx, width=(0.5, w))
    mirror.z = h + 0.25
    mirror.y = d / 2 - mirror.size[1] / 2
    toilet = _piece("toilet", ctx)
    toilet.x = float(ctx.rng.choice([-1, 1])) * (w / 2 + float(ctx.rng.uniform(0.2, 0.3)) + toilet.size[0] / 2)
    toilet.y = d / 2 - toilet.size[1] / 2
    return Group("vanity", [vanity, mirror, toilet], "wall")


def _bathtub_group(ctx: Context) -> Group:
    short = min(ctx.room.width, ctx.room.depth)
    return Group("bathtub", [_piece("bathtub", ctx, width=(1.5, max(1.5, short - 0.05)))], "corner")


GroupBuilder = Callable[[Context], Group]


@dataclass(frozen=True)
class GroupKind:
    build: GroupBuilder
    receptacles: tuple[str, ...]  # receptacle categories every such group has
    maybe: tuple[str, ...] = ()  # ones it sometimes has


GROUPS: dict[str, GroupKind] = {
    "bed": GroupKind(_bed_group, ("bed", "nightstand"), ("bench",)),
    "seating": GroupKind(_seating_group, ("couch", "coffee table"), ("end table", "armchair")),
    "small couch": GroupKind(_small_couch_group, ("couch",)),
    "tv": GroupKind(_tv_group, ()),
    "reading corner": GroupKind(_reading_corner, ("armchair",), ("end table",)),
    "desk": GroupKind(_desk_group, ("desk",)),
    "dining table": GroupKind(lambda ctx: _table_group(ctx, kitchen=False), ("table",), ("bench",)),
    "kitchen table": GroupKind(lambda ctx: _table_group(ctx, kitchen=True), ("table",)),
    "counters": GroupKind(_counters_group, ("kitchen counter",)),
    "vanity": GroupKind(_vanity_group, ("kitchen counter",)),
    "bathtub": GroupKind(_bathtub_group, ()),
    "wardrobe": GroupKind(_single("wardrobe"), ()),
    "chest of drawers": GroupKind(_single("chest of drawers"), ("chest of drawers",)),
    "bookshelf": GroupKind(_single("bookshelf"), ("bookshelf",)),
    "shelf": GroupKind(_single("shelf"), ("shelf",)),
    "bathroom shelf": GroupKind(_single("shelf", width=(0.6, 0.8), depth=(0.28, 0.35)), ("shelf",)),
    "pantry": GroupKind(_single("pantry"), ("pantry",)),
    "mantle": GroupKind(_single("mantle"), ("mantle",)),
}


def program_receptacles(room_type: str) -> tuple[set[str], set[str]]:
    """(receptacle categories every room of this type has, ones it may have)."""
    rt = ROOM_TYPES[room_type]
    always = {c for e in rt.program if e.probability >= 1.0 for c in GROUPS[e.group].receptacles}
    maybe = {c for e in rt.program for c in (*GROUPS[e.group].receptacles, *GROUPS[e.group].maybe)} - always
    if rt.sill_probability > 0 and rt.windows[1] > 0:
        maybe.add("window sill")
    return always, maybe
