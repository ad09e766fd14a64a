"""`spfactory audit`: how good is the real-image pipeline, measured where the truth is known.

Run a build recipe over sim renders exported with `spfactory export-coco`: every image shows
its SP target object (and maybe others), and the true scene without the target is in
`empty/`. The audit feeds each image through the recipe's stages one at a time and measures:

- detect:  precision / recall against every annotated object (IoU >= 0.5, same category);
- segment: IoU of each mask with its object's true mask, and how much of the object it covers
           (what the inpainter cannot remove if it is not covered);
- inpaint: PSNR and SSIM of the inpainted image against the true empty render, inside the
           hole and outside it (only for holes of an SP target: other objects are in both; the
           empty render lacks every SP target of the view, so the pixels of targets a sample
           did not remove count neither inside nor outside);
- verify:  how often the check is right: it should find the object on the original picture
           (reject) and not on the true empty render (pass); and how many inpainted outputs pass.
"""

from __future__ import annotations

import itertools
import json
from pathlib import Path

import cv2
import numpy as np
from skimage.metrics import structural_similarity

from spfactory.core.engine import Pipeline
from spfactory.core.masks import decode_rle
from spfactory.core.paths import inside
from spfactory.core.recipe import RecipeError
from spfactory.core.sample import Reject, Sample
from spfactory.show import overlay_target
from spfactory.vision.boxes import iou

MATCH_IOU = 0.5
EXAMPLE_STRIDE = 7  # examples from every 7th inpainted sample: neighbours are views of one object


def match(predicted: list[dict], truth: list[dict], min_iou: float = MATCH_IOU) -> list[tuple[int, int]]:
    """Greedy one-to-one matching, best score first: (predicted index, true index) pairs of the
    same category with box IoU >= min_iou."""
    pairs, taken = [], set()
    order = sorted(range(len(predicted)), key=lambda i: -(predicted[i].get("score") or 1.0))
    for i in order:
        candidates = [
            (iou(predicted[i]["bbox"], t["bbox"]), j)
            for j, t in enumerate(truth)
            if j not in taken and t["category"] == predicted[i]["category"]
        ]
        best = max(candidates, default=(0.0, -1))
        if best[0] >= min_iou:
            pairs.append((i, best[1]))
            taken.add(best[1])
    return pairs


def mask_scores(predicted: np.ndarray, true: np.ndarray) -> tuple[float, float]:
    """(IoU, share of the true mask covered by the predicted one)."""
    inter = np.logical_and(predicted, true).sum()
    union = np.logical_or(predicted, true).sum()
    return (inter / union if union else 1.0), (inter / true.sum() if true.sum() else 1.0)


def psnr(a: np.ndarray, b: np.ndarray, where: np.ndarray) -> float:
    """Peak signal-to-noise ratio (dB, 8-bit) over the pixels `where`; inf when identical."""
    if not where.any():
        return float("nan")
    mse = np.mean((a[where].astype(np.float64) - b[where]) ** 2)
    return float("inf") if mse == 0 else float(10 * np.log10(255.0**2 / mse))


def ssim(a: np.ndarray, b: np.ndarray, where: np.ndarray) -> float:
    """Mean structural similarity (scikit-image, 7x7 windows) over the pixels `where`."""
    if not where.any():
        return float("nan")
    _, ssim_map = structural_similarity(a, b, channel_axis=-1, data_range=255, full=True)
    return float(ssim_map.mean(-1)[where].mean())


