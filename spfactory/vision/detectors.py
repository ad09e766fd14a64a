"""Open-vocabulary detectors: images and text prompts in, each image's boxes above a score out.

Backends (registered as `detector`s by their recipe name): `owlv2`, `owlvit` and `grounding-dino`,
from transformers. Every registered detector is a backend of the `detect` and `verify` stages
and of the eval method `prior_detector`, with no other change: a new one is a `Detector`
subclass here (its docstring describes it in the recipe schema). Which boxes to keep (merging,
suppression, limits) is the caller's choice."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from spfactory.core.registry import register
from spfactory.vision import boxes
from spfactory.vision.devices import Device
from spfactory.vision.hub import load_model, load_pretrained

MIN_SIDE = 1.0  # pixels: smaller boxes are not objects


@dataclass(frozen=True)
class Detection:
    category: str
    bbox: tuple[float, float, float, float]  # xyxy, pixels of the image detected on
    score: float | None  # None for ground truth

    def as_object(self, stage: str, model: str) -> dict:
        return {"category": self.category, "bbox": list(self.bbox), "score": self.score, "stage": stage, "model": model}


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

    name: ClassVar[str]  # the recipe's backend name
    model_types: ClassVar[tuple[str, ...]]  # the config.json model_type values it loads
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


@register("detector")
class Owlv2Detector(OwlDetector):
    """OWLv2 (transformers)."""

    name = "owlv2"
    model_types = ("owlv2",)
    default_model = "google/owlv2-base-patch16-ensemble"
    pads_to_square = True

    def model_class(self) -> type:
        from transformers import Owlv2ForObjectDetection

        return Owlv2ForObjectDetection

    def image_processor_class(self) -> type:
        from transformers.models.owlv2.image_processing_pil_owlv2 import Owlv2ImageProcessorPil

        return Owlv2ImageProcessorPil


@register("detector")
class OwlViTDetector(OwlDetector):
    """OWL-ViT (transformers; the paper's appendix compares it)."""

    name = "owlvit"
    model_types = ("owlvit",)
    default_model = "google/owlvit-base-patch32"
    pads_to_square = False  # it resizes the whole image to a square, so boxes span the image

    def model_class(self) -> type:
        from transformers import OwlViTForObjectDetection

        return OwlViTForObjectDetection

    def image_processor_class(self) -> type:
        from transformers.models.owlvit.image_processing_pil_owlvit import OwlViTImageProcessorPil

        return OwlViTImageProcessorPil


@register("detector")
class GroundingDinoDetector(Detector):
    """Grounding DINO (transformers), prompted "a. b. c.".

    Queries are scored against the tokens of that one text; a prompt's score is its best token's.
    Boxes are normalised to each image (padding in a batch is masked)."""

    name = "grounding-dino"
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
