"""`detect`: find the recipe's object categories in each image (files["orig.jpg"]).

Backends: every registered detector (spfactory.vision.detectors: `owlv2`, `owlvit` and
`grounding-dino`, open-vocabulary detectors from transformers, prompted with vocabulary.PROMPTS)
and `coco` (no weights: the source's ground-truth boxes; its own stage class, since it reads the
source's annotations, not the image). Every backend then keeps, per category, the best boxes:
overlapping boxes of clustered things (books) merge into one, other overlapping boxes go through
non-maximum suppression, and at most `max_per_category` remain (the paper's code: 4). An image
with none is rejected.

The detectors themselves are in spfactory.vision.detectors; the stage base here is shared with
the `verify` stage, which re-detects on the inpainted image."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar

import numpy as np
from pydantic import Field, create_model

from spfactory.core import registry
from spfactory.core.components import Resources, Stage, StageCheckError, Task
from spfactory.core.recipe import Params
from spfactory.core.registry import register
from spfactory.core.sample import Reject, Sample
from spfactory.photos.vocabulary import MERGE_OVERLAPPING, prompts_for
from spfactory.vision import boxes
from spfactory.vision.detectors import Detection, Detector
from spfactory.vision.devices import Device, check_device, uses_gpu
from spfactory.vision.hub import check_model

GROUND_TRUTH_MODEL = "coco-ground-truth"
MODEL_HELP = "a folder written by save_pretrained, or a hub id"


# --- choosing the boxes to keep -------------------------------------------------------------


class MergeParams(Params):
    merge_categories: list[str] = Field(
        list(MERGE_OVERLAPPING), description="categories whose overlapping boxes merge into one (clusters of books)"
    )
    merge_iou: float = Field(
        0.0, ge=0, lt=1, description="boxes of those categories merge when their IoU exceeds this (0: any overlap)"
    )


def select(
    detections: Sequence[Detection],
    merge_categories: Sequence[str],
    merge_iou: float,
    nms_iou: float | None,
    max_per_category: int | None,
) -> list[Detection]:
    """Per category (in order of first appearance): merge (merge categories) or suppress (others,
    unless `nms_iou` is None) overlapping boxes, then keep the `max_per_category` best."""
    by_category: dict[str, list[Detection]] = {}
    for detection in detections:
        by_category.setdefault(detection.category, []).append(detection)
    kept = []
    for category, group in by_category.items():
        if category in merge_categories:
            group = _merged(group, merge_iou)
        elif nms_iou is not None:
            group = [group[i] for i in boxes.nms([d.bbox for d in group], [d.score or 0.0 for d in group], nms_iou)]
        group = sorted(group, key=lambda d: -(d.score or 0.0))  # stable: ground truth keeps its order
        kept += group[:max_per_category]
    return kept


def _merged(group: list[Detection], min_iou: float) -> list[Detection]:
    merged = []
    for members in boxes.merge_overlapping([d.bbox for d in group], min_iou):
        scores = [group[i].score for i in members if group[i].score is not None]
        bbox = boxes.union_box([group[i].bbox for i in members])
        merged.append(Detection(group[members[0]].category, bbox, max(scores) if scores else None))
    return merged


# --- the stages -----------------------------------------------------------------------------


class ModelParams(MergeParams):
    """What detect and verify share: the detector and how its boxes are kept."""

    model: str = Field(description=MODEL_HELP)
    score_threshold: float = Field(0.3, ge=0, le=1, description="keep boxes scoring above this")
    nms_iou: float = Field(
        0.5, ge=0, le=1, description="drop a box overlapping a better one of its category with IoU above this"
    )
    prompts: dict[str, list[str]] | None = Field(
        None, description="category -> text prompts, replacing the built-in ones (vocabulary.PROMPTS) for it"
    )
    batch_size: int = Field(4, ge=1, description="images per forward pass")
    device: Device = Field("auto", description="auto (CUDA when available), cpu or cuda")


class DetectParams(ModelParams):
    max_per_category: int = Field(4, ge=1, description="keep at most this many boxes per category (the best)")


def image_problem(image: Any, name: str) -> str | None:
    """Why `image` (files[name]) is not an RGB picture the models can read, or None."""
    if image is None:
        return f"no image files[{name!r}]"
    if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
        shape = getattr(image, "shape", None)
        return f"files[{name!r}] is not an HxWx3 uint8 RGB array (got {type(image).__name__} of shape {shape})"
    if min(image.shape[:2]) < 2:
        return f"files[{name!r}] is too small to detect in ({image.shape[1]}x{image.shape[0]} pixels)"
    return None


class DetectorStage(Stage):
    """A stage that runs a detector over one image file of each sample (detect, verify): every
    registered detector is a backend of it, with `model` defaulting to the detector's standard one."""

    backend_kind = "detector"
    image_file: ClassVar[str]

    @classmethod
    def params_for(cls, backend: type[Detector]) -> type[Params]:
        """The stage's parameters, with `model` defaulting to the detector's standard checkpoint."""
        model = (str, Field(backend.default_model, description=MODEL_HELP))
        return create_model(cls.Params.__name__, __base__=cls.Params, __doc__=cls.Params.__doc__, model=model)

    def __init__(self, params, recipe):
        super().__init__(params, recipe)
        self.detector: type[Detector] = registry.lookup("detector", self.backend)
        self.resources = Resources(gpus=1 if uses_gpu(params.device) else 0, batch_size=params.batch_size, model=True)
        self._detector: Detector | None = None

    def describe(self) -> str:
        return f"stage {self.name} (backend {self.backend})"

    def check(self) -> None:
        try:
            prompts_for(self.recipe.categories, self.params.prompts)
        except ValueError as error:
            raise StageCheckError(f"{self.describe()}: {error}") from None
        check_device(self.params.device, self.describe())
        check_model(self.params.model, self.detector.model_types, self.describe())

    def setup(self) -> None:
        prompts = prompts_for(self.recipe.categories, self.params.prompts)
        self._detector = self.detector(self.params.model, self.params.device, prompts)

    def provenance(self) -> dict:
        return {**super().provenance(), "model": self.params.model}

    def selected(self, detections: list[Detection], max_per_category: int | None) -> list[Detection]:
        p = self.params
        return select(detections, p.merge_categories, p.merge_iou, p.nms_iou, max_per_category)

    def process(self, batch: list[Sample], task: Task):
        ready = []
        for sample in batch:
            problem = image_problem(sample.files.get(self.image_file), self.image_file)
            if problem:
                yield Reject(sample.key, problem)
            else:
                ready.append(sample)
        if ready:
            found = self._detector.detect([s.files[self.image_file] for s in ready], self.params.score_threshold)
            for sample, detections in zip(ready, found):
                yield self.judge(sample, detections)

    def judge(self, sample: Sample, detections: list[Detection]) -> Sample | Reject:
        raise NotImplementedError


