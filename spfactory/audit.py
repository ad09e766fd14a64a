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
from spfactory.shortcut import SCORES, shortcut_audit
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
