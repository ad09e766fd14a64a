"""Augmentations move image and masks together; photometric ones leave masks alone."""

from __future__ import annotations

import numpy as np

from spfactory.train.augment import affine_matrix, augment, colour_jitter
from spfactory.train.recipe import AugmentConfig

OFF = {"hflip": 0.0, "affine": {"p": 0.0}, "blur": {"p": 0.0}, "noise": {"p": 0.0}, "jitter": {"p": 0.0}}


def painted(height: int = 48, width: int = 64) -> tuple[np.ndarray, np.ndarray]:
    """A mask (an L shape, so flips and rotations show) and an image that is that mask, white on black."""
    mask = np.zeros((height, width), bool)
    mask[10:30, 12:20] = True
    mask[24:30, 20:40] = True
    image = np.repeat(mask[..., None], 3, axis=2).astype(np.uint8) * 255
    return image, mask


def test_flip_moves_image_and_mask_together():
    image, mask = painted()
    config = AugmentConfig(**{**OFF, "hflip": 1.0})
    out, (flipped,) = augment(image, [mask], config, np.random.default_rng(0))
    assert np.array_equal(flipped, mask[:, ::-1])
    assert np.array_equal(out[..., 0] > 127, flipped)


def test_affine_moves_image_and_masks_together():
    image, mask = painted()
    ids = mask.astype(np.uint16) * 300  # instance ids survive as ids (nearest neighbour)
    config = AugmentConfig(**{**OFF, "affine": {"p": 1.0, "degrees": 30, "translate": 0.2, "scale": [0.8, 1.2]}})
    for seed in range(5):
        out, (warped, warped_ids) = augment(image, [mask, ids], config, np.random.default_rng(seed))
        assert warped.dtype == bool and warped_ids.dtype == np.uint16
        assert set(np.unique(warped_ids)) <= {0, 300}
        assert np.array_equal(warped_ids > 0, warped)
        # the image's white region is the mask, up to the anti-aliased rim of linear interpolation
        disagree = (out[..., 0] > 127) != warped
        assert disagree.sum() <= 0.25 * warped.sum() and warped.sum() > 0
        assert not np.array_equal(warped, mask)


def test_affine_matrix_of_known_transforms():
    shift = affine_matrix(64, 48, angle=0, scale=1, shift=(5, -3))
    assert np.allclose(shift, [[1, 0, 5], [0, 1, -3]])
    quarter = affine_matrix(5, 5, angle=90, scale=1, shift=(0, 0))  # counter-clockwise about the centre (2, 2)
    assert np.allclose(quarter @ [4, 2, 1], [2, 0])


def test_photometric_augmentations_change_the_image_only():
    image, mask = painted()
    image = (image * 0.5 + 60).astype(np.uint8)
    image[..., 1] //= 2  # some colour, so saturation and hue have something to change
    config = AugmentConfig(
        hflip=0.0,
        affine={"p": 0.0},
        blur={"p": 1.0, "sigma": [1.0, 1.0]},
        noise={"p": 1.0, "std": 0.05},
        jitter={"p": 1.0},
    )
    out, (kept,) = augment(image, [mask], config, np.random.default_rng(3))
    assert np.array_equal(kept, mask)
    assert out.shape == image.shape and out.dtype == np.uint8
    assert np.abs(out.astype(int) - image).mean() > 2


def test_jitter_at_zero_strength_is_the_identity_and_draws_repeat_with_the_seed():
    image = np.random.default_rng(0).integers(0, 256, (16, 16, 3), dtype=np.uint8)
    none = AugmentConfig(**OFF).jitter.model_copy(update={"brightness": 0, "contrast": 0, "saturation": 0, "hue": 0})
    assert np.array_equal(colour_jitter(image, none, np.random.default_rng(0)), image)
    config = AugmentConfig()
    first = augment(image, [image[..., 0] > 100], config, np.random.default_rng(7))
    second = augment(image, [image[..., 0] > 100], config, np.random.default_rng(7))
    assert np.array_equal(first[0], second[0]) and np.array_equal(first[1][0], second[1][0])


def test_crop_zooms_into_any_part_and_moves_image_and_masks_together():
    image, mask = painted()
    config = AugmentConfig(**{**OFF, "crop": {"p": 1.0, "scale": [0.5, 0.5]}})
    centres = set()
    for seed in range(8):
        out, (cropped,) = augment(image, [mask], config, np.random.default_rng(seed))
        assert out.shape == image.shape and cropped.shape == mask.shape and cropped.dtype == bool
        assert np.array_equal(out[..., 0] > 127, cropped)  # nearest and linear agree on a 2x zoom of blocks
        if cropped.any():
            assert cropped.sum() <= 4 * mask.sum() + 8  # a half-side crop enlarges by 2 in each direction
            ys, xs = np.nonzero(cropped)
            centres.add((round(xs.mean() / 8), round(ys.mean() / 8)))
    assert len(centres) >= 3, "the crops land in different places"
    whole = AugmentConfig(**{**OFF, "crop": {"p": 1.0, "scale": [1.0, 1.0]}})
    out, (same,) = augment(image, [mask], whole, np.random.default_rng(0))
    assert np.array_equal(out, image) and np.array_equal(same, mask)
