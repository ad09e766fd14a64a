"""The paired comparison with a scene bootstrap (`compare.against`): intervals worked out by hand on
two scenes, the choice of the reference method, and the report's section on hand-made samples."""

from __future__ import annotations

import numpy as np
import pytest

from spfactory.eval.compare import SceneSums, interval, paired_differences, reference_label
from spfactory.eval.methods import EvalError
from spfactory.eval.report import evaluate
from tests.eval.handmade import Hand, box, write_run
from tests.eval.test_eval import SHAPE, VASE_ON_TABLE, eval_recipe, room


def sums(differences: dict[str, list[float]]) -> SceneSums:
    scenes = [scene for scene, values in differences.items() for _ in values]
    result = SceneSums(scenes)
    for scene, values in differences.items():
        for value in values:
            result.add(scene, value)
    return result


def test_the_interval_of_two_scenes_by_hand():
    # scene a: two samples 1 point (in [0, 1] units) ahead; scene b: one sample level. Mean 2/3.
    # Resampling two scenes gives (a, a) -> 1, (b, b) -> 0, (a, b) -> 2/3, the first two a quarter each:
    # the 95% interval runs from 0 to 1.
    result = interval(sums({"a": [1.0, 1.0], "b": [0.0]}), resamples=4000, confidence=0.95, seed=0)
    assert result == {"difference": 66.67, "low": 0.0, "high": 100.0, "scenes": 2, "ahead": 1, "behind": 0}


def test_a_difference_every_scene_agrees_on_has_no_spread():
    result = interval(sums({"a": [-0.2, -0.2], "b": [-0.2], "c": [-0.2] * 3}), 500, 0.9, seed=1)
    assert result == {"difference": -20.0, "low": -20.0, "high": -20.0, "scenes": 3, "ahead": 0, "behind": 3}


def test_scenes_without_samples_are_not_resampled_one_scene_has_no_interval_and_none_no_difference():
    empty = SceneSums(["a", "b"])
    assert interval(empty, 200, 0.95, 0) is None
    only_b = SceneSums(["a", "b"])
    only_b.add("b", 0.5)
    # one scene: a difference, no interval
    assert interval(only_b, 200, 0.95, 0) == {
        "difference": 50.0,
        "low": None,
        "high": None,
        "scenes": 1,
        "ahead": 1,
        "behind": 0,
    }


def test_paired_differences_per_view_skip_what_either_method_leaves_undefined():
    rows = [{"trp": 1.0, "rsr": None}, {"trp": 0.0, "rsr": 1.0}, {"trp": 1.0, "rsr": 0.5}]
    reference = [{"trp": 0.0, "rsr": 1.0}, {"trp": 0.0, "rsr": 0.0}, {"trp": 1.0, "rsr": None}]
    result = paired_differences(
        rows, reference, ["a", "a", "b"], ["polar", "frontier", "polar"], ["trp", "rsr"], 200, 0.95, 0
    )
    assert result["all"]["trp"]["difference"] == pytest.approx(100 / 3, abs=0.01)
    # RSR is defined for both on the second sample only
    assert result["all"]["rsr"] == {
        "difference": 100.0,
        "low": None,
        "high": None,
        "scenes": 1,
        "ahead": 1,
        "behind": 0,
    }
    assert result["views"]["polar"]["trp"]["difference"] == 50.0 and result["views"]["polar"]["rsr"] is None
    assert result["views"]["frontier"]["trp"] == {
        "difference": 0.0,
        "low": None,
        "high": None,
        "scenes": 1,
        "ahead": 0,
        "behind": 0,
    }


def test_the_reference_is_a_label_or_a_method_kind_one_entry_has():
    entries = [
        ("CLIP-UNet", "clip_unet"),
        ("oracle 6", "prior_detector"),
        ("oracle 5", "prior_detector"),
        ("E", "empty"),
    ]
    assert reference_label("oracle 5", entries) == "oracle 5"
    assert reference_label("empty", entries) == "E"
    with pytest.raises(EvalError, match="the method of 2 entries .oracle 6, oracle 5.: give one of their labels"):
        reference_label("prior_detector", entries)
    with pytest.raises(EvalError, match="no method is labelled or of kind 'centre'; the labels: CLIP-UNet, oracle 6"):
        reference_label("centre", entries)


