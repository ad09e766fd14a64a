"""Turning the raw files of one sample (bytes by extension) into arrays."""

from __future__ import annotations

import json

import cv2
import numpy as np

from spfactory.core.masks import decode_rle
from spfactory.core.sample import check_schema_version

# Optional per-view masks (uint8 PNG, 255 = inside), decoded to bool arrays under these names.
MASK_FILES = ("surface", "placement", "geometry", "reachable")


def _image(data: bytes, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    array = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if array is None:
        raise ValueError("corrupt image data")
    return array


def _rgb(data: bytes) -> np.ndarray:
    return np.ascontiguousarray(_image(data, cv2.IMREAD_COLOR)[..., ::-1])


def category_of(meta: dict) -> str | None:
    """The category a sample asks about: its own, or its first object's (None: no object)."""
    objects = meta.get("objects") or []
    return meta.get("category") or (objects[0]["category"] if objects else None)


def decode_sample(raw: dict, as_tensors: bool = False, pictures_only: bool = False) -> dict:
    """Decode a WebDataset sample dict ({"__key__", "jpg", "json", ...: bytes}) to arrays.

    With `as_tensors`, images become float CHW tensors in [0, 1] and masks float 1xHxW. A sample
    without the input image (jpg or png) or an object without its mask raises KeyError, unless
    `pictures_only`: the output of `load` or `download` alone holds the picture (orig.jpg) and
    nothing else, so its `image` and `target` (and such objects' `mask`) are None."""
    meta = json.loads(raw["json"])
    check_schema_version(meta)
    objects = [
        {**o, "mask": decode_rle(o["mask"]) if "mask" in o or not pictures_only else None} for o in meta["objects"]
    ]
    image = target = None
    if "jpg" in raw or "png" in raw or not pictures_only:
        image = _rgb(raw["jpg"] if "jpg" in raw else raw["png"])
        target = np.zeros((meta["height"], meta["width"]), bool)
        for obj in objects:
            if obj["mask"] is not None:
                target |= obj["mask"]
    camera = meta.get("camera")
    sample = {
        "key": raw["__key__"],
        "image": image,
        "image_with_object": _rgb(raw["orig.jpg"]) if "orig.jpg" in raw else None,
        "target": target,
        "category": category_of(meta),
        "objects": objects,
        "receptacles": meta.get("receptacles", []),
        "receptacle_ids": _image(raw["receptacles.png"]) if "receptacles.png" in raw else None,
        **{name: _image(raw[f"{name}.png"]) > 0 if f"{name}.png" in raw else None for name in MASK_FILES},
        "depth": _image(raw["depth.png"]).astype(np.float32) / 1000.0 if "depth.png" in raw else None,
        "camera": None
        if camera is None
        else {
            "K": np.asarray(camera["K"], np.float64),
            "world_from_camera": None
            if camera.get("world_from_camera") is None
            else np.asarray(camera["world_from_camera"], np.float64),
        },
        "meta": meta,
    }
    return to_tensors(sample) if as_tensors else sample


def to_tensors(sample: dict) -> dict:
    import torch

    out = dict(sample)
    for name in ("image", "image_with_object"):
        if sample[name] is not None:
            out[name] = torch.from_numpy(sample[name]).permute(2, 0, 1).float().div_(255)
    for name in ("target", *MASK_FILES):
        if sample[name] is not None:
            out[name] = torch.from_numpy(sample[name]).float()[None]
    if sample["depth"] is not None:
        out["depth"] = torch.from_numpy(sample["depth"])[None]
    if sample["receptacle_ids"] is not None:
        out["receptacle_ids"] = torch.from_numpy(sample["receptacle_ids"].astype(np.int64))
    return out
