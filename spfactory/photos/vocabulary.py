"""The object categories of Semantic Placement and the words detectors are prompted with."""

from __future__ import annotations

# Category -> text prompts. A detection of any prompt counts as the category.
PROMPTS: dict[str, tuple[str, ...]] = {
    "cushion": ("cushion", "pillow", "throw pillow"),
    "potted plant": ("potted plant", "houseplant", "plant in a pot"),
    "book": ("book",),
    "vase": ("vase", "flower vase"),
    "alarm clock": ("alarm clock", "clock"),
    "laptop": ("laptop", "notebook computer"),
    "table lamp": ("table lamp", "desk lamp", "lamp"),
    "toaster": ("toaster",),
    "trash can": ("trash can", "garbage can", "waste basket", "bin"),
}

# Small things that sit in clusters: overlapping boxes of these merge into one (the paper's code).
MERGE_OVERLAPPING: tuple[str, ...] = ("book",)


def prompts_for(categories: list[str], overrides: dict[str, list[str]] | None = None) -> list[tuple[str, str]]:
    """(prompt, category) pairs for the detector, in a stable order."""
    unknown = sorted(set(overrides or {}) - set(categories))
    if unknown:
        raise ValueError(f"prompts given for categories not in the recipe: {unknown}")
    pairs = []
    for category in categories:
        words = (overrides or {}).get(category) or PROMPTS.get(category) or (category,)
        pairs += [(word, category) for word in words]
    return pairs
