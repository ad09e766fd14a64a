"""`spfactory eval`: score every method on the same samples; report.md, report.json, examples.png,
category_swap.png.

Per sample (see spfactory/eval/metrics.py for the definitions), against the SP target
`target_of(sample, "object")` (the removed objects' mask; on a frame that shows none of them,
every valid surface in view):
- TrP: semantic precision of the predicted mask A against the target;
- RSP, RSR: semantic precision / recall of A restricted to upward-facing surfaces against
  T = the instance map of the receptacles valid for the category (metrics.receptacles: appendix
  Table 5), restricted to upward-facing surfaces. Only for categories with valid receptacles
  (not trash cans: Table 5 lists none, the floor is not counted, appendix B.1) and samples
  with receptacle labels; RSR only where T has a receptacle (N > 0);
- IoU, Dice, pixel precision and recall of A against the target.
Each column is the mean over the samples where it is defined, in percent.

Every report starts with the ground-truth row (method `target`: the target as the prediction),
the metrics' self-check: it must score TrP 100. The category swap asks every method for each
category on the same images and measures how much its mask changes between categories that
belong on different receptacles (a method that ignores the category does not change at all)."""

from __future__ import annotations

import json
import sys
import time
from collections import defaultdict
from collections.abc import Iterator
from itertools import combinations
from pathlib import Path

import cv2
import numpy as np
from pydantic import TypeAdapter

from spfactory.core import registry
from spfactory.data import SPDataset
from spfactory.data.targets import target_of
from spfactory.eval.compare import paired_differences, reference_label, scene_of
from spfactory.eval.methods import GROUND_TRUTH, EvalError
from spfactory.eval.metrics import Scoring, mask_change, report_metrics
from spfactory.eval.predictions import PredictionWriter
from spfactory.eval.priors import valid_receptacles
from spfactory.eval.recipe import DataConfig, EvalRecipe, MethodEntry, MetricsConfig
from spfactory.sim.catalog import OBJECT_CATEGORIES
from spfactory.train.data import Samples, Skipped

BATCH = 32
PREDICTION_COLOUR = np.array([40, 220, 255])  # cyan
TARGET_COLOUR = np.array([255, 40, 40])  # red, as in spfactory show
TILE_HEIGHT = 150
LABEL_WIDTH = 130  # category_swap.png: the method names' column
SELF_CHECK_TRP = 99.9  # the ground truth as prediction must score at least this TrP
SWAP_PICTURES = 3  # samples drawn in category_swap.png


def score_sample(prediction: np.ndarray, sample: dict, metrics: MetricsConfig) -> dict[str, float | None]:
    """Every metric's value for one sample (None where it is not defined)."""
    scoring = Scoring(prediction, sample, metrics)
    return {metric.name: metric.score(scoring) for metric in report_metrics()}


GROUPS = ("categories", "views")
# the headline table's columns, in this order (other kinds of view follow, sorted)
VIEWS = ("polar", "frontier, object in view", "frontier, object out of view")


def groups_of(sample: dict) -> dict[str, str]:
    """What the report breaks the scores down by: the category, and the kind of view: the
    simulator's viewpoint sampler (polar views look at the object, frontier views are an exploring
    robot's, with the object in view or not), ", object out of view" when the objects' own mask is
    empty (whatever the target falls back to)."""
    viewpoint = (sample.get("meta") or {}).get("source", {}).get("viewpoint") or {}
    view = str(viewpoint.get("sampler", "unknown"))
    if not sample["target"].any():
        view += ", object out of view"
    elif view == "frontier":
        view += ", object in view"
    return {"categories": sample["category"], "views": view}


