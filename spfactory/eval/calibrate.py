"""`spfactory calibrate`: choose a CLIP-UNet's threshold per category on calibration samples.

The model's probabilities are not on one scale for every category (a confident cushion is not a
confident vase), so one threshold for all is a compromise. Calibration runs the model once over
samples kept apart from the ones you report (other homes than the eval's), scores its mask at
each threshold of a grid with the eval's own metrics, and keeps, per category, the threshold with
the best mean of one metric (ties: the one nearest `model.threshold`). A category with too few
samples keeps `model.threshold`.

    <output>/thresholds.json   what an eval's `thresholds:` reads: the checkpoint, surfaces_only,
                               the thresholds, and every category's value at every threshold
    <output>/report.md         the same as tables; the all-category rows are on the calibration
                               samples themselves, so they flatter the choice: score it elsewhere

An eval uses them with `{method: clip_unet, checkpoint: ..., thresholds: <output>/thresholds.json}`."""

from __future__ import annotations

import json
from collections import defaultdict
from pathlib import Path

import numpy as np
from pydantic import Field, field_validator, model_validator

from spfactory.core.recipe import Params, read_recipe_yaml, validate_model
from spfactory.eval.methods import ClipUNet, ClipUNetParams, EvalError, Threshold
from spfactory.eval.metrics import report_metrics
from spfactory.eval.recipe import DataConfig, MetricsConfig
from spfactory.eval.report import Scores, groups_of, percent_cell, progress_bar, sample_batches, score_sample

THRESHOLDS_FILE = "thresholds.json"


class CalibrationConfig(Params):
    maximise: str = Field("trp", description="the metric whose per-category mean is maximised: trp, rsp, rsr, iou, ...")
    grid: list[Threshold] = Field(
        [0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 0.98], min_length=1, description="the thresholds to try"
    )
    min_samples: int = Field(
        30, ge=1, description="a category with fewer samples (where the metric is defined) keeps model.threshold"
    )

    @field_validator("maximise")
    @classmethod
    def _a_metric(cls, value: str) -> str:
        names = [metric.name for metric in report_metrics()]
        if value not in names:
            raise ValueError(f"no metric {value!r}; the metrics: {', '.join(names)}")
        return value


class CalibrateRecipe(Params):
    """A calibration recipe (docs/train-eval.md: Per-category thresholds)."""

    name: str = Field(description="recipe name, in the report")
    description: str = ""
    output: str = Field(description="folder for thresholds.json and report.md")
    cpu_threads: int | None = Field(None, ge=1, description="torch threads on a CPU (null: one per core)")
    data: DataConfig = Field(description="the calibration samples: not the ones you report (other homes)")
    metrics: MetricsConfig = MetricsConfig()
    model: ClipUNetParams = Field(description="the CLIP-UNet to calibrate; its `threshold` is the fallback")
    calibrate: CalibrationConfig = CalibrationConfig()

    @model_validator(mode="after")
    def _not_calibrated_already(self):
        if self.model.thresholds is not None:
            raise ValueError("model.thresholds: calibration chooses them; leave it out")
        return self