@register("stage")
class Detect(DetectorStage):
    """Open-vocabulary detection of the recipe's categories in the photo."""

    name = "detect"
    image_file = "orig.jpg"
    Params = DetectParams

    def judge(self, sample: Sample, detections: list[Detection]) -> Sample | Reject:
        kept = self.selected(detections, self.params.max_per_category)
        if not kept:
            categories = ", ".join(self.recipe.categories)
            return Reject(sample.key, f"no detection of {categories} above score {self.params.score_threshold}")
        sample.meta.setdefault("objects", []).extend(d.as_object(self.name, self.params.model) for d in kept)
        return sample


class CocoDetectParams(MergeParams):
    max_per_category: int = Field(4, ge=1, description="keep at most this many boxes per category (in file order)")


@register("stage")
class DetectCoco(Stage):
    """The source's ground-truth boxes (meta["extra"]["ground_truth"]) as detections: no weights."""

    name = "detect"
    backend = "coco"
    Params = CocoDetectParams

    def provenance(self) -> dict:
        return {**super().provenance(), "model": GROUND_TRUTH_MODEL}

    def process(self, batch: list[Sample], task: Task):
        for sample in batch:
            yield self.detect(sample)

    def detect(self, sample: Sample) -> Sample | Reject:
        truth = sample.meta.get("extra", {}).get("ground_truth")
        if truth is None:
            return Reject(
                sample.key,
                "no meta['extra']['ground_truth']: the coco backend needs a source that knows the objects (a COCO file)",
            )
        wanted = set(self.recipe.categories)
        detections = [
            Detection(gt["category"], tuple(float(v) for v in gt["bbox"]), None)
            for gt in truth
            if gt["category"] in wanted and boxes.area(gt["bbox"]) > 0
        ]
        p = self.params
        kept = select(detections, p.merge_categories, p.merge_iou, None, p.max_per_category)
        if not kept:
            return Reject(sample.key, f"no ground-truth object of {', '.join(self.recipe.categories)}")
        sample.meta.setdefault("objects", []).extend(d.as_object(self.name, GROUND_TRUTH_MODEL) for d in kept)
        return sample
