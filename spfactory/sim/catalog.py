"""Object and receptacle categories of the simulator, with real-world sizes.

Sizes are (min, max) ranges in metres along the item's local axes: x = width (left-right
as seen from the front), y = depth (front-back), z = height. Receptacles have their back at
local +y, so a receptacle placed against a wall has the wall behind its +y side.
"""

from __future__ import annotations

from dataclasses import dataclass

Range = tuple[float, float]

FLOOR = "floor"


@dataclass(frozen=True)
class ObjectCategory:
    name: str
    width: Range
    depth: Range
    height: Range
    mass_kg: Range
    square_footprint: bool = False  # round or square things: depth is drawn equal to width


@dataclass(frozen=True)
class ReceptacleCategory:
    name: str
    width: Range
    depth: Range
    height: Range
    against_wall: bool  # placed with its back to a wall (else free-standing)


OBJECT_CATEGORIES: dict[str, ObjectCategory] = {
    c.name: c
    for c in (
        ObjectCategory("cushion", (0.35, 0.50), (0.30, 0.45), (0.10, 0.16), (0.3, 0.8)),
        ObjectCategory("potted plant", (0.14, 0.24), (0.14, 0.24), (0.25, 0.50), (0.8, 3.0), True),
        ObjectCategory("book", (0.13, 0.21), (0.19, 0.28), (0.02, 0.05), (0.3, 1.2)),
        ObjectCategory("vase", (0.09, 0.16), (0.09, 0.16), (0.15, 0.35), (0.4, 1.5), True),
        ObjectCategory("alarm clock", (0.09, 0.14), (0.05, 0.07), (0.09, 0.13), (0.2, 0.5)),
        ObjectCategory("laptop", (0.30, 0.38), (0.21, 0.26), (0.20, 0.25), (1.2, 2.2)),
        ObjectCategory("table lamp", (0.20, 0.32), (0.20, 0.32), (0.35, 0.55), (1.0, 2.5), True),
        ObjectCategory("toaster", (0.25, 0.32), (0.15, 0.20), (0.17, 0.22), (1.5, 2.5)),
        ObjectCategory("trash can", (0.25, 0.38), (0.25, 0.38), (0.30, 0.60), (1.0, 3.0), True),
    )
}

RECEPTACLE_CATEGORIES: dict[str, ReceptacleCategory] = {
    c.name: c
    for c in (
        ReceptacleCategory("table", (1.00, 1.60), (0.70, 0.95), (0.72, 0.78), False),
        ReceptacleCategory("coffee table", (0.80, 1.20), (0.50, 0.70), (0.38, 0.48), False),
        ReceptacleCategory("kitchen counter", (1.40, 2.40), (0.60, 0.65), (0.88, 0.92), True),
        ReceptacleCategory("shelf", (0.70, 1.00), (0.30, 0.38), (1.30, 1.80), True),
        ReceptacleCategory("bed", (1.40, 1.80), (1.95, 2.10), (0.50, 0.60), True),
        ReceptacleCategory("couch", (1.60, 2.20), (0.85, 0.95), (0.75, 0.90), True),
        ReceptacleCategory("nightstand", (0.42, 0.55), (0.36, 0.45), (0.50, 0.65), True),
        ReceptacleCategory("desk", (1.10, 1.50), (0.60, 0.75), (0.72, 0.76), True),
    )
}

# Table 5 of the paper's appendix, restricted to the receptacles this simulator builds:
# Bookshelf/Shelve/Shelf -> shelf, Bedside Table -> nightstand, Sofa -> couch; receptacles
# we do not build (armchair, bench, window sill, chest of drawers, balcony, mantle, end table,
# workstation, pantry) are left out. Trash cans stand on the floor of any room.
VALID_RECEPTACLES: dict[str, tuple[str, ...]] = {
    "cushion": ("couch", "bed"),
    "potted plant": ("table", "shelf"),
    "book": ("coffee table", "table", "shelf", "desk", "nightstand", "bed"),
    "vase": ("coffee table", "table", "shelf"),
    "alarm clock": ("nightstand", "desk", "shelf"),
    "laptop": ("desk", "table"),
    "table lamp": ("desk", "nightstand", "shelf"),
    "toaster": ("kitchen counter", "shelf"),
    "trash can": (FLOOR,),
}