def two_homes_run(folder):
    """Two homes: in home-a two polar views (a vase, a cushion in view); in home-b a frontier view
    with a book in view and one with the vase out of view (its placement label: the table top)."""
    common = {"image": np.full((*SHAPE, 3), 90, np.uint8), **room()}
    table_top = box(SHAPE, 10, 15, 0, 20)
    return write_run(
        folder,
        [
            Hand("a-vase", "vase", VASE_ON_TABLE, viewpoint="polar", scene="home-a", **common),
            Hand("a-cushion", "cushion", box(SHAPE, 6, 14, 28, 36), viewpoint="polar", scene="home-a", **common),
            Hand("b-book", "book", box(SHAPE, 8, 12, 2, 8), viewpoint="frontier", scene="home-b", **common),
            Hand(
                "b-away",
                "vase",
                np.zeros(SHAPE, bool),
                placement=table_top,
                viewpoint="frontier",
                scene="home-b",
                **common,
            ),
        ],
    )


def test_the_report_compares_every_method_with_the_reference_over_the_homes(tmp_path):
    run = two_homes_run(tmp_path / "run")
    methods = [{"method": "prior_detector"}, {"method": "empty"}, {"method": "surfaces"}]
    recipe = eval_recipe(run, tmp_path / "report", methods, compare={"against": "prior_detector", "resamples": 4000})
    report = evaluate(recipe, progress=False)
    rows = {row["label"]: row for row in report["methods"]}
    reference = "Prior+Detector (oracle, table6)"
    assert report["compare"] == {
        "against": "prior_detector",
        "label": reference,
        "resamples": 4000,
        "confidence": 0.95,
        "seed": 0,
    }
    assert rows["Ground truth (the target as prediction)"]["compared"] is None and rows[reference]["compared"] is None
    # TrP per sample, the oracle: 0, 0, 0, 1 (only the out-of-view table top is the target); empty: 0 on all
    # four (every target has a place). So empty is 0 behind in home-a and 1 behind on both of home-b's:
    # -25 points, resamples (a, a) 0, (b, b) -50, (a, b) -25.
    trp = rows["Empty"]["compared"]["all"]["trp"]
    assert trp == {"difference": -25.0, "low": -50.0, "high": 0.0, "scenes": 2, "ahead": 0, "behind": 1}
    away = rows["Empty"]["compared"]["views"]["frontier, object out of view"]["trp"]
    assert away == {"difference": -100.0, "low": None, "high": None, "scenes": 1, "ahead": 0, "behind": 1}
    md = (tmp_path / "report" / "report.md").read_text()
    section = md.split(f"## Against {reference}\n")[1]
    assert "95% interval of 4000 resamples of the 2 scenes" in section
    trp_table = section.split("TrP:\n\n")[1].splitlines()
    assert trp_table[0] == (
        "| Method | all views | scenes ahead / behind | polar | frontier, object in view | frontier, object out of view |"
    )
    assert trp_table[2] == (
        "| Empty | -25.0 (-50.0, +0.0) | 0 / 1 of 2 | +0.0 (one scene) | +0.0 (one scene) | -100.0 (one scene) |"
    )
    # every upward surface out of view: the table top (the target) and two false positives, TrP 1/3
    assert trp_table[3] == (
        "| All upward surfaces | -16.7 (-33.3, +0.0) | 0 / 1 of 2 | +0.0 (one scene) | +0.0 (one scene) | -66.7 (one scene) |"
    )


def test_an_unknown_reference_stops_the_eval_before_any_work(tmp_path):
    run = two_homes_run(tmp_path / "run")
    recipe = eval_recipe(run, tmp_path / "report", [{"method": "empty"}], compare={"against": "oracle"})
    with pytest.raises(EvalError, match="compare.against: no method is labelled or of kind 'oracle'"):
        evaluate(recipe, progress=False)
    assert not (tmp_path / "report").exists()
