"""`spfactory predict`: a trained CLIP-UNet on your own pictures: image(s) + a category ->
`<name>.mask.png` (255 where the object could go) and `<name>.overlay.png` (the mask on the picture)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from spfactory.core.paths import safe_name
from spfactory.eval.methods import ClipUNet, ClipUNetParams
from spfactory.eval.report import PREDICTION_COLOUR, overlay
from spfactory.vision.images import ImageError, decode_image

IMAGE_SUFFIXES = {".jpg", ".jpeg", ".png", ".webp", ".bmp", ".tif", ".tiff"}


@dataclass
class Prediction:
    image: Path
    mask: Path | None = None
    overlay: Path | None = None
    coverage: float = 0.0  # share of the image predicted
    error: str | None = None


def image_files(paths: list[Path]) -> list[Path]:
    """The images named, with folders expanded to the images directly in them (sorted)."""
    out = []
    for path in paths:
        if path.is_dir():
            out += sorted(p for p in path.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        else:
            out.append(path)
    return out


def predict_images(
    checkpoint: str | Path,
    images: list[Path],
    category: str,
    output: Path,
    threshold: float = 0.5,
    device: str = "auto",
) -> list[Prediction]:
    """Predict the SP mask of `category` for every image; an unreadable image is reported, not fatal."""
    method = ClipUNet(ClipUNetParams(checkpoint=str(checkpoint), threshold=threshold, device=device))
    output.mkdir(parents=True, exist_ok=True)
    results = []
    for path in image_files(images):
        try:
            rgb = decode_image(path.read_bytes()).pixels
        except (OSError, ImageError) as error:
            results.append(Prediction(path, error=str(error)))
            continue
        mask = method.predict([{"image": rgb, "category": category, "key": path.stem}])[0]
        name = safe_name(path.stem)  # never a path: the stem of "..png" is "."
        mask_path, overlay_path = output / f"{name}.mask.png", output / f"{name}.overlay.png"
        cv2.imwrite(str(mask_path), mask.astype(np.uint8) * 255)
        cv2.imwrite(str(overlay_path), overlay(rgb, mask, PREDICTION_COLOUR)[..., ::-1])
        results.append(Prediction(path, mask_path, overlay_path, float(mask.mean())))
    return results