class Scores:
    """Per-method values over samples, overall and per group (category, kind of view)."""

    def __init__(self):
        self.values: dict[str, list[float]] = defaultdict(list)
        self.grouped = {group: defaultdict(lambda: defaultdict(list)) for group in GROUPS}

    def add(self, row: dict, groups: dict[str, str]) -> None:
        for column, value in row.items():
            if value is not None:
                self.values[column].append(value)
                for group, name in groups.items():
                    self.grouped[group][name][column].append(value)

    @staticmethod
    def _summary(values: dict[str, list[float]]) -> dict:
        columns = [metric.name for metric in report_metrics()]
        return {
            column: round(100 * float(np.mean(values[column])), 2) if values.get(column) else None for column in columns
        } | {f"n_{column}": len(values.get(column, [])) for column in columns}

    def summary(self) -> dict:
        return {
            **self._summary(self.values),
            **{group: {k: self._summary(v) for k, v in sorted(self.grouped[group].items())} for group in GROUPS},
        }


class ExamplePicker:
    """Deterministic qualitative examples: the first sample of each category, then every
    `stride`-th sample, until `count`."""

    def __init__(self, count: int, stride: int):
        self.count, self.stride = count, stride
        self.categories: set[str] = set()
        self.seen = 0
        self.picked: list[dict] = []

    def offer(self, sample: dict) -> bool:
        self.seen += 1
        if len(self.picked) >= self.count:
            return False
        category = sample["category"]
        new_category = category not in self.categories
        # stride picks skip the category just picked: neighbouring samples are views of one object
        other = not self.picked or self.picked[-1]["sample"]["category"] != category
        if new_category or (self.seen % self.stride == 0 and other):
            self.categories.add(category)
            self.picked.append({"sample": sample, "predictions": {}})
            return True
        return False


# --- category swap ----------------------------------------------------------------------------


def swap_categories(seen: set[str]) -> list[str]:
    """The categories the swap asks for: those of the evaluated samples (what a model trained on
    such data knows) that have a row in the receptacle table, in the catalog's order."""
    return [category for category in OBJECT_CATEGORIES if category in seen]


def swap_pairs(categories: list[str]) -> list[tuple[int, int]]:
    """The pairs (indices) of categories that belong on different receptacles (Table 5, the one table
    of where objects belong): a mask that knows the category must differ between them."""
    valid = [valid_receptacles(category, "table5") for category in categories]
    return [(i, j) for i, j in combinations(range(len(categories)), 2) if valid[i] != valid[j]]


def asked_for(sample: dict, category: str) -> dict:
    """The sample asking for another category. render-sim's placement labels belong to the sample's
    own category: dropped, so no method can read them."""
    return {**sample, "category": category, "placement": None, "geometry": None, "reachable": None}


class SwapScores:
    """One method's mask changes over (sample, category pair)s: IoU where either mask is non-empty,
    the centroid's move where both are."""

    def __init__(self):
        self.iou: list[float] = []
        self.move: list[float] = []
        self.pairs = self.both_empty = 0

    def add(self, masks: list[np.ndarray], pairs: list[tuple[int, int]]) -> None:
        for i, j in pairs:
            iou, move = mask_change(masks[i], masks[j])
            self.pairs += 1
            if iou is None:
                self.both_empty += 1
                continue
            self.iou.append(iou)
            if move is not None:
                self.move.append(move)

    def summary(self) -> dict:
        mean = {
            name: round(float(np.mean(v)), 4) if v else None for name, v in (("iou", self.iou), ("move", self.move))
        }
        return {
            **mean,
            "pairs": self.pairs,
            "both_empty": self.both_empty,
            "n_iou": len(self.iou),
            "n_move": len(self.move),
        }


