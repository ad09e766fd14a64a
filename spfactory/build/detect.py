"""`detect`: find the recipe's object categories in each image (files["orig.jpg"]).

Backends: `owlv2`, `owlvit` and `grounding-dino` (open-vocabulary detectors from transformers,
prompted with vocabulary.PROMPTS) and `coco` (no weights: the source's ground-truth boxes).
Every backend then keeps, per category, the best boxes: overlapping boxes of clustered things
(books) merge into one, other overlapping boxes go through non-maximum suppression, and at most
`max_per_category` remain (the paper's code: 4). An image with none is rejected.

The detector classes here are shared with the `verify` stage, which re-detects on the
inpainted image."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, TypeVar

import numpy as np
from pydantic import Field, create_model

from spfactory.build import boxes
from spfactory.build.models import Device, check_device, check_model, load_model, load_pretrained, uses_gpu
from spfactory.build.vocabulary import MERGE_OVERLAPPING, prompts_for
from spfactory.core.components import Resources, Stage, StageCheckError, Task
from spfactory.core.recipe import Params
from spfactory.core.registry import register
from spfactory.core.sample import Reject, Sample

GROUND_TRUTH_MODEL = "coco-ground-truth"
MODEL_HELP = "a folder written by save_pretrained, or a hub id"
MIN_SIDE = 1.0  # pixels: smaller boxes are not objects


@dataclass(frozen=True)
class Detection:
    category: str
    bbox: tuple[float, float, float, float]  # xyxy, pixels of the image detected on
    score: float | None  # None for ground truth

    def as_object(self, stage: str, model: str) -> dict:
        return {"category": self.category, "bbox": list(self.bbox), "score": self.score, "stage": stage, "model": model}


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


# --- turning model outputs into detections --------------------------------------------------


def decode_queries(
    scores: np.ndarray,
    pred_boxes: np.ndarray,
    categories: Sequence[str],
    frame: tuple[float, float],
    image: tuple[int, int],
    threshold: float,
) -> list[Detection]:
    """One image's model output -> detections scoring above `threshold`, in pixels of the image.

    `scores` (queries, prompts) in 0..1; `categories[p]` is prompt p's category; `pred_boxes`
    (queries, 4) are normalised cx, cy, w, h over `frame` (width, height). Each query counts as
    its best prompt; boxes under a pixel wide or high once clipped to the image (those in OWLv2's
    padding) are dropped."""
    best, best_score = scores.argmax(axis=1), scores.max(axis=1)
    pixels = boxes.to_pixels(boxes.cxcywh_to_xyxy(pred_boxes), frame, image)
    found = []
    for q in np.nonzero(best_score > threshold)[0]:
        x0, y0, x1, y1 = (float(v) for v in pixels[q])
        if x1 - x0 >= MIN_SIDE and y1 - y0 >= MIN_SIDE:
            found.append(Detection(categories[best[q]], (x0, y0, x1, y1), float(best_score[q])))
    return found


def prompt_text(prompts: Sequence[str]) -> tuple[str, list[tuple[int, int]]]:
    """Grounding DINO's text, "a. b. c.", and each prompt's character span in it."""
    text, spans = "", []
    for prompt in prompts:
        start = len(text) + (1 if text else 0)
        text = f"{text} {prompt}." if text else f"{prompt}."
        spans.append((start, start + len(prompt)))
    return text, spans


def token_prompts(offsets: Sequence[tuple[int, int]], spans: Sequence[tuple[int, int]]) -> np.ndarray:
    """For each token (by its character offsets), the index of the prompt it belongs to, or -1
    (special tokens, the dots)."""
    owner = np.full(len(offsets), -1)
    for t, (start, end) in enumerate(offsets):
        for p, (first, last) in enumerate(spans):
            if end > start and first <= start and end <= last:
                owner[t] = p
    return owner


def prompt_scores(token_probs: np.ndarray, owner: np.ndarray, prompts: int) -> np.ndarray:
    """(queries, tokens) probabilities -> (queries, prompts): each prompt scores its best token."""
    scores = np.zeros((token_probs.shape[0], prompts))
    for p in range(prompts):
        tokens = np.nonzero(owner == p)[0]
        if len(tokens):  # a prompt with no tokens (an empty string) never scores
            scores[:, p] = token_probs[:, tokens].max(axis=1)
    return scores


def _sigmoid(logits) -> np.ndarray:
    return logits.float().sigmoid().cpu().numpy()


class Detector:
    """A loaded open-vocabulary detector: images in, each image's detections above a score out."""

    model_types: ClassVar[tuple[str, ...]]
    default_model: ClassVar[str]

    def __init__(self, model: str, device: Device, prompts: list[tuple[str, str]]):
        self.prompts = [prompt for prompt, _ in prompts]
        self.categories = [category for _, category in prompts]
        self.net: Any = None
        self.load(model, device)

    def load(self, model: str, device: Device) -> None:
        """Set `net` and whatever `inputs` needs (image processor, encoded prompts)."""
        raise NotImplementedError

    def inputs(self, images: list[np.ndarray]) -> dict:
        raise NotImplementedError

    def decode(self, outputs: Any, sizes: list[tuple[int, int]], threshold: float) -> list[list[Detection]]:
        """Model outputs for images of `sizes` (width, height) -> each image's detections above `threshold`."""
        raise NotImplementedError

    def detect(self, images: list[np.ndarray], threshold: float) -> list[list[Detection]]:
        import torch

        device = self.net.device
        inputs = {name: value.to(device) for name, value in self.inputs(images).items()}
        with torch.inference_mode():
            outputs = self.net(**inputs)
        return self.decode(outputs, [(image.shape[1], image.shape[0]) for image in images], threshold)


