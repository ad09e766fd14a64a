"""spfactory's shard writer and reader against raw webdataset on the same samples."""

from __future__ import annotations

import tempfile
import time
from pathlib import Path

import webdataset as wds

from spfactory.core.components import Task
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


def _timed(fn, *args) -> float:
    start = time.perf_counter()
    fn(*args)
    return time.perf_counter() - start


def write_ours(samples, folder: Path) -> None:
    writer = ShardWriter(folder, "shards", "train-000000", "train", 500, 10**10)
    for s in samples:
        writer.write(s)
    writer.close()


def write_raw(samples, folder: Path) -> None:
    folder.mkdir()
    with wds.ShardWriter(str(folder / "train-%06d.tar"), maxcount=500, verbose=0, encoder=False) as sink:
        for s in samples:
            sink.write({"__key__": s.key, "json": encode_file("json", s.meta), **s.files})


def read_ours(shards: list[str], count: int) -> None:
    assert sum(1 for _ in SPDataset(shards)) == count


def read_raw(shards: list[str], count: int) -> None:
    assert sum(1 for _ in wds.WebDataset(shards, shardshuffle=False).decode("rgb8")) == count


def run(count: int = 2000, size: int = 256, repeats: int = 3) -> dict:
    samples = make_samples(count, size)
    times = {"ours_write": [], "raw_write": [], "ours_read": [], "raw_read": []}
    with tempfile.TemporaryDirectory() as tmp:
        for repeat in range(repeats):
            ours, raw = Path(tmp) / f"ours{repeat}", Path(tmp) / f"raw{repeat}"
            # alternate who goes first, so neither always gets the warmer cache
            for side in ("ours", "raw") if repeat % 2 == 0 else ("raw", "ours"):
                if side == "ours":
                    times["ours_write"].append(_timed(write_ours, samples, ours))
                else:
                    times["raw_write"].append(_timed(write_raw, samples, raw))
            ours_shards = sorted(str(p) for p in (ours / "shards").glob("*.tar"))
            raw_shards = sorted(str(p) for p in raw.glob("*.tar"))
            times["ours_read"].append(_timed(read_ours, ours_shards, count))
            times["raw_read"].append(_timed(read_raw, raw_shards, count))
    rate = {k: count / min(v) for k, v in times.items()}
    return {
        "samples": count,
        "image_size": size,
        "samples_per_s": {k: round(v, 1) for k, v in rate.items()},
        "write_ratio": round(rate["ours_write"] / rate["raw_write"], 3),
        "read_ratio": round(rate["ours_read"] / rate["raw_read"], 3),
        "write_plus_read_ratio": round(
            (min(times["raw_write"]) + min(times["raw_read"])) / (min(times["ours_write"]) + min(times["ours_read"])), 3
        ),
    }
