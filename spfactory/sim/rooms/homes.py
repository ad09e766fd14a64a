"""Procedural homes: several rooms of spfactory.sim.rooms.types' room types in one scene.

A home is a rectangle of rooms in one of two plans, with inner walls WALL_THICKNESS thick:
- slicing: the rectangle is cut recursively, each cut across the longer side of its part, at the
  share of the target floor areas (drawn from each room type's size ranges) of the rooms on
  either side;
- hallway (HALLWAY_PROBABILITY, 3 rooms or more): the rooms in two rows, south and north of a
  hallway (an unfurnished room with no objects) that runs the home's length.
Rooms that share a long enough stretch of wall may get an open doorway (no leaf, DOORWAY_WIDTH
wide); the doorways form a spanning tree grown from the living room, through the hallway where
there is one, in which a bathroom is entered from one room only, sometimes plus one doorway
that closes a loop. The front
door (a closed leaf, like a single room's doors) is in an outer wall of the living room, sometimes
a back door in the kitchen's. Each room is furnished by its type's program (furnish.furnish_room)
with every doorway's zone kept free on both sides; windows go in outer walls only. A plan whose
programs do not fit, or whose free floor is not one region, is drawn again.

`generate_home` returns one SceneSpec: `room` is the home's extent, `rooms` the rooms with their
types, `doorways` the openings between them, `room_type` "home". Deterministic in (scene id,
seed, arguments), like generate_scene.
"""

from __future__ import annotations

import logging
from collections.abc import Mapping, Sequence

import numpy as np

from spfactory.sim.rooms.floor import blocks_robot, floor_regions, free_floor
from spfactory.sim.rooms.furnish import RoomLayout, furnish_room
from spfactory.sim.rooms.generate import checked_categories, furnished_scene
from spfactory.sim.rooms.types import MAX_ROOMS, ROOM_TYPES, RoomType, belongs
from spfactory.sim.rooms.walls import WALL_THICKNESS, WALLS, keep_clear_zone, place_doors, wall_face
from spfactory.sim.scene import FLOOR_ID, LABEL_WALL, Doorway, Opening, Room, SceneSpec, scene_rng

log = logging.getLogger(__name__)


CORE_ROOMS = ("living room", "kitchen", "bedroom", "bathroom")  # the first rooms of an n-room home
EXTRA_ROOMS = ("bedroom", "office", "dining room", "bathroom")  # what further rooms are drawn from
DOORWAY_WIDTH = (0.85, 1.0)
DOORWAY_JAMB = 0.3  # a doorway stays this far from the ends of the wall two rooms share
DOORWAY_APART = 0.3  # zones kept free in front of two openings of a room stay this far apart
HALLWAY_PROBABILITY = 0.5  # homes of 3 or more rooms: rooms in two rows on either side of a hallway
HALLWAY_WIDTH = (1.1, 1.5)
LOOP_PROBABILITY = 0.35  # one doorway more than the spanning tree needs
BACK_DOOR_PROBABILITY = 0.3
MAX_ASPECT = 2.2  # a room's long side over its short side
PLAN_ATTEMPTS = 40  # floor plans drawn until one has fitting room sizes and joined rooms
HOME_ATTEMPTS = 8  # plans furnished until every program fits and the free floor is one region
FURNISH_ATTEMPTS = 3  # tries of a room's program in its rectangle
_EPS = 1e-6

# A hallway is furnished by nothing and holds no objects; it is no ROOM_TYPES entry, so single
# rooms are never hallways.
HALLWAY = RoomType(
    "hallway",
    HALLWAY_WIDTH,
    (2.0, 15.0),
    program=(),
    objects=(),
    clutter=(),
    floor_colors=((0.55, 0.42, 0.30), (0.62, 0.50, 0.38), (0.72, 0.72, 0.70)),
    wall_colors=((0.88, 0.86, 0.80), (0.88, 0.88, 0.88)),
    doors=(1, 1),
    windows=(0, 1),
    sill_probability=0.0,
)