def category_swap(
    methods: list[tuple[str, object]], samples: list[dict], categories: list[str], shown: list[int]
) -> tuple[dict[str, dict], dict[str, list[list[np.ndarray]]]]:
    """Per method label: its SwapScores summary over `samples` asked for each of `categories`, and its
    masks (one per category) for the samples at the indices `shown`."""
    pairs = swap_pairs(categories)
    scores = {label: SwapScores() for label, _ in methods}
    pictures: dict[str, list[list[np.ndarray]]] = {label: [] for label, _ in methods}
    if not pairs:
        return {label: score.summary() for label, score in scores.items()}, pictures
    step = max(1, BATCH // len(categories))  # whole samples per predict call, so masks never pile up
    for start in range(0, len(samples), step):
        group = samples[start : start + step]
        copies = [asked_for(sample, category) for sample in group for category in categories]
        for label, method in methods:
            masks = method.predict(copies)
            for k in range(len(group)):
                per_category = masks[k * len(categories) : (k + 1) * len(categories)]
                scores[label].add(per_category, pairs)
                if start + k in shown:
                    pictures[label].append(per_category)
    return {label: score.summary() for label, score in scores.items()}, pictures


def _spread(count: int, n: int) -> list[int]:
    """`n` indices spread evenly over range(count): the first, the last and between."""
    return sorted({round(k * (count - 1) / max(1, n - 1)) for k in range(n)}) if count else []


# --- evaluating -------------------------------------------------------------------------------


def with_ground_truth(entries: list) -> list:
    """The recipe's method entries behind the ground-truth row (the recipe's own entry where it
    lists one: its label is kept), which every report shows first."""
    listed = [entry for entry in entries if entry.method == GROUND_TRUTH]
    first = listed[:1] or [TypeAdapter(MethodEntry).validate_python({"method": GROUND_TRUTH})]
    return first + [entry for entry in entries if entry.method != GROUND_TRUTH]


def self_check(row: dict) -> dict:
    """Whether the ground truth as prediction scores what it must (TrP 100): the metrics agree with the target."""
    return {
        "method": row["label"],
        "trp": row["trp"],
        "rsp": row["rsp"],
        "trp_at_least": SELF_CHECK_TRP,
        "holds": row["trp"] is not None and row["trp"] >= SELF_CHECK_TRP,
    }


def sample_batches(data: DataConfig, skipped: list[tuple[str, str]]) -> Iterator[list[dict]]:
    """The decoded samples of `data`, BATCH at a time, up to its limit; each unreadable one goes to
    `skipped` as (key, reason). Raises EvalError at once when the data is missing, and after the
    last batch when there was nothing to score."""
    try:
        source = SPDataset(data.path, split=data.split, rank=0, world_size=1)
    except FileNotFoundError as error:
        raise EvalError(f"data: {error}") from None
    return _batches(source, data, skipped)


def _batches(source: SPDataset, data: DataConfig, skipped: list[tuple[str, str]]) -> Iterator[list[dict]]:
    batch: list[dict] = []
    read = 0
    for item in Samples(source):
        if isinstance(item, Skipped):
            skipped.append(tuple(item))
            continue
        batch.append(item)
        read += 1
        if len(batch) == BATCH or read == data.limit:
            yield batch
            batch = []
        if read == data.limit:
            break
    if batch:
        yield batch
    if not read:
        raise EvalError(f"data: no usable samples in {data.path} (split {data.split}); {len(skipped)} skipped")


def evaluate(recipe: EvalRecipe, progress: bool = True) -> dict:
    """Run every method over the samples; write the report; return report.json's content."""
    if recipe.cpu_threads:
        import torch

        torch.set_num_threads(recipe.cpu_threads)
    entries = with_ground_truth(recipe.methods)
    methods = [(params, registry.lookup("method", params.method)(params)) for params in entries]
    labels = [method.label for _, method in methods]
    if len(set(labels)) != len(labels):
        raise EvalError(f"two methods share a report name ({', '.join(labels)}): give them distinct `label`s")
    # the ground truth is drawn as the target already, and a study must not rank it
    shown = labels[1:]
    against = recipe.compare.against
    reference = None if against is None else reference_label(against, [(m.label, p.method) for p, m in methods])
    skipped: list[tuple[str, str]] = []
    batches = sample_batches(recipe.data, skipped)
    scores = {label: Scores() for label in labels}
    per_sample: dict[str, list[dict]] = {label: [] for label in labels}  # for the paired comparison
    scenes: list[str] = []
    views: list[str] = []
    seconds = dict.fromkeys(labels, 0.0)
    picker = ExamplePicker(recipe.examples.count, recipe.examples.stride)
    saved = PredictionWriter(Path(recipe.output), shown) if recipe.save_predictions else None
    swap_samples: list[dict] = []
    seen_categories: set[str] = set()
    evaluated = 0
    bar = progress_bar() if progress else None

    def run(batch: list[dict]) -> None:
        picked = [picker.offer(sample) for sample in batch]
        swap_samples.extend(batch[: recipe.category_swap.samples - len(swap_samples)])
        seen_categories.update(sample["category"] for sample in batch)
        if saved is not None:
            saved.add_samples(batch)
        groups = [groups_of(sample) for sample in batch]
        scenes.extend(scene_of(sample) for sample in batch)
        views.extend(group["views"] for group in groups)
        for label, (_, method) in zip(labels, methods):
            start = time.perf_counter()
            predictions = method.predict(batch)
            seconds[label] += time.perf_counter() - start
            if saved is not None and label in shown:
                saved.add_masks(label, batch, predictions)
            for sample, prediction, chosen, group in zip(batch, predictions, picked, groups):
                row = score_sample(prediction, sample, recipe.metrics)
                scores[label].add(row, group)
                per_sample[label].append(row)
                if chosen and label in shown:
                    next(p for p in picker.picked if p["sample"] is sample)["predictions"][label] = prediction
        if bar is not None:
            bar.update(len(batch))

    for batch in batches:
        run(batch)
        evaluated += len(batch)
    if bar is not None:
        bar.close()
    swap, swap_results, swap_picture = None, {}, None
    if recipe.category_swap.samples:
        categories = swap_categories(seen_categories)
        pictured = _spread(len(swap_samples), SWAP_PICTURES)
        swapped = [(label, method) for label, (_, method) in zip(labels, methods) if label in shown]
        swap_results, masks = category_swap(swapped, swap_samples, categories, pictured)
        swap = {
            "samples": len(swap_samples),
            "categories": categories,
            "pairs_per_sample": len(swap_pairs(categories)),
        }
        if any(masks.values()):
            swap_picture = ([swap_samples[i] for i in pictured], categories, masks)
    grouped = [metric.name for metric in report_metrics() if metric.by_group]
    compare = recipe.compare
    compared = {
        label: paired_differences(
            per_sample[label],
            per_sample[reference],
            scenes,
            views,
            grouped,
            compare.resamples,
            compare.confidence,
            compare.seed,
        )
        for label in shown
        if reference is not None and label != reference
    }
    rows = [
        {
            "label": label,
            "method": params.method,
            "params": params.model_dump(mode="json", exclude={"api_key"}),
            **scores[label].summary(),
            "seconds": round(seconds[label], 2),
            "category_swap": swap_results.get(label),  # None for the ground truth: it ignores the category
            "compared": compared.get(label),  # None for the reference and the ground truth
            **({"notes": method.notes()} if hasattr(method, "notes") else {}),
        }
        for label, (params, method) in zip(labels, methods)
    ]
    report = {
        "name": recipe.name,
        "data": recipe.data.model_dump(mode="json"),
        "metrics": recipe.metrics.model_dump(mode="json"),
        "samples": evaluated,
        "skipped": len(skipped),
        "skipped_examples": [f"{key}: {reason}" for key, reason in skipped[:10]],
        **({"predictions": saved.finish()} if saved is not None else {}),
        "self_check": self_check(rows[0]),
        "category_swap": swap,
        "compare": None if reference is None else {**compare.model_dump(mode="json"), "label": reference},
        "methods": rows,
    }
    write_report(report, picker.picked, shown, Path(recipe.output), swap_picture)
    if progress and not report["self_check"]["holds"]:
        print(self_check_line(report["self_check"]).replace("**", ""), file=sys.stderr)
    return report


def progress_bar(desc: str = "eval"):
    from tqdm import tqdm

    return tqdm(desc=desc, unit="sample", dynamic_ncols=True)


# --- writing ----------------------------------------------------------------------------------


def percent_cell(value: float | None) -> str:
    return "-" if value is None else f"{value:.1f}"


def _table(rows: list[dict], header: list[str], cells) -> list[str]:
    lines = ["| Method | " + " | ".join(header) + " |", "|---|" + "---|" * len(header)]
    return lines + [f"| {row['label']} | " + " | ".join(cells(row)) + " |" for row in rows]


def _grouped_cells(group: str, names: list[str], columns: list[str]):
    return lambda row: [" / ".join(percent_cell(row[group][name][c]) for c in columns) for name in names]


def _footnote(metrics: list, first: dict) -> str:
    """Over how many samples each column is the mean: those defined for every sample first."""
    every = [metric for metric in metrics if metric.defined_for is None]
    some = [metric for metric in metrics if metric.defined_for is not None]
    parts = [f"{', '.join(m.header for m in every)} over {first[f'n_{every[0].name}']} samples"] if every else []
    parts += [", ".join(f"{m.header} over {first[f'n_{m.name}']} ({m.defined_for})" for m in some)] if some else []
    return "; ".join(parts) + "."


def self_check_line(check: dict) -> str:
    scores = f"TrP {percent_cell(check['trp'])}, RSP {percent_cell(check['rsp'])}"
    if check["holds"]:
        return (
            f"Self-check: the ground truth as prediction (first row) scores {scores}; "
            f"it holds (TrP >= {check['trp_at_least']}): the metrics agree with the target."
        )
    return (
        f"**WARNING: the self-check fails**: the ground truth as prediction scores {scores}, "
        f"under TrP {check['trp_at_least']}: the metrics disagree with the target they score, "
        "so no number in this report can be trusted."
    )


def _swap_lines(report: dict) -> list[str]:
    swap = report["category_swap"]
    lines = ["", "## Category swap", ""]
    if not swap["pairs_per_sample"]:
        return lines + [
            f"The {swap['samples']} samples' categories ({', '.join(swap['categories']) or 'none'}) hold no two "
            "that belong on different receptacles: nothing to swap."
        ]
    lines += [
        f"The first {swap['samples']} samples, each asked for every category of the data "
        f"({', '.join(swap['categories'])}), compared over the {swap['pairs_per_sample']} pairs of categories "
        "per sample whose valid receptacles (Table 5) differ: the mean IoU of the two masks (pairs where both "
        "are empty left out and counted) and how far the mask moves (the distance between their centroids, "
        "in % of the image diagonal, where both are non-empty). A method that ignores the category scores "
        "IoU 1.00 and move 0.0; the ground truth does not depend on the asked category. Picture: "
        "`category_swap.png`.",
        "",
    ]

    def cells(row: dict) -> list[str]:
        values = row["category_swap"]
        if values is None:
            return ["-"] * 4
        iou = "-" if values["iou"] is None else f"{values['iou']:.2f}"
        move = "-" if values["move"] is None else f"{100 * values['move']:.1f}"
        return [iou, move, str(values["pairs"]), str(values["both_empty"])]

    return lines + _table(report["methods"], ["Mean IoU", "Mean move (% of diagonal)", "Pairs", "Both empty"], cells)


def _difference_cell(value: dict | None) -> str:
    if value is None:
        return "-"
    if value["low"] is None:
        return f"{value['difference']:+.1f} (one scene)"
    return f"{value['difference']:+.1f} ({value['low']:+.1f}, {value['high']:+.1f})"


def _compare_lines(report: dict, views: list[str]) -> list[str]:
    compare, columns = report["compare"], [m for m in report_metrics() if m.by_group]
    rows = [row for row in report["methods"] if row.get("compared")]
    first = rows[0]["compared"]["all"][columns[0].name] if rows else None
    scenes = f"the {first['scenes']} scenes" if first else "the scenes"
    lines = [
        "",
        f"## Against {compare['label']}",
        "",
        f"Each method minus {compare['label']} on the same samples, in points, with the "
        f"{100 * compare['confidence']:g}% interval of {compare['resamples']} resamples of {scenes} (a scene's "
        "views are drawn together: they share its rooms), and in how many scenes the method is ahead / behind "
        "on average. An interval that holds 0 is a difference these scenes cannot tell from none.",
    ]
    for metric in columns:

        def cells(row: dict, name: str = metric.name) -> list[str]:
            overall = row["compared"]["all"][name]
            tally = "-" if overall is None else f"{overall['ahead']} / {overall['behind']} of {overall['scenes']}"
            return [_difference_cell(overall), tally] + [
                _difference_cell(row["compared"]["views"].get(view, {}).get(name)) for view in views
            ]

        lines += ["", f"{metric.header}:", "", *_table(rows, ["all views", "scenes ahead / behind", *views], cells)]
    return lines


def markdown(report: dict) -> str:
    metrics, first = report["metrics"], report["methods"][0]
    columns = report_metrics()
    grouped = [metric.name for metric in columns if metric.by_group]
    grouped_title = " / ".join(metric.header for metric in columns if metric.by_group)
    views = [v for v in VIEWS if v in first["views"]] + sorted(set(first["views"]) - set(VIEWS))
    lines = [
        f"# {report['name']}",
        "",
        f"{report['samples']} samples of `{report['data']['path']}` (split {report['data']['split']}); "
        f"{report['skipped']} skipped. Percentages. The target: the hidden object's mask, or every valid "
        f"surface in view where the object is out of view; receptacles valid per appendix {metrics['receptacles']}; "
        f"a predicted component is ignored when it is under {100 * metrics['min_component']:.1f}% of the image "
        f"and under the target's largest piece; IoT > {metrics['iot_threshold']}.",
        "",
        f"## Per kind of view ({grouped_title})",
        "",
        *_table(
            report["methods"],
            [f"{name} (n = {first['views'][name][f'n_{grouped[0]}']})" for name in views],
            _grouped_cells("views", views, grouped),
        ),
        "",
        self_check_line(report["self_check"]),
        "",
        "## All views",
        "",
        *_table(
            report["methods"], [m.header for m in columns], lambda row: [percent_cell(row[m.name]) for m in columns]
        ),
        "",
        _footnote(columns, first),
    ]
    if report.get("compare"):
        lines += _compare_lines(report, views)
    categories = sorted(first["categories"])
    lines += [
        "",
        f"## Per category ({grouped_title})",
        "",
        "Samples: " + ", ".join(f"{name}: {first['categories'][name][f'n_{grouped[0]}']}" for name in categories) + ".",
        "",
        *_table(report["methods"], categories, _grouped_cells("categories", categories, grouped)),
    ]
    if report["category_swap"] is not None:
        lines += _swap_lines(report)
    if "predictions" in report:
        lines += ["", f"Each sample's input and every method's mask: `{report['predictions']['folder']}/` (PNG)."]
    notes = [row for row in report["methods"] if row.get("notes")]
    for row in notes:
        lines += ["", f"{row['label']}: {json.dumps(row['notes'])}"]
    return "\n".join(lines) + "\n"


def write_report(
    report: dict, examples: list[dict], labels: list[str], folder: Path, swap_picture: tuple | None = None
) -> None:
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "report.json").write_text(json.dumps(report, indent=1) + "\n")
    (folder / "report.md").write_text(markdown(report))
    if examples:
        grid = examples_grid(examples, labels)
        cv2.imwrite(str(folder / "examples.png"), grid[..., ::-1])
    (folder / "category_swap.png").unlink(missing_ok=True)  # a picture of another run would mislead
    if swap_picture is not None:
        cv2.imwrite(str(folder / "category_swap.png"), swap_grid(*swap_picture, labels)[..., ::-1])


