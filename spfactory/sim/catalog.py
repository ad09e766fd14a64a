"""Object and receptacle categories of the simulator, with real-world sizes, and the paper's tables.

Sizes are (min, max) ranges in metres along the item's local axes: x = width (left-right
as seen from the front), y = depth (front-back), z = height. Receptacles have their back at
local +y, so a receptacle placed against a wall has the wall behind its +y side. A receptacle's
height is the top of its collidable parts above the floor (decorations such as handles and taps may
stick out): a window sill's is the sill top, a mantle's the mantel shelf top.

Every category has shape variants (`ProceduralShape.variant` indexes `variants`); a variant
may narrow the category's size ranges (a closed laptop is flatter than an open one). Sizes of
receptacles follow common furniture dimensions: E. Neufert, "Architects' Data" (furniture and
room chapters), J. Panero & M. Zelnik, "Human Dimension and Interior Space" (1979), EN 1116
(kitchen worktops 850-950 mm high, 600 mm deep), mattress standards (EU 90-180 x 200 cm, US
twin to king 99-193 x 190-203 cm) and catalogue ranges of common retailers.

Receptacles (appendix Tables 5 and 6)
-------------------------------------
Table 5 lists, per object category, the receptacles the paper found such objects on in HSSD;
Table 6 the receptacles an LLM proposed for the Prior+Detector baseline. Both are kept
verbatim (row order kept, synonyms mapped to one canonical name through
`RECEPTACLE_ALIASES`, duplicates dropped) as `TABLE5_RECEPTACLES` and `TABLE6_RECEPTACLES`.

`VALID_RECEPTACLES` is the one table of where objects belong, for the whole project: what the
simulator places objects on, what its placement labels count as valid, what the metrics
(RSP/RSR) and the embodied success check count. It is Table 5, because Table 5 is where such
objects are in the paper's data, while Table 6 is one baseline's guess (an LLM's): scoring
against Table 6, or placing on it, would grade the data by the baseline's prior. Two readings:
- the paper's "Shelf"/"Shelves" includes the simulator's bookshelves (`SHELF_KINDS`);
- trash cans stand on the floor (`FLOOR`): Table 5 has none, and Table 6's trash-can row names
  rooms, not receptacles: it is `TRASH_CAN_ROOMS` (the room types that get trash cans).
Table 6's entries outside Table 5 (window sill, mantle, bench, end table, pantry, ...) are
built as furniture all the same: surfaces where nothing of these categories belongs.
Canonical receptacle names are the keys of RECEPTACLE_CATEGORIES; `canonical_receptacle`
maps any name (also the category names of loaded scenes such as HSSD's) to one of them.
"""

from __future__ import annotations

from dataclasses import dataclass

Range = tuple[float, float]

FLOOR = "floor"
OUTDOOR_RECEPTACLES = ("balcony",)  # named by Table 6, never built: the simulator's rooms are indoors


@dataclass(frozen=True)
class Variant:
    """One shape variant of a category; None ranges are the category's."""

    name: str
    width: Range | None = None
    depth: Range | None = None
    height: Range | None = None
    square_footprint: bool = False  # round or square things: depth is drawn equal to width


@dataclass(frozen=True)
class ObjectCategory:
    name: str
    width: Range  # the ranges cover every variant
    depth: Range
    height: Range
    mass_kg: Range
    variants: tuple[Variant, ...]

    def size_ranges(self, variant: int) -> tuple[Range, Range, Range]:
        return _size_ranges(self, variant)


@dataclass(frozen=True)
class ReceptacleCategory:
    name: str
    width: Range
    depth: Range
    height: Range
    variants: tuple[Variant, ...]

    def size_ranges(self, variant: int) -> tuple[Range, Range, Range]:
        return _size_ranges(self, variant)


def _size_ranges(category: ObjectCategory | ReceptacleCategory, variant: int) -> tuple[Range, Range, Range]:
    v = category.variants[variant]
    return (v.width or category.width, v.depth or category.depth, v.height or category.height)


def _square(name: str, width: Range | None = None, height: Range | None = None) -> Variant:
    return Variant(name, width, width, height, square_footprint=True)