def generate_home(
    scene_id: str,
    seed: int,
    num_objects: int = 12,
    categories: Sequence[str] | None = None,
    rooms: int | Sequence[str] | None = None,
    clutter: float = 1.0,
    room_type_weights: Mapping[str, float] | None = None,
) -> SceneSpec:
    """A furnished home with up to `num_objects` objects over its rooms.

    `rooms`: the room types (a list), or how many rooms (1 to MAX_ROOMS; default drawn from 3 to
    5): a living room, a kitchen, a bedroom and a bathroom first, further rooms drawn by
    `room_type_weights` (default: the types' weights) among EXTRA_ROOMS. A type whose weight is 0
    is left out. `categories` and `clutter` are as in generate_scene; objects go only in rooms
    they belong in (ValueError when no room holds any of the categories).
    """
    categories = checked_categories(categories, clutter)
    rng = scene_rng(scene_id, seed)
    types = home_room_types(rooms, room_type_weights, rng)
    if not any(_holds_any(t, categories) for t in types):
        raise ValueError(f"no room of this home ({', '.join(types)}) has a place for any of {list(categories)}")
    wall_height = float(rng.uniform(2.4, 2.7))
    for attempt in range(HOME_ATTEMPTS):
        last = attempt == HOME_ATTEMPTS - 1
        home = _furnished_home(types, wall_height, rng, partial=last)
        if home is None:
            continue
        extent, layouts, doorways = home
        spec = furnished_scene(scene_id, seed, extent, layouts, rng, categories, num_objects, clutter, "home", doorways)
        joined = home_floor_regions(spec) == 1
        if joined or last:
            if not joined:
                log.warning("home %s seed %d: the free floor is not one region", scene_id, seed)
            return spec
    raise ValueError(f"home {scene_id}: found no floor plan with doorways for {', '.join(types)}")


def home_room_types(
    rooms: int | Sequence[str] | None, weights: Mapping[str, float] | None, rng: np.random.Generator
) -> list[str]:
    """The room types of a home (see generate_home)."""
    if rooms is not None and not isinstance(rooms, int):
        unknown = sorted(set(rooms) - set(ROOM_TYPES))
        if unknown or not 1 <= len(rooms) <= MAX_ROOMS:
            raise ValueError(f"rooms: need 1 to {MAX_ROOMS} of {sorted(ROOM_TYPES)}, got {list(rooms)}")
        return list(rooms)
    count = int(rng.integers(3, 6)) if rooms is None else rooms
    if not 1 <= count <= MAX_ROOMS:
        raise ValueError(f"rooms: a home has 1 to {MAX_ROOMS} rooms, got {count}")
    weights = {n: t.weight for n, t in ROOM_TYPES.items()} if weights is None else dict(weights)
    unknown = sorted(set(weights) - set(ROOM_TYPES))
    if unknown:
        raise ValueError(f"unknown room types {unknown}; choose from {sorted(ROOM_TYPES)}")
    types = [t for t in CORE_ROOMS if weights.get(t, 0) > 0][:count]
    extra = [t for t in EXTRA_ROOMS if weights.get(t, 0) > 0] or [t for t in ROOM_TYPES if weights.get(t, 0) > 0]
    while len(types) < count:
        # no type more than twice while another is left (three bathrooms do not fit a plan)
        left = [t for t in extra if types.count(t) < 2] or extra
        p = np.array([weights[t] for t in left])
        types.append(left[rng.choice(len(left), p=p / p.sum())])
    return types


def _holds_any(room_type: str, categories: Sequence[str]) -> bool:
    return any(belongs(c, room_type) for c in categories)


# ---------------------------------------------------------------------------------------------
# Floor plans.


