"""Training losses: soft Dice (the paper's) and binary cross-entropy, on logits; cross-entropy of
the auxiliary receptacle head."""

from __future__ import annotations

import torch
import torch.nn.functional as F

from spfactory.data.targets import UNLABELLED


def soft_dice(logits: torch.Tensor, targets: torch.Tensor, smooth: float = 1.0) -> torch.Tensor:
    """1 - Dice of sigmoid(logits) with the targets, per sample, averaged over the batch."""
    probs = logits.float().sigmoid().flatten(1)
    targets = targets.float().flatten(1)
    overlap = (probs * targets).sum(1)
    return (1 - (2 * overlap + smooth) / (probs.sum(1) + targets.sum(1) + smooth)).mean()


def placement_loss(
    logits: torch.Tensor, targets: torch.Tensor, dice: float = 1.0, bce: float = 0.0
) -> tuple[torch.Tensor, dict[str, torch.Tensor]]:
    """The weighted sum and its parts (detached, for logging)."""
    parts: dict[str, torch.Tensor] = {}
    total = logits.new_zeros((), dtype=torch.float32)
    if dice:
        parts["dice"] = soft_dice(logits, targets)
        total = total + dice * parts["dice"]
    if bce:
        parts["bce"] = F.binary_cross_entropy_with_logits(logits.float(), targets.float())
        total = total + bce * parts["bce"]
    return total, {name: value.detach() for name, value in parts.items()}


def receptacle_loss(logits: torch.Tensor, classes: torch.Tensor) -> torch.Tensor:
    """Cross-entropy of the receptacle head's class logits (B, K, h, w) with the class map
    (B, 1, H, W), taken nearest-neighbour at the logits' size; unlabelled pixels (real images) do
    not count. 0 when no pixel is labelled."""
    target = F.interpolate(classes.float(), size=logits.shape[-2:], mode="nearest")[:, 0].long()
    if not (target != UNLABELLED).any():
        return logits.sum() * 0.0  # keeps the graph (DDP expects every parameter used)
    return F.cross_entropy(logits.float(), target, ignore_index=UNLABELLED)
