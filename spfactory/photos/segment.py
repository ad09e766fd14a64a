"""`segment`: a mask for every detected object, which becomes the Semantic Placement target.

Backends: every registered segmenter (spfactory.vision.segmenters: `sam`, Segment Anything,
prompted with each box's centre point and optionally the box) and `coco` (no weights: the
source's ground-truth masks; its own stage class, since it matches annotations to boxes rather
than reading the image). Then, as in the paper's code, each mask is dilated (15x15) so
inpainting also covers the object's edge, and objects whose mask covers more than 10% of the
image are dropped; an image with no object left is rejected. (The paper's final 8% limit per
sample is the `object_area` stage.)

The paper's code took SAM's best-scored mask only for some categories (books, laptops, ...) and
the first mask for the rest; here every category gets the best-scored one, as its text says."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from pydantic import Field

from spfactory.core import registry
from spfactory.core.components import Resources, Stage, Task
from spfactory.core.masks import decode_rle, encode_rle
from spfactory.core.recipe import Params
from spfactory.core.registry import register
from spfactory.core.sample import Reject, Sample
from spfactory.photos.detect import GROUND_TRUTH_MODEL, image_problem
from spfactory.vision import boxes
from spfactory.vision.devices import check_device, uses_gpu
from spfactory.vision.hub import check_model
from spfactory.vision.segmenters import Segmenter

# A mask (HxW bool, the image's size), or the reason an object has none.
MaskOrReason = np.ndarray | str

NO_MASK = "no mask"
INSIDE = 0.9  # a ground-truth box lies inside an object's box when this share of it does


class MaskParams(Params):
    dilation: int = Field(
        15, ge=0, description="grow each mask with a dilation x dilation square (0: not at all; the paper's code: 15)"
    )
    max_fraction: float = Field(
        0.10,
        gt=0,
        le=1,
        description="drop objects whose dilated mask covers more of the image (the paper's code: 0.10)",
    )


def dilate(mask: np.ndarray, size: int) -> np.ndarray:
    """`mask` grown by a size x size square of ones (size 0 or 1: unchanged)."""
    if size <= 1:
        return mask.astype(bool)
    import cv2

    return cv2.dilate(mask.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)


def finish(sample: Sample, masks: Sequence[MaskOrReason], params: MaskParams) -> Sample | Reject:
    """Dilate each object's mask, drop objects with no mask or a too large one, store the rest
    as COCO RLE in object["mask"]; reject the sample when no object is left."""
    kept, dropped = [], []
    for obj, mask in zip(sample.meta["objects"], masks):
        reason = mask if isinstance(mask, str) else None
        if reason is None and not mask.any():
            reason = NO_MASK
        if reason is None:
            mask = dilate(mask, params.dilation)
            fraction = float(mask.mean())
            if fraction > params.max_fraction:
                reason = f"mask covers {fraction:.1%} of the image, more than {params.max_fraction:.0%}"
        if reason is None:
            kept.append({**obj, "mask": encode_rle(mask)})
        else:
            dropped.append({"category": obj["category"], "bbox": obj["bbox"], "reason": reason})
    if not kept:
        return Reject(sample.key, _none_left(dropped, params.max_fraction), {"dropped": dropped})
    sample.meta["objects"] = kept
    if dropped:
        sample.meta.setdefault("extra", {})["segment_dropped"] = dropped
    return sample


def _none_left(dropped: list[dict], max_fraction: float) -> str:
    too_large = sum(d["reason"].startswith("mask covers") for d in dropped)
    if too_large == len(dropped):
        return f"every object mask covers more than {max_fraction:.0%} of the image"
    if too_large == 0:
        reasons = sorted({d["reason"] for d in dropped})
        return NO_MASK if reasons == [NO_MASK] else f"{NO_MASK}: {'; '.join(reasons)}"
    return (
        f"no object left: {len(dropped) - too_large} without a mask, "
        f"{too_large} with a mask covering more than {max_fraction:.0%} of the image"
    )


def objects_problem(sample: Sample) -> str | None:
    if not sample.meta.get("objects"):
        return "no objects to segment (the detect stage runs before segment)"
    return None


@register("stage")
class Segment(Stage):
    """A mask for each detected object from a segmenter backend, prompted with the object's box."""

    name = "segment"
    backend_kind = "segmenter"
    Params = MaskParams

    def __init__(self, params, recipe):
        super().__init__(params, recipe)
        self.segmenter: type[Segmenter] = registry.lookup("segmenter", self.backend)
        self.resources = Resources(gpus=1 if uses_gpu(params.device) else 0, batch_size=params.batch_size, model=True)
        self._segmenter: Segmenter | None = None

    def check(self) -> None:
        what = f"stage {self.name} (backend {self.backend})"
        check_device(self.params.device, what)
        check_model(self.params.model, self.segmenter.model_types, what)

    def setup(self) -> None:
        self._segmenter = self.segmenter(self.params)

    def provenance(self) -> dict:
        return {**super().provenance(), "model": self.params.model}

    def process(self, batch: list[Sample], task: Task):
        ready = []
        for sample in batch:
            problem = image_problem(sample.files.get("orig.jpg"), "orig.jpg") or objects_problem(sample)
            if problem:
                yield Reject(sample.key, problem)
            else:
                ready.append(sample)
        if ready:
            images = [s.files["orig.jpg"] for s in ready]
            object_boxes = [[o["bbox"] for o in s.meta["objects"]] for s in ready]
            for sample, sample_masks in zip(ready, self._segmenter.segment(images, object_boxes)):
                yield finish(sample, list(sample_masks), self.params)


