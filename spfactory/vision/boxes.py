"""Axis-aligned boxes: xyxy pixel coordinates (x0, y0, x1, y1), x1 and y1 exclusive like `mask_bbox`.

The paper's public code computes IoU with `x_left = max(box1[0], box1[0])` (box1 twice), so
its overlaps are too large whenever box2 starts to the right of box1; `iou` here is the
standard one, and the tests hold it to hand-computed values."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

Box = Sequence[float]


def area(box: Box) -> float:
    """Area of a box; 0 for an empty or inverted one."""
    x0, y0, x1, y1 = box
    return max(0.0, x1 - x0) * max(0.0, y1 - y0)


def intersection(a: Box, b: Box) -> float:
    width = min(a[2], b[2]) - max(a[0], b[0])
    height = min(a[3], b[3]) - max(a[1], b[1])
    return max(0.0, width) * max(0.0, height)


def iou(a: Box, b: Box) -> float:
    """Intersection over union; boxes that only touch, or have no area, give 0."""
    inter = intersection(a, b)
    union = area(a) + area(b) - inter
    return inter / union if union > 0 else 0.0


def covered_fraction(inner: Box, outer: Box) -> float:
    """How much of `inner`'s area lies inside `outer` (0 when `inner` has no area)."""
    inner_area = area(inner)
    return intersection(inner, outer) / inner_area if inner_area > 0 else 0.0


def union_box(boxes: Sequence[Box]) -> tuple[float, float, float, float]:
    """The smallest box holding all of `boxes`."""
    return (
        min(b[0] for b in boxes),
        min(b[1] for b in boxes),
        max(b[2] for b in boxes),
        max(b[3] for b in boxes),
    )


def nms(boxes: Sequence[Box], scores: Sequence[float], max_iou: float) -> list[int]:
    """Non-maximum suppression: indices of the boxes kept, best score first; a box is dropped when
    it overlaps an already kept one with IoU above `max_iou`."""
    kept: list[int] = []
    for i in sorted(range(len(boxes)), key=lambda i: -scores[i]):
        if all(iou(boxes[i], boxes[k]) <= max_iou for k in kept):
            kept.append(i)
    return kept


def merge_overlapping(boxes: Sequence[Box], min_iou: float = 0.0) -> list[list[int]]:
    """Groups of box indices whose boxes overlap with IoU above `min_iou` (0: any overlap), directly
    or through other members (a row of books becomes one group). Each group is sorted; groups are
    ordered by their first index."""
    parent = list(range(len(boxes)))

    def root(i: int) -> int:
        while parent[i] != i:
            i = parent[i]
        return i

    for i in range(len(boxes)):
        for j in range(i + 1, len(boxes)):
            if iou(boxes[i], boxes[j]) > min_iou:
                parent[root(j)] = root(i)
    groups: dict[int, list[int]] = {}
    for i in range(len(boxes)):
        groups.setdefault(root(i), []).append(i)
    return sorted(groups.values())


def cxcywh_to_xyxy(boxes: np.ndarray) -> np.ndarray:
    """(..., 4) centre-x, centre-y, width, height -> (..., 4) x0, y0, x1, y1."""
    cx, cy, w, h = np.moveaxis(np.asarray(boxes, dtype=np.float64), -1, 0)
    return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=-1)


def to_pixels(normalized_xyxy: np.ndarray, frame: tuple[float, float], image: tuple[int, int]) -> np.ndarray:
    """Boxes normalised to a `frame` (width, height) -> pixels, clipped to the `image` (width, height).

    The frame is what the model's 0..1 coordinates span: the image itself for most detectors, the
    padded square for OWLv2 (it pads the bottom and right of an image to a square before resizing)."""
    boxes = np.asarray(normalized_xyxy, dtype=np.float64) * np.array([frame[0], frame[1], frame[0], frame[1]])
    limits = np.array([image[0], image[1], image[0], image[1]], dtype=np.float64)
    return np.clip(boxes, 0.0, limits)


def scale(box: Box, sx: float, sy: float) -> tuple[float, float, float, float]:
    """A box in another image size: x scaled by `sx`, y by `sy`."""
    return (box[0] * sx, box[1] * sy, box[2] * sx, box[3] * sy)


def centre(box: Box) -> tuple[float, float]:
    return ((box[0] + box[2]) / 2, (box[1] + box[3]) / 2)
