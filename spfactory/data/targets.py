"""Which mask a sample asks a model to predict: its SP target, of one of three kinds.

- `object`: the paper's target, the hidden objects' pixels. A frame that shows none of them
  (a robot's view with the object out of sight) still has places for it: there the target is
  the placement label (every valid surface in view), and empty only when none is in view;
- `placement`: every visible upward surface of a receptacle valid for the category
  (render-sim's `placement.png`), the objects' pixels included;
- `geometry`: the part of it where the object's footprint fits (`geometry.png`).
Samples without the placement labels (real images) have only the `object` target: the other
kinds fall back to it.

`receptacle_classes` is a different kind of label: which receptacle each pixel shows, whatever
the category asked about (render-sim's receptacles.png with the JSON's categories)."""

from __future__ import annotations

from typing import Literal

import numpy as np

from spfactory.sim.catalog import FLOOR, RECEPTACLE_CATEGORIES, canonical_receptacle

TargetKind = Literal["object", "placement", "geometry"]
TARGET_KINDS: tuple[str, ...] = ("object", "placement", "geometry")


def target_of(sample: dict, kind: TargetKind = "object") -> np.ndarray:
    """The (H, W) bool target of a decoded sample (`spfactory.data.decode_sample`)."""
    objects = np.asarray(sample["target"], bool)
    label = sample.get("placement" if kind == "object" else kind)
    if label is None:
        return objects
    label = np.asarray(label, bool)
    if kind == "object":
        return objects if objects.any() else label
    return label | objects


# The classes of the receptacle map (`receptacle_classes`): what each pixel shows, for training a
# model to tell receptacles apart (CLIP-UNet's auxiliary head). 255 marks pixels without a label.
RECEPTACLE_CLASSES: tuple[str, ...] = ("other", FLOOR, *RECEPTACLE_CATEGORIES)
UNLABELLED = 255


def receptacle_classes(sample: dict) -> np.ndarray:
    """(H, W) uint8: per pixel the index in RECEPTACLE_CLASSES of the receptacle it shows (0:
    none, e.g. a wall), from `receptacles.png` and the JSON's categories; all UNLABELLED when the
    sample has no receptacle labels (real images)."""
    ids = sample.get("receptacle_ids")
    if ids is None:
        return np.full(np.asarray(sample["target"]).shape, UNLABELLED, np.uint8)
    by_id = np.zeros(int(ids.max()) + 1, np.uint8)
    for receptacle in sample.get("receptacles") or []:
        name = FLOOR if receptacle["category"] == FLOOR else canonical_receptacle(receptacle["category"])
        if name in RECEPTACLE_CLASSES and receptacle["id"] < len(by_id):
            by_id[receptacle["id"]] = RECEPTACLE_CLASSES.index(name)
    return by_id[ids]
