"""Our `download` stage against img2dataset, on the same URL list served on loopback.

Both run as a subprocess with one process and the same number of threads, fetch the same URLs
(a share of them faulty: HTTP 404, an HTML page, a truncated JPEG, an empty body, a refused
connection), shrink images to at most 256 px on the longer side, encode JPEG at quality 95 and
write WebDataset tars, with no retries. Reported: images/s for each (images written / wall
time of the whole process, and / the time the tool itself reports for its shard), their
ratio, and how many URLs each rejected.

img2dataset pins webdataset<0.3 (spfactory pins 1.0.2), so it runs from a virtualenv of its
own, `.venv-bench/` in the repository root, created on first use (about a minute)."""

from __future__ import annotations

import io
import json
import os
import subprocess
import sys
import tempfile
import threading
import time
from http.server import BaseHTTPRequestHandler, ThreadingHTTPServer
from pathlib import Path

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
from PIL import Image

ROOT = Path(__file__).resolve().parents[1]
BENCH_VENV = ROOT / ".venv-bench"
IMG2DATASET = "img2dataset==1.47.0"
FAULTS = ("missing", "html", "truncated", "empty", "refused")

OURS = """
import json, sys
import spfactory.photos.download, spfactory.photos.sources
from spfactory.core.run import run_recipe
from spfactory.core.recipe import validate_recipe
print(json.dumps(run_recipe(validate_recipe(json.load(open(sys.argv[1]))), progress=False)))
"""


