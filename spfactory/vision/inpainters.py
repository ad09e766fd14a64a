"""Inpainters, the models behind the `inpaint` stage: OpenCV (no weights), LaMa (TorchScript) and
Stable Diffusion, registered as `inpainter`s by their recipe name (opencv, lama, sd). Every
registered inpainter is a backend of the `inpaint` stage and a choice of its mixture, with no
other change: a new one is an `Inpainter` subclass here (its docstring describes it in the
recipe schema).

Each backend fills holes in one image: `inpaint(image, masks, seeds)` takes an RGB uint8 HxWx3
image and boolean HxW hole masks and returns, per mask, the filled image (the model's raw
output at the image's size) or a `Failed` reason. The stage pastes the output into the
original inside the hole only, so no backend has to keep the other pixels itself."""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import ClassVar, Literal

import numpy as np
from pydantic import Field

from spfactory.core.components import StageCheckError
from spfactory.core.recipe import Params
from spfactory.core.registry import register
from spfactory.vision.devices import Device, check_device, resolve_device, uses_gpu
from spfactory.vision.hub import looks_like_a_path

LAMA_MULTIPLE = 8  # big-lama downsamples 3 times: its input sides must divide by 8
SD_MULTIPLE = 8  # the Stable Diffusion VAE works on 8x8 pixel blocks


class OpenCVParams(Params):
    method: Literal["telea", "ns"] = Field(
        "telea", description="cv2.inpaint algorithm: telea (fast marching) or ns (Navier-Stokes)"
    )
    radius: float = Field(5.0, gt=0, le=100, description="neighbourhood radius around each hole pixel, pixels")


class ModelParams(Params):
    device: Device = Field("auto", description="cpu or cuda; auto: the GPU when torch sees one here, else the CPU")
    batch_size: int = Field(1, ge=1, le=64, description="masks of one image filled in one forward pass")


class LamaParams(ModelParams):
    model: str = Field(
        description="path to big-lama.pt, the TorchScript export of LaMa big-lama (as used by lama-cleaner)"
    )


class SDParams(ModelParams):
    model: str = Field(
        description="a diffusers inpainting pipeline: a local folder, or a hub id such as "
        "stabilityai/stable-diffusion-2-inpainting"
    )
    prompt: str = Field("background", description="what to paint into the hole")
    negative_prompt: str = Field("", description="what to steer away from (empty: nothing)")
    steps: int = Field(50, ge=1, le=1000, description="denoising steps")
    guidance: float = Field(7.5, ge=0, description="classifier-free guidance scale")
    fp16: bool = Field(True, description="half precision on a GPU (the CPU always uses float32)")
    resolution: int | None = Field(
        512,
        ge=SD_MULTIPLE,
        description="the longer side is resized to this before inpainting (SD 2 works best at 512), "
        "then back; null keeps the image's size. Sides are rounded to multiples of 8",
    )


@dataclass(frozen=True)
class Failed:
    """A mask the backend could not fill, and why."""

    reason: str


class Inpainter:
    """One backend, configured by its `Params` (or a model derived from them, such as a stage's)."""

    name: ClassVar[str]  # the recipe's backend name
    Params: ClassVar[type[Params]]
    loads_model: ClassVar[bool] = True  # whether setup() loads weights (the ray executor pools such stages)

    def __init__(self, params: Params):
        self.params = params

    @property
    def needs_gpu(self) -> bool:
        """Whether executors must place it on a GPU worker."""
        return uses_gpu(self.params.device)

    def check(self) -> None:
        """Cheap checks before any task (the model file exists, the device is there)."""

    def load(self) -> None:
        """Load the model, once per worker."""

    def inpaint(self, image: np.ndarray, masks: list[np.ndarray], seeds: list[int]) -> list[np.ndarray | Failed]:
        raise NotImplementedError


