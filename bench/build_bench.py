"""Build throughput per stage on 2 cores: weight-free backends (coco + opencv) and tiny random
models (OWLv2 + SAM + OpenCV), on the same synthetic pictures exported as COCO; and peak memory
of the weight-free build as the input grows 10x.

The baseline is the weight-free pipeline itself: where does the time go, stage by stage."""

from __future__ import annotations

import json
import sys
import tempfile
import time
from pathlib import Path

import memory_bench

from spfactory.core.recipe import validate_recipe
from spfactory.core.run import run_recipe
from spfactory.export import export_coco

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # the tests' tiny model builders
from tests.photos.tiny_models import build_owlv2, build_sam, random_model_stages  # noqa: E402

CATEGORIES = ["vase", "book", "laptop"]
TINY_IMAGES = 60


def pictures_as_coco(folder: Path, count: int) -> Path:
    run = folder / "pictures"
    run_recipe(
        validate_recipe(
            {
                "name": "bench-pictures",
                "output": str(run),
                "categories": CATEGORIES,
                "shards": {"max_samples": 500},
                "source": {"kind": "synthetic", "samples": count, "samples_per_task": 500, "val_fraction": 0},
                "stages": [{"stage": "draw_tabletop", "size": 256}],
            }
        ),
        progress=False,
    )
    return export_coco(run, folder / "coco")


def build_recipe(coco: Path, output: Path, detect: dict, segment: dict, items_per_task: int = 100) -> dict:
    """load -> detect -> segment -> OpenCV inpainting over the COCO folder."""
    return {
        "name": "bench-build",
        "output": str(output),
        "categories": CATEGORIES,
        "shards": {"max_samples": 1000},
        "source": {"kind": "coco", "annotations": str(coco), "items_per_task": items_per_task, "val_fraction": 0},
        "stages": [
            {"stage": "load"},
            detect,
            segment,
            {"stage": "inpaint", "backend": "opencv"},
        ],
    }


def _timed_build(recipe: dict, limit: int | None = None) -> dict:
    recipe["source"]["limit"] = limit
    start = time.perf_counter()
    stats = run_recipe(validate_recipe(recipe), progress=False)
    seconds = time.perf_counter() - start
    stages = stats["stages"]
    return {
        "images_per_s": round(stages["source"]["items_out"] / seconds, 1),
        "samples": stats["samples"],
        "seconds_by_stage": {name: round(v["seconds"], 2) for name, v in stages.items()},
    }


def _memory_child(samples: int, folder: Path) -> float:
    coco = pictures_as_coco(folder / str(samples), samples)
    recipe = build_recipe(
        coco,
        folder / str(samples) / "out",
        {"stage": "detect", "backend": "coco"},
        {"stage": "segment", "backend": "coco", "max_fraction": 1.0},
    )
    return memory_bench._peak_mb(recipe, "write")


def run(images: int = 300) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        coco = pictures_as_coco(tmp, images)
        weight_free = _timed_build(
            build_recipe(
                coco,
                tmp / "free",
                {"stage": "detect", "backend": "coco"},
                {"stage": "segment", "backend": "coco", "max_fraction": 1.0},
            )
        )
        owl, sam = build_owlv2(tmp / "owlv2"), build_sam(tmp / "sam")
        tiny = _timed_build(
            build_recipe(
                coco,
                tmp / "tiny",
                *random_model_stages(owl, sam),  # (build from fewer images: random masks are huge)
            ),
            limit=TINY_IMAGES,
        )
        peaks = {n: _memory_child(n, tmp / "memory") for n in (200, 2000)}
    return {
        "images": {"weight_free": images, "tiny_models": TINY_IMAGES},
        "weight_free": weight_free,
        "tiny_models": tiny,
        "tiny_vs_weight_free_images_per_s": round(tiny["images_per_s"] / weight_free["images_per_s"], 3),
        "peak_rss_mb_weight_free": {str(k): round(v, 1) for k, v in peaks.items()},
        "memory_growth_10x": round(peaks[2000] / peaks[200], 3),
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