def plan_hallway(types: Sequence[str], wall_height: float, rng: np.random.Generator) -> tuple[Room, list[Room]] | None:
    """(the extent, a room rectangle per type, then the hallway's) of a plan with the rooms in
    two rows, south and north of a hallway that runs the home's length; None if the rooms'
    shapes came out wrong in PLAN_ATTEMPTS."""
    t = WALL_THICKNESS
    for _ in range(PLAN_ATTEMPTS):
        areas = np.array([rng.uniform(*ROOM_TYPES[n].width) * rng.uniform(*ROOM_TYPES[n].depth) for n in types])
        rows: list[list[int]] = [[], []]
        for i in rng.permutation(len(types)):  # each room to the row with less floor so far
            rows[int(sum(areas[rows[1]]) < sum(areas[rows[0]]))].append(int(i))
        depths = [float(np.sqrt(areas[row].mean()) * rng.uniform(0.9, 1.2)) for row in rows]
        length = float(areas.sum() / sum(depths))
        hall = float(rng.uniform(*HALLWAY_WIDTH))
        y0 = (0.0, depths[0] + hall + 2 * t)  # the rows' south edges
        rects: dict[int, Room] = {}
        for row, y, depth in zip(rows, y0, depths, strict=True):
            x = 0.0
            widths = areas[row] / areas[row].sum() * (length - t * (len(row) - 1))
            for k, (i, w) in enumerate(zip(row, widths, strict=True)):
                end = length if k == len(row) - 1 else float(x + w)  # the last room ends at the home's end
                rects[i] = Room(x, y, end, y + depth, wall_height)
                x = end + t
        rooms = [rects[i] for i in range(len(types))]
        if all(_suits(r, ROOM_TYPES[n]) for r, n in zip(rooms, types, strict=True)):
            rooms.append(Room(0.0, depths[0] + t, length, depths[0] + t + hall, wall_height))
            return Room(0.0, 0.0, length, y0[1] + depths[1], wall_height), rooms
    return None


def plan_rooms(types: Sequence[str], wall_height: float, rng: np.random.Generator) -> tuple[Room, list[Room]] | None:
    """(the home's extent, a room rectangle per type) of a slicing floor plan whose rooms suit
    their types' sizes and are all joined by walls long enough for a doorway; None if none was
    found in PLAN_ATTEMPTS."""
    for _ in range(PLAN_ATTEMPTS):
        sizes = [(rng.uniform(*ROOM_TYPES[t].width), rng.uniform(*ROOM_TYPES[t].depth)) for t in types]
        areas = np.array([w * d for w, d in sizes])
        total = areas.sum() + WALL_THICKNESS * np.sqrt(areas).sum()  # the inner walls take some floor
        aspect = rng.uniform(1.0, 1.7)
        width = float(np.sqrt(total * aspect))
        depth = float(total / width)
        extent = (0.0, 0.0, width, depth) if rng.random() < 0.5 else (0.0, 0.0, depth, width)
        order = list(rng.permutation(len(types)))
        rects: dict[int, tuple[float, float, float, float]] = {}
        _split(extent, order, areas, rng, rects)
        rooms = [Room(*(float(v) for v in rects[i]), wall_height) for i in range(len(types))]
        if all(_suits(r, ROOM_TYPES[t]) for r, t in zip(rooms, types, strict=True)) and _joined(rooms):
            return Room(*extent, wall_height), rooms
    return None


def _split(
    rect: tuple[float, float, float, float],
    order: list[int],
    areas: np.ndarray,
    rng: np.random.Generator,
    out: dict[int, tuple[float, float, float, float]],
) -> None:
    """Cut `rect` across its longer side between the first k rooms of `order` and the rest, k
    the one that keeps both parts' shapes closest to square, and recurse."""
    if len(order) == 1:
        out[order[0]] = rect
        return
    x0, y0, x1, y1 = rect
    along_x = x1 - x0 >= y1 - y0
    length, other = (x1 - x0, y1 - y0) if along_x else (y1 - y0, x1 - x0)
    best = None
    for k in range(1, len(order)):
        share = areas[order[:k]].sum() / areas[order].sum()
        cut = share * length
        badness = max(_aspect(cut / k**0.5, other), _aspect((length - cut) / (len(order) - k) ** 0.5, other))
        if best is None or badness < best[0]:
            best = (badness, k, cut)
    _, k, cut = best
    half = WALL_THICKNESS / 2
    if along_x:
        first, second = (x0, y0, x0 + cut - half, y1), (x0 + cut + half, y0, x1, y1)
    else:
        first, second = (x0, y0, x1, y0 + cut - half), (x0, y0 + cut + half, x1, y1)
    _split(first, order[:k], areas, rng, out)
    _split(second, order[k:], areas, rng, out)


def _aspect(a: float, b: float) -> float:
    return max(a, b) / max(min(a, b), _EPS)


