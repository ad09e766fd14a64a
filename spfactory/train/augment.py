"""The paper's training augmentations (flip, affine, blur, noise, colour jitter) on uint8 numpy
images, with OpenCV (torchvision does not work beside this torch build), plus a large random
crop: a zoom into any part of the picture, so that where a target lies in the frame says nothing
about where it belongs (object-centred views put it in the middle).

Geometric ones (crop, flip, affine) move the image and every mask together: the image with linear
interpolation, masks with nearest-neighbour, both with 0 outside the source. Photometric ones
touch only the image."""

from __future__ import annotations

import cv2
import numpy as np

from spfactory.train.recipe import AffineConfig, AugmentConfig, CropConfig, JitterConfig


def augment(
    image: np.ndarray, masks: list[np.ndarray], config: AugmentConfig, rng: np.random.Generator
) -> tuple[np.ndarray, list[np.ndarray]]:
    """One random draw of every augmentation: (H, W, 3) uint8 image and (H, W) masks -> the same shapes."""
    if rng.random() < config.crop.p:
        image, masks = random_crop(image, masks, config.crop, rng)
    if rng.random() < config.hflip:
        image, masks = image[:, ::-1], [m[:, ::-1] for m in masks]
    if rng.random() < config.affine.p:
        image, masks = random_affine(image, masks, config.affine, rng)
    image = np.ascontiguousarray(image)
    masks = [np.ascontiguousarray(m) for m in masks]
    if rng.random() < config.jitter.p:
        image = colour_jitter(image, config.jitter, rng)
    if rng.random() < config.blur.p:
        sigma = rng.uniform(*config.blur.sigma)
        image = cv2.GaussianBlur(image, (0, 0), sigmaX=sigma)
    if rng.random() < config.noise.p and config.noise.std > 0:
        noise = rng.normal(0.0, config.noise.std * 255, image.shape)
        image = np.clip(image + noise, 0, 255).astype(np.uint8)
    return image, masks


def random_crop(
    image: np.ndarray, masks: list[np.ndarray], config: CropConfig, rng: np.random.Generator
) -> tuple[np.ndarray, list[np.ndarray]]:
    """A crop of the image's aspect, its side drawn from `scale`, anywhere in the picture, resized
    back to the image's size (image bilinear, masks nearest-neighbour)."""
    height, width = image.shape[:2]
    side = rng.uniform(*config.scale)
    w, h = max(1, round(width * side)), max(1, round(height * side))
    x0, y0 = int(rng.integers(0, width - w + 1)), int(rng.integers(0, height - h + 1))
    image = cv2.resize(
        np.ascontiguousarray(image[y0 : y0 + h, x0 : x0 + w]), (width, height), interpolation=cv2.INTER_LINEAR
    )
    masks = [resize_mask(m[y0 : y0 + h, x0 : x0 + w], (width, height)) for m in masks]
    return image, masks


def resize_mask(mask: np.ndarray, size: tuple[int, int]) -> np.ndarray:
    """To (width, height), nearest-neighbour: labels stay labels, bool and uint16 keep their type."""
    source = np.ascontiguousarray(mask.view(np.uint8) if mask.dtype == bool else mask)
    return cv2.resize(source, size, interpolation=cv2.INTER_NEAREST).astype(mask.dtype)


def affine_matrix(width: int, height: int, angle: float, scale: float, shift: tuple[float, float]) -> np.ndarray:
    """Rotate by `angle` degrees and zoom by `scale` about the centre, then shift by (dx, dy) px."""
    matrix = cv2.getRotationMatrix2D(((width - 1) / 2, (height - 1) / 2), angle, scale)
    matrix[:, 2] += shift
    return matrix


def random_affine(
    image: np.ndarray, masks: list[np.ndarray], config: AffineConfig, rng: np.random.Generator
) -> tuple[np.ndarray, list[np.ndarray]]:
    height, width = image.shape[:2]
    shift = (rng.uniform(-1, 1) * config.translate * width, rng.uniform(-1, 1) * config.translate * height)
    matrix = affine_matrix(
        width, height, rng.uniform(-config.degrees, config.degrees), rng.uniform(*config.scale), shift
    )
    warp = {"dsize": (width, height), "borderMode": cv2.BORDER_CONSTANT, "borderValue": 0}
    image = cv2.warpAffine(np.ascontiguousarray(image), matrix, flags=cv2.INTER_LINEAR, **warp)
    masks = [_warp_mask(m, matrix, warp) for m in masks]
    return image, masks


def _warp_mask(mask: np.ndarray, matrix: np.ndarray, warp: dict) -> np.ndarray:
    """Nearest-neighbour, so labels stay labels; bool and uint16 (instance ids) keep their type."""
    source = np.ascontiguousarray(mask.view(np.uint8) if mask.dtype == bool else mask)
    return cv2.warpAffine(source, matrix, flags=cv2.INTER_NEAREST, **warp).astype(mask.dtype)


def colour_jitter(image: np.ndarray, config: JitterConfig, rng: np.random.Generator) -> np.ndarray:
    """Brightness, contrast, saturation and hue, in a random order (as torchvision's ColorJitter)."""
    out = image.astype(np.float32)
    for step in rng.permutation(4):
        if step == 0:
            out *= rng.uniform(1 - config.brightness, 1 + config.brightness)
        elif step == 1:
            grey = cv2.cvtColor(np.clip(out, 0, 255).astype(np.uint8), cv2.COLOR_RGB2GRAY).mean()
            out = grey + (out - grey) * rng.uniform(1 - config.contrast, 1 + config.contrast)
        elif step == 2:
            grey = cv2.cvtColor(np.clip(out, 0, 255).astype(np.uint8), cv2.COLOR_RGB2GRAY)[..., None]
            out = grey + (out - grey) * rng.uniform(1 - config.saturation, 1 + config.saturation)
        elif config.hue > 0:
            hsv = cv2.cvtColor(np.clip(out, 0, 255).astype(np.uint8), cv2.COLOR_RGB2HSV)
            shift = int(round(rng.uniform(-config.hue, config.hue) * 180))  # OpenCV hue is 0..179
            hsv[..., 0] = ((hsv[..., 0].astype(np.int16) + shift) % 180).astype(np.uint8)
            out = cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB).astype(np.float32)
    return np.clip(out, 0, 255).astype(np.uint8)
