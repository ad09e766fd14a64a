"""Per-sample predictions of an eval run (`save_predictions: true`), for `spfactory study` and your own
analysis. The format is written and read here only:

    <output>/predictions/
      samples.jsonl          one line per evaluated sample: key, file, category, width, height
      images/<file>.png      the model input (the scene without the object), lossless
      <method>/<file>.png    each method's mask: uint8, 255 where the object could go

`report.json` names the folder of each method under `predictions.methods` (label -> folder).
Masks are written batch by batch, so no prediction stays in memory; the folder is written as
`predictions.partial/` and renamed when the eval finishes, so a killed eval leaves no folder that
looks complete."""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from spfactory.core.paths import inside, is_one_name, safe_name

FOLDER = "predictions"
SAMPLES = "samples.jsonl"
IMAGES = "images"


def file_name(key: str) -> str:
    """A file name for a sample key (keys come from shards, so never a path: see safe_name)."""
    return f"{safe_name(key)}.png"


def _method_folders(labels: list[str]) -> dict[str, str]:
    folders: dict[str, str] = {}
    for label in labels:
        slug = re.sub(r"[^a-z0-9]+", "-", label.lower()).strip("-") or "method"
        name, n = slug, 2
        while name in folders.values() or name == IMAGES:
            name, n = f"{slug}-{n}", n + 1
        folders[label] = name
    return folders


def _write_png(path: Path, array: np.ndarray) -> None:
    if not cv2.imwrite(str(path), array):
        raise OSError(f"could not write {path}")


class PredictionWriter:
    """Streams an eval's inputs and masks into `<output>/predictions.partial/`; `finish()` renames it."""

    def __init__(self, output: Path, labels: list[str]):
        self.final = output / FOLDER
        self.folder = output / f"{FOLDER}.partial"
        shutil.rmtree(self.folder, ignore_errors=True)  # what a killed eval left
        self.methods = _method_folders(labels)
        for name in (IMAGES, *self.methods.values()):
            (self.folder / name).mkdir(parents=True)
        self.index = (self.folder / SAMPLES).open("w")

    def add_samples(self, samples: list[dict]) -> None:
        for sample in samples:
            name = file_name(sample["key"])
            _write_png(self.folder / IMAGES / name, np.ascontiguousarray(sample["image"][..., ::-1]))
            height, width = sample["image"].shape[:2]
            line = {
                "key": sample["key"],
                "file": name,
                "category": sample["category"],
                "width": width,
                "height": height,
            }
            self.index.write(json.dumps(line) + "\n")

    def add_masks(self, label: str, samples: list[dict], masks: list[np.ndarray]) -> None:
        folder = self.folder / self.methods[label]
        for sample, mask in zip(samples, masks):
            _write_png(folder / file_name(sample["key"]), mask.astype(np.uint8) * 255)

    def finish(self) -> dict:
        """Move the folder into place; what report.json records about it."""
        self.index.close()
        shutil.rmtree(self.final, ignore_errors=True)
        self.folder.rename(self.final)
        return {
            "folder": FOLDER,
            "samples": f"{FOLDER}/{SAMPLES}",
            "images": f"{FOLDER}/{IMAGES}",
            "methods": {label: f"{FOLDER}/{name}" for label, name in self.methods.items()},
        }


@dataclass
class SavedPredictions:
    """What one eval folder saved: its samples by key and a mask folder per method label."""

    eval_folder: Path
    samples: dict[str, dict]
    images: Path
    methods: dict[str, Path]

    def image(self, key: str) -> Path:
        return self.images / self.samples[key]["file"]

    def mask_path(self, label: str, key: str) -> Path:
        return self.methods[label] / self.samples[key]["file"]

    def mask(self, label: str, key: str) -> np.ndarray:
        path = self.mask_path(label, key)
        mask = cv2.imread(str(path), cv2.IMREAD_GRAYSCALE)
        if mask is None:
            raise ValueError(f"{path}: not a readable PNG mask")
        return mask > 127


def read_predictions(eval_folder: str | Path) -> SavedPredictions:
    """The saved predictions of an eval output folder; ValueError (with what to do) when it has none."""
    folder = Path(eval_folder)
    report_path = folder / "report.json"
    if not report_path.is_file():
        raise ValueError(f"{folder}: no report.json; is it the `output` of an eval recipe that has run?")
    try:
        saved = json.loads(report_path.read_text()).get("predictions")
    except json.JSONDecodeError as error:
        raise ValueError(f"{report_path}: not valid JSON ({error})") from None
    unsaved = ValueError(
        f"{folder}: the eval saved no predictions; run it again with them: "
        "spfactory eval RECIPE --set save_predictions=true"
    )
    if not saved:
        raise unsaved
    try:  # an eval folder may come from anyone: nothing it names is read from outside it
        index, images = inside(folder, saved["samples"]), inside(folder, saved["images"])
        methods = {label: inside(folder, path) for label, path in saved["methods"].items()}
    except ValueError as error:
        raise ValueError(f"{report_path}: predictions: {error}") from None
    if not index.is_file():
        raise unsaved
    samples = {}
    for line in index.read_text().splitlines():
        sample = json.loads(line)
        if not is_one_name(sample["file"]):
            raise ValueError(f"{index}: sample {sample['key']!r}: {sample['file']!r} is not a file name in its folder")
        samples[sample["key"]] = sample
    return SavedPredictions(eval_folder=folder, samples=samples, images=images, methods=methods)
