"""`spfactory show`: a gallery of samples with their masks overlaid (a PNG contact sheet and HTML)."""

from __future__ import annotations

import html
import json
import random
import shutil
from pathlib import Path
from urllib.parse import quote

import cv2
import numpy as np
import webdataset as wds

from spfactory.core import centroids
from spfactory.core.paths import safe_name
from spfactory.data import decode_sample, shard_paths

TARGET_COLOUR = np.array([255, 40, 40])  # red: where the object was (the SP target)
TILE_HEIGHT = 160
SHEET_MAX = 48
CENTROIDS_PNG = "centroids.png"


def _palette(n: int) -> np.ndarray:
    hues = (np.arange(n) * 47) % 180
    hsv = np.stack([hues, np.full(n, 200), np.full(n, 255)], 1).astype(np.uint8)[None]
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)[0]


def _outline(image: np.ndarray, mask: np.ndarray, colour) -> None:
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(image, contours, -1, tuple(int(c) for c in colour), 1)


def overlay_target(image: np.ndarray, target: np.ndarray) -> np.ndarray:
    out = image.copy()
    out[target] = (0.45 * out[target] + 0.55 * TARGET_COLOUR).astype(np.uint8)
    _outline(out, target, (255, 255, 255))
    return out


def overlay_receptacles(image: np.ndarray, ids: np.ndarray, surface: np.ndarray | None) -> np.ndarray:
    """Receptacle instances tinted by id; their upward-facing surfaces drawn brighter."""
    out = (image * 0.5).astype(np.uint8)
    colours = _palette(int(ids.max()) + 1)
    for rid in np.unique(ids[ids > 0]):
        region = ids == rid
        out[region] = (0.4 * image[region] + 0.6 * colours[rid]).astype(np.uint8)
        if surface is not None:
            top = region & surface
            out[top] = (0.2 * image[top] + 0.8 * np.minimum(colours[rid].astype(int) + 80, 255)).astype(np.uint8)
        _outline(out, region, colours[rid])
    return out


PLACEMENT_COLOUR = np.array([60, 110, 255])  # blue: valid receptacle surface, the object does not fit there
FITS_COLOUR = np.array([40, 220, 90])  # green: valid and the object's footprint fits
REACH_COLOUR = (255, 230, 40)  # yellow outline: a Stretch robot can reach it


def overlay_placement(image: np.ndarray, placement: np.ndarray, fits: np.ndarray, reachable: np.ndarray) -> np.ndarray:
    """Where the category may go: valid surfaces (blue), where it fits (green), reachable (yellow outline)."""
    out = (image * 0.5).astype(np.uint8)
    for mask, colour in ((placement, PLACEMENT_COLOUR), (fits, FITS_COLOUR)):
        out[mask] = (0.3 * image[mask] + 0.7 * colour).astype(np.uint8)
    _outline(out, reachable, REACH_COLOUR)
    return out


def sample_tile(sample: dict) -> np.ndarray:
    """[with object | input + SP target | receptacles + upward surfaces (or the bare input)
    | placement labels, where render-sim wrote them], captioned."""
    panels = [sample["image_with_object"] if sample["image_with_object"] is not None else sample["image"]]
    if sample["image"] is not None:  # else a download- or load-only output: the picture is all there is
        panels.append(overlay_target(sample["image"], sample["target"]))
        if sample["receptacle_ids"] is not None:
            panels.append(overlay_receptacles(sample["image"], sample["receptacle_ids"], sample["surface"]))
        else:  # no receptacle labels (real images): show the input itself, e.g. to judge inpainting
            panels.append(sample["image"])
        if sample.get("placement") is not None:
            panels.append(
                overlay_placement(sample["image"], sample["placement"], sample["geometry"], sample["reachable"])
            )
    scale = TILE_HEIGHT / panels[0].shape[0]
    panels = [cv2.resize(p, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA) for p in panels]
    strip = np.concatenate(panels, 1)
    caption = np.full((22, strip.shape[1], 3), 30, np.uint8)
    cv2.putText(
        caption, f"{sample['category']}  {sample['key']}", (4, 15), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (235, 235, 235), 1
    )
    return np.concatenate([caption, strip], 0)


def pick_samples(output: Path, split: str | None, count: int, seed: int) -> list[dict]:
    """A seeded uniform pick of `count` samples (reservoir sampling over the raw records, so
    only the chosen ones are decoded and held in memory)."""
    rng = random.Random(seed)
    chosen: list[dict] = []
    records = wds.WebDataset(shard_paths(output, split), shardshuffle=False, empty_check=False)
    for i, raw in enumerate(records):
        if len(chosen) < count:
            chosen.append(raw)
        elif (j := rng.randint(0, i)) < count:
            chosen[j] = raw
    return sorted((decode_sample(raw, pictures_only=True) for raw in chosen), key=lambda s: s["key"])


