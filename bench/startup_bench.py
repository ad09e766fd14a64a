"""How fast the CLI starts: `spfactory --help` and `spfactory validate recipes/sim-demo.yaml` against a bare
`python -c "import typer, pydantic, yaml, numpy"` (the libraries the CLI cannot start without), each in a
fresh process. Goal: at most 2x its wall time and 2x its peak memory (RSS). All run with compiled bytecode, as
installed packages do, in a cache of their own (this machine's PYTHONDONTWRITEBYTECODE would make every run
compile spfactory again)."""

from __future__ import annotations

import json
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
# Each command writes its own peak RSS (VmHWM) on exit to the file $SPFACTORY_BENCH_PEAK names. Not ru_maxrss:
# Linux carries that over from the forking parent across exec, and `make bench`'s parent holds SAPIEN and torch.
PEAK = (
    "import atexit, os\n"
    "atexit.register(lambda: open(os.environ['SPFACTORY_BENCH_PEAK'], 'w').write(next(line.split()[1] for line "
    "in open('/proc/self/status') if line.startswith('VmHWM'))))\n"
)
CLI = "import runpy, sys\nsys.argv = ['spfactory', *{args!r}]\nrunpy.run_module('spfactory', run_name='__main__')"
BASELINE = [sys.executable, "-c", PEAK + "import typer, pydantic, yaml, numpy"]
COMMANDS = {
    "help": [sys.executable, "-c", PEAK + CLI.format(args=["--help"])],
    "validate": [sys.executable, "-c", PEAK + CLI.format(args=["validate", "recipes/sim-demo.yaml"])],
}


def measure(argv: list[str], env: dict[str, str]) -> tuple[float, float]:
    """Wall seconds and peak RSS (MB) of one run of `argv`, in the repository root."""
    with tempfile.TemporaryFile() as errors, tempfile.NamedTemporaryFile("r") as peak:
        start = time.perf_counter()
        done = subprocess.run(
            argv, cwd=ROOT, stdout=subprocess.DEVNULL, stderr=errors, env={**env, "SPFACTORY_BENCH_PEAK": peak.name}
        )
        seconds = time.perf_counter() - start
        if done.returncode:
            errors.seek(0)
            raise RuntimeError(f"{' '.join(argv[1:])} failed: {errors.read().decode()[-2000:]}")
        return seconds, int(peak.read()) / 1024  # kilobytes


def run(repeats: int = 5) -> dict:
    commands = {"baseline": BASELINE, **COMMANDS}
    runs: dict[str, list[tuple[float, float]]] = {name: [] for name in commands}
    with tempfile.TemporaryDirectory() as cache:
        env = {key: value for key, value in os.environ.items() if key != "PYTHONDONTWRITEBYTECODE"}
        env["PYTHONPYCACHEPREFIX"] = cache
        for argv in commands.values():
            measure(argv, env)  # compiles into the cache and warms the file cache
        for _ in range(repeats):  # interleaved, so load on the machine hits every command alike
            for name, argv in commands.items():
                runs[name].append(measure(argv, env))
    seconds = {name: statistics.median(s for s, _ in values) for name, values in runs.items()}
    megabytes = {name: statistics.median(m for _, m in values) for name, values in runs.items()}
    return {
        "baseline": 'python -c "import typer, pydantic, yaml, numpy"',
        "seconds": {name: round(value, 3) for name, value in seconds.items()},
        "peak_rss_mb": {name: round(value, 1) for name, value in megabytes.items()},
        "time_ratio": {name: round(seconds[name] / seconds["baseline"], 2) for name in COMMANDS},
        "rss_ratio": {name: round(megabytes[name] / megabytes["baseline"], 2) for name in COMMANDS},
    }


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
