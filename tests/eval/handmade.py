"""Hand-made run folders: samples whose masks, receptacles and surfaces are drawn by the test, written
as spfactory shards (+ manifest.json), so train and eval read them through `spfactory.data`."""

from __future__ import annotations

import json
from dataclasses import dataclass, field
from pathlib import Path

import cv2
import numpy as np
import webdataset as wds

from spfactory.core.masks import encode_rle


@dataclass
class Hand:
    key: str
    category: str
    target: np.ndarray  # bool HxW
    image: np.ndarray | None = None  # uint8 HxWx3 (default: grey)
    receptacles: list[tuple[int, str]] = field(default_factory=list)  # (id, category)
    receptacle_ids: np.ndarray | None = None  # uint16 HxW
    surface: np.ndarray | None = None  # bool HxW
    placement: np.ndarray | None = None  # bool HxW: render-sim's placement label
    viewpoint: str | None = None  # the viewpoint sampler (meta source.viewpoint.sampler)
    scene: str | None = None  # the scene it was taken in (meta source.uri)
    split: str = "val"
    replace: dict[str, bytes] = field(default_factory=dict)  # raw files overriding the encoded ones
    drop: tuple[str, ...] = ()  # raw files left out


def _png(array: np.ndarray) -> bytes:
    return cv2.imencode(".png", array)[1].tobytes()


def encode(hand: Hand) -> dict:
    height, width = hand.target.shape
    image = hand.image if hand.image is not None else np.full((height, width, 3), 128, np.uint8)
    meta = {
        "key": hand.key,
        "width": width,
        "height": height,
        "split": hand.split,
        "objects": [{"category": hand.category, "mask": encode_rle(hand.target)}],
        "receptacles": [{"id": rid, "category": category} for rid, category in hand.receptacles],
    }
    source = {"viewpoint": {"sampler": hand.viewpoint}} if hand.viewpoint is not None else {}
    if hand.scene is not None:
        source["uri"] = hand.scene
    if source:
        meta["source"] = source
    raw = {
        "__key__": hand.key,
        "jpg": cv2.imencode(".jpg", image[..., ::-1])[1].tobytes(),
        "json": json.dumps(meta).encode(),
    }
    if hand.receptacle_ids is not None:
        raw["receptacles.png"] = _png(hand.receptacle_ids.astype(np.uint16))
    for name, mask in (("surface", hand.surface), ("placement", hand.placement)):
        if mask is not None:
            raw[f"{name}.png"] = _png(mask.astype(np.uint8) * 255)
    raw.update(hand.replace)
    for name in hand.drop:
        raw.pop(name, None)
    return raw


def write_run(folder: Path, samples: list[Hand], per_shard: int = 1000) -> Path:
    """A run folder holding `samples` in shards of `per_shard`, split by each sample's split."""
    (folder / "shards").mkdir(parents=True, exist_ok=True)
    shards = []
    for split in sorted({s.split for s in samples}):
        members = [s for s in samples if s.split == split]
        for index in range(0, len(members), per_shard):
            path = f"shards/{split}-{index // per_shard:06d}-000.tar"
            with wds.TarWriter(str(folder / path)) as writer:
                for hand in members[index : index + per_shard]:
                    writer.write(encode(hand))
            shards.append({"path": path, "split": split, "samples": len(members[index : index + per_shard])})
    (folder / "manifest.json").write_text(json.dumps({"shards": shards}))
    return folder


def box(shape: tuple[int, int], y0: int, y1: int, x0: int, x1: int) -> np.ndarray:
    mask = np.zeros(shape, bool)
    mask[y0:y1, x0:x1] = True
    return mask