# --- ground truth ---------------------------------------------------------------------------


class CocoSegmentParams(MaskParams):
    match_iou: float = Field(
        0.5,
        gt=0,
        le=1,
        description="a ground-truth mask of the object's category belongs to it when their boxes overlap with "
        "at least this IoU, or when its box lies inside the object's (a merged cluster of books)",
    )


def ground_truth_mask(obj: dict, truth: list[dict], size: tuple[int, int], match_iou: float) -> MaskOrReason:
    """The union of the ground-truth masks that belong to `obj` (see match_iou), or why there is none.
    `size` is the image's (height, width)."""
    matching = [
        gt
        for gt in truth
        if gt["category"] == obj["category"]
        and (
            boxes.iou(gt["bbox"], obj["bbox"]) >= match_iou or boxes.covered_fraction(gt["bbox"], obj["bbox"]) >= INSIDE
        )
    ]
    if not matching:
        return "no ground-truth object matches its box"
    with_mask = [gt["mask"] for gt in matching if gt.get("mask")]
    if not with_mask:
        return "its ground truth has no mask"
    union = np.zeros(size, bool)
    for rle in with_mask:
        if tuple(rle["size"]) != size:
            return f"ground-truth mask of size {list(rle['size'])} does not match the image ({size[0]}x{size[1]})"
        union |= decode_rle(rle)
    return union


@register("stage")
class SegmentCoco(Stage):
    """The source's ground-truth masks (meta["extra"]["ground_truth"]), matched to objects by box."""

    name = "segment"
    backend = "coco"
    Params = CocoSegmentParams

    def provenance(self) -> dict:
        return {**super().provenance(), "model": GROUND_TRUTH_MODEL}

    def process(self, batch: list[Sample], task: Task):
        for sample in batch:
            yield self.segment(sample)

    def segment(self, sample: Sample) -> Sample | Reject:
        truth = sample.meta.get("extra", {}).get("ground_truth")
        problem = objects_problem(sample) or (None if truth is not None else "no meta['extra']['ground_truth']")
        if problem:
            return Reject(sample.key, problem)
        size = (sample.meta["height"], sample.meta["width"])
        masks = [ground_truth_mask(obj, truth, size, self.params.match_iou) for obj in sample.meta["objects"]]
        return finish(sample, masks, self.params)
