"""Room types and their furniture programs: which groups, objects and clutter a room of each type has."""

from __future__ import annotations

from dataclasses import dataclass

from spfactory.sim.catalog import OBJECT_CATEGORIES, TRASH_CAN_ROOMS, Range
from spfactory.sim.scene import Color


@dataclass(frozen=True)
class ProgramEntry:
    """One furniture group of a room program: `count` of them with `probability` each."""

    group: str
    probability: float = 1.0
    count: tuple[int, int] = (1, 1)


@dataclass(frozen=True)
class RoomType:
    name: str
    width: Range
    depth: Range
    program: tuple[ProgramEntry, ...]
    objects: tuple[str, ...]  # object categories that belong in this room
    clutter: tuple[str, ...]  # distractor kinds for its surfaces
    floor_colors: tuple[Color, ...]
    wall_colors: tuple[Color, ...]
    doors: tuple[int, int] = (1, 1)
    door_width: Range = (0.80, 0.90)
    windows: tuple[int, int] = (1, 2)
    window_width: Range = (0.9, 1.6)
    window_bottom: Range = (0.80, 1.00)
    sill_probability: float = 0.5
    weight: float = 1.0  # how often it is drawn when no room type is given


_WOOD_FLOORS = ((0.55, 0.42, 0.30), (0.42, 0.32, 0.24), (0.70, 0.58, 0.42), (0.62, 0.50, 0.38))
_TILE_FLOORS = ((0.72, 0.72, 0.70), (0.55, 0.55, 0.53), (0.80, 0.78, 0.72), (0.45, 0.42, 0.40))
_WARM_WALLS = ((0.88, 0.86, 0.80), (0.86, 0.80, 0.74), (0.78, 0.80, 0.74), (0.90, 0.88, 0.84))
_COOL_WALLS = ((0.80, 0.84, 0.86), (0.88, 0.88, 0.88), (0.76, 0.82, 0.84))
_ALL_OBJECTS = tuple(OBJECT_CATEGORIES)

ROOM_TYPES: dict[str, RoomType] = {
    t.name: t
    for t in (
        RoomType(
            "living room",
            (4.0, 6.5),
            (3.6, 5.5),
            (
                ProgramEntry("seating"),
                ProgramEntry("tv", 0.7),
                ProgramEntry("bookshelf", 0.5, (1, 2)),
                ProgramEntry("shelf", 0.4),
                ProgramEntry("mantle", 0.3),
                ProgramEntry("reading corner", 0.35),
                ProgramEntry("chest of drawers", 0.25),
            ),
            ("cushion", "potted plant", "book", "vase", "alarm clock", "laptop", "table lamp"),
            ("picture frame", "candle", "bowl", "box", "fruit bowl", "mug"),
            _WOOD_FLOORS,
            _WARM_WALLS + _COOL_WALLS,
            doors=(1, 2),
            weight=0.25,
        ),
        RoomType(
            "bedroom",
            (3.2, 5.0),
            (3.2, 4.6),
            (
                ProgramEntry("bed"),
                ProgramEntry("chest of drawers"),
                ProgramEntry("wardrobe", 0.5),
                ProgramEntry("desk", 0.3),
                ProgramEntry("reading corner", 0.25),
                ProgramEntry("shelf", 0.3),
                ProgramEntry("bookshelf", 0.2),
            ),
            ("cushion", "potted plant", "book", "vase", "alarm clock", "laptop", "table lamp", "trash can"),
            ("picture frame", "candle", "box", "mug", "jar"),
            _WOOD_FLOORS,
            _WARM_WALLS + _COOL_WALLS,
            weight=0.25,
        ),
        RoomType(
            "kitchen",
            (3.0, 5.0),
            (2.8, 4.5),
            (
                ProgramEntry("counters"),
                ProgramEntry("kitchen table", 0.6),
                ProgramEntry("pantry", 0.5),
                ProgramEntry("shelf", 0.3),
            ),
            ("potted plant", "book", "vase", "laptop", "toaster", "trash can"),
            ("mug", "bowl", "fruit bowl", "jar", "bottle", "box"),
            _TILE_FLOORS + _WOOD_FLOORS[:2],
            _WARM_WALLS[:1] + _COOL_WALLS,
            doors=(1, 2),
            window_bottom=(1.02, 1.15),
            weight=0.2,
        ),
        RoomType(
            "dining room",
            (3.4, 5.5),
            (3.2, 4.8),
            (
                ProgramEntry("dining table"),
                ProgramEntry("chest of drawers", 0.7),
                ProgramEntry("shelf", 0.35),
                ProgramEntry("bookshelf", 0.25),
                ProgramEntry("mantle", 0.2),
            ),
            ("cushion", "potted plant", "book", "vase", "laptop", "table lamp", "alarm clock"),
            ("fruit bowl", "bowl", "candle", "bottle", "mug", "picture frame"),
            _WOOD_FLOORS,
            _WARM_WALLS,
            doors=(1, 2),
            weight=0.1,
        ),
        RoomType(
            "office",
            (3.0, 4.6),
            (2.8, 4.2),
            (
                ProgramEntry("desk"),
                ProgramEntry("bookshelf", 0.6),
                ProgramEntry("shelf", 0.4),
                ProgramEntry("chest of drawers", 0.4),
                ProgramEntry("reading corner", 0.35),
                ProgramEntry("small couch", 0.2),
            ),
            ("cushion", "potted plant", "book", "vase", "alarm clock", "laptop", "table lamp", "trash can"),
            ("mug", "box", "picture frame", "jar", "bottle"),
            _WOOD_FLOORS + _TILE_FLOORS[1:2],
            _COOL_WALLS + _WARM_WALLS[:1],
            weight=0.1,
        ),
        RoomType(
            "bathroom",
            (2.6, 3.8),
            (2.3, 3.4),
            (
                ProgramEntry("vanity"),
                ProgramEntry("bathtub", 0.7),
                ProgramEntry("bathroom shelf", 0.8),
            ),
            ("potted plant", "vase", "book", "trash can"),
            ("bottle", "jar", "candle", "box"),
            _TILE_FLOORS,
            _COOL_WALLS + ((0.92, 0.92, 0.90),),
            door_width=(0.70, 0.80),
            windows=(0, 1),
            window_width=(0.6, 1.0),
            window_bottom=(1.15, 1.35),
            sill_probability=0.5,
            weight=0.1,
        ),
    )
}


def belongs(category: str, room_type: str) -> bool:
    """Whether objects of a category are placed in rooms of a type (trash cans: Table 6's rooms;
    none in a type outside ROOM_TYPES, a home's hallway)."""
    if category == "trash can":
        return room_type in TRASH_CAN_ROOMS
    return room_type in ROOM_TYPES and category in ROOM_TYPES[room_type].objects


MAX_ROOMS = 6  # the most rooms of a procedural home (rooms.homes); here so recipes validate without the generator