class Audit:
    """Accumulates the measurements; `report()` summarises them."""

    def __init__(self):
        self.detect = {"true_positive": 0, "false_positive": 0, "false_negative": 0}
        self.masks: list[tuple[float, float]] = []
        self.fidelity: list[dict] = []
        self.verify = {"found_on_original": 0, "absent_on_empty": 0, "checked": 0, "outputs_passed": 0, "outputs": 0}
        self.examples: list[np.ndarray] = []
        self.errors: list[str] = []

    def detections(self, predicted: list[dict], truth: list[dict]) -> list[tuple[int, int]]:
        pairs = match(predicted, truth)
        self.detect["true_positive"] += len(pairs)
        self.detect["false_positive"] += len(predicted) - len(pairs)
        self.detect["false_negative"] += len(truth) - len(pairs)
        return pairs

    def report(self) -> dict:
        d = self.detect
        found = d["true_positive"] + d["false_positive"]
        present = d["true_positive"] + d["false_negative"]
        fid = self.fidelity
        v = self.verify

        def mean(key: str) -> float | None:
            values = [f[key] for f in fid if np.isfinite(f[key])]
            return round(float(np.mean(values)), 3) if values else None

        return {
            "errors": self.errors,
            "detect": {
                **d,
                "precision": _ratio(d["true_positive"], found),
                "recall": _ratio(d["true_positive"], present),
            },
            "segment": {
                "objects": len(self.masks),
                "mean_iou": round(float(np.mean([m[0] for m in self.masks])), 3) if self.masks else None,
                "mean_coverage": round(float(np.mean([m[1] for m in self.masks])), 3) if self.masks else None,
            },
            "inpaint": {
                "samples": len(fid),
                "psnr_inside": mean("psnr_inside"),
                "psnr_outside": mean("psnr_outside"),
                "ssim_inside": mean("ssim_inside"),
                "ssim_outside": mean("ssim_outside"),
            },
            "verify": {
                **v,
                "accuracy": _ratio(v["found_on_original"] + v["absent_on_empty"], 2 * v["checked"]),
                "pass_rate_on_outputs": _ratio(v["outputs_passed"], v["outputs"]),
            }
            if v["checked"] or v["outputs"]
            else None,
        }


def _points(scores: dict) -> str:
    return " / ".join("-" if scores[name] is None else f"{scores[name]:+.1f}" for name in SCORES)


def _ratio(a: int, b: int) -> float | None:
    return round(a / b, 3) if b else None


def _read_rgb(path: Path) -> np.ndarray:
    image = cv2.imread(str(path), cv2.IMREAD_COLOR)
    if image is None:
        raise FileNotFoundError(f"{path}: cannot read the true empty image (was the folder made by export-coco?)")
    return np.ascontiguousarray(image[..., ::-1])


def run_audit(
    recipe, report_dir: Path, limit: int | None = None, examples: int = 8, shortcut: dict | None = None
) -> dict:
    """Audit a build recipe whose source is a `coco` folder written by `spfactory export-coco`. With
    `shortcut` (the keyword arguments of `shortcut_audit`, {} for its defaults), also the shortcut gap,
    in `report_dir/shortcut/`."""
    if recipe.source.kind != "coco":
        raise RecipeError(
            f"{recipe.name}: audit needs a recipe whose source is `coco`, reading a folder made by `spfactory export-coco`"
        )
    annotations_path = Path(recipe.source.annotations)
    root = annotations_path.parent
    targets = _sp_targets(annotations_path)
    pipeline = Pipeline(recipe)
    for stage in pipeline.stages:
        stage.check()
    pipeline.setup()
    audit = Audit()
    seen = 0
    for task in pipeline.plan():
        for item in pipeline.source.read(task):
            if limit is not None and seen >= limit:
                break
            seen += 1
            try:
                _audit_image(pipeline, task, item, root, targets, audit, examples)
            except Exception as error:  # one bad image must not end the audit
                audit.errors.append(f"{item.meta['source']['uri']}: {type(error).__name__}: {error}")
    report = audit.report()
    report["images"] = seen
    report["recipe"] = recipe.name
    if shortcut is not None:
        table = shortcut_audit(recipe, report_dir / "shortcut", **shortcut)
        report["shortcut"] = {key: table[key] for key in ("gap", "deficit_on_empty", "goal")}
    _write_report(report_dir, report, audit.examples)
    return report


def _sp_targets(annotations_path: Path) -> dict[int, list[dict]]:
    """Image id -> the COCO annotations of its SP targets (export-coco marks them): the objects
    the true empty render lacks."""
    try:
        annotations = json.loads(annotations_path.read_text()).get("annotations", [])
    except (OSError, ValueError) as error:
        raise RecipeError(f"source.annotations: cannot read {annotations_path}: {error}") from None
    targets: dict[int, list[dict]] = {}
    for ann in annotations:
        if ann.get("spfactory_target"):
            targets.setdefault(ann["image_id"], []).append(ann)
    return targets


