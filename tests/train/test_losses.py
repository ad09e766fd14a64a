"""The placement losses on hand-made logits: known values, and the presence term's gradient where
soft Dice has none."""

from __future__ import annotations

import math

import torch

from spfactory.train.losses import placement_loss, presence, soft_dice


def blob(strength: float, pixels: int) -> torch.Tensor:
    """(1, 1, 20, 20) logits: -10 everywhere, `strength` on the first `pixels` pixels."""
    logits = torch.full((400,), -10.0)
    logits[:pixels] = strength
    return logits.reshape(1, 1, 20, 20)


def test_presence_scores_the_top_pixels_against_having_a_place():
    empty, placed = torch.zeros(1, 1, 20, 20), torch.zeros(1, 1, 20, 20)
    placed[0, 0, 5, 5] = 1
    # 0.5% of 400 pixels: the top 2 logits, here 4 and -10, mean -3
    logits = blob(4.0, 1)
    assert math.isclose(float(presence(logits, empty)), math.log1p(math.exp(-3.0)), rel_tol=1e-5)
    assert math.isclose(float(presence(logits, placed)), math.log1p(math.exp(3.0)), rel_tol=1e-5)
    total, parts = placement_loss(logits, empty, dice=0.0, bce=0.0, presence_weight=2.0)
    assert set(parts) == {"presence"} and math.isclose(float(total), 2 * float(parts["presence"]), rel_tol=1e-6)


def test_presence_still_pushes_down_a_confident_blob_on_a_picture_with_no_place():
    empty = torch.zeros(1, 1, 20, 20)
    logits = blob(5.0, 100).requires_grad_()
    soft_dice(logits, empty).backward()
    dice_push = float(logits.grad[0, 0].flatten()[:100].abs().max())
    logits.grad = None
    presence(logits, empty).backward()
    presence_push = float(logits.grad[0, 0].flatten()[:100].abs().max())
    assert dice_push < 1e-3  # saturated: 1 - 1 / (100 + 1) barely moves
    assert presence_push > 0.4  # sigmoid(5) / 2 on each of the top 2 pixels
