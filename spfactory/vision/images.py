"""Decoding one image from bytes, safely, into the RGB uint8 array every stage works on.

Whatever the file holds (CMYK, 16-bit, alpha, grayscale, palette, EXIF-rotated), the result is
an HxWx3 uint8 array the right way up; anything that cannot become one raises `ImageError`
with the reason, which the `load` and `download` stages turn into a `Reject`."""

from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np
from pydantic import Field

from spfactory.core.masks import decode_rle, encode_rle
from spfactory.core.recipe import Params
from spfactory.core.sample import Sample

if TYPE_CHECKING:
    from PIL import Image

DEFAULT_MAX_PIXELS = 64_000_000
PILLOW_MAX_PIXELS = 89_478_485  # PIL.Image.MAX_IMAGE_PIXELS, its bomb limit (PIL is imported where images are decoded)
_SIXTEEN_BIT_MODES = ("I;16", "I;16L", "I;16B", "I;16N", "I")
_ALPHA_MODES = ("RGBA", "RGBa", "LA", "La", "PA")


class ImageError(ValueError):
    """The bytes are not an image we can use; `reason` says why, for rejects.jsonl."""

    def __init__(self, reason: str):
        super().__init__(reason)
        self.reason = reason


class ImageParams(Params):
    """How stages that decode images treat them (shared by `load` and `download`)."""

    max_pixels: int = Field(
        DEFAULT_MAX_PIXELS,
        ge=1,
        le=PILLOW_MAX_PIXELS,
        description="refuse images with more pixels than this before decoding them (decompression bombs)",
    )
    max_side: int | None = Field(
        None, ge=8, description="shrink images whose longer side exceeds this, keeping the aspect (never enlarges)"
    )
    exif_transpose: bool = Field(True, description="turn photos the way their EXIF orientation tag says")


@dataclass
class DecodedImage:
    pixels: np.ndarray  # HxWx3 uint8 RGB, after orientation and resizing
    original_size: tuple[int, int]  # (width, height) after orientation, before resizing
    format: str  # the file format Pillow found: JPEG, PNG, WEBP, ...


def decode_image(data: bytes, params: ImageParams | None = None) -> DecodedImage:
    """Decode `data` into an RGB uint8 array, or raise `ImageError` saying why not."""
    from PIL import Image

    params = params or ImageParams()
    if not data:
        raise ImageError("empty file (0 bytes)")
    try:
        image = Image.open(io.BytesIO(data))
    except Image.DecompressionBombError:
        raise ImageError(f"image has far more than max_pixels ({params.max_pixels:,}) pixels") from None
    except Image.UnidentifiedImageError:
        raise ImageError(f"not an image file Pillow can read ({len(data)} bytes starting {data[:8]!r})") from None
    file_format = image.format or "unknown"
    width, height = image.size
    if width * height > params.max_pixels:  # checked from the header, before any pixel is decoded
        raise ImageError(
            f"image is {width}x{height} = {width * height:,} pixels, over max_pixels ({params.max_pixels:,})"
        )
    try:
        original_size = _viewed_size(image) if params.exif_transpose else image.size
        _draft(image, params.max_side)
        image.load()
        if params.exif_transpose:
            from PIL import ImageOps

            image = ImageOps.exif_transpose(image)
        pixels = _to_rgb(image)
    except ImageError:
        raise
    except OSError as error:  # Pillow's "image file is truncated", "broken data stream", ...
        raise ImageError(f"truncated or corrupt {file_format} image: {error}") from None
    except Exception as error:  # a corrupt file can fail anywhere inside a decoder
        raise ImageError(f"corrupt {file_format} image: {type(error).__name__}: {error}") from None
    return DecodedImage(_shrink(pixels, params.max_side), original_size, file_format)


def _viewed_size(image: Image.Image) -> tuple[int, int]:
    """(width, height) once turned as EXIF says: orientations 5-8 swap the sides."""
    from PIL import ExifTags

    turned = image.getexif().get(ExifTags.Base.Orientation) in (5, 6, 7, 8)
    return (image.height, image.width) if turned else image.size


def _draft(image: Image.Image, max_side: int | None) -> None:
    """Let JPEG decode at 1/2, 1/4 or 1/8 scale when the result is shrunk anyway (much faster);
    the draft stays at least as large as the final size, so quality is not lost."""
    if image.format != "JPEG" or max_side is None or max(image.size) <= max_side:
        return
    scale = max_side / max(image.size)
    image.draft(image.mode, (math.ceil(image.width * scale), math.ceil(image.height * scale)))


def _to_rgb(image: Image.Image) -> np.ndarray:
    mode = image.mode
    if mode in _SIXTEEN_BIT_MODES:  # 16-bit grayscale: scale 0..65535 to 0..255 (convert("L") would clip)
        values = np.asarray(image).astype(np.int64).clip(0, 65535)
        gray = ((values * 255 + 32767) // 65535).astype(np.uint8)
        return np.repeat(gray[..., None], 3, axis=2)
    if mode == "F":
        raise ImageError("32-bit float images are not supported (no agreed range to map to 0..255)")
    if mode in _ALPHA_MODES or "transparency" in image.info:
        rgba = np.asarray(image.convert("RGBA"), np.uint16)
        alpha = rgba[..., 3:]
        # composite on white: what a viewer shows, and what img2dataset does
        return ((rgba[..., :3] * alpha + 255 * (255 - alpha) + 127) // 255).astype(np.uint8)
    return np.asarray(image.convert("RGB"))


def _shrink(pixels: np.ndarray, max_side: int | None) -> np.ndarray:
    height, width = pixels.shape[:2]
    if max_side is None or max(width, height) <= max_side:
        return pixels
    size = _scaled_size(width, height, max_side)
    import cv2

    return cv2.resize(pixels, size, interpolation=cv2.INTER_AREA)  # INTER_AREA: no aliasing when shrinking


def _scaled_size(width: int, height: int, max_side: int) -> tuple[int, int]:
    scale = max_side / max(width, height)
    return max(1, round(width * scale)), max(1, round(height * scale))


def set_image(sample: Sample, image: DecodedImage) -> Sample:
    """Put decoded pixels on a sample (files["orig.jpg"], width, height, extra["original_size"]);
    ground truth in meta["extra"]["ground_truth"] (pixels of the original) is rescaled with them."""
    height, width = image.pixels.shape[:2]
    sample.files["orig.jpg"] = image.pixels
    sample.meta["width"], sample.meta["height"] = width, height
    extra = sample.meta.setdefault("extra", {})
    extra["original_size"] = list(image.original_size)
    extra["format"] = image.format
    if (width, height) != image.original_size and extra.get("ground_truth"):
        extra["ground_truth"] = [_rescaled(gt, image.original_size, (width, height)) for gt in extra["ground_truth"]]
    return sample


def _rescaled(truth: dict, old: tuple[int, int], new: tuple[int, int]) -> dict:
    sx, sy = new[0] / old[0], new[1] / old[1]
    x0, y0, x1, y1 = truth["bbox"]
    scaled = {**truth, "bbox": [x0 * sx, y0 * sy, x1 * sx, y1 * sy]}
    if truth.get("mask"):
        import cv2

        mask = decode_rle(truth["mask"]).astype(np.uint8)
        scaled["mask"] = encode_rle(cv2.resize(mask, new, interpolation=cv2.INTER_NEAREST) > 0)
    return scaled
