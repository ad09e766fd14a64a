"""Where a run's SP targets lie in the picture: a histogram of the objects' centroids.

A dataset whose targets all sit in the middle of the frame teaches a camera bias, not Semantic
Placement (a fixed centred blob then scores well). Every run counts, per written sample, the
centre of each object's box on a GRID x GRID grid over the frame, and the samples with no object
in view; stats.json's `targets` holds it and `spfactory show` draws it."""

from __future__ import annotations

GRID = 10
CENTRE_CELLS = range(GRID // 2 - 1, GRID // 2 + 1)  # the middle 2 x 2 cells: 4% of the frame


def empty() -> dict:
    return {"grid": GRID, "centroids": [[0] * GRID for _ in range(GRID)], "objects": 0, "samples_without_object": 0}


def add(histogram: dict, meta: dict) -> None:
    """Count one sample's objects (their xyxy pixel boxes) by where their centres are."""
    objects = [o for o in meta.get("objects") or [] if o.get("bbox")]
    if not objects:
        histogram["samples_without_object"] += 1
        return
    width, height = meta["width"], meta["height"]
    for obj in objects:
        x0, y0, x1, y1 = obj["bbox"]
        column = min(GRID - 1, max(0, int((x0 + x1) / 2 / width * GRID)))
        row = min(GRID - 1, max(0, int((y0 + y1) / 2 / height * GRID)))
        histogram["centroids"][row][column] += 1
        histogram["objects"] += 1


def merge(into: dict, other: dict) -> None:
    for row, counts in enumerate(other["centroids"]):
        for column, count in enumerate(counts):
            into["centroids"][row][column] += count
    into["objects"] += other["objects"]
    into["samples_without_object"] += other["samples_without_object"]


def centre_share(histogram: dict) -> float | None:
    """The share of centroids in the middle 4% of the frame (uniform spread: 0.04)."""
    if not histogram["objects"]:
        return None
    middle = sum(histogram["centroids"][r][c] for r in CENTRE_CELLS for c in CENTRE_CELLS)
    return middle / histogram["objects"]
