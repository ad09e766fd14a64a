"""Category names of user scenes: aliases to the catalog's receptacle and object categories, or clutter."""

from __future__ import annotations

from spfactory.sim.catalog import OBJECT_CATEGORIES, RECEPTACLE_CATEGORIES, canonical_receptacle

CLUTTER = "clutter"

# Names scene datasets use for the 9 object categories (after lower-casing, "_" -> " ").
OBJECT_ALIASES: dict[str, str] = {
    "plant": "potted plant",
    "houseplant": "potted plant",
    "flowerpot": "potted plant",
    "pillow": "cushion",
    "throw pillow": "cushion",
    "books": "book",
    "desk lamp": "table lamp",
    "bedside lamp": "table lamp",
    "trashcan": "trash can",
    "trash bin": "trash can",
    "garbage can": "trash can",
    "waste bin": "trash can",
    "wastebasket": "trash can",
    "ashcan": "trash can",
}


def normalise_category(name: str) -> str:
    """Lower case, `_` and `-` as spaces, single spaces: how category names are compared."""
    return " ".join(name.lower().replace("_", " ").replace("-", " ").split())


def classify(raw: str) -> tuple[str, str]:
    """("receptacle" | "object" | "clutter", canonical name) of a raw category name."""
    name = normalise_category(raw)
    receptacle = canonical_receptacle(name)  # through catalog RECEPTACLE_ALIASES
    if receptacle in RECEPTACLE_CATEGORIES:  # not the outdoor ones (balcony)
        return "receptacle", receptacle
    obj = OBJECT_ALIASES.get(name, name)
    if obj in OBJECT_CATEGORIES:
        return "object", obj
    return CLUTTER, name


def check_category_map(category_map: dict[str, str]) -> None:
    """Raise ValueError naming the values of a category map that are no category we know."""
    unknown = sorted(v for v in category_map.values() if v != CLUTTER and classify(v)[0] == CLUTTER)
    if unknown:
        raise ValueError(
            f"category_map values {unknown} are neither an object category ({', '.join(OBJECT_CATEGORIES)}), "
            f"a receptacle category ({', '.join(RECEPTACLE_CATEGORIES)}) nor {CLUTTER!r}"
        )