def _audit_image(
    pipeline: Pipeline, task, item: Sample, root: Path, targets: dict[int, list[dict]], audit: Audit, examples: int
) -> None:
    image_info = item.meta["extra"]["coco_image"]
    truth = item.meta["extra"]["ground_truth"]
    empty = None
    batch = [item]
    for stage in pipeline.stages:
        before = batch
        results = list(stage.process(batch, task))
        batch = [r for r in results if not isinstance(r, Reject)]
        if stage.name == "detect":
            audit.detections(batch[0].meta["objects"] if batch else [], truth)
        elif stage.name == "segment" and batch:
            objects = batch[0].meta["objects"]
            for i, j in match(objects, truth):
                if "mask" in truth[j]:
                    audit.masks.append(mask_scores(decode_rle(objects[i]["mask"]), decode_rle(truth[j]["mask"])))
        elif stage.name == "inpaint":
            # a COCO file may come from anyone: it names files in its folder only
            empty = _read_rgb(inside(root, image_info["empty_file_name"]))
            absent = targets.get(image_info["id"], [])
            target_boxes = [[x, y, x + w, y + h] for x, y, w, h in (a["bbox"] for a in absent)]
            target_pixels = np.zeros(empty.shape[:2], bool)
            for ann in absent:
                target_pixels |= decode_rle(ann["segmentation"])
            # with the SSIM window's margin: a window across such an object's edge sees it
            target_pixels = cv2.dilate(target_pixels.astype(np.uint8), np.ones((7, 7), np.uint8)) > 0
            for sample in batch:
                _inpaint_fidelity(sample, empty, target_boxes, target_pixels, audit, examples)
        elif stage.name == "verify":
            audit.verify["outputs"] += len(before)
            audit.verify["outputs_passed"] += len(batch)
            if empty is not None and before:
                _verify_accuracy(stage, task, before[0], empty, audit)
        if not batch:
            return


def _inpaint_fidelity(
    sample: Sample, empty: np.ndarray, target_boxes: list, target_pixels: np.ndarray, audit: Audit, examples: int
) -> None:
    removed = sample.meta["objects"]
    if not any(iou(o["bbox"], box) >= MATCH_IOU for o in removed for box in target_boxes):
        return  # a hole where another object was: that object is in the empty image too
    hole = np.zeros(empty.shape[:2], bool)
    for obj in removed:
        hole |= decode_rle(obj["mask"])
    outside = ~(hole | target_pixels)  # a target this sample left in place differs from the empty render
    painted = sample.files["jpg"]
    audit.fidelity.append(
        {
            "psnr_inside": psnr(painted, empty, hole),
            "psnr_outside": psnr(painted, empty, outside),
            "ssim_inside": ssim(painted, empty, hole),
            "ssim_outside": ssim(painted, empty, outside),
        }
    )
    if len(audit.examples) < examples and len(audit.fidelity) % EXAMPLE_STRIDE == 1:
        original = sample.files["orig.jpg"]
        difference = (np.abs(painted.astype(int) - empty) * 3).clip(0, 255).astype(np.uint8)
        audit.examples.append(np.concatenate([original, overlay_target(original, hole), painted, empty, difference], 1))


def _verify_accuracy(stage, task, sample: Sample, empty: np.ndarray, audit: Audit) -> None:
    """The verifier should find the object on the original picture and not on the true empty one."""
    on_original = Sample(
        sample.key, json.loads(json.dumps(sample.meta)), {**sample.files, "jpg": sample.files["orig.jpg"]}
    )
    on_empty = Sample(sample.key, json.loads(json.dumps(sample.meta)), {**sample.files, "jpg": empty})
    audit.verify["checked"] += 1
    audit.verify["found_on_original"] += isinstance(next(iter(stage.process([on_original], task))), Reject)
    audit.verify["absent_on_empty"] += not isinstance(next(iter(stage.process([on_empty], task))), Reject)