class OwlDetector(Detector):
    """OWL-ViT and OWLv2: one box per image patch, scored against every text prompt."""

    pads_to_square: ClassVar[bool]

    def load(self, model: str, device: Device) -> None:
        from transformers import AutoTokenizer

        self.net = load_model(self.model_class(), model, device)
        self.image_processor = load_pretrained(self.image_processor_class(), model)
        tokenizer = load_pretrained(AutoTokenizer, model)
        length = self.net.config.text_config.max_position_embeddings
        self.text = tokenizer(
            self.prompts, padding="max_length", truncation=True, max_length=length, return_tensors="pt"
        )

    def model_class(self) -> type:
        raise NotImplementedError

    def image_processor_class(self) -> type:
        raise NotImplementedError

    def inputs(self, images: list[np.ndarray]) -> dict:
        pixels = self.image_processor(images=images, return_tensors="pt", input_data_format="channels_last")
        return {
            "pixel_values": pixels["pixel_values"],
            "input_ids": self.text["input_ids"].repeat(len(images), 1),
            "attention_mask": self.text["attention_mask"].repeat(len(images), 1),
        }

    def frame(self, width: int, height: int) -> tuple[float, float]:
        """What the model's normalised boxes span: OWLv2 pads the image to a square first."""
        side = max(width, height)
        return (side, side) if self.pads_to_square else (width, height)

    def decode(self, outputs: Any, sizes: list[tuple[int, int]], threshold: float) -> list[list[Detection]]:
        scores, pred_boxes = _sigmoid(outputs.logits), outputs.pred_boxes.float().cpu().numpy()
        return [
            decode_queries(scores[i], pred_boxes[i], self.categories, self.frame(*size), size, threshold)
            for i, size in enumerate(sizes)
        ]


class Owlv2Detector(OwlDetector):
    model_types = ("owlv2",)
    default_model = "google/owlv2-base-patch16-ensemble"
    pads_to_square = True

    def model_class(self) -> type:
        from transformers import Owlv2ForObjectDetection

        return Owlv2ForObjectDetection

    def image_processor_class(self) -> type:
        from transformers.models.owlv2.image_processing_pil_owlv2 import Owlv2ImageProcessorPil

        return Owlv2ImageProcessorPil


class OwlViTDetector(OwlDetector):
    model_types = ("owlvit",)
    default_model = "google/owlvit-base-patch32"
    pads_to_square = False  # it resizes the whole image to a square, so boxes span the image

    def model_class(self) -> type:
        from transformers import OwlViTForObjectDetection

        return OwlViTForObjectDetection

    def image_processor_class(self) -> type:
        from transformers.models.owlvit.image_processing_pil_owlvit import OwlViTImageProcessorPil

        return OwlViTImageProcessorPil