def _suits(room: Room, rt: RoomType) -> bool:
    """Whether a rectangle suits a room type: not much narrower or longer than its size ranges."""
    short, long = sorted((room.width, room.depth))
    smallest = min(rt.width[0], rt.depth[0])
    largest = max(rt.width[1], rt.depth[1])
    return short >= smallest - 0.1 and long <= largest + 0.6 and long / short <= MAX_ASPECT


def shared_walls(rooms: Sequence[Room], min_length: float = 0.0) -> list[tuple[int, int, str, float, float]]:
    """(i, j, the wall of room i that faces room j, start, end) of every pair of rooms on the two
    sides of one inner wall, over a stretch at least `min_length` long."""
    pairs = []
    for i, a in enumerate(rooms):
        for j, b in enumerate(rooms):
            if abs(b.x0 - a.x1 - WALL_THICKNESS) < _EPS:
                wall, lo, hi = "east", max(a.y0, b.y0), min(a.y1, b.y1)
            elif abs(b.y0 - a.y1 - WALL_THICKNESS) < _EPS:
                wall, lo, hi = "north", max(a.x0, b.x0), min(a.x1, b.x1)
            else:
                continue
            if hi - lo >= min_length:
                pairs.append((i, j, wall, float(lo), float(hi)))
    return pairs


def _min_shared() -> float:
    return DOORWAY_WIDTH[1] + 2 * DOORWAY_JAMB


def _joined(rooms: Sequence[Room]) -> bool:
    """Whether doorways can join every room: the graph of long enough shared walls is connected."""
    reached, edges = {0}, shared_walls(rooms, _min_shared())
    for _ in rooms:
        reached |= {j for i, j, *_ in edges if i in reached} | {i for i, j, *_ in edges if j in reached}
    return len(reached) == len(rooms)


# ---------------------------------------------------------------------------------------------
# Doorways and doors.


def _doorway_edges(types: Sequence[str], rooms: Sequence[Room], rng: np.random.Generator) -> list[tuple]:
    """The shared walls that get a doorway: a random spanning tree grown from the living room (or
    the first room) that enters each bathroom once and goes through the hallway where there is
    one, maybe one more wall (of two rooms) that closes a loop."""
    edges = shared_walls(rooms, _min_shared())
    start = types.index("living room") if "living room" in types else 0
    tree, reached = [], {start}
    while len(reached) < len(rooms):
        crossing = [e for e in edges if (e[0] in reached) != (e[1] in reached)]
        # a bathroom reached already leads nowhere while another way is left
        costs = [
            rng.random()
            + 10.0 * (types[e[0] if e[0] in reached else e[1]] == "bathroom")
            - 1.0 * ("hallway" in (types[e[0]], types[e[1]]))  # the hallway is the way in
            for e in crossing
        ]
        edge = crossing[int(np.argmin(costs))]
        tree.append(edge)
        reached |= {edge[0], edge[1]}
    spare = [e for e in edges if e not in tree and not {"bathroom", "hallway"} & {types[e[0]], types[e[1]]}]
    if spare and rng.random() < LOOP_PROBABILITY:
        tree.append(spare[rng.integers(len(spare))])
    return tree


def _place_doorway(
    edge: tuple[int, int, str, float, float],
    rooms: Sequence[Room],
    openings: list[list[Opening]],
    rng: np.random.Generator,
) -> Doorway | None:
    """An open doorway somewhere along a shared wall, its zones clear of the rooms' other
    openings' zones; it is added to both rooms' `openings`. None when it fits nowhere."""
    i, j, wall, lo, hi = edge
    back = {"east": "west", "north": "south"}[wall]
    for _ in range(30):
        width = float(rng.uniform(*DOORWAY_WIDTH))
        if hi - lo - 2 * DOORWAY_JAMB < width:
            return None
        start = float(rng.uniform(lo + DOORWAY_JAMB, hi - DOORWAY_JAMB - width))
        top = float(rng.uniform(2.0, 2.1))
        zones = (
            keep_clear_zone(rooms[i], wall, start, start + width),
            keep_clear_zone(rooms[j], back, start, start + width),
        )
        mine = Opening("doorway", wall, start, start + width, 0.0, top, zones[0])
        theirs = Opening("doorway", back, start, start + width, 0.0, top, zones[1])
        if _apart(mine, openings[i]) and _apart(theirs, openings[j]):
            openings[i].append(mine)
            openings[j].append(theirs)
            return Doorway((i, j), wall, start, start + width, top, zones)
    return None


