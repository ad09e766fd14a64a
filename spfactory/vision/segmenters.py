"""Segmenters: an image and object boxes in, one mask per object out.

Backends (registered as `segmenter`s by their recipe name): `sam`, Segment Anything from
transformers, prompted with each box's centre point and optionally the box; of its 3 masks the
one with the best predicted IoU is kept. Every registered segmenter is a backend of the
`segment` stage, with its `Params` after the stage's own: a new one is a `Segmenter` subclass
here (its docstring describes it in the recipe schema)."""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any, ClassVar, Literal

import numpy as np
from pydantic import Field

from spfactory.core.recipe import Params
from spfactory.core.registry import register
from spfactory.vision import boxes
from spfactory.vision.devices import Device
from spfactory.vision.hub import load_model, load_pretrained


class Segmenter:
    """A loaded segmenter: images and each image's object boxes in, one mask per box out."""

    name: ClassVar[str]  # the recipe's backend name
    model_types: ClassVar[tuple[str, ...]]  # the config.json model_type values it loads
    Params: ClassVar[type[Params]]  # with at least `model`, `device` and `batch_size` (images per call)

    def __init__(self, params: Params):
        self.params = params

    def segment(self, images: list[np.ndarray], object_boxes: list[list[boxes.Box]]) -> list[np.ndarray]:
        """Each image's masks, (objects, height, width) bool at the image's own size."""
        raise NotImplementedError


class SamParams(Params):
    model: str = Field("facebook/sam-vit-huge", description="a folder written by save_pretrained, or a hub id")
    prompt: Literal["point", "point+box"] = Field(
        "point", description="prompt SAM with the box centre (the paper) or the centre and the box"
    )
    batch_size: int = Field(4, ge=1, description="images per forward pass of the image encoder")
    device: Device = Field("auto", description="auto (CUDA when available), cpu or cuda")


def sam_prompts(
    object_boxes: Sequence[boxes.Box], original: tuple[int, int], resized: tuple[int, int], with_box: bool
) -> dict:
    """SAM's prompt tensors for one image: each box's centre point (label 1 = on the object), and
    the box itself when `with_box`, in the coordinates of the resized image the model sees.
    `original` and `resized` are (height, width)."""
    import torch

    sx, sy = resized[1] / original[1], resized[0] / original[0]
    scaled = [boxes.scale(box, sx, sy) for box in object_boxes]
    prompts = {
        "input_points": torch.tensor([[[boxes.centre(box)] for box in scaled]], dtype=torch.float32),
        "input_labels": torch.ones((1, len(scaled), 1), dtype=torch.int64),
    }
    if with_box:
        prompts["input_boxes"] = torch.tensor([scaled], dtype=torch.float32)
    return prompts


def best_masks(pred_masks: Any, iou_scores: Any) -> Any:
    """(objects, 3, h, w) mask logits and (objects, 3) predicted IoUs -> (objects, h, w): for each
    object, the mask SAM rates best."""
    import torch

    best = iou_scores.argmax(dim=1)
    return pred_masks[torch.arange(pred_masks.shape[0]), best]


@register("segmenter")
class SamSegmenter(Segmenter):
    """Segment Anything (transformers), prompted with each box's centre point.

    The image encoder runs once per batch, the mask decoder once per image."""

    name = "sam"
    model_types = ("sam",)
    Params = SamParams

    def __init__(self, params: SamParams):
        from transformers import SamModel
        from transformers.models.sam.image_processing_pil_sam import SamImageProcessorPil

        super().__init__(params)
        self.net = load_model(SamModel, params.model, params.device)
        self.processor = load_pretrained(SamImageProcessorPil, params.model)

    def segment(self, images: list[np.ndarray], object_boxes: list[list[boxes.Box]]) -> list[np.ndarray]:
        import torch

        with_box = self.params.prompt == "point+box"
        device = self.net.device
        encoded = self.processor(images=images, return_tensors="pt", input_data_format="channels_last")
        masks = []
        with torch.inference_mode():
            embeddings = self.net.get_image_embeddings(encoded["pixel_values"].to(device))
            for i, image_boxes in enumerate(object_boxes):
                original = tuple(encoded["original_sizes"][i].tolist())
                resized = tuple(encoded["reshaped_input_sizes"][i].tolist())
                prompts = {k: v.to(device) for k, v in sam_prompts(image_boxes, original, resized, with_box).items()}
                out = self.net(image_embeddings=embeddings[i : i + 1], multimask_output=True, **prompts)
                masks.append(self.to_image_size(best_masks(out.pred_masks[0], out.iou_scores[0]), original, resized))
        return masks

    def to_image_size(self, low_res: Any, original: tuple[int, int], resized: tuple[int, int]) -> np.ndarray:
        """(objects, h, w) mask logits over the padded model input -> (objects, height, width) bool
        masks of the image: the padding is cut off, then the rest is scaled to the image's size."""
        full = self.processor.post_process_masks([low_res[:, None].float()], [original], [resized])[0]
        return full[:, 0].cpu().numpy()
