"""Checkpoint folders: `config.json` (the architecture) + `model.safetensors` (the weights).

    save_pretrained(model, "out/train/model")
    model = from_pretrained("out/train/model")

Weights load only from safetensors, never from pickles (a pickle can run code). Frozen
pretrained parts (a frozen CLIP trunk, the text models) are not stored: they are rebuilt from
the folder or hub id in the config, so that source must be there when loading."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import torch
from pydantic import ValidationError
from safetensors.torch import load_file, save_file

from spfactory.model.clip_unet import CLIPUNet
from spfactory.model.config import ModelConfig
from spfactory.model.pretrained import ModelError

ARCHITECTURE = "spfactory-clip-unet"
FORMAT = 1
CONFIG = "config.json"
WEIGHTS = "model.safetensors"
PICKLES = ("pytorch_model.bin", "model.pt", "model.pth", "model.ckpt")


def save_pretrained(model: CLIPUNet, folder: str | Path, extra: dict[str, Any] | None = None) -> Path:
    """Write the checkpoint folder (atomically per file); `extra` goes into config.json too."""
    from spfactory import __version__

    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    weights = {k: v.detach().cpu().contiguous() for k, v in model.own_state_dict().items()}
    temp = folder / (WEIGHTS + ".tmp")
    save_file(weights, str(temp))
    temp.chmod(0o644)  # safetensors writes 0600; a checkpoint is for others to read too
    temp.replace(folder / WEIGHTS)
    config = {
        "architecture": ARCHITECTURE,
        "format": FORMAT,
        "spfactory_version": __version__,
        "model": model.config.model_dump(mode="json"),
        **(extra or {}),
    }
    temp = folder / (CONFIG + ".tmp")
    temp.write_text(json.dumps(config, indent=1) + "\n")
    temp.replace(folder / CONFIG)
    return folder


def read_config(folder: str | Path) -> dict[str, Any]:
    """A checkpoint's config.json, checked to be ours."""
    folder = Path(folder)
    if not folder.is_dir():
        raise ModelError(f"checkpoint {folder}: no such folder (a checkpoint is a folder written by spfactory train)")
    path = folder / CONFIG
    if not path.is_file():
        raise ModelError(f"checkpoint {folder}: no {CONFIG}; a checkpoint folder holds {CONFIG} and {WEIGHTS}")
    try:
        config = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as error:
        raise ModelError(f"checkpoint {folder}: {CONFIG} is not valid JSON ({error})") from None
    if not isinstance(config, dict) or config.get("architecture") != ARCHITECTURE:
        found = config.get("architecture") or config.get("model_type") if isinstance(config, dict) else None
        raise ModelError(
            f"checkpoint {folder} holds a {found or 'different'!s} model, not an spfactory CLIP-UNet "
            f"(its {CONFIG} has architecture {found!r}, expected {ARCHITECTURE!r})"
        )
    return config


def model_config(folder: str | Path) -> ModelConfig:
    config = read_config(folder)
    try:
        return ModelConfig.model_validate(config.get("model"))
    except ValidationError as error:
        raise ModelError(f"checkpoint {folder}: the model in {CONFIG} is not valid: {error}") from None


def from_pretrained(folder: str | Path, device: str | torch.device = "cpu") -> CLIPUNet:
    """Build the model its config.json describes and load its weights (safetensors only)."""
    model = CLIPUNet(model_config(folder))
    load_weights(model, folder)
    return model.to(device)


def load_weights(model: CLIPUNet, folder: str | Path) -> None:
    """Load a checkpoint's weights into `model`, whose architecture must be the checkpoint's
    (else a `ModelError` lists the differences: e.g. a recipe resuming another model's checkpoint)."""
    folder = Path(folder)
    differences = config_differences(model_config(folder).model_dump(mode="json"), model.config.model_dump(mode="json"))
    if differences:
        raise ModelError(
            f"checkpoint {folder} has another architecture than the model asked for:\n  "
            + "\n  ".join(differences)
            + "\n(make the recipe's model match it, or start elsewhere: another output folder for resume, another model for init)"
        )
    weights_path = folder / WEIGHTS
    if not weights_path.is_file():
        pickles = [name for name in PICKLES if (folder / name).exists()]
        hint = f" ({', '.join(pickles)} is there: pickled weights are not loaded, they can run code)" if pickles else ""
        raise ModelError(f"checkpoint {folder}: no {WEIGHTS}{hint}")
    try:
        weights = load_file(str(weights_path))
    except Exception as error:  # safetensors raises its own error types for damaged files
        raise ModelError(f"checkpoint {folder}: {WEIGHTS} is damaged ({error})") from None
    check_weights(model, weights, folder)
    model.load_state_dict(weights, strict=False)  # the frozen pretrained parts come from their source


def check_weights(model: CLIPUNet, weights: dict[str, torch.Tensor], folder: Path) -> None:
    """Every stored tensor must be one of the model's own, with the same shape, and none missing."""
    expected = {k: tuple(v.shape) for k, v in model.own_state_dict().items()}
    stored = {k: tuple(v.shape) for k, v in weights.items()}
    problems = [f"missing: {k} {expected[k]}" for k in sorted(set(expected) - set(stored))]
    problems += [f"unexpected: {k} {stored[k]}" for k in sorted(set(stored) - set(expected))]
    problems += [
        f"{k}: shape {stored[k]} in {WEIGHTS}, {expected[k]} in the model of {CONFIG}"
        for k in sorted(set(stored) & set(expected))
        if stored[k] != expected[k]
    ]
    if problems:
        shown = problems[:8] + ([f"... and {len(problems) - 8} more"] if len(problems) > 8 else [])
        raise ModelError(
            f"checkpoint {folder}: the weights do not fit the architecture in its {CONFIG}:\n  " + "\n  ".join(shown)
        )


def config_differences(found: Any, wanted: Any, path: str = "") -> list[str]:
    """'key.path: A in the checkpoint, B asked for' for every leaf that differs."""
    if isinstance(found, dict) and isinstance(wanted, dict):
        out = []
        for key in sorted(set(found) | set(wanted)):
            out += config_differences(found.get(key), wanted.get(key), f"{path}.{key}" if path else key)
        return out
    return [] if found == wanted else [f"{path}: {found!r} in the checkpoint, {wanted!r} asked for"]