OBJECT_CATEGORIES: dict[str, ObjectCategory] = {
    c.name: c
    for c in (
        ObjectCategory(
            "cushion",
            (0.30, 0.55),
            (0.25, 0.50),
            (0.08, 0.16),
            (0.3, 0.8),
            (
                _square("square", (0.35, 0.50), (0.10, 0.16)),
                Variant("rectangular", (0.40, 0.55), (0.25, 0.35), (0.08, 0.14)),
                _square("round", (0.30, 0.45), (0.08, 0.14)),
            ),
        ),
        ObjectCategory(
            "potted plant",
            (0.10, 0.32),
            (0.10, 0.32),
            (0.15, 0.60),
            (0.5, 3.0),
            (
                _square("bush", (0.16, 0.28), (0.25, 0.50)),
                _square("leafy", (0.20, 0.32), (0.35, 0.60)),
                _square("succulent", (0.10, 0.20), (0.15, 0.25)),
            ),
        ),
        ObjectCategory(
            "book",
            (0.03, 0.24),
            (0.14, 0.30),
            (0.02, 0.30),
            (0.3, 2.0),
            (
                Variant("lying", (0.13, 0.21), (0.19, 0.28), (0.02, 0.05)),
                Variant("stack", (0.15, 0.24), (0.21, 0.30), (0.06, 0.14)),
                Variant("upright", (0.03, 0.06), (0.14, 0.22), (0.20, 0.30)),  # spine to the front
            ),
        ),
        ObjectCategory(
            "vase",
            (0.08, 0.22),
            (0.08, 0.22),
            (0.12, 0.40),
            (0.3, 2.0),
            (
                _square("amphora", (0.10, 0.18), (0.18, 0.35)),
                _square("cylinder", (0.08, 0.14), (0.20, 0.40)),
                _square("bottle", (0.10, 0.17), (0.18, 0.35)),
                _square("bowl", (0.14, 0.22), (0.12, 0.18)),
            ),
        ),
        ObjectCategory(
            "alarm clock",
            (0.08, 0.16),
            (0.05, 0.09),
            (0.06, 0.14),
            (0.2, 0.5),
            (
                Variant("twin bell", (0.09, 0.14), (0.05, 0.07), (0.09, 0.13)),
                Variant("digital", (0.11, 0.16), (0.06, 0.09), (0.06, 0.09)),
                Variant("round", (0.08, 0.12), (0.05, 0.07), (0.09, 0.14)),
            ),
        ),
        ObjectCategory(
            "laptop",
            (0.30, 0.38),
            (0.21, 0.38),
            (0.015, 0.25),
            (1.2, 2.2),
            (
                # depth: the base plus how far the open lid leans back behind it
                Variant("open", (0.30, 0.38), (0.26, 0.32), (0.20, 0.25)),
                Variant("wide open", (0.30, 0.38), (0.32, 0.38), (0.16, 0.20)),
                Variant("closed", (0.30, 0.38), (0.21, 0.26), (0.015, 0.025)),
            ),
        ),
        ObjectCategory(
            "table lamp",
            (0.15, 0.40),
            (0.15, 0.40),
            (0.25, 0.60),
            (0.8, 2.5),
            (
                _square("cone shade", (0.20, 0.32), (0.35, 0.55)),
                _square("drum shade", (0.22, 0.40), (0.40, 0.60)),
                _square("globe", (0.15, 0.26), (0.25, 0.40)),
            ),
        ),
        ObjectCategory(
            "toaster",
            (0.22, 0.42),
            (0.15, 0.22),
            (0.17, 0.24),
            (1.2, 3.0),
            (
                Variant("two slot", (0.25, 0.32), (0.15, 0.20), (0.17, 0.22)),
                Variant("four slot", (0.34, 0.42), (0.17, 0.22), (0.18, 0.22)),
                Variant("retro", (0.22, 0.30), (0.15, 0.20), (0.18, 0.24)),
            ),
        ),
        ObjectCategory(
            "trash can",
            (0.22, 0.40),
            (0.20, 0.40),
            (0.30, 0.65),
            (1.0, 4.0),
            (
                _square("round", (0.25, 0.38), (0.30, 0.60)),
                Variant("square", (0.22, 0.35), (0.20, 0.32), (0.30, 0.55)),
                _square("pedal", (0.25, 0.40), (0.35, 0.65)),
            ),
        ),
    )
}