def make_pictures(count: int = 8, size: tuple[int, int] = (640, 480)) -> list[bytes]:
    """Photo-like JPEGs (smooth gradients with some grain), about 40-60 KB each."""
    rng = np.random.default_rng(0)
    y, x = np.mgrid[0 : size[1], 0 : size[0]]
    pictures = []
    for i in range(count):
        base = np.stack([(x * (i + 1) // 7) % 256, (y * 255 // size[1]), ((x + y) // (i + 2)) % 256], axis=-1)
        grain = rng.normal(0, 6, base.shape)
        pixels = np.clip(base + grain, 0, 255).astype(np.uint8)
        out = io.BytesIO()
        Image.fromarray(pixels).save(out, "JPEG", quality=90)
        pictures.append(out.getvalue())
    return pictures


class _Handler(BaseHTTPRequestHandler):
    protocol_version = "HTTP/1.1"

    def do_GET(self):
        kind, _, name = self.path.strip("/").partition("/")
        pictures = self.server.pictures
        picture = pictures[int(name.split(".")[0]) % len(pictures)]
        status, body, content_type = {
            "img": (200, picture, "image/jpeg"),
            "missing": (404, b"not found", "text/plain"),
            "html": (200, b"<html><body>a page</body></html>", "text/html"),
            "truncated": (200, picture[: len(picture) // 2], "image/jpeg"),
            "empty": (200, b"", "image/jpeg"),
        }[kind]
        self.send_response(status)
        self.send_header("Content-Type", content_type)
        self.send_header("Content-Length", str(len(body)))
        self.end_headers()
        self.wfile.write(body)

    def log_message(self, *args):
        pass


class _Server(ThreadingHTTPServer):
    daemon_threads = True

    def __init__(self, pictures: list[bytes]):
        super().__init__(("127.0.0.1", 0), _Handler)
        self.pictures = pictures

    def handle_error(self, request, client_address):
        pass  # clients closing connections early is not news here


def serve(pictures: list[bytes]) -> ThreadingHTTPServer:
    server = _Server(pictures)
    threading.Thread(target=server.serve_forever, daemon=True).start()
    return server


def url_list(port: int, count: int, faulty_share: float) -> list[str]:
    """`count` URLs; every 1/faulty_share-th one is faulty, cycling through FAULTS."""
    every = max(1, round(1 / faulty_share)) if faulty_share > 0 else count + 1
    urls = []
    for i in range(count):
        if i % every == every - 1:
            fault = FAULTS[(i // every) % len(FAULTS)]
            urls.append(
                f"http://127.0.0.1:9/{i}.jpg" if fault == "refused" else f"http://127.0.0.1:{port}/{fault}/{i}.jpg"
            )
        else:
            urls.append(f"http://127.0.0.1:{port}/img/{i}.jpg")
    return urls


def run_ours(urls: list[str], folder: Path, threads: int, max_side: int, timeout_s: float) -> dict:
    folder.mkdir(parents=True)
    metadata = folder / "urls.parquet"
    pq.write_table(pa.table({"url": urls, "caption": ["bench"] * len(urls)}), metadata)
    recipe = {
        "name": "download-bench",
        "output": str(folder / "out"),
        "categories": ["vase"],
        "shards": {"max_samples": 100_000, "max_megabytes": 100_000},
        "source": {
            "kind": "laion_parquet",
            "path": str(metadata),
            "queries": [],
            "items_per_task": len(urls),
            "val_fraction": 0,
        },
        "stages": [
            {
                "stage": "download",
                "threads": threads,
                "batch_size": 4 * threads,
                "timeout_s": timeout_s,
                "retries": 0,
                "retry_pass": False,
                "max_side": max_side,
                "allow_private_addresses": True,
            }
        ],
    }
    (folder / "recipe.json").write_text(json.dumps(recipe))
    start = time.perf_counter()
    done = subprocess.run(
        [sys.executable, "-c", OURS, str(folder / "recipe.json")], capture_output=True, text=True, cwd=ROOT
    )
    wall = time.perf_counter() - start
    if done.returncode != 0:
        raise RuntimeError(f"our download run failed:\n{done.stderr[-2000:]}")
    stats = json.loads(done.stdout.strip().splitlines()[-1])
    [marker] = (folder / "out" / ".spfactory" / "tasks").glob("*.json")
    return {
        "images": stats["samples"],
        "failed": stats["rejected"],
        "wall_s": wall,
        "tool_s": json.loads(marker.read_text())["seconds"],
    }


def img2dataset_bin() -> Path:
    """img2dataset's CLI in .venv-bench/, installed there on first use."""
    binary = BENCH_VENV / "bin" / "img2dataset"
    if not binary.exists():
        print(f"installing {IMG2DATASET} into {BENCH_VENV} (first use) ...", file=sys.stderr, flush=True)
        subprocess.run([sys.executable, "-m", "venv", str(BENCH_VENV)], check=True, capture_output=True)
        install = [str(BENCH_VENV / "bin" / "pip"), "install", "-q", "--disable-pip-version-check", IMG2DATASET]
        done = subprocess.run(install, capture_output=True, text=True)
        if done.returncode != 0:
            raise RuntimeError(f"pip install {IMG2DATASET} failed: {done.stderr.strip()[-1500:]}")
    return binary


def run_img2dataset(urls: list[str], folder: Path, threads: int, max_side: int, timeout_s: float) -> dict:
    binary = img2dataset_bin()
    folder.mkdir(parents=True)
    (folder / "urls.txt").write_text("\n".join(urls) + "\n")
    command = [
        str(binary),
        "--url_list", str(folder / "urls.txt"),
        "--input_format", "txt",
        "--output_folder", str(folder / "out"),
        "--output_format", "webdataset",
        "--processes_count", "1",
        "--thread_count", str(threads),
        "--number_sample_per_shard", str(len(urls)),
        "--resize_mode", "keep_ratio_largest",
        "--resize_only_if_bigger", "True",
        "--image_size", str(max_side),
        "--encode_format", "jpg",
        "--encode_quality", "95",
        "--timeout", str(timeout_s),
        "--retries", "0",
        "--extract_exif", "False",  # we keep no EXIF either
        "--compute_hash", "None",  # nor a content hash
        "--enable_wandb", "False",
    ]  # fmt: skip
    env = {**os.environ, "NO_ALBUMENTATIONS_UPDATE": "1", "WANDB_MODE": "disabled"}
    start = time.perf_counter()
    done = subprocess.run(command, capture_output=True, text=True, env=env, cwd=folder)
    wall = time.perf_counter() - start
    stats_files = sorted((folder / "out").glob("*_stats.json"))
    if done.returncode != 0 or not stats_files:
        raise RuntimeError(f"img2dataset failed (exit {done.returncode}):\n{done.stderr[-2000:]}")
    stats = [json.loads(f.read_text()) for f in stats_files]
    failed = sum(s["failed_to_download"] + s["failed_to_resize"] for s in stats)
    return {
        "images": sum(s["successes"] for s in stats),
        "failed": failed,
        "wall_s": wall,
        "tool_s": sum(s["duration"] for s in stats),
    }


def _summary(runs: list[dict]) -> dict:
    """The median run by images/s, with every run's rate (the machine may be shared)."""
    rated = sorted(
        (
            {**r, "images_per_s": r["images"] / r["wall_s"], "images_per_s_in_tool": r["images"] / r["tool_s"]}
            for r in runs
        ),
        key=lambda r: r["images_per_s"],
    )
    median = rated[len(rated) // 2]
    summary = {k: round(v, 2) if isinstance(v, float) else v for k, v in median.items()}
    summary["images_per_s_each_run"] = [round(r["images"] / r["wall_s"], 1) for r in runs]
    return summary


def run(
    count: int = 1000,
    threads: int = 16,
    faulty_share: float = 0.1,
    max_side: int = 256,
    timeout_s: float = 10,
    repeats: int = 3,
) -> dict:
    server = serve(make_pictures())
    urls = url_list(server.server_address[1], count, faulty_share)
    setup = {"urls": count, "faulty_urls": sum("/img/" not in u for u in urls), "threads": threads, "processes": 1}
    results: dict = {"setup": {**setup, "max_side": max_side, "repeats": repeats}}
    runs: dict[str, list[dict]] = {"ours": [], "img2dataset": []}
    tools = {"ours": run_ours, "img2dataset": run_img2dataset}
    try:
        with tempfile.TemporaryDirectory() as tmp:
            for repeat in range(repeats):
                # alternate who goes first, so neither always meets the same machine state
                for name in ("ours", "img2dataset") if repeat % 2 == 0 else ("img2dataset", "ours"):
                    if name == "img2dataset" and "img2dataset" in results:
                        continue  # it could not be run
                    folder = Path(tmp) / f"{name}-{repeat}"
                    try:
                        runs[name].append(tools[name](urls, folder, threads, max_side, timeout_s))
                    except (RuntimeError, OSError, subprocess.SubprocessError) as error:
                        if name == "ours":
                            raise
                        results["img2dataset"] = {
                            "error": f"img2dataset could not be run, so there is no ratio: {error}"
                        }
    finally:
        server.shutdown()
        server.server_close()
    results["ours"] = _summary(runs["ours"])
    if "img2dataset" not in results:
        theirs = results["img2dataset"] = _summary(runs["img2dataset"])
        results["ratio"] = round(results["ours"]["images_per_s"] / theirs["images_per_s"], 2)
        results["ratio_in_tool"] = round(results["ours"]["images_per_s_in_tool"] / theirs["images_per_s_in_tool"], 2)
    return results


if __name__ == "__main__":
    print(json.dumps(run(), indent=1))
