"""Is a method ahead of another, or is the difference what these scenes happen to give?

`spfactory eval` with `compare.against: <a method>` scores every other method against that one on
the same samples: per metric and kind of view, the mean difference in points, and a confidence
interval from a paired bootstrap over scenes. Scenes, not samples, are resampled: the views of one
home share its rooms and furniture, so they stand or fall together, and resampling views one by one
would give intervals far too narrow. A scene is the sample's `meta.source.uri` (render-sim: the
home; a photo: its URL, so each photo is its own scene).

Each scene j gives the sum S_j of the per-sample differences and their count N_j; a resample draws
the scenes with replacement (weights w_j, how often each was drawn) and its difference is
sum(w S) / sum(w N). The interval is the percentile interval of those differences: rough with a few
scenes, none with one (a single home says nothing about how homes vary)."""

from __future__ import annotations

import numpy as np

from spfactory.eval.methods import EvalError


def scene_of(sample: dict) -> str:
    """The unit of resampling: the scene a sample was taken in, else the sample itself."""
    source = (sample.get("meta") or {}).get("source") or {}
    return str(source.get("uri") or sample["key"])


def reference_label(against: str, entries: list[tuple[str, str]]) -> str:
    """The report name of the method to compare with: `against` is a label, or a method kind that
    exactly one entry has. `entries` are (label, method kind) in the recipe's order."""
    labels = [label for label, _ in entries]
    if against in labels:
        return against
    kinds = [label for label, kind in entries if kind == against]
    if len(kinds) == 1:
        return kinds[0]
    if kinds:
        raise EvalError(
            f"compare.against: {against!r} is the method of {len(kinds)} entries ({', '.join(kinds)}): "
            "give one of their labels"
        )
    raise EvalError(f"compare.against: no method is labelled or of kind {against!r}; the labels: {', '.join(labels)}")


class SceneSums:
    """Per scene, the sum and count of one metric's paired differences over some samples."""

    def __init__(self, scenes: list[str]):
        self.index = {scene: j for j, scene in enumerate(dict.fromkeys(scenes))}
        self.sums = np.zeros(len(self.index))
        self.counts = np.zeros(len(self.index))

    def add(self, scene: str, difference: float) -> None:
        j = self.index[scene]
        self.sums[j] += difference
        self.counts[j] += 1


def interval(sums: SceneSums, resamples: int, confidence: float, seed: int) -> dict | None:
    """The mean difference (points), its bootstrap interval over the scenes that have samples (None
    with one scene: nothing to resample), and how many of those scenes have a mean ahead / behind;
    None without samples."""
    present = sums.counts > 0
    total, count = sums.sums[present], sums.counts[present]
    if not count.size:
        return None
    low = high = None
    if count.size > 1:
        rng = np.random.default_rng(seed)
        weights = rng.multinomial(count.size, np.full(count.size, 1 / count.size), size=resamples)
        drawn = (weights @ total) / (weights @ count)  # every resample draws at least one scene with samples
        tail = 100 * (1 - confidence) / 2
        low, high = (round(100 * float(v), 2) for v in np.percentile(drawn, [tail, 100 - tail]))
    return {
        "difference": round(100 * total.sum() / count.sum(), 2),
        "low": low,
        "high": high,
        "scenes": int(count.size),
        "ahead": int((total > 0).sum()),
        "behind": int((total < 0).sum()),
    }


def paired_differences(
    rows: list[dict],
    reference: list[dict],
    scenes: list[str],
    views: list[str],
    metrics: list[str],
    resamples: int,
    confidence: float,
    seed: int,
) -> dict:
    """One method's per-sample `rows` against the reference method's (the same samples, in the same
    order, taken in `scenes`, of the kinds of view `views`): {"all": {metric: interval}, "views":
    {view: {metric: interval}}}, a metric compared where both define it."""
    groups = ["all", *sorted(set(views))]
    sums = {(group, metric): SceneSums(scenes) for group in groups for metric in metrics}
    for row, base, scene, view in zip(rows, reference, scenes, views, strict=True):
        for metric in metrics:
            if row[metric] is None or base[metric] is None:
                continue
            difference = row[metric] - base[metric]
            sums[("all", metric)].add(scene, difference)
            sums[(view, metric)].add(scene, difference)
    result = {
        group: {metric: interval(sums[(group, metric)], resamples, confidence, seed) for metric in metrics}
        for group in groups
    }
    return {"all": result.pop("all"), "views": result}
