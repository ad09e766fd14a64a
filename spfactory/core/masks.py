"""Binary masks as COCO run-length encodings (pycocotools), the form they take in sample JSON.

pycocotools is imported by the functions that use it: the stages importing this module are
loaded to validate a recipe, which needs none of it."""

from __future__ import annotations

import numpy as np


def encode_rle(mask: np.ndarray) -> dict:
    """Encode a HxW boolean/0-1 mask as COCO RLE: {"size": [h, w], "counts": str}."""
    from pycocotools import mask as coco_mask

    if mask.ndim != 2:
        raise ValueError(f"a mask must be 2-D (HxW), got shape {mask.shape}")
    rle = coco_mask.encode(np.asfortranarray(mask.astype(np.uint8)))
    return {"size": [int(rle["size"][0]), int(rle["size"][1])], "counts": rle["counts"].decode("ascii")}


def decode_rle(rle: dict) -> np.ndarray:
    """Decode COCO RLE (compressed string counts or uncompressed list counts) to a HxW bool mask."""
    from pycocotools import mask as coco_mask

    counts = rle["counts"]
    if isinstance(counts, list):  # uncompressed RLE, as some COCO files hold
        rle = coco_mask.frPyObjects(rle, *rle["size"])
    elif isinstance(counts, str):
        rle = {"size": rle["size"], "counts": counts.encode("ascii")}
    return coco_mask.decode(rle).astype(bool)


def mask_area(rle: dict) -> int:
    from pycocotools import mask as coco_mask

    if isinstance(rle["counts"], list):  # uncompressed: its runs alternate 0s and 1s
        return int(sum(rle["counts"][1::2]))
    return int(coco_mask.area({"size": rle["size"], "counts": rle["counts"].encode("ascii")}))


def mask_bbox(mask: np.ndarray) -> list[float]:
    """Tight xyxy pixel box of a non-empty mask (x1, y1 exclusive)."""
    ys, xs = np.nonzero(mask)
    if len(xs) == 0:
        raise ValueError("the mask is empty: it has no bounding box")
    return [float(xs.min()), float(ys.min()), float(xs.max() + 1), float(ys.max() + 1)]
