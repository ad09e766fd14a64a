"""Eval recipes (`spfactory eval RECIPE`): which shards, which methods, how to score."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from pydantic import Field

from spfactory.core import registry
from spfactory.core.recipe import (
    Params,
    RecipeError,
    apply_override,
    component_union,
    read_recipe_yaml,
    validate_model,
)
from spfactory.eval.metrics import IOT_THRESHOLD, MIN_COMPONENT_FRACTION
from spfactory.eval.priors import PriorTable


class DataConfig(Params):
    path: str = Field(description="a run's output folder (holding manifest.json)")
    split: str | None = Field("val", description="the split to evaluate (null: all)")
    limit: int | None = Field(None, ge=1, description="evaluate at most this many samples (in shard order)")


class MetricsConfig(Params):
    receptacles: PriorTable = Field(
        "table5", description="valid receptacles for RSP/RSR: table5 (the paper's metrics) or table6"
    )
    min_component: float = Field(
        MIN_COMPONENT_FRACTION,
        ge=0,
        lt=1,
        description="ignore a predicted component smaller than this share of the image and than the "
        "target's largest connected piece",
    )
    iot_threshold: float = Field(IOT_THRESHOLD, gt=0, lt=1, description="a component covers a label when IoT > this")


class ExamplesConfig(Params):
    count: int = Field(8, ge=0, description="qualitative examples in examples.png (0: none)")
    stride: int = Field(23, ge=1, description="after one example per category, take every stride-th sample")


class CategorySwapConfig(Params):
    samples: int = Field(
        64,
        ge=0,
        description="ask each method for every category on the first this many samples (0: no category swap)",
    )


class CompareConfig(Params):
    against: str | None = Field(
        None,
        description="a method of `methods`, by its label or by its method kind where one entry has it (e.g. "
        "prior_detector): every other method's difference from it per metric and kind of view, with a "
        "confidence interval from resampling the scenes (null: no comparison)",
    )
    resamples: int = Field(2000, ge=100, description="bootstrap resamples of the scenes")
    confidence: float = Field(0.95, gt=0, lt=1, description="the interval's confidence level")
    seed: int = Field(0, description="the resampling's seed (the same resamples for every method and metric)")


# a `methods:` entry: any registered method's Params, picked by `method: <its name>`
MethodEntry = component_union("method", "method")


class EvalRecipe(Params):
    """An evaluation recipe (docs/train-eval.md: Eval recipe reference)."""

    name: str = Field(description="recipe name, in the report")
    description: str = ""
    output: str = Field(description="report folder: report.md, report.json, examples.png")
    cpu_threads: int | None = Field(
        None,
        ge=1,
        description="torch threads on a CPU (null: one per core); 1 is far faster when other work shares the cores",
    )
    data: DataConfig
    metrics: MetricsConfig = MetricsConfig()
    examples: ExamplesConfig = ExamplesConfig()
    category_swap: CategorySwapConfig = CategorySwapConfig()
    compare: CompareConfig = CompareConfig()
    save_predictions: bool = Field(
        False,
        description="also write each sample's input (images/<key>.png) and every method's mask "
        "(<method>/<key>.png, 255 = the object could go here; lossless PNG) to output/predictions/, "
        "with samples.jsonl listing the samples: the input of `spfactory study create`",
    )
    methods: list[MethodEntry] = Field(min_length=1, description="the methods to compare, one row each")


def load_eval_recipe(
    path: str | Path, overrides: list[str] | tuple[str, ...] = (), methods: list[str] | None = None
) -> EvalRecipe:
    """The recipe; with `methods`, only its methods of those kinds, plus a default entry for a kind
    it lacks (fine for the baselines; clip_unet then needs --set methods.N.checkpoint=...)."""
    raw = read_recipe_yaml(path)
    known = registry.components("method")
    if methods:
        unknown = sorted(set(methods) - set(known))
        if unknown:
            raise RecipeError(f"--method {', '.join(unknown)}: no such method; the methods: {', '.join(known)}")
        listed: list[Any] = raw.get("methods") or []
        kept = [m for m in listed if isinstance(m, dict) and m.get("method") in methods]
        present = {m["method"] for m in kept}
        raw["methods"] = kept + [{"method": name} for name in methods if name not in present]
    for assignment in overrides:  # after the selection, so --set can reach a method --method added
        apply_override(raw, assignment)
    return validate_model(EvalRecipe, raw, str(path), tags=frozenset(known))