@register("inpainter")
class OpenCVInpainter(Inpainter):
    """OpenCV (Telea or Navier-Stokes): no weights, fast, smooth fills."""

    name = "opencv"
    Params = OpenCVParams
    loads_model = False
    needs_gpu = False

    def inpaint(self, image: np.ndarray, masks: list[np.ndarray], seeds: list[int]) -> list[np.ndarray | Failed]:
        import cv2

        flag = cv2.INPAINT_TELEA if self.params.method == "telea" else cv2.INPAINT_NS
        return [cv2.inpaint(image, mask.astype(np.uint8), self.params.radius, flag) for mask in masks]


@register("inpainter")
class LamaInpainter(Inpainter):
    """LaMa big-lama (a TorchScript file): the paper's main inpainter.

    big-lama.pt: forward(image Bx3xHxW in [0, 1], mask Bx1xHxW with 1 = hole) -> Bx3xHxW in [0, 1]."""

    name = "lama"
    Params = LamaParams

    def check(self) -> None:
        check_device(self.params.device, "stage inpaint (lama)")
        path = Path(self.params.model).expanduser()
        if not path.is_file():
            raise StageCheckError(
                f"stage inpaint (lama): no model file at {str(path)!r}. Pass model: /path/to/big-lama.pt, "
                "the TorchScript export of LaMa big-lama (the file lama-cleaner and simple-lama-inpainting download)"
            )

    def load(self) -> None:
        import torch

        self.device = resolve_device(self.params.device)
        self.model = torch.jit.load(str(Path(self.params.model).expanduser()), map_location=self.device).eval()

    def inpaint(self, image: np.ndarray, masks: list[np.ndarray], seeds: list[int]) -> list[np.ndarray | Failed]:
        import torch

        height, width = image.shape[:2]
        padded = torch.from_numpy(pad_to_multiple(image, LAMA_MULTIPLE)).permute(2, 0, 1).float().div(255)
        filled = []
        for chunk in _chunks(masks, self.params.batch_size):
            holes = np.stack([pad_to_multiple(mask, LAMA_MULTIPLE) for mask in chunk])
            images = padded[None].repeat(len(chunk), 1, 1, 1).to(self.device)
            holes = torch.from_numpy(holes)[:, None].float().to(self.device)
            with torch.inference_mode():
                output = self.model(images, holes)[:, :, :height, :width]
            filled += list(_to_uint8(output.permute(0, 2, 3, 1).cpu().numpy()))
        return filled


