"""The device a model runs on, as recipes name it: `auto` (CUDA when torch sees a GPU), `cpu` or `cuda`.

torch is imported inside the functions: validating a recipe must not load it."""

from __future__ import annotations

from typing import Literal

from spfactory.core.components import StageCheckError

Device = Literal["auto", "cpu", "cuda"]


def check_device(device: Device, what: str) -> None:
    """Raise `StageCheckError` when `device` asks for a GPU that torch cannot see; `what` names the component."""
    if device == "cuda":
        import torch

        if not torch.cuda.is_available():
            raise StageCheckError(
                f"{what}: device cuda was asked for, but torch sees no GPU here; pass device: auto or cpu"
            )


def resolve_device(device: Device) -> str:
    """`auto` is CUDA when torch sees a GPU, else the CPU."""
    if device != "auto":
        return device
    import torch

    return "cuda" if torch.cuda.is_available() else "cpu"


def uses_gpu(device: Device) -> bool:
    return resolve_device(device) == "cuda"