RECEPTACLE_CATEGORIES: dict[str, ReceptacleCategory] = {
    c.name: c
    for c in (
        # Seating (heights: the backrest's top; seats are 0.40-0.47 m high).
        ReceptacleCategory(
            "couch",
            (1.40, 2.30),
            (0.80, 1.00),
            (0.70, 0.95),
            (
                Variant("track arms", height=(0.78, 0.95)),
                Variant("rolled arms", height=(0.78, 0.95)),
                Variant("low modern", height=(0.70, 0.80)),
            ),
        ),
        ReceptacleCategory(
            "armchair",
            (0.70, 0.95),
            (0.75, 0.95),
            (0.75, 1.10),
            (
                Variant("club", height=(0.75, 0.90)),
                Variant("wingback", height=(0.95, 1.10)),
                Variant("lounge", width=(0.70, 0.85), height=(0.75, 0.90)),
            ),
        ),
        # Height: the headboard's top; the mattress top is about half of it (0.45-0.65 m).
        ReceptacleCategory(
            "bed",
            (0.95, 1.95),
            (2.00, 2.20),
            (0.90, 1.30),
            (Variant("panel headboard"), Variant("upholstered headboard"), Variant("footboard")),
        ),
        ReceptacleCategory(
            "bench",
            (0.90, 1.50),
            (0.35, 0.45),
            (0.42, 0.50),
            (Variant("upholstered"), Variant("wood slab"), Variant("storage box")),
        ),
        # Tables.
        ReceptacleCategory(
            "coffee table",
            (0.70, 1.30),
            (0.50, 0.80),
            (0.35, 0.48),
            (Variant("lower shelf"), Variant("block"), _square("round", (0.70, 0.80))),
        ),
        ReceptacleCategory(
            "table",
            (0.80, 2.00),
            (0.75, 1.00),
            (0.72, 0.78),
            (Variant("square legs"), Variant("round legs"), Variant("trestle", width=(1.20, 2.00))),
        ),
        ReceptacleCategory(
            "desk",
            (1.00, 1.60),
            (0.55, 0.80),
            (0.72, 0.76),
            (Variant("pedestal"), Variant("writing desk"), Variant("panel legs")),
        ),
        ReceptacleCategory(
            "end table",
            (0.40, 0.65),
            (0.40, 0.65),
            (0.48, 0.70),
            (_square("lower shelf"), _square("round pedestal", (0.40, 0.60)), _square("cube")),
        ),
        # Cabinets and shelving.
        ReceptacleCategory(
            "nightstand",
            (0.40, 0.60),
            (0.35, 0.45),
            (0.45, 0.70),
            (Variant("drawer and niche", height=(0.55, 0.70)), Variant("two drawers"), Variant("legs")),
        ),
        ReceptacleCategory(
            "chest of drawers",
            (0.70, 1.30),
            (0.40, 0.55),
            (0.70, 1.20),
            (Variant("wide drawers"), Variant("split top drawers"), Variant("sideboard", height=(0.70, 0.90))),
        ),
        ReceptacleCategory(
            "shelf",
            (0.60, 1.20),
            (0.28, 0.45),
            (0.80, 1.90),
            (Variant("ladder", height=(1.20, 1.90)), Variant("metal frame"), Variant("low", height=(0.80, 1.00))),
        ),
        ReceptacleCategory(
            "bookshelf",
            (0.60, 1.00),
            (0.25, 0.38),
            (1.40, 2.00),
            (Variant("open"), Variant("cupboard base"), Variant("narrow", width=(0.60, 0.70))),
        ),
        ReceptacleCategory(
            "pantry",
            (0.50, 0.90),
            (0.45, 0.62),
            (1.80, 2.20),
            (Variant("larder niche"), Variant("open shelves")),
        ),
        ReceptacleCategory(
            "kitchen counter",
            (0.80, 3.20),
            (0.45, 0.65),
            (0.80, 0.95),
            (
                Variant("cabinets", (1.00, 3.20), (0.58, 0.65), (0.86, 0.95)),
                Variant("sink", (1.20, 3.20), (0.58, 0.65), (0.86, 0.95)),
                Variant("hob", (1.20, 3.20), (0.58, 0.65), (0.86, 0.95)),
                # A bathroom vanity: HSSD labels it a counter too, and the tables know no other.
                Variant("vanity", (0.80, 1.40), (0.45, 0.55), (0.80, 0.90)),
            ),
        ),
        # Fixed to the room.
        ReceptacleCategory(
            "window sill",
            (0.80, 1.80),
            (0.18, 0.32),
            (0.80, 1.40),
            (Variant("painted board"), Variant("stone slab")),
        ),
        ReceptacleCategory(
            "mantle",
            (1.20, 1.80),
            (0.30, 0.45),
            (1.00, 1.35),
            (Variant("classic surround"), Variant("modern block")),
        ),
    )
}