def load_calibrate_recipe(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> CalibrateRecipe:
    return validate_model(CalibrateRecipe, read_recipe_yaml(path, overrides), str(path))


def choose(means: dict[float, float], samples: int, default: float, min_samples: int) -> float:
    """The threshold with the best mean (ties: the one nearest the default); the default when the
    category has fewer than `min_samples` samples."""
    if samples < min_samples or not means:
        return default
    return max(means, key=lambda t: (means[t], -abs(t - default)))


def calibrate(recipe: CalibrateRecipe, progress: bool = True) -> dict:
    """Score the model at every threshold of the grid, choose each category's; write the files; return thresholds.json's content."""
    if recipe.cpu_threads:
        import torch

        torch.set_num_threads(recipe.cpu_threads)
    method = ClipUNet(recipe.model)
    default, metric = recipe.model.threshold, recipe.calibrate.maximise
    grid = sorted({*recipe.calibrate.grid, default})  # the fallback is always scored, for the comparison
    # category -> threshold -> each sample's (metric values, its groups for the report's breakdowns)
    rows: dict[str, dict[float, list[tuple[dict, dict]]]] = defaultdict(lambda: defaultdict(list))
    skipped: list[tuple[str, str]] = []
    bar = progress_bar("calibrate") if progress else None
    for batch in sample_batches(recipe.data, skipped):
        logits = method.logits([s["image"] for s in batch], [s["category"] for s in batch])
        for sample, logit in zip(batch, logits):
            groups, by_threshold = groups_of(sample), rows[sample["category"]]
            for threshold in grid:
                row = score_sample(method.mask(logit, sample, threshold), sample, recipe.metrics)
                by_threshold[threshold].append((row, groups))
        if bar is not None:
            bar.update(len(batch))
    if bar is not None:
        bar.close()
    table, chosen = {}, {}
    for category, by_threshold in sorted(rows.items()):
        values = {t: [row[metric] for row, _ in pairs if row[metric] is not None] for t, pairs in by_threshold.items()}
        counted = len(values[default])
        means = {t: float(np.mean(v)) for t, v in values.items() if v}
        chosen[category] = choose(means, counted, default, recipe.calibrate.min_samples)
        table[category] = {"samples": counted, "values": {str(t): round(100 * m, 2) for t, m in means.items()}}
    summaries = {str(t): _summary(rows, dict.fromkeys(rows, t)) for t in grid}
    summaries["chosen"] = _summary(rows, chosen)
    result = {
        "name": recipe.name,
        "output": recipe.output,
        "checkpoint": recipe.model.checkpoint,
        "surfaces_only": recipe.model.surfaces_only,
        "default": default,
        "maximise": metric,
        "min_samples": recipe.calibrate.min_samples,
        "data": recipe.data.model_dump(mode="json"),
        "metrics": recipe.metrics.model_dump(mode="json"),
        "skipped": len(skipped),
        "thresholds": chosen,
        "categories": table,
        "all_categories": summaries,
    }
    folder = Path(recipe.output)
    folder.mkdir(parents=True, exist_ok=True)
    (folder / THRESHOLDS_FILE).write_text(json.dumps(result, indent=1) + "\n")
    (folder / "report.md").write_text(markdown(result))
    return result


def _summary(rows: dict, thresholds: dict[str, float]) -> dict:
    """Every metric over all categories' samples, each category at its threshold."""
    scores = Scores()
    for category, by_threshold in rows.items():
        for row, groups in by_threshold[thresholds[category]]:
            scores.add(row, groups)
    return scores.summary()


def read_thresholds(path: str, params: ClipUNetParams) -> dict[str, float]:
    """The per-category thresholds of a thresholds.json, checked against the method that uses them."""
    file = Path(path)
    write = "write it with `spfactory calibrate RECIPE` (e.g. recipes/calibrate-sim-ft-128.yaml)"
    if not file.is_file():
        raise EvalError(f"thresholds: no file {path}; {write}, or give {{category: threshold}}")
    try:
        content = json.loads(file.read_text())
        thresholds, checkpoint, surfaces_only = content["thresholds"], content["checkpoint"], content["surfaces_only"]
    except (ValueError, KeyError, TypeError):
        raise EvalError(f"thresholds: {path} is not a thresholds.json of `spfactory calibrate`; {write}") from None
    if Path(checkpoint).resolve() != Path(params.checkpoint).resolve():
        raise EvalError(
            f"thresholds: {path} was calibrated for {checkpoint}, not {params.checkpoint}: a model's "
            f"thresholds do not fit another's; calibrate this checkpoint (with `spfactory calibrate RECIPE`)"
        )
    if surfaces_only != params.surfaces_only:
        raise EvalError(
            f"thresholds: {path} was calibrated with surfaces_only: {str(surfaces_only).lower()}; "
            f"set the same here, or calibrate again with surfaces_only: {str(params.surfaces_only).lower()}"
        )
    return {str(category): float(value) for category, value in thresholds.items()}


# --- report.md ------------------------------------------------------------------------------------


def markdown(result: dict) -> str:
    metric = next(m.header for m in report_metrics() if m.name == result["maximise"])
    grid = sorted({float(t) for row in result["categories"].values() for t in row["values"]})
    data = result["data"]
    lines = [
        f"# {result['name']}",
        "",
        f"Per-category thresholds of `{result['checkpoint']}`"
        f"{' on upward surfaces' if result['surfaces_only'] else ''}, chosen for the best mean {metric} on "
        f"`{data['path']}` (split {data['split']}); {result['skipped']} samples skipped. A category with fewer "
        f"than {result['min_samples']} samples keeps {result['default']}. Use them in an eval: "
        f"`thresholds: {Path(result['output']) / THRESHOLDS_FILE}` beside `checkpoint:`.",
        "",
        f"## {metric} per category and threshold (bold: chosen)",
        "",
        "| Category | Samples | " + " | ".join(f"{t:g}" for t in grid) + " |",
        "|---|---|" + "---|" * len(grid),
    ]
    for category, row in result["categories"].items():
        cells = []
        for t in grid:
            value = row["values"].get(str(t))
            cell = percent_cell(value)
            cells.append(f"**{cell}**" if t == result["thresholds"][category] else cell)
        lines.append(f"| {category} | {row['samples']} | " + " | ".join(cells) + " |")
    edge = [c for c, t in result["thresholds"].items() if t in (grid[0], grid[-1]) and t != result["default"]]
    if edge:  # the best may lie beyond the grid
        lines += ["", f"Chosen at the end of the grid: {', '.join(edge)}; a wider `calibrate.grid` may do better."]
    headers = [m.header for m in report_metrics()]
    names = [m.name for m in report_metrics()]
    lines += [
        "",
        "## All categories (on these samples: the chosen row is fitted to them; score it on other homes)",
        "",
        "| Thresholds | " + " | ".join(headers) + " |",
        "|---|" + "---|" * len(headers),
    ]
    for key, summary in result["all_categories"].items():
        label = "chosen per category" if key == "chosen" else key
        lines.append(f"| {label} | " + " | ".join(percent_cell(summary.get(name)) for name in names) + " |")
    return "\n".join(lines) + "\n"
