"""Peak memory of a run and of a full read as the number of samples grows 10x, and of a run whose
every item is rejected as the number of rejects grows 10x (each task streams its rejects to a file
and rejects.jsonl is those files joined, so neither a task nor the driver holds them).

Each measurement runs in a fresh process and reports its own peak resident set size (VmHWM)."""

from __future__ import annotations

import json
import subprocess
import sys
import tempfile
from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq

CHILD = r"""
import json, sys
from spfactory.core.run import run_recipe
from spfactory.core.recipe import validate_recipe
from spfactory.data import SPDataset
recipe = validate_recipe(json.loads(sys.argv[1]))
if sys.argv[2] == "write":
    run_recipe(recipe, progress=False)
else:
    assert sum(1 for _ in SPDataset(recipe.output, split=None)) > 0
# VmHWM, not ru_maxrss: Linux carries ru_maxrss over from the forking parent across exec
print(next(int(line.split()[1]) for line in open("/proc/self/status") if line.startswith("VmHWM")) / 1024)
"""


def _peak_mb(recipe: dict, mode: str) -> float:
    done = subprocess.run(
        [sys.executable, "-c", CHILD, json.dumps(recipe), mode], capture_output=True, text=True, check=True
    )
    return float(done.stdout.strip().splitlines()[-1])


def synthetic_recipe(output: Path, samples: int) -> dict:
    return {
        "name": f"memory-{samples}",
        "output": str(output),
        "categories": ["vase", "book"],
        "shards": {"max_samples": 200},
        "source": {"kind": "synthetic", "samples": samples, "samples_per_task": 200, "val_fraction": 0.1},
        "stages": [{"stage": "draw_tabletop", "size": 256}],
    }


def rejects_recipe(output: Path, rejects: int) -> dict:
    """`rejects` URLs the download stage refuses before any request (an unsupported scheme), in
    tasks of 1000; one process runs the tasks and finalises the folder."""
    urls = output.with_name(f"{output.name}.parquet")
    table = pa.table({"url": [f"ftp://example.com/{i}.jpg" for i in range(rejects)], "caption": ["x"] * rejects})
    pq.write_table(table, urls, row_group_size=1000)  # laion_parquet's tasks are whole row groups
    return {
        "name": f"rejects-{rejects}",
        "output": str(output),
        "categories": ["vase"],
        "source": {
            "kind": "laion_parquet",
            "path": str(urls),
            "queries": [],
            "items_per_task": 1000,
            "val_fraction": 0,
        },
        "stages": [{"stage": "download"}],
    }


def run(small: int = 1000, rejects: int = 20_000) -> dict:
    peaks = {}
    with tempfile.TemporaryDirectory() as tmp:
        for samples in (small, 10 * small):
            recipe = synthetic_recipe(Path(tmp) / str(samples), samples)
            peaks[samples] = {"write_mb": _peak_mb(recipe, "write"), "read_mb": _peak_mb(recipe, "read")}
        rejected = {
            n: _peak_mb(rejects_recipe(Path(tmp) / f"rejects-{n}", n), "write") for n in (rejects, 10 * rejects)
        }
    big = peaks[10 * small]
    return {
        "peak_rss_mb": {str(k): {m: round(v, 1) for m, v in p.items()} for k, p in peaks.items()},
        "write_growth_10x": round(big["write_mb"] / peaks[small]["write_mb"], 3),
        "read_growth_10x": round(big["read_mb"] / peaks[small]["read_mb"], 3),
        "all_rejected_peak_rss_mb": {str(n): round(mb, 1) for n, mb in rejected.items()},
        "rejects_growth_10x": round(rejected[10 * rejects] / rejected[rejects], 3),
    }