# Synonyms of canonical receptacle names, lower case (spaces, not underscores); also used to
# read the category names of loaded scenes.
RECEPTACLE_ALIASES: dict[str, str] = {
    "sofa": "couch",
    "loveseat": "couch",
    "settee": "couch",
    "arm chair": "armchair",
    "accent chair": "armchair",
    "bedside table": "nightstand",
    "night stand": "nightstand",
    "nightstand table": "nightstand",
    "shelve": "shelf",
    "shelves": "shelf",
    "shelving": "shelf",
    "shelving unit": "shelf",
    "book shelf": "bookshelf",
    "bookcase": "bookshelf",
    "book case": "bookshelf",
    "workstation": "desk",
    "writing desk": "desk",
    "counter": "kitchen counter",
    "countertop": "kitchen counter",
    "kitchen countertop": "kitchen counter",
    "bathroom counter": "kitchen counter",
    "vanity": "kitchen counter",
    "dresser": "chest of drawers",
    "chest": "chest of drawers",
    "chest of drawer": "chest of drawers",
    "sideboard": "chest of drawers",
    "side table": "end table",
    "accent table": "end table",
    "dining table": "table",
    "kitchen table": "table",
    "windowsill": "window sill",
    "mantel": "mantle",
    "mantelpiece": "mantle",
    "fireplace": "mantle",
    "larder": "pantry",
    "pantry cabinet": "pantry",
}


def canonical_receptacle(name: str) -> str | None:
    """The canonical receptacle category of a name ("Sofa", "bedside_table"), None if unknown."""
    key = " ".join(name.lower().replace("_", " ").replace("-", " ").split())
    key = RECEPTACLE_ALIASES.get(key, key)
    return key if key in RECEPTACLE_CATEGORIES or key in OUTDOOR_RECEPTACLES else None


def _canonical_row(*names: str) -> tuple[str, ...]:
    """A table row in canonical names, in the paper's order, synonyms merged."""
    row: list[str] = []
    for name in names:
        canonical = canonical_receptacle(name)
        if canonical is None:
            raise ValueError(f"catalog: the paper's receptacle {name!r} has no canonical category")
        if canonical not in row:
            row.append(canonical)
    return tuple(row)


# Appendix Table 5: receptacles of each object category in HSSD (trash cans: "-").
TABLE5_RECEPTACLES: dict[str, tuple[str, ...]] = {
    "cushion": _canonical_row("Couch", "Bed", "Sofa", "Armchair"),
    "potted plant": _canonical_row("Coffee Table", "Table", "Chest of Drawers", "Shelve", "Kitchen Counter"),
    "book": _canonical_row("Coffee Table", "Table", "Shelves", "Couch", "Sofa"),
    "vase": _canonical_row("Coffee Table", "Table", "Chest of Drawers", "Shelf", "Kitchen Counter"),
    "alarm clock": _canonical_row("Bedside Table", "Table", "Chest of Drawers"),
    "laptop": _canonical_row("Bed", "Desk", "Coffee Table", "Table"),
    "table lamp": _canonical_row("Bedside Table", "Chest of Drawers"),
    "toaster": _canonical_row("Kitchen Counter"),
    "trash can": (),
}

