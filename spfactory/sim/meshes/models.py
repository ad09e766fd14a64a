"""Procedural models at real-world sizes: a shape rebuilt from (category, size, colours, variant),
and how variants, sizes and colours are drawn."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from spfactory.sim.catalog import (
    FURNITURE,
    OBJECT_CATEGORIES,
    RECEPTACLE_CATEGORIES,
    SURFACE_CLUTTER,
    ClutterCategory,
    ObjectCategory,
    ReceptacleCategory,
)
from spfactory.sim.meshes.clutter import CLUTTER_BUILDERS
from spfactory.sim.meshes.objects import OBJECT_BUILDERS, build_object
from spfactory.sim.meshes.receptacles import RECEPTACLE_BUILDERS, build_receptacle
from spfactory.sim.scene import Color, Colors, Part, Size


@dataclass(frozen=True)
class ProceduralShape:
    """A procedural model, rebuilt from its category, size, colours and shape variant."""

    category: str
    size: Size
    colors: Colors
    variant: int = 0

    def parts(self) -> list[Part]:
        if self.category in RECEPTACLE_BUILDERS:
            return build_receptacle(self.category, self.size, self.colors, self.variant).parts
        if self.category in OBJECT_BUILDERS:
            return build_object(self.category, self.size, self.colors, self.variant)
        return CLUTTER_BUILDERS[self.category](self.size, self.colors)


def sample_variant(category: ObjectCategory | ReceptacleCategory, rng: np.random.Generator) -> int:
    return int(rng.integers(len(category.variants)))


def sample_size(
    category: ObjectCategory | ReceptacleCategory | ClutterCategory, rng: np.random.Generator, variant: int = 0
) -> Size:
    """A size drawn uniformly within the category's (or its variant's) ranges."""
    if isinstance(category, ClutterCategory):
        ranges, square = (category.width, category.depth, category.height), category.square_footprint
    else:
        ranges, square = category.size_ranges(variant), category.variants[variant].square_footprint
    w, d, h = (float(rng.uniform(*r)) for r in ranges)
    return (w, w if square else d, h)


_WOOD = [(0.55, 0.38, 0.22), (0.40, 0.26, 0.15), (0.72, 0.56, 0.38), (0.86, 0.82, 0.74), (0.26, 0.22, 0.20)]
_FABRIC = [
    (0.45, 0.50, 0.58),
    (0.70, 0.64, 0.55),
    (0.42, 0.45, 0.30),
    (0.45, 0.18, 0.16),
    (0.18, 0.22, 0.36),
    (0.50, 0.50, 0.50),
]
_BRIGHT = [
    (0.80, 0.20, 0.15),
    (0.90, 0.70, 0.15),
    (0.15, 0.55, 0.55),
    (0.85, 0.45, 0.15),
    (0.45, 0.25, 0.60),
    (0.20, 0.40, 0.75),
]
_BEDDING = [(0.90, 0.90, 0.88), (0.65, 0.75, 0.85), (0.85, 0.80, 0.70), (0.55, 0.60, 0.55), (0.75, 0.55, 0.50)]
_STONE = [(0.55, 0.55, 0.53), (0.15, 0.15, 0.16), (0.85, 0.82, 0.76), (0.70, 0.68, 0.64)]
_CABINET = [(0.92, 0.92, 0.90), (0.55, 0.38, 0.22), (0.40, 0.48, 0.55), (0.30, 0.36, 0.30), (0.78, 0.74, 0.66)]
_PAINTED = [(0.93, 0.93, 0.91), (0.88, 0.86, 0.80), (0.80, 0.80, 0.78)]
_GREENS = [(0.16, 0.42, 0.14), (0.25, 0.50, 0.20), (0.12, 0.32, 0.18), (0.35, 0.55, 0.25)]
_POT = [(0.72, 0.38, 0.24), (0.90, 0.90, 0.88), (0.35, 0.36, 0.38), (0.20, 0.28, 0.45)]
_DEVICE = [(0.70, 0.71, 0.73), (0.25, 0.25, 0.27), (0.10, 0.10, 0.11)]
_SCREEN = [(0.05, 0.08, 0.14), (0.10, 0.18, 0.30)]
_SHADE = [(0.95, 0.92, 0.85), (0.90, 0.86, 0.75), (0.85, 0.85, 0.85)]
_LAMP_BASE = [(0.10, 0.10, 0.10), (0.70, 0.55, 0.25), (0.92, 0.92, 0.90), (0.55, 0.38, 0.22)]
_CERAMICS = [(0.92, 0.92, 0.90), (0.30, 0.45, 0.60), (0.75, 0.35, 0.25), (0.85, 0.78, 0.55), (0.20, 0.20, 0.22)]
_GLASSES = [(0.25, 0.45, 0.25), (0.45, 0.28, 0.12), (0.80, 0.85, 0.85)]
_PHOTOS = [(0.35, 0.55, 0.75), (0.60, 0.50, 0.35), (0.30, 0.50, 0.30), (0.75, 0.60, 0.55)]
_SANITARY = [(0.95, 0.95, 0.94)]

# (primary, secondary) palettes per category; what each colour paints is up to its builder.
PALETTES: dict[str, tuple[list[Color], list[Color]]] = {
    "table": (_WOOD, _WOOD),
    "coffee table": (_WOOD, _WOOD),
    "end table": (_WOOD, _WOOD),
    "desk": (_WOOD, _WOOD),
    "nightstand": (_WOOD, _WOOD),
    "chest of drawers": (_WOOD, _WOOD),
    "bench": (_FABRIC, _WOOD),
    "shelf": (_WOOD, _WOOD),
    "bookshelf": (_WOOD, _WOOD),
    "pantry": (_CABINET, _WOOD),
    "kitchen counter": (_CABINET, _STONE),
    "window sill": (_PAINTED + _STONE[2:], _PAINTED),
    "mantle": (_PAINTED + _STONE, _WOOD),
    "bed": (_WOOD + _FABRIC[:2], _BEDDING),
    "couch": (_FABRIC, _WOOD),
    "armchair": (_FABRIC + _BRIGHT[2:4], _WOOD),
    "cushion": (_BRIGHT, _BRIGHT),
    "potted plant": (_POT, _GREENS),
    "book": (_BRIGHT + _FABRIC, _BRIGHT),
    "vase": (_BRIGHT + _BEDDING, _BRIGHT),
    "alarm clock": (_BRIGHT + _DEVICE, _DEVICE),
    "laptop": (_DEVICE, _SCREEN),
    "table lamp": (_LAMP_BASE, _SHADE),
    "toaster": (_DEVICE + _BRIGHT[:2], _DEVICE),
    "trash can": (_DEVICE + _CABINET, _DEVICE),
    "mug": (_CERAMICS, _CERAMICS),
    "bowl": (_CERAMICS, _CERAMICS),
    "fruit bowl": (_CERAMICS + _WOOD[:2], _CERAMICS),
    "box": (_CABINET + _BRIGHT[:3], _CABINET),
    "picture frame": (_WOOD + _DEVICE[1:], _PHOTOS),
    "candle": (_PAINTED + _BEDDING[2:], _PAINTED),
    "bottle": (_GLASSES, _DEVICE + _BRIGHT[:2]),
    "jar": (_GLASSES[2:], _DEVICE),
    "monitor": (_DEVICE[1:], _SCREEN),
    "dining chair": (_WOOD, _FABRIC + _WOOD),
    "office chair": (_DEVICE[1:] + _FABRIC[:1], _DEVICE),
    "tv stand": (_WOOD + _CABINET[:1], _WOOD + _CABINET[:1]),
    "tv": (_DEVICE[1:], _SCREEN[:1]),
    "wardrobe": (_WOOD + _CABINET[:1], _WOOD + _CABINET[:1]),
    "fridge": (_PAINTED[:1] + _DEVICE[:1], _DEVICE),
    "upper cabinet": (_CABINET, _CABINET),
    "toilet": (_SANITARY, _SANITARY),
    "bathtub": (_SANITARY, _SANITARY),
    "mirror": (_WOOD + _PAINTED, _PAINTED),
    "rug": (_FABRIC + _BEDDING, _FABRIC + _BRIGHT[:3]),
}


def jitter_color(color: Color, rng: np.random.Generator, amount: float = 0.12) -> Color:
    """A random brightness variation of `color`, so two items of a palette rarely match."""
    scaled = np.clip(np.asarray(color) * rng.uniform(1 - amount, 1 + amount), 0.0, 1.0)
    return tuple(float(c) for c in scaled)


def sample_colors(category: str, rng: np.random.Generator) -> Colors:
    primary, secondary = PALETTES[category]
    return (
        jitter_color(primary[rng.integers(len(primary))], rng),
        jitter_color(secondary[rng.integers(len(secondary))], rng),
    )


def category_of(name: str) -> ObjectCategory | ReceptacleCategory | ClutterCategory:
    """The catalog entry of any category the builders know."""
    for table in (OBJECT_CATEGORIES, RECEPTACLE_CATEGORIES, SURFACE_CLUTTER, FURNITURE):
        if name in table:
            return table[name]
    raise KeyError(f"no category {name!r} in the catalog")