def _write_report(folder: Path, report: dict, examples: list[np.ndarray]) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "audit.json").write_text(json.dumps(report, indent=1) + "\n")
    rows = [
        (
            "detection precision / recall (IoU >= 0.5)",
            f"{report['detect']['precision']} / {report['detect']['recall']}",
        ),
        (
            "mask IoU / coverage of the object",
            f"{report['segment']['mean_iou']} / {report['segment']['mean_coverage']}",
        ),
        (
            "inpainting PSNR inside / outside the hole (dB)",
            f"{report['inpaint']['psnr_inside']} / {report['inpaint']['psnr_outside']}",
        ),
        (
            "inpainting SSIM inside / outside the hole",
            f"{report['inpaint']['ssim_inside']} / {report['inpaint']['ssim_outside']}",
        ),
    ]
    if report["verify"]:
        rows.append(("verification accuracy (original: found, empty: not found)", str(report["verify"]["accuracy"])))
        rows.append(("inpainted outputs passing verification", str(report["verify"]["pass_rate_on_outputs"])))
    if "shortcut" in report:
        short = report["shortcut"]
        rows.append(
            (
                "shortcut gap: inpainting-trained probe, inpainted minus true empty inputs (TrP / RSP / RSR / IoU, points)",
                _points(short["gap"]["all"]),
            )
        )
        rows.append(
            (
                "that probe behind the true-empty-trained one on true empty inputs (points)",
                _points(short["deficit_on_empty"]),
            )
        )
        rows.append(
            (f"within {short['goal']['points']:g} points on TrP and RSP", "yes" if short["goal"]["met"] else "no")
        )
    table = "\n".join(f"| {name} | {value} |" for name, value in rows)
    text = (
        f"# Audit of `{report['recipe']}` on {report['images']} images\n\n| measure | value |\n|---|---|\n{table}\n\n"
        "Inpainting is compared with the true empty render; `examples.png` rows: original | hole | "
        "inpainted | true empty | difference x3.\n"
    )
    if "shortcut" in report:
        text += "The shortcut gap's 2 x 2 table, per view kind: `shortcut/shortcut.md`; pictures: `shortcut/shortcut.png`.\n"
    (folder / "audit.md").write_text(text)
    if examples:
        cv2.imwrite(str(folder / "examples.png"), np.concatenate(examples, 0)[..., ::-1])


# --------------------------------------------------------------------------- the shortcut audit
#
# Does a model trained on inpainted pictures learn where objects belong, or where the fill is? On
# sim renders both inputs exist: the true empty render and the with-object render put through the
# build recipe's inpainting. `inpainted_twin` writes the second as a run with the sim run's keys and
# labels (only `<key>.jpg` differs); a probe model is trained on each input kind with everything else
# equal and each is evaluated on both (`spfactory eval`); `shortcut_table` reads the four reports.

TWIN_SEED_NAME = "inpainted-twin"


def inpainted_twin(sim_run: str | Path, recipe, output: str | Path, limit: int | None = None) -> dict:
    """Write `output` as a copy of the sim run whose input image `<key>.jpg` is the with-object render
    (`orig.jpg`) with every SP target removed by the recipe's inpaint stage (the holes are the true
    masks, dilated by the recipe's segment `dilation`: what the ground-truth detect and segment give;
    the other objects in view are in the sample's objects too, as detect finds them, so decoys keep
    off them). A view with no target in view is copied as it is (nothing to remove). Returns the
    summary also written to `output/twin.json`."""
    import webdataset as wds

    from spfactory.core.components import Task
    from spfactory.core.shards import encode_file, sha256_of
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
    counts = {"inpainted": 0, "copied": 0, "failed": 0, "decoys": 0}
    failures: list[str] = []
    shards = []
    for entry, path in zip(manifest["shards"], shard_paths(sim_run)):
        if limit is not None and counts["inpainted"] + counts["copied"] >= limit:
            break
        target = output / entry["path"]
        tmp = target.with_suffix(".tar.tmp")
        task = Task(TWIN_SEED_NAME, entry["split"], [], seed=recipe.seed)
        written = 0
        with wds.TarWriter(str(tmp)) as writer:
            for raw in wds.WebDataset(path, shardshuffle=False, empty_check=False):
                if limit is not None and counts["inpainted"] + counts["copied"] >= limit:
                    break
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
        shards.append({**entry, "samples": written, "bytes": target.stat().st_size, "sha256": sha256_of(target)})
    summary = {"sim_run": str(sim_run), "recipe": recipe.name, "dilation": dilation, **counts, "failures": failures}
    manifest.update(shards=shards, inpainted_twin=summary)
    (output / "manifest.json").write_text(json.dumps(manifest, indent=1) + "\n")
    (output / "twin.json").write_text(json.dumps(summary, indent=1) + "\n")
    return summary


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
