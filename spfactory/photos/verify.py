"""`verify`: re-detect on the inpainted image (files["jpg"]) and reject samples whose removed
object is still there: its category detected again, overlapping the removed box with IoU >=
`iou_threshold`.

Backends: every registered detector, as for the detect stage, with the same parameters (a
recipe may verify with another detector than it detected with). Unlike detect, verify keeps
every box above the score, not only the best few per category: a re-detection ranked fifth
still means the object was not removed.

The paper's code rejected at IoU > 0.9, computed with a faulty IoU (its intersection's left
edge was box1's, twice, which overstates overlaps); with the standard IoU 0.9 would pass
objects that were only partly removed, so the default here is 0.5, the usual "same object"
overlap in detection benchmarks. Each removed object records what was found in
object["verification"]."""

from __future__ import annotations

from pydantic import Field

from spfactory.core.registry import register
from spfactory.core.sample import Reject, Sample
from spfactory.photos.detect import DetectorStage, ModelParams
from spfactory.vision import boxes
from spfactory.vision.detectors import Detection


class VerifyParams(ModelParams):
    iou_threshold: float = Field(
        0.5,
        gt=0,
        le=1,
        description="reject when the removed category is detected again overlapping the removed box with at "
        "least this IoU (the paper's code: above 0.9, with a faulty IoU)",
    )


def verification(obj: dict, detections: list[Detection], model: str, iou_threshold: float) -> dict:
    """What re-detection found for one removed object: the best-overlapping box of its category."""
    same = [(boxes.iou(d.bbox, obj["bbox"]), d.score) for d in detections if d.category == obj["category"]]
    max_iou, score = max(same, key=lambda pair: pair[0], default=(0.0, None))
    return {"model": model, "iou_threshold": iou_threshold, "max_iou": max_iou, "score": score}


@register("stage")
class Verify(DetectorStage):
    """Re-detection on the inpainted image: rejects samples whose removed object is found again."""

    name = "verify"
    image_file = "jpg"
    Params = VerifyParams

    def judge(self, sample: Sample, detections: list[Detection]) -> Sample | Reject:
        objects = sample.meta.get("objects") or []
        if not objects:
            return Reject(sample.key, "no removed object to verify (the inpaint stage runs before verify)")
        kept = self.selected(detections, max_per_category=None)
        threshold = self.params.iou_threshold
        found = []
        for obj in objects:
            obj["verification"] = verification(obj, kept, self.params.model, threshold)
            if obj["verification"]["max_iou"] >= threshold:
                found.append(obj)
        if found:
            reasons = [
                f"{o['category']} detected again where it was removed (IoU {o['verification']['max_iou']:.2f} "
                f">= {threshold}, score {o['verification']['score']:.2f})"
                for o in found
            ]
            return Reject(sample.key, "; ".join(reasons), {"verification": [o["verification"] for o in objects]})
        return sample