class GroundingDinoDetector(Detector):
    """Grounding DINO: queries scored against the tokens of one text, "a. b. c."; a prompt's score
    is its best token's. Boxes are normalised to each image (padding in a batch is masked)."""

    model_types = ("grounding-dino",)
    default_model = "IDEA-Research/grounding-dino-tiny"

    def load(self, model: str, device: Device) -> None:
        from transformers import AutoTokenizer, GroundingDinoForObjectDetection
        from transformers.models.grounding_dino.image_processing_pil_grounding_dino import (
            GroundingDinoImageProcessorPil,
        )

        self.net = load_model(GroundingDinoForObjectDetection, model, device)
        self.image_processor = load_pretrained(GroundingDinoImageProcessorPil, model)
        tokenizer = load_pretrained(AutoTokenizer, model)
        text, spans = prompt_text(self.prompts)
        self.text = tokenizer([text], return_tensors="pt", return_offsets_mapping=True)
        offsets = self.text.pop("offset_mapping")[0].tolist()
        if len(offsets) > self.net.config.max_text_len:
            raise ValueError(
                f"the prompts make {len(offsets)} tokens and this Grounding DINO reads at most "
                f"{self.net.config.max_text_len}: give fewer or shorter prompts (the `prompts` parameter)"
            )
        self.owner = token_prompts(offsets, spans)

    def inputs(self, images: list[np.ndarray]) -> dict:
        pixels = self.image_processor(images=images, return_tensors="pt", input_data_format="channels_last")
        text = {name: value.repeat(len(images), 1) for name, value in self.text.items()}
        return {"pixel_values": pixels["pixel_values"], "pixel_mask": pixels["pixel_mask"], **text}

    def decode(self, outputs: Any, sizes: list[tuple[int, int]], threshold: float) -> list[list[Detection]]:
        probs, pred_boxes = _sigmoid(outputs.logits), outputs.pred_boxes.float().cpu().numpy()
        found = []
        for i, size in enumerate(sizes):
            scores = prompt_scores(probs[i], self.owner, len(self.prompts))
            found.append(decode_queries(scores, pred_boxes[i], self.categories, size, size, threshold))
        return found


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


P = TypeVar("P", bound=type[Params])


def with_default_model(params: P, detector: type[Detector]) -> P:
    """`params` with `model` defaulting to the detector's standard checkpoint on the hub."""
    model = (str, Field(detector.default_model, description=MODEL_HELP))
    return create_model(params.__name__, __base__=params, __doc__=params.__doc__, model=model)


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
    """A stage that runs a detector backend over one image file of each sample (detect, verify)."""

    detector: ClassVar[type[Detector]]
    image_file: ClassVar[str]

    def __init__(self, params, recipe):
        super().__init__(params, recipe)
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


class ModelDetect(DetectorStage):
    name = "detect"
    image_file = "orig.jpg"

    def judge(self, sample: Sample, detections: list[Detection]) -> Sample | Reject:
        kept = self.selected(detections, self.params.max_per_category)
        if not kept:
            categories = ", ".join(self.recipe.categories)
            return Reject(sample.key, f"no detection of {categories} above score {self.params.score_threshold}")
        sample.meta.setdefault("objects", []).extend(d.as_object(self.name, self.params.model) for d in kept)
        return sample


@register("stage")
class DetectOwlv2(ModelDetect):
    """Open-vocabulary detection with OWLv2 (transformers)."""

    backend = "owlv2"
    detector = Owlv2Detector
    Params = with_default_model(DetectParams, Owlv2Detector)


@register("stage")
class DetectOwlViT(ModelDetect):
    """Open-vocabulary detection with OWL-ViT (transformers; the paper's appendix compares it)."""

    backend = "owlvit"
    detector = OwlViTDetector
    Params = with_default_model(DetectParams, OwlViTDetector)


@register("stage")
class DetectGroundingDino(ModelDetect):
    """Open-vocabulary detection with Grounding DINO (transformers), prompted "a. b. c."."""

    backend = "grounding-dino"
    detector = GroundingDinoDetector
    Params = with_default_model(DetectParams, GroundingDinoDetector)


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
