"""The one sample record every producer writes and every consumer reads (docs/shard-format.md).

A sample is a set of files sharing a key in a WebDataset tar:
  <key>.jpg               the scene WITHOUT the object (the model input)
  <key>.orig.jpg          the scene WITH the object
  <key>.json              metadata (`SampleMeta`, schema in schemas/sample.schema.json)
  <key>.depth.png         optional, uint16 millimetres
  <key>.receptacles.png   optional, uint16 receptacle instance ids (0 = none)
  <key>.surface.png       optional, uint8 upward-facing-surface mask (255 = up)
  <key>.placement.png     optional, uint8: visible upward surfaces of the category's valid receptacles
  <key>.geometry.png      optional, uint8: the part of placement.png where the object's footprint fits
  <key>.reachable.png     optional, uint8: the part of placement.png a Stretch robot's arm can reach
"""

from __future__ import annotations

import hashlib
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from spfactory.core.errors import UserError

SCHEMA_VERSION = 1  # of the sample format; readers refuse samples of another (newer) version


class _Strict(BaseModel):
    model_config = ConfigDict(extra="forbid")


class RLE(_Strict):
    """COCO run-length encoding of a binary mask (pycocotools, compressed counts)."""

    size: tuple[int, int] = Field(description="[height, width]")
    counts: str


class Verification(_Strict):
    """The re-detection on the inpainted image that checked the object is really gone."""

    model: str
    iou_threshold: float
    max_iou: float = Field(description="largest IoU of a same-category detection with the removed box (0 if none)")
    score: float | None = Field(None, description="score of that detection; null when none was found")


class ObjectAnnotation(_Strict):
    category: str
    bbox: tuple[float, float, float, float] = Field(description="xyxy in pixels")
    mask: RLE = Field(description="the object's pixels: the Semantic Placement target")
    score: float | None = Field(None, description="detector score; null for ground truth")
    stage: str = Field(description="the stage that produced this annotation")
    model: str | None = Field(None, description="model id or backend that produced it")
    receptacle_id: int | None = Field(
        None, description="id (in `receptacles`) of the receptacle it stands on; the floor is a receptacle too"
    )
    position: tuple[float, float, float] | None = Field(None, description="world xyz of its base, metres")
    verification: Verification | None = None


class Receptacle(_Strict):
    id: int = Field(description="instance id, as in <key>.receptacles.png")
    category: str
    mask: RLE | None = None
    surface_height: float | None = Field(None, description="world z of its top surface, metres")


class Camera(_Strict):
    K: tuple[tuple[float, float, float], ...] = Field(description="3x3 intrinsics, OpenCV convention")
    world_from_camera: tuple[tuple[float, float, float, float], ...] | None = Field(
        None, description="4x4 pose, OpenCV camera axes (x right, y down, z forward)"
    )


class Source(_Strict):
    kind: Literal["sim", "url", "file", "hf", "coco", "synthetic"]
    uri: str = Field(description="scene id, URL or path the sample comes from")
    viewpoint: dict[str, Any] | None = None


class Provenance(_Strict):
    recipe: str
    recipe_hash: str
    spfactory_version: str
    stages: list[dict[str, Any]] = Field(description="each stage's name, backend, model and parameters")


class SampleMeta(_Strict):
    schema_version: Literal[1] = Field(
        SCHEMA_VERSION,
        description="version of this format, in every sample spfactory writes; readers refuse other versions "
        "(a sample without it is version 1)",
    )
    key: str
    width: int
    height: int
    split: str
    source: Source
    category: str | None = Field(
        None,
        description="the category asked about; set where `objects` can be empty (a view with none of it in sight), "
        "else it is objects[0].category",
    )
    objects: list[ObjectAnnotation]
    receptacles: list[Receptacle] = []
    camera: Camera | None = None
    provenance: Provenance
    extra: dict[str, Any] = Field({}, description="producer-specific fields")


@dataclass
class Sample:
    """A sample in flight between stages: metadata plus arrays keyed by file extension."""

    key: str
    meta: dict[str, Any]
    files: dict[str, np.ndarray | bytes] = field(default_factory=dict)


@dataclass
class Reject:
    """An item a stage dropped, and why; it ends up in rejects.jsonl."""

    key: str
    reason: str
    detail: dict[str, Any] = field(default_factory=dict)
    stage: str = ""


class SampleFormatError(UserError, ValueError):
    """A sample in a format version this spfactory does not read."""


def check_schema_version(meta: dict) -> None:
    """Refuse a sample of another format version (samples written before the version was recorded are 1)."""
    version = meta.get("schema_version", 1)
    if version != SCHEMA_VERSION:
        from spfactory import __version__

        raise SampleFormatError(
            f"sample {meta.get('key')!r} is in sample format version {version!r}, and this spfactory ({__version__}) "
            f"reads version {SCHEMA_VERSION}: read it with the spfactory that wrote it (its manifest.json names the "
            "version), or upgrade spfactory (pip install --upgrade spfactory)"
        )


def hashed_key(*parts: object) -> str:
    """A deterministic, filename-safe key from the parts that identify a sample.

    WebDataset splits file names at the first dot, so keys never contain one."""
    text = "/".join(str(p) for p in parts)
    return hashlib.sha1(text.encode()).hexdigest()[:16]