# Appendix Table 6: the LLM's receptacles of the Prior+Detector baseline (trash cans: rooms).
TABLE6_RECEPTACLES: dict[str, tuple[str, ...]] = {
    "cushion": _canonical_row("Couch", "Bed", "Sofa", "Armchair", "Bench"),
    "potted plant": _canonical_row("Window Sill", "Table", "Chest of Drawers", "Shelve", "Balcony"),
    "book": _canonical_row("Coffee Table", "Table", "Bookshelf", "Desk", "Nightstand", "Bed"),
    "vase": _canonical_row("Coffee Table", "Table", "Shelf", "Mantle", "Window Sill"),
    "alarm clock": _canonical_row("Bedside Table", "Nightstand", "Desk", "Shelf"),
    "laptop": _canonical_row("Desk", "Table", "Workstation"),
    "table lamp": _canonical_row("Desk", "Nightstand", "End Table", "Shelf"),
    "toaster": _canonical_row("Kitchen Counter", "Shelf", "Pantry"),
    "trash can": (),
}
TRASH_CAN_ROOMS: tuple[str, ...] = ("kitchen", "bathroom", "bedroom", "office")  # Table 6's trash-can row


SHELF_KINDS = ("shelf", "bookshelf")  # the paper's "Shelf" / "Shelves": any shelf


def _belongs_on(category: str) -> tuple[str, ...]:
    names = [kind for name in TABLE5_RECEPTACLES[category] for kind in (SHELF_KINDS if name == "shelf" else (name,))]
    return tuple(names) or (FLOOR,)


# The one table of where each object category belongs (see the module docs): Table 5.
VALID_RECEPTACLES: dict[str, tuple[str, ...]] = {category: _belongs_on(category) for category in OBJECT_CATEGORIES}


@dataclass(frozen=True)
class ClutterCategory:
    """Scenery that is neither receptacle nor object: furniture, fixtures, distractors on surfaces."""

    name: str
    width: Range
    depth: Range
    height: Range
    square_footprint: bool = False


# Distractors on receptacle surfaces: none of them is one of the 9 object categories.
SURFACE_CLUTTER: dict[str, ClutterCategory] = {
    c.name: c
    for c in (
        ClutterCategory("mug", (0.10, 0.12), (0.08, 0.09), (0.09, 0.11)),
        ClutterCategory("bowl", (0.14, 0.22), (0.14, 0.22), (0.06, 0.09), True),
        ClutterCategory("fruit bowl", (0.24, 0.32), (0.24, 0.32), (0.10, 0.14), True),
        ClutterCategory("box", (0.15, 0.30), (0.12, 0.22), (0.10, 0.18)),
        ClutterCategory("picture frame", (0.13, 0.25), (0.08, 0.12), (0.15, 0.28)),
        ClutterCategory("candle", (0.06, 0.10), (0.06, 0.10), (0.08, 0.22), True),
        ClutterCategory("bottle", (0.06, 0.09), (0.06, 0.09), (0.18, 0.30), True),
        ClutterCategory("jar", (0.08, 0.12), (0.08, 0.12), (0.10, 0.18), True),
        ClutterCategory("monitor", (0.50, 0.62), (0.18, 0.22), (0.38, 0.48)),
    )
}

# Other furniture and fixtures (they stand on the floor or hang on a wall).
FURNITURE: dict[str, ClutterCategory] = {
    c.name: c
    for c in (
        ClutterCategory("dining chair", (0.42, 0.50), (0.48, 0.55), (0.80, 0.95)),
        ClutterCategory("office chair", (0.58, 0.66), (0.58, 0.66), (0.90, 1.10), True),
        ClutterCategory("tv stand", (1.20, 1.80), (0.38, 0.48), (0.40, 0.58)),
        ClutterCategory("tv", (0.90, 1.45), (0.20, 0.24), (0.58, 0.90)),
        ClutterCategory("wardrobe", (0.90, 1.60), (0.55, 0.62), (1.90, 2.20)),
        ClutterCategory("fridge", (0.60, 0.75), (0.62, 0.72), (1.70, 1.95)),
        ClutterCategory("upper cabinet", (0.60, 3.20), (0.32, 0.36), (0.60, 0.75)),
        ClutterCategory("toilet", (0.36, 0.42), (0.62, 0.72), (0.75, 0.85)),
        ClutterCategory("bathtub", (1.50, 1.80), (0.70, 0.80), (0.50, 0.60)),
        ClutterCategory("mirror", (0.50, 1.00), (0.03, 0.03), (0.60, 0.90)),
        ClutterCategory("rug", (1.20, 2.40), (0.80, 1.70), (0.006, 0.006)),
    )
}
