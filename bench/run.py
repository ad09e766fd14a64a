"""`make bench`: every figure as a ratio against a baseline run side by side in this script.

Writes bench/results.json and prints it; `python bench/run.py NAME ...` runs only those.
Goals: shard write+read >= 0.9 of raw webdataset;
render-sim >= 0.8 of a bare SAPIEN loop; download >= 1.0x img2dataset's images/s; peak memory
flat when the input grows 10x (the LAION query's driver too); the query's selection >= 0.5x single-threaded
DuckDB's rows/s and 2 workers >= 1.6x 1; build throughput per stage (where the time goes); the training
data path >= 2x what a step consumes, and a training step >= 0.9 of a bare PyTorch loop; `spfactory --help` and
`spfactory validate` start in <= 2x the time and memory of importing typer, pydantic, yaml and numpy."""

from __future__ import annotations

import importlib
import json
import sys
import time
import traceback
from pathlib import Path

sys.path.insert(0, str(Path(__file__).parent))

# Each bench's module is imported only when it runs: worker processes started with spawn import this
# file again, and importing every bench here (SAPIEN, torch) cost each query worker seconds.
BENCHES = {
    "startup": "startup_bench",
    "shards": "shards_bench",
    "render_sim": "sim_bench",
    "download": "download_bench",
    "query": "query_bench",
    "build": "build_bench",
    "memory": "memory_bench",
    "train": "train_bench",
    "embodied": "embodied_bench",
}


def main(names: list[str]) -> None:
    """Every bench, or those named (`python bench/run.py train embodied`). results.json is rewritten after
    each one, keeping the figures of benches not run this time; a bench that fails is recorded with its
    error and the others still run."""
    unknown = sorted(set(names) - set(BENCHES))
    if unknown:
        sys.exit(f"no bench named {', '.join(unknown)}; the benches: {', '.join(BENCHES)}")
    out = Path(__file__).parent / "results.json"
    results = json.loads(out.read_text()) if out.exists() else {}
    failed = []
    for name in names or list(BENCHES):
        start = time.perf_counter()
        print(f"bench {name} ...", file=sys.stderr, flush=True)
        try:
            results[name] = importlib.import_module(BENCHES[name]).run()
        except Exception as error:  # one broken bench must not cost the others' figures
            results[name] = {"error": f"{type(error).__name__}: {error}"}
            failed.append(name)
            traceback.print_exc()
        results[name]["bench_seconds"] = round(time.perf_counter() - start, 1)
        print(json.dumps({name: results[name]}, indent=1), flush=True)
        out.write_text(json.dumps(results, indent=1) + "\n")
    print(f"wrote {out}")
    if failed:
        sys.exit(f"these benches failed (their errors are above and in {out}): {', '.join(failed)}")


if __name__ == "__main__":
    main(sys.argv[1:])
