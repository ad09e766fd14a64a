"""spfactory's shard writer and reader against raw webdataset on the same samples."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import webdataset as wds

from spfactory.core.engine import Task
from spfactory.core.recipe import validate_recipe
from spfactory.core.shards import ShardWriter, encode_file
from spfactory.data import SPDataset
from spfactory.synthetic import DrawTabletop

PROVENANCE = {"recipe": "bench", "recipe_hash": "0", "spfactory_version": "0", "stages": []}


def make_samples(count: int, size: int):
    recipe = validate_recipe(
        {
            "name": "bench",
            "output": "unused",
            "categories": ["vase"],
            "source": {"kind": "synthetic", "samples": count},
            "stages": [{"stage": "draw_tabletop", "size": size}],
        }
    )
    drawer = DrawTabletop(recipe.stages[0], recipe)
    samples = []
    for i in range(count):
        sample = drawer.draw(i, Task("bench", "train", []))
        sample.meta.update(split="train", provenance=PROVENANCE)
        # encode once: both writers get the same bytes, so we time the writers, not the codecs
        sample.files = {ext: encode_file(ext, value) for ext, value in sample.files.items()}
        samples.append(sample)
    return samples


def _timed(fn) -> float:
    start = time.perf_counter()
    fn()
    return time.perf_counter() - start


def run(count: int = 2000, size: int = 256, repeats: int = 3) -> dict:
    samples = make_samples(count, size)
    best = {"ours_write": 1e9, "raw_write": 1e9, "ours_read": 1e9, "raw_read": 1e9}
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        for repeat in range(repeats):
            ours_dir, raw_dir = tmp / f"ours{repeat}", tmp / f"raw{repeat}"
            raw_dir.mkdir()

            def write_ours():
                writer = ShardWriter(ours_dir, "shards", "train-000000", "train", 500, 10**10)
                for s in samples:
                    writer.write(s)
                writer.close()

            def write_raw():
                with wds.ShardWriter(str(raw_dir / "train-%06d.tar"), maxcount=500, verbose=0, encoder=False) as sink:
                    for s in samples:
                        sink.write({"__key__": s.key, "json": encode_file("json", s.meta), **s.files})

            best["ours_write"] = min(best["ours_write"], _timed(write_ours))
            best["raw_write"] = min(best["raw_write"], _timed(write_raw))
            ours_shards = sorted(str(p) for p in (ours_dir / "shards").glob("*.tar"))
            raw_shards = sorted(str(p) for p in raw_dir.glob("*.tar"))

            def read_ours():
                assert sum(1 for _ in SPDataset(ours_shards)) == count

            def read_raw():
                assert sum(1 for _ in wds.WebDataset(raw_shards, shardshuffle=False).decode("rgb8")) == count

            best["ours_read"] = min(best["ours_read"], _timed(read_ours))
            best["raw_read"] = min(best["raw_read"], _timed(read_raw))
    rate = {k: count / v for k, v in best.items()}
    return {
        "samples": count,
        "image_size": size,
        "samples_per_s": {k: round(v, 1) for k, v in rate.items()},
        "write_ratio": round(rate["ours_write"] / rate["raw_write"], 3),
        "read_ratio": round(rate["ours_read"] / rate["raw_read"], 3),
    }
