"""Which mask a sample asks a model to predict: its SP target, of one of three kinds.

- `object`: the paper's target, the hidden objects' pixels. A frame that shows none of them
  (a robot's view with the object out of sight) still has places for it: there the target is
  the placement label (every valid surface in view), and empty only when none is in view;
- `placement`: every visible upward surface of a receptacle valid for the category
  (render-sim's `placement.png`), the objects' pixels included;
- `geometry`: the part of it where the object's footprint fits (`geometry.png`).
Samples without the placement labels (real images) have only the `object` target: the other
kinds fall back to it."""

from __future__ import annotations

from typing import Literal

import numpy as np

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