def make_gallery(output: str | Path, split: str | None = None, count: int = 24, seed: int = 0) -> tuple[Path, Path]:
    output = Path(output)
    samples = pick_samples(output, split, count, seed)
    if not samples:
        raise FileNotFoundError(f"{output} has no samples to show")
    folder = output / "gallery"
    shutil.rmtree(folder / "tiles", ignore_errors=True)  # no stale tiles of an earlier gallery
    (folder / "tiles").mkdir(parents=True)
    tiles = [sample_tile(s) for s in samples]
    rows = []
    for sample, tile in zip(samples, tiles):
        name = f"tiles/{safe_name(sample['key'])}.png"  # keys come from the shards: never a path
        cv2.imwrite(str(folder / name), tile[..., ::-1])
        rows.append((sample, name))
    columns = 2 if tiles[0].shape[1] > 400 else 4
    width = max(t.shape[1] for t in tiles)
    # the sheet shows the first SHEET_MAX samples (a picture stays viewable); the page shows all
    padded = [np.pad(t, ((0, 4), (0, width - t.shape[1] + 4), (0, 0))) for t in tiles[:SHEET_MAX]]
    padded += [np.zeros_like(padded[0])] * (-len(padded) % columns)
    sheet = np.concatenate([np.concatenate(padded[i : i + columns], 1) for i in range(0, len(padded), columns)], 0)
    sheet_path = folder / "sheet.png"
    cv2.imwrite(str(sheet_path), sheet[..., ::-1])
    histogram = _target_histogram(output)
    if histogram is not None:
        cv2.imwrite(str(folder / CENTROIDS_PNG), centroid_picture(histogram)[..., ::-1])
    page = folder / "index.html"
    page.write_text(_html(output, rows, histogram is not None))
    return sheet_path, page


def _target_histogram(output: Path) -> dict | None:
    try:
        histogram = json.loads((output / "stats.json").read_text()).get("targets")
    except (OSError, ValueError):
        return None
    return histogram if histogram and histogram.get("objects") else None


def centroid_picture(histogram: dict, cell: int = 40) -> np.ndarray:
    """Where the targets' centres lie in the frame: the stats.json histogram as a heat map
    (brighter = more, the count in each cell), the middle 4% outlined."""
    counts = np.asarray(histogram["centroids"], np.float64)
    grid = counts.shape[0]
    heat = (255 * counts / max(counts.max(), 1)).astype(np.uint8)
    image = cv2.applyColorMap(cv2.resize(heat, (grid * cell, grid * cell), interpolation=cv2.INTER_NEAREST), 2)
    image = np.ascontiguousarray(image[..., ::-1])  # BGR colour map -> RGB
    for row in range(grid):
        for column in range(grid):
            text = str(int(counts[row, column]))
            at = (column * cell + 4, row * cell + 24)
            cv2.putText(image, text, at, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (0, 0, 0), 3, cv2.LINE_AA)
            cv2.putText(image, text, at, cv2.FONT_HERSHEY_SIMPLEX, 0.4, (255, 255, 255), 1, cv2.LINE_AA)
    middle = (grid // 2 - 1) * cell
    cv2.rectangle(image, (middle, middle), (middle + 2 * cell - 1, middle + 2 * cell - 1), (255, 255, 255), 1)
    share = centroids.centre_share(histogram)
    caption = f"{histogram['objects']} target centroids; {100 * share:.1f}% in the middle 4% of the frame"
    strip = np.full((24, image.shape[1], 3), 30, np.uint8)
    cv2.putText(strip, caption, (4, 16), cv2.FONT_HERSHEY_SIMPLEX, 0.4, (235, 235, 235), 1, cv2.LINE_AA)
    return np.vstack([strip, image])


def _html(output: Path, rows: list[tuple[dict, str]], with_centroids: bool = False) -> str:
    items = []
    for sample, name in rows:
        meta = sample["meta"]
        receptacles = ", ".join(sorted({r["category"] for r in meta.get("receptacles", [])})) or "none"
        items.append(
            f'<figure><img src="{html.escape(quote(name))}" loading="lazy"><figcaption><b>{html.escape(str(sample["category"]))}</b> '
            f"&middot; {html.escape(sample['key'])} &middot; {meta['split']} &middot; source "
            f"{html.escape(meta['source']['uri'])} &middot; receptacles: {html.escape(receptacles)}</figcaption></figure>"
        )
    return (
        "<!doctype html><meta charset='utf-8'><title>spfactory gallery</title>"
        "<style>body{font-family:sans-serif;background:#222;color:#ddd}figure{display:inline-block;margin:6px}"
        "figcaption{font-size:12px;max-width:520px}</style>"
        f"<h1>{html.escape(str(output))}</h1><p>Each row: the scene with the object | the model input (object removed) "
        "with the SP target in red | receptacle instances, upward-facing surfaces brighter | (render-sim) the "
        "category's valid surfaces: blue, green where its footprint fits, outlined yellow where a Stretch "
        "robot reaches.</p>"
        + (
            f'<p>Where the targets lie in the frame (all samples of the run, stats.json): <br><img src="{CENTROIDS_PNG}">'
            "</p>"
            if with_centroids
            else ""
        )
        + "\n".join(items)
    )