def _apart(opening: Opening, others: Sequence[Opening]) -> bool:
    a = opening.keep_clear
    for o in others:
        b = o.keep_clear
        if max(b.x0 - a.x1, a.x0 - b.x1, b.y0 - a.y1, a.y0 - b.y1) < DOORWAY_APART:
            return False
    return True


def outer_walls(room: Room, extent: Room) -> list[str]:
    """The walls of a room that are walls of the home's extent."""
    return [w for w in WALLS if abs(wall_face(room, w) - wall_face(extent, w)) < _EPS]


def _outer_doors(
    types: Sequence[str], rooms: Sequence[Room], extent: Room, openings: list[list[Opening]], rng: np.random.Generator
) -> None:
    """The front door in the living room's outer walls (else the first room's that has any but
    a bathroom), sometimes a back door in the kitchen's."""
    order = sorted(range(len(rooms)), key=lambda i: (types[i] != "living room", types[i] == "bathroom", i))
    wanted = [next((i for i in order if outer_walls(rooms[i], extent)), None)]
    if "kitchen" in types and rng.random() < BACK_DOOR_PROBABILITY:
        wanted.append(types.index("kitchen"))
    for i in dict.fromkeys(w for w in wanted if w is not None):
        rt = ROOM_TYPES.get(types[i], HALLWAY)
        openings[i] += place_doors(rooms[i], rt, rng, 1, outer_walls(rooms[i], extent), openings[i])


def _furnished_home(
    types: Sequence[str], wall_height: float, rng: np.random.Generator, partial: bool
) -> tuple[Room, list[RoomLayout], list[Doorway]] | None:
    """A floor plan with doorways and doors, each room furnished; None when a doorway or a
    room's program did not fit (with `partial`, programs keep what fitted)."""
    hallway = len(types) >= 3 and rng.random() < HALLWAY_PROBABILITY
    plan = (plan_hallway if hallway else plan_rooms)(types, wall_height, rng)
    if plan is None:
        return None
    extent, rooms = plan
    room_types = [ROOM_TYPES[t] for t in types] + [HALLWAY] * hallway
    types = [rt.name for rt in room_types]
    openings: list[list[Opening]] = [[] for _ in rooms]
    doorways = [_place_doorway(e, rooms, openings, rng) for e in _doorway_edges(types, rooms, rng)]
    if any(d is None for d in doorways):
        return None
    _outer_doors(types, rooms, extent, openings, rng)
    layouts = []
    for rt, room, doors in zip(room_types, rooms, openings, strict=True):
        layout = furnish_room(rt, room, doors, rng, outer_walls(room, extent), FURNISH_ATTEMPTS, partial)
        if layout is None:
            return None
        layouts.append(layout)
    return extent, layouts, doorways


# ---------------------------------------------------------------------------------------------
# Checks.


def home_free_floor(spec: SceneSpec) -> np.ndarray:
    """The free-floor raster (layout.free_floor) of a whole scene: where a robot fits between the
    walls (inner walls included, doorways open), furniture and floor objects."""
    boxes = [b.bounds for b in spec.structure if b.bounds is not None and b.label != LABEL_WALL]
    boxes += [r.bounds for r in spec.receptacles]
    boxes += [o.bounds for o in spec.objects if o.receptacle_id == FLOOR_ID]
    for body in spec.structure:
        if body.label == LABEL_WALL and body.name.startswith("wall"):
            boxes += [p.mesh.bounds for p in body.shape.parts()]
    footprints = [np.array([b[0][0], b[0][1], b[1][0], b[1][1]]) for b in boxes if blocks_robot(b)]
    return free_floor(spec.room, footprints)


def home_floor_regions(spec: SceneSpec) -> int:
    """How many separate regions the free floor of a scene has (1: every room reachable)."""
    return floor_regions(home_free_floor(spec))