@register("inpainter")
class SDInpainter(Inpainter):
    """A Stable Diffusion inpainting pipeline (diffusers), seeded per sample.

    Stable Diffusion 1.x/2.x inpainting, or whatever AutoPipelineForInpainting makes of the folder;
    each mask gets its own seeded noise."""

    name = "sd"
    Params = SDParams

    def check(self) -> None:
        check_device(self.params.device, "stage inpaint (sd)")
        model = self.params.model
        path = Path(model).expanduser()
        if path.exists():
            if not (path / "model_index.json").is_file():
                raise StageCheckError(
                    f"stage inpaint (sd): {str(path)!r} is not a diffusers pipeline folder (it has no "
                    "model_index.json). Pass model: a folder saved with save_pretrained, or a hub id"
                )
        elif looks_like_a_path(model):
            raise StageCheckError(
                f"stage inpaint (sd): no pipeline folder at {str(path)!r}. Pass model: a local diffusers "
                "folder (e.g. a download of stabilityai/stable-diffusion-2-inpainting) or a hub id (owner/name)"
            )
        else:  # a hub id: its pipeline config must be there (an unknown id fails now, not mid-run)
            from diffusers import DiffusionPipeline

            try:
                DiffusionPipeline.load_config(model)
            except Exception as error:  # offline, unknown id, no access
                raise StageCheckError(
                    f"stage inpaint (sd): could not find the pipeline {model!r} on the hub ({type(error).__name__}). "
                    "Check the id, or pass model: a local diffusers folder saved with save_pretrained"
                ) from None

    def load(self) -> None:
        import torch
        from diffusers import AutoPipelineForInpainting

        device = resolve_device(self.params.device)
        dtype = torch.float16 if self.params.fp16 and device.startswith("cuda") else torch.float32
        model = self.params.model
        local = Path(model).expanduser()
        try:
            # torch_dtype, not dtype: the spelling every diffusers >= 0.35 takes (0.42 warns it is deprecated)
            pipeline = AutoPipelineForInpainting.from_pretrained(
                str(local) if local.exists() else model, torch_dtype=dtype
            )
        except OSError as error:
            raise RuntimeError(
                f"could not load the inpainting pipeline {model!r} ({error}); pass model: a local diffusers folder"
            ) from error
        pipeline.set_progress_bar_config(disable=True)
        self.pipeline = pipeline.to(device)

    def inpaint(self, image: np.ndarray, masks: list[np.ndarray], seeds: list[int]) -> list[np.ndarray | Failed]:
        import torch
        from PIL import Image

        height, width = image.shape[:2]
        size_h, size_w = diffusion_size(height, width, self.params.resolution)
        resized = Image.fromarray(_resize(image, size_h, size_w))
        o = self.params
        filled: list[np.ndarray | Failed] = []
        for chunk in _chunks(list(zip(masks, seeds)), o.batch_size):
            holes = [Image.fromarray(_resize_mask(mask, size_h, size_w)) for mask, _ in chunk]
            result = self.pipeline(
                prompt=[o.prompt] * len(chunk),
                negative_prompt=[o.negative_prompt] * len(chunk),
                image=[resized] * len(chunk),
                mask_image=holes,
                height=size_h,
                width=size_w,
                num_inference_steps=o.steps,
                guidance_scale=o.guidance,
                # CPU generators: the same noise on any device
                generator=[torch.Generator("cpu").manual_seed(seed) for _, seed in chunk],
                output_type="np",
            )
            flagged = result.nsfw_content_detected or [False] * len(chunk)
            for output, nsfw in zip(_to_uint8(result.images), flagged):
                if nsfw:
                    filled.append(Failed("the pipeline's safety checker blanked the inpainted image"))
                else:
                    filled.append(_resize(output, height, width))
        return filled


def pad_to_multiple(array: np.ndarray, multiple: int) -> np.ndarray:
    """Pad the bottom and right of an HxW(xC) array by reflection until both sides divide by `multiple`."""
    height, width = array.shape[:2]
    pad = [(0, -height % multiple), (0, -width % multiple)] + [(0, 0)] * (array.ndim - 2)
    return np.pad(array, pad, mode="reflect")


def diffusion_size(height: int, width: int, resolution: int | None) -> tuple[int, int]:
    """(height, width) to run diffusion at: the longer side scaled to `resolution`, both rounded to multiples of 8."""
    scale = resolution / max(height, width) if resolution else 1.0
    return tuple(max(SD_MULTIPLE, round(side * scale / SD_MULTIPLE) * SD_MULTIPLE) for side in (height, width))


def _resize(array: np.ndarray, height: int, width: int) -> np.ndarray:
    if array.shape[:2] == (height, width):
        return array
    import cv2

    shrinking = height * width < array.shape[0] * array.shape[1]
    return cv2.resize(array, (width, height), interpolation=cv2.INTER_AREA if shrinking else cv2.INTER_CUBIC)


def _resize_mask(mask: np.ndarray, height: int, width: int) -> np.ndarray:
    """The hole at another size as 0/255: a pixel is a hole where any part of it was (never shrinks the hole)."""
    import cv2

    interpolation = cv2.INTER_AREA if height * width < mask.size else cv2.INTER_LINEAR
    grey = cv2.resize(mask.astype(np.uint8) * 255, (width, height), interpolation=interpolation)
    return np.where(grey > 0, 255, 0).astype(np.uint8)


def _to_uint8(images: np.ndarray) -> np.ndarray:
    return np.clip(np.round(images * 255), 0, 255).astype(np.uint8)


def _chunks(items: list, size: int) -> Iterator[list]:
    for start in range(0, len(items), size):
        yield items[start : start + size]
