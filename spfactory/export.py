"""`spfactory export-coco`: a run's with-object images as a COCO dataset.

This turns render-sim output into the input of the real-image pipeline (`recipes/demo-build.yaml`
reads it with the `coco` source), and keeps the true empty render of every image beside it,
which `spfactory audit` compares the pipeline's inpainting against."""

from __future__ import annotations

import json
import os
from pathlib import Path

import webdataset as wds

from spfactory.core.masks import mask_area
from spfactory.core.paths import safe_name
from spfactory.core.sample import check_schema_version
from spfactory.data import shard_paths


def export_coco(
    run: str | Path, destination: str | Path, split: str | None = None, categories: list[str] | None = None
) -> Path:
    """Write `destination/images/<key>.jpg` (with the object), `destination/empty/<key>.jpg`
    (the true scene without it) and `destination/annotations.json`; returns the latter."""
    destination = Path(destination)
    for folder in ("images", "empty"):
        (destination / folder).mkdir(parents=True, exist_ok=True)
    names = categories or json.loads((Path(run) / "manifest.json").read_text())["recipe"]["categories"]
    category_ids = {name: i + 1 for i, name in enumerate(names)}
    images, annotations = [], []
    # the files as stored (bytes): copied, not decoded and re-encoded
    for raw in wds.WebDataset(shard_paths(run, split), shardshuffle=False, empty_check=False):
        meta = json.loads(raw["json"])
        check_schema_version(meta)
        if "orig.jpg" not in raw:
            raise ValueError(f"{run}: sample {meta['key']} has no image with the object (orig.jpg) to export")
        file_name = f"{safe_name(meta['key'])}.jpg"  # keys come from the shards: never a path
        (destination / "images" / file_name).write_bytes(raw["orig.jpg"])
        (destination / "empty" / file_name).write_bytes(raw["jpg"])
        image_id = len(images) + 1
        images.append(
            {
                "id": image_id,
                "file_name": file_name,
                "width": meta["width"],
                "height": meta["height"],
                "empty_file_name": f"empty/{file_name}",
                "spfactory_key": meta["key"],
            }
        )
        # the SP target(s), then the other objects in view (present in both images)
        targets = [(obj, True) for obj in meta["objects"]]
        others = [(obj, False) for obj in meta.get("extra", {}).get("other_objects", [])]
        for obj, is_target in targets + others:
            x0, y0, x1, y1 = obj["bbox"]
            annotations.append(
                {
                    "id": len(annotations) + 1,
                    "image_id": image_id,
                    "category_id": category_ids[obj["category"]],
                    "bbox": [x0, y0, x1 - x0, y1 - y0],  # COCO boxes are xywh
                    "area": mask_area(obj["mask"]),
                    "segmentation": obj["mask"],
                    "iscrowd": 0,
                    "spfactory_target": is_target,  # absent from the empty image
                }
            )
    coco = {
        "info": {"description": f"exported by spfactory from {run}"},
        "images": images,
        "annotations": annotations,
        "categories": [{"id": i, "name": name} for name, i in category_ids.items()],
    }
    path = destination / "annotations.json"
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(coco))
    os.replace(tmp, path)
    return path
