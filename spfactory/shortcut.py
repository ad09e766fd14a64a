"""The shortcut audit (`spfactory audit --shortcut`).

Does a model trained on inpainted pictures learn where objects belong, or where the fill is? On
sim renders both inputs exist: the true empty render and the with-object render put through the
build recipe's inpainting. `inpainted_twin` writes the second as a run with the sim run's keys and
labels (only `<key>.jpg` differs); a probe model is trained on each input kind with everything else
equal and each is evaluated on both (`spfactory eval`); `shortcut_table` reads the four reports."""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import cv2
import numpy as np

from spfactory.core.engine import Pipeline
from spfactory.core.masks import decode_rle
from spfactory.core.recipe import RecipeError, recipe_hash
from spfactory.core.sample import Reject, Sample

TWIN_SEED_NAME = "inpainted-twin"
TWIN_COUNTS = ("inpainted", "copied", "failed", "decoys")  # per shard and in the summary


def inpainted_twin(sim_run: str | Path, recipe, output: str | Path) -> dict:
    """Write `output` as a copy of the sim run whose input image `<key>.jpg` is the with-object render
    (`orig.jpg`) with every SP target removed by the recipe's inpaint stage (the holes are the true
    masks, dilated by the recipe's segment `dilation`: what the ground-truth detect and segment give;
    the other objects in view are in the sample's objects too, as detect finds them, so decoys keep
    off them). A view with no target in view is copied as it is (nothing to remove). Each finished
    shard gets a marker, so a rerun of the same recipe after an interruption redoes only the shards
    without an intact one. Returns the summary also written to `output/twin.json`."""
    from spfactory.core.output import STATE_DIR, intact, write_json_atomic
    from spfactory.data import shard_paths

    sim_run, output = Path(sim_run), Path(output)
    stages = {stage.name: stage for stage in Pipeline(recipe).stages}
    if "inpaint" not in stages:
        raise RecipeError(f"{recipe.name}: the shortcut audit needs a recipe with an inpaint stage")
    inpaint = stages["inpaint"]
    dilation = stages["segment"].params.dilation if "segment" in stages else 0
    inpaint.check()
    inpaint.setup()
    manifest = json.loads((sim_run / "manifest.json").read_text())
    (output / "shards").mkdir(parents=True, exist_ok=True)
    counts = dict.fromkeys(TWIN_COUNTS, 0)
    failures: list[str] = []
    shards = []
    made_by = recipe_hash(recipe)  # a marker of another recipe's twin does not count
    for entry, path in zip(manifest["shards"], shard_paths(sim_run)):
        marker = output / STATE_DIR / f"twin-{Path(entry['path']).name}.json"
        done = json.loads(marker.read_text()) if marker.exists() else None  # written atomically: whole or absent
        if not (done and done.get("recipe_hash") == made_by and intact(output / entry["path"], done["shard"]["bytes"])):
            done = {"recipe_hash": made_by, **_twin_shard(path, entry, output, recipe, inpaint, dilation)}
            write_json_atomic(marker, done)
        shards.append(done["shard"])
        counts = {name: counts[name] + done["counts"][name] for name in TWIN_COUNTS}
        failures += done["failures"]
    summary = {"sim_run": str(sim_run), "recipe": recipe.name, "dilation": dilation, **counts, "failures": failures}
    manifest.update(shards=shards, inpainted_twin=summary)
    (output / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    (output / "twin.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


def _twin_shard(path: str, entry: dict, output: Path, recipe, inpaint, dilation: int) -> dict:
    """One shard of the twin, written whole (through a .tmp) before its record is returned."""
    import webdataset as wds

    from spfactory.core.components import Task
    from spfactory.core.shards import encode_file, sha256_of

    target = output / entry["path"]
    tmp = target.with_suffix(".tar.tmp")
    task = Task(TWIN_SEED_NAME, entry["split"], [], seed=recipe.seed)
    counts = dict.fromkeys(TWIN_COUNTS, 0)
    failures, written = [], 0
    with wds.TarWriter(str(tmp)) as writer:
        for raw in wds.WebDataset(path, shardshuffle=False, empty_check=False):
            meta = json.loads(raw["json"])
            files = {ext: value for ext, value in raw.items() if not ext.startswith("__")}
            if meta["objects"]:
                result = _twin_image(meta, raw["orig.jpg"], inpaint, dilation, task)
                if isinstance(result, Reject):
                    counts["failed"] += 1
                    failures.append(f"{meta['key']}: {result.reason}")
                    continue
                image, record = result
                meta.setdefault("extra", {})["inpainted"] = {"recipe": recipe.name, **record}
                files["jpg"], files["json"] = encode_file("jpg", image), encode_file("json", meta)
                counts["inpainted"] += 1
                counts["decoys"] += len(record.get("decoys", []))
            else:
                counts["copied"] += 1
            writer.write({"__key__": raw["__key__"], **files})
            written += 1
    tmp.replace(target)
    shard = {**entry, "samples": written, "bytes": target.stat().st_size, "sha256": sha256_of(target)}
    return {"shard": shard, "counts": counts, "failures": failures}


def _twin_image(meta: dict, orig_jpg: bytes, inpaint, dilation: int, task) -> tuple[np.ndarray, dict] | Reject:
    """The with-object render with all of the view's targets removed as one hole (one fill: every
    instance of the category is hidden in the true empty view)."""
    from spfactory.core.masks import encode_rle, mask_bbox
    from spfactory.photos.segment import dilate

    image = cv2.imdecode(np.frombuffer(orig_jpg, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].copy()
    holes = [(meta["category"], np.logical_or.reduce([decode_rle(o["mask"]) for o in meta["objects"]]))]
    holes += [(o["category"], decode_rle(o["mask"])) for o in meta.get("extra", {}).get("other_objects", [])]
    objects = []
    for category, hole in holes:
        grown = dilate(hole, dilation)
        objects.append({"category": category, "bbox": mask_bbox(grown), "mask": encode_rle(grown)})
    sample = Sample(meta["key"], {**meta, "objects": objects}, {"orig.jpg": image})
    first = next(iter(inpaint.process([sample], task)))  # the removal of object 0: the targets
    if isinstance(first, Reject):
        return first
    extra = first.meta["extra"]
    record = {key: extra[key] for key in ("inpaint_backend", "inpaint_choice", "decoys") if key in extra}
    return first.files["jpg"], record


VIEW_KINDS = ("polar", "frontier, object in view", "frontier, object out of view")
SCORES = ("trp", "rsp", "rsr", "iou")


def shortcut_gap(on_inpainted: dict, on_empty: dict) -> dict:
    """Per score, how many points better the model does on inpainted inputs than on true empty ones
    (`on_*`: score name -> percent, None where undefined)."""
    return {
        name: None
        if on_inpainted.get(name) is None or on_empty.get(name) is None
        else round(on_inpainted[name] - on_empty[name], 1)
        for name in SCORES
    }


def _row(report: dict, label: str, view: str | None = None) -> dict:
    for method in report["methods"]:
        if method["label"] == label or method["method"] == label:
            return method if view is None else method["views"].get(view, {})
    raise ValueError(f"{report['name']}: no method {label!r} in the report")


def shortcut_table(reports: dict[tuple[str, str], dict], model: str = "clip_unet", goal: float = 5.0) -> dict:
    """The 2 x 2: `reports[(trained on, tested on)]` is a `spfactory eval` report.json, both kinds
    `empty` and `inpainted`. Returns the cells (all views and per view kind), the shortcut gap of the
    inpainting-trained model and the mitigation check (within `goal` points of the true-empty-trained
    model on true empty inputs, TrP and RSP)."""
    cells = {}
    for (trained, tested), report in sorted(reports.items()):
        cells[f"{trained}/{tested}"] = {
            "all": {name: _row(report, model).get(name) for name in SCORES},
            **{view: {name: _row(report, model, view).get(name) for name in SCORES} for view in VIEW_KINDS},
        }
    gap = {
        view: shortcut_gap(cells["inpainted/inpainted"][view], cells["inpainted/empty"][view])
        for view in ("all", *VIEW_KINDS)
    }
    deficit = shortcut_gap(cells["empty/empty"]["all"], cells["inpainted/empty"]["all"])
    return {
        "cells": cells,
        "gap": gap,
        "deficit_on_empty": deficit,
        "goal": {
            "points": goal,
            "met": all(deficit[name] is not None and deficit[name] <= goal for name in ("trp", "rsp")),
        },
        "samples": {key: reports[tuple(key.split("/"))]["samples"] for key in cells},
    }


def shortcut_markdown(table: dict, references: dict | None = None) -> str:
    """The 2 x 2 table, the gap and the check, as Markdown; `references` (a report.json) adds its
    rows of the trivial methods (the input-blind ones: the same on both inputs)."""

    def cell(scores: dict) -> str:
        return " / ".join("-" if scores.get(n) is None else f"{scores[n]:.1f}" for n in SCORES)

    lines = [
        "| trained on / tested on | all views | " + " | ".join(VIEW_KINDS) + " |",
        "|---" * (2 + len(VIEW_KINDS)) + "|",
    ]
    for key, views in table["cells"].items():
        lines.append(
            f"| {key.replace('/', ' / ')} | " + " | ".join(cell(views[v]) for v in ("all", *VIEW_KINDS)) + " |"
        )
    if references:
        for method in references["methods"]:
            if method["method"] in ("target", "centre", "empty", "full", "surfaces"):
                views = [method] + [method["views"].get(v, {}) for v in VIEW_KINDS]
                lines.append(f"| {method['label']} (either input) | " + " | ".join(cell(v) for v in views) + " |")
    gap = table["gap"]
    lines += [
        "",
        "Cells: TrP / RSP / RSR / IoU, percent.",
        "",
        "**Shortcut gap** (the inpainting-trained model, inpainted minus true empty inputs, points): "
        + "; ".join(f"{view}: {cell(gap[view])}" for view in gap),
        "",
        f"Inpainting-trained vs true-empty-trained model on true empty inputs (points behind): "
        f"{cell(table['deficit_on_empty'])}; goal: within {table['goal']['points']:g} on TrP and RSP: "
        + ("**met**" if table["goal"]["met"] else "**not met**"),
    ]
    return "\n".join(lines) + "\n"


PICTURE_STRIDE = 53  # every 53rd held-out view with the object in view: neighbours are views of one object
PICTURE_COLUMNS = (
    "true empty + target",
    "inpainted",
    "empty-trained on empty",
    "empty-trained on inpainted",
    "inpaint-trained on empty",
    "inpaint-trained on inpainted",
    "|inpainted - empty| x4 under that mask",
)


def shortcut_pictures(
    empty_run: str | Path, twin_run: str | Path, models: dict[str, str | Path], path: Path, count: int = 6
) -> None:
    """Held-out views with the object in view, one per row: both inputs, each model's mask (cyan) on
    each input, and the difference of the inputs where the inpainting-trained model predicts on the
    inpainted one (what it may be reading). `models`: {"empty": folder, "inpainted": folder}."""
    from spfactory.data import SPDataset
    from spfactory.data.targets import target_of
    from spfactory.eval.methods import ClipUNet, ClipUNetParams
    from spfactory.eval.report import PREDICTION_COLOUR, TARGET_COLOUR, overlay

    pairs = zip(SPDataset(empty_run, "val", rank=0, world_size=1), SPDataset(twin_run, "val", rank=0, world_size=1))
    in_view = (pair for pair in pairs if pair[0]["objects"])
    chosen = list(itertools.islice(in_view, 0, PICTURE_STRIDE * count, PICTURE_STRIDE))
    methods = {kind: ClipUNet(ClipUNetParams(checkpoint=str(folder))) for kind, folder in models.items()}
    masks = {
        (kind, tested): methods[kind].predict([pair[i] for pair in chosen])
        for kind in ("empty", "inpainted")
        for i, tested in enumerate(("empty", "inpainted"))
    }
    rows = []
    for n, (empty, twin) in enumerate(chosen):
        reading = masks[("inpainted", "inpainted")][n]
        difference = (np.abs(twin["image"].astype(int) - empty["image"]) * 4).clip(0, 255).astype(np.uint8)
        difference[~reading] //= 4
        tiles = [overlay(empty["image"], target_of(empty, "object"), TARGET_COLOUR), twin["image"]]
        tiles += [
            overlay(sample["image"], masks[(kind, tested)][n], PREDICTION_COLOUR)
            for kind in ("empty", "inpainted")
            for tested, sample in (("empty", empty), ("inpainted", twin))
        ]
        tiles.append(
            overlay(
                difference,
                reading & ~cv2.erode(reading.astype(np.uint8), np.ones((3, 3))).astype(bool),
                PREDICTION_COLOUR,
            )
        )
        rows.append(np.hstack([np.pad(t, ((0, 2), (0, 2), (0, 0))) for t in tiles]))
    width = rows[0].shape[1] // len(PICTURE_COLUMNS)
    header = np.full((34, rows[0].shape[1], 3), 30, np.uint8)
    for i, text in enumerate(PICTURE_COLUMNS):
        for line, words in enumerate(_two_lines(text)):
            cv2.putText(
                header,
                words,
                (i * width + 3, 13 + 14 * line),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.36,
                (235, 235, 235),
                1,
                cv2.LINE_AA,
            )
    path.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(path), np.vstack([header, *rows])[..., ::-1])


def _two_lines(text: str) -> list[str]:
    words = text.split()
    half = (len(words) + 1) // 2
    return [" ".join(words[:half]), " ".join(words[half:])]


def shortcut_audit(
    recipe,
    folder: str | Path,
    train_recipe: str | Path = "recipes/train-shortcut.yaml",
    eval_recipe: str | Path = "recipes/eval-shortcut.yaml",
) -> dict:
    """The whole experiment for one build recipe, in `folder`: the inpainted twin (`inpainted/`) of the
    sim run the train recipe reads (`data.path`: true empty inputs), a probe trained on it
    (`train-inpainted/`) beside the true-empty probe (the train recipe's own output: trained once and
    reused by every build recipe audited), both evaluated on both inputs (`eval/<trained>-on-<tested>/`),
    `shortcut.md`, `shortcut.json` and `shortcut.png`."""
    import subprocess
    import sys

    from spfactory.eval.recipe import load_eval_recipe
    from spfactory.eval.report import evaluate
    from spfactory.train.recipe import load_train_recipe

    train = load_train_recipe(train_recipe)
    if not isinstance(train.data.path, str):
        raise RecipeError(f"{train_recipe}: the shortcut audit needs one sim run as data.path, not a list")
    sim_run, empty_probe = Path(train.data.path), Path(train.output)
    folder = Path(folder)
    twin = folder / "inpainted"
    if not (twin / "twin.json").exists():
        inpainted_twin(sim_run, recipe, twin)
    probes = {"empty": (empty_probe, sim_run), "inpainted": (folder / "train-inpainted", twin)}
    # side by side, one torch thread each: on a few shared cores far faster than one after the other
    runs = [
        subprocess.Popen(
            [
                sys.executable,
                "-m",
                "spfactory",
                "train",
                str(train_recipe),
                "--set",
                f"data.path={data}",
                "--set",
                f"output={out}",
            ],
            stdout=subprocess.DEVNULL,
        )
        for out, data in probes.values()
    ]
    if any(run.wait() for run in runs):
        raise RuntimeError(f"training a probe of {train_recipe} failed (its error is above)")
    reports = {}
    inputs = {"empty": sim_run, "inpainted": twin}
    for trained, (out, _) in probes.items():
        for tested, data in inputs.items():
            overrides = [
                f"data.path={data}",
                f"methods.0.checkpoint={out / 'model'}",
                f"output={folder / 'eval' / f'{trained}-on-{tested}'}",
            ]
            # the input-blind baselines score the same on every input: once is enough
            only = None if (trained, tested) == ("empty", "empty") else ["clip_unet"]
            reports[(trained, tested)] = evaluate(
                load_eval_recipe(eval_recipe, overrides, methods=only), progress=False
            )
    table = shortcut_table(reports)
    table["recipe"] = recipe.name
    (folder / "shortcut.json").write_text(json.dumps(table, indent=1) + "\n")
    text = f"# Shortcut audit of `{recipe.name}`\n\n" + shortcut_markdown(table, reports[("empty", "empty")])
    (folder / "shortcut.md").write_text(text)
    shortcut_pictures(
        sim_run, twin, {kind: out / "model" for kind, (out, _) in probes.items()}, folder / "shortcut.png"
    )
    return table