def overlay(image: np.ndarray, mask: np.ndarray, colour: np.ndarray) -> np.ndarray:
    out = image.copy()
    out[mask] = (0.45 * out[mask] + 0.55 * colour).astype(np.uint8)
    contours, _ = cv2.findContours(mask.astype(np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    cv2.drawContours(out, contours, -1, (255, 255, 255), 1)
    return out


def _tile(image: np.ndarray) -> np.ndarray:
    height, width = image.shape[:2]
    return cv2.resize(image, (round(width * TILE_HEIGHT / height), TILE_HEIGHT), interpolation=cv2.INTER_AREA)


def _wrapped(text: str, width: int) -> list[str]:
    """`text` wrapped at word boundaries into lines that fit a caption `width` pixels wide."""
    per_line = max(1, width // 7)
    rows: list[str] = []
    for word in text.split():
        if rows and len(rows[-1]) + 1 + len(word) <= per_line:
            rows[-1] += " " + word
        else:
            rows.append(word[:per_line])
    return rows


def _caption(text: str, width: int, lines: int = 1) -> np.ndarray:
    """A dark strip with `text`, wrapped at word boundaries onto at most `lines` lines."""
    strip = np.full((8 + 15 * lines, width, 3), 30, np.uint8)
    for i, row in enumerate(_wrapped(text, width)[:lines]):
        cv2.putText(strip, row, (4, 17 + 15 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.42, (235, 235, 235), 1, cv2.LINE_AA)
    return strip


def _padded(tile: np.ndarray) -> np.ndarray:
    """A tile with a 2-pixel black gap right and below."""
    return np.pad(tile, ((0, 2), (0, 2), (0, 0)))


def examples_grid(examples: list[dict], labels: list[str]) -> np.ndarray:
    """Like the paper's Figures 10-13: per row the input with the true target (red), then each
    method's mask (cyan); the header names the columns, each row its category."""
    rows = []
    for example in examples:
        sample = example["sample"]
        tiles = [_tile(overlay(sample["image"], target_of(sample, "object"), TARGET_COLOUR))]
        tiles += [_tile(overlay(sample["image"], example["predictions"][label], PREDICTION_COLOUR)) for label in labels]
        width = tiles[0].shape[1]
        tiles = [np.vstack([_caption(sample["category"] if i == 0 else "", width), t]) for i, t in enumerate(tiles)]
        rows.append(np.hstack([_padded(t) for t in tiles]))
    width = rows[0].shape[1] // (len(labels) + 1)
    texts = ["input + target (red)", *labels]
    lines = max(len(_wrapped(text, width)) for text in texts)  # every method's whole name
    header = np.hstack([_caption(text, width, lines) for text in texts])
    header = np.pad(header, ((0, 0), (0, rows[0].shape[1] - header.shape[1]), (0, 0)))
    return np.vstack([header, *rows])


def swap_grid(
    samples: list[dict], categories: list[str], masks: dict[str, list[list[np.ndarray]]], labels: list[str]
) -> np.ndarray:
    """category_swap.png: per sample a block with one row per method and one column per asked
    category, the method's mask (cyan) over the input; the sample's own category is starred."""
    blocks = []
    for k, sample in enumerate(samples):
        rows = []
        for label in labels:
            tiles = [_padded(_tile(overlay(sample["image"], mask, PREDICTION_COLOUR))) for mask in masks[label][k]]
            name = _caption(label, LABEL_WIDTH, lines=(TILE_HEIGHT - 8) // 15)
            name = np.pad(name, ((0, tiles[0].shape[0] - name.shape[0]), (0, 2), (0, 0)))
            rows.append(np.hstack([name, *tiles]))
        column = tiles[0].shape[1]
        asked = [f"{c} *" if c == sample["category"] else c for c in categories]
        header = np.hstack([_caption("asked for:", LABEL_WIDTH + 2), *(_caption(c, column) for c in asked)])
        title = _caption(f"{sample['key']} (its object: {sample['category']} *)", header.shape[1])
        blocks.append(np.vstack([title, header, *rows]))
    width = max(block.shape[1] for block in blocks)
    return np.vstack([np.pad(block, ((0, 6), (0, width - block.shape[1]), (0, 0))) for block in blocks])
