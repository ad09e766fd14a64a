"""Shared by the source and download tests: hand-made images with known pixels, and a helper
that runs a tiny recipe through the real engine and reads back what it wrote."""

from __future__ import annotations

import io
import json
import struct
import tarfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image

import spfactory.photos.download  # noqa: F401  (registers the download stage)
import spfactory.photos.sources  # noqa: F401  (registers the sources and the load stage)
from spfactory.core.recipe import validate_recipe
from spfactory.core.run import run_recipe

RED, BLUE = (220, 30, 30), (30, 30, 220)


def encode(image: Image.Image, fmt: str, **options) -> bytes:
    out = io.BytesIO()
    image.save(out, fmt, **options)
    return out.getvalue()


def halves(width: int, height: int) -> Image.Image:
    """Left half red, right half blue."""
    pixels = np.empty((height, width, 3), np.uint8)
    pixels[:, : width // 2], pixels[:, width // 2 :] = RED, BLUE
    return Image.fromarray(pixels)


def exif_rotated_jpeg() -> bytes:
    """Stored 40 wide x 20 high (left red, right blue) with EXIF Orientation 6 ("turn 90 degrees
    clockwise to view"): viewed, it is 20 wide x 40 high with red on top."""
    exif = Image.Exif()
    exif[0x0112] = 6
    return encode(halves(40, 20), "JPEG", quality=95, exif=exif)


def alpha_png() -> bytes:
    """24x8 RGBA in 8-pixel bands: opaque red, half-transparent red (alpha 128), transparent blue."""
    rgba = np.zeros((8, 24, 4), np.uint8)
    rgba[:, :8] = (200, 0, 0, 255)
    rgba[:, 8:16] = (200, 0, 0, 128)
    rgba[:, 16:] = (0, 0, 200, 0)
    return encode(Image.fromarray(rgba, "RGBA"), "PNG")


def gray16_png() -> bytes:
    """24x8 16-bit grayscale in 8-pixel bands: 0, 32896 (= 128 * 257), 65535."""
    values = np.repeat(np.array([[0, 32896, 65535]], np.uint16), 8, axis=1).repeat(8, axis=0)
    return encode(Image.fromarray(values), "PNG")


def rgb16_png() -> bytes:
    ok, buffer = cv2.imencode(".png", np.full((4, 4, 3), [65535, 0, 32896], np.uint16))  # BGR order
    assert ok
    return buffer.tobytes()


def huge_png(width: int = 100_000, height: int = 100_000) -> bytes:
    """A valid 1x1 PNG whose header claims `width` x `height` (a decompression bomb's header)."""
    data = bytearray(encode(Image.new("L", (1, 1)), "PNG"))
    ihdr = bytes(data[16:29])
    ihdr = struct.pack(">II", width, height) + ihdr[8:]
    data[16:29] = ihdr
    data[29:33] = struct.pack(">I", zlib.crc32(b"IHDR" + ihdr))
    return bytes(data)


def truncated_jpeg() -> bytes:
    noise = np.random.default_rng(0).integers(0, 255, (64, 64, 3), dtype=np.uint8)
    data = encode(Image.fromarray(noise), "JPEG", quality=90)
    return data[: len(data) * 6 // 10]


@pytest.fixture(scope="session")
def images() -> dict[str, bytes]:
    return {
        "good.jpg": encode(halves(48, 32), "JPEG", quality=95),
        "alpha.png": alpha_png(),
        "exif.jpg": exif_rotated_jpeg(),
        "cmyk.jpg": encode(Image.new("CMYK", (16, 16), (0, 255, 255, 0)), "JPEG", quality=95),
        "gray16.png": gray16_png(),
        "rgb16.png": rgb16_png(),
        "gray.png": encode(Image.new("L", (8, 8), 100), "PNG"),
        "truncated.jpg": truncated_jpeg(),
        "huge.png": huge_png(),
    }


@dataclass
class Run:
    samples: dict[str, dict]  # key -> {"meta", "pixels" (decoded orig.jpg)}
    rejects: list[dict]
    stats: dict
    output: Path

    def reasons(self, by: str) -> dict[str, str]:
        """detail[by] (url, uri) -> reject reason."""
        return {r["detail"][by]: r["reason"] for r in self.rejects}

    def by_uri(self) -> dict[str, dict]:
        return {s["meta"]["source"]["uri"]: s for s in self.samples.values()}


def run_build(output: Path, source: dict, stages: list[dict], categories: list[str] | None = None) -> Run:
    recipe = validate_recipe(
        {
            "name": "build-test",
            "output": str(output),
            "categories": categories or ["vase"],
            "source": source,
            "stages": stages,
        }
    )
    stats = run_recipe(recipe, progress=False)
    samples: dict[str, dict] = {}
    for shard in sorted((output / "shards").glob("*.tar")):
        with tarfile.open(shard) as tar:
            for member in tar.getmembers():
                key, ext = member.name.split(".", 1)
                data = tar.extractfile(member).read()
                entry = samples.setdefault(key, {})
                if ext == "json":
                    entry["meta"] = json.loads(data)
                elif ext == "orig.jpg":
                    entry["pixels"] = np.asarray(Image.open(io.BytesIO(data)).convert("RGB"))
    rejects = [json.loads(line) for line in (output / "rejects.jsonl").read_text().splitlines()]
    return Run(samples, rejects, stats, output)


def near(pixel, expected, tolerance: int = 8) -> bool:
    return bool(np.all(np.abs(np.asarray(pixel, int) - np.asarray(expected, int)) <= tolerance))
