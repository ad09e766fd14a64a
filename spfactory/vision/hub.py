"""Where the vision models come from: a local folder (written by `save_pretrained`) or a hub id,
checked before a run and loaded on the device asked for.

transformers is imported inside the functions that need it: every command loads the component
modules (to validate recipes), importing transformers takes seconds, and only model backends
need it, in `check()` and `setup()`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from spfactory.core.components import StageCheckError
from spfactory.vision.devices import Device, resolve_device

SAVED_FOLDER = (
    "a folder written by save_pretrained (config.json, the weights, preprocessor_config.json, tokenizer files)"
)


def looks_like_a_path(model: str) -> bool:
    """A hub id is `org/name` (or a bare `name`); anything else (./x, /x, ~/x, a/b/c) is a folder."""
    return model.startswith(("/", ".", "~")) or model.count("/") > 1 or model.endswith("/") or "\\" in model


def model_location(model: str) -> str:
    """The folder for a local model, the hub id otherwise; a missing folder is a `StageCheckError`."""
    path = Path(model).expanduser()
    if path.exists():
        if not path.is_dir():
            raise StageCheckError(f"model {model!r} is a file; pass {SAVED_FOLDER}, or a hub id")
        if not (path / "config.json").is_file():
            raise StageCheckError(f"model folder {model!r} holds no config.json; pass {SAVED_FOLDER}, or a hub id")
        return str(path)
    if looks_like_a_path(model):
        raise StageCheckError(f"model folder {model!r} does not exist; pass {SAVED_FOLDER}, or a hub id")
    return model


def check_model(model: str, model_types: tuple[str, ...], what: str) -> None:
    """Raise `StageCheckError` unless `model` is a folder or hub id whose config is one of `model_types`.

    `what` names the stage and backend for the message, e.g. "stage detect (backend owlv2)"."""
    try:
        location = model_location(model)
    except StageCheckError as error:
        raise StageCheckError(f"{what}: {error}") from None
    from transformers import AutoConfig

    try:
        config = AutoConfig.from_pretrained(location)
    except Exception as error:  # OSError offline, ValueError for an unknown model type, ...
        raise StageCheckError(
            f"{what}: could not load the config of model {model!r} ({type(error).__name__}: {error}). "
            f"On a machine without the hub, pass {SAVED_FOLDER}."
        ) from None
    if config.model_type not in model_types:
        raise StageCheckError(
            f"{what}: model {model!r} is a {config.model_type!r} model; this backend needs "
            f"{' or '.join(repr(t) for t in model_types)}"
        )


def load_model(model_class: type, model: str, device: Device) -> Any:
    """`model_class.from_pretrained` from a folder or hub id, in eval mode on the resolved device."""
    return model_class.from_pretrained(model_location(model)).to(resolve_device(device)).eval()


def load_pretrained(component_class: type, model: str) -> Any:
    """A processor part (image processor, tokenizer) stored with the model."""
    return component_class.from_pretrained(model_location(model))
