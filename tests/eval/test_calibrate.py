"""Per-category thresholds (`spfactory calibrate`) with a model of known probabilities on hand-made
samples: the values at every threshold, the choice and its ties, the files, their use in an eval and
the errors for thresholds that belong to another model."""

from __future__ import annotations

import json

import numpy as np
import pytest

from spfactory.core.recipe import RecipeError, validate_model
from spfactory.eval.calibrate import CalibrateRecipe, calibrate, choose, load_calibrate_recipe
from spfactory.eval.methods import ClipUNet, ClipUNetParams, EvalError
from tests.eval.handmade import Hand, write_run
from tests.eval.test_eval import SHAPE, room

P = 0.75  # the model's probability on every pixel, whatever the category


@pytest.fixture(scope="module")
def sure_model(tmp_path_factory):
    """A model folder whose sigmoid is P everywhere: it predicts every pixel below P, none above."""
    import torch

    from spfactory.model import CLIPUNet, ModelConfig, save_pretrained
    from tests.model.test_model import TINY

    net = CLIPUNet(ModelConfig(**TINY))
    with torch.no_grad():
        net.logit.weight.zero_()
        net.logit.bias.fill_(float(np.log(P / (1 - P))))
    return save_pretrained(net, tmp_path_factory.mktemp("models") / "sure")


@pytest.fixture(scope="module")
def calibration_run(tmp_path_factory):
    """A vase whose frame shows no place for it (best: predict nothing) and a book on the bed (best:
    every upward surface, TrP 1/3: the bed top is right, the table top and the floor are wrong)."""
    parts = room()
    bed_top = np.zeros(SHAPE, bool)
    bed_top[10:15, 25:40] = True
    return write_run(
        tmp_path_factory.mktemp("runs") / "calib",
        [
            Hand("vase-away", "vase", np.zeros(SHAPE, bool), **parts),
            Hand("book-bed", "book", bed_top, **parts),
        ],
    )


def recipe(run, model, output, **calibration) -> CalibrateRecipe:
    raw = {
        "name": "calibrate-test",
        "output": str(output),
        "data": {"path": str(run)},
        "model": {"checkpoint": str(model), "surfaces_only": True},
        "calibrate": {"grid": [0.3, 0.5, 0.7, 0.8, 0.9], "min_samples": 1, **calibration},
    }
    return validate_model(CalibrateRecipe, raw, "test")


def test_choose_takes_the_best_mean_and_breaks_ties_towards_the_default():
    assert choose({0.5: 0.4, 0.8: 0.6, 0.9: 0.6}, 50, 0.5, 30) == 0.8
    assert choose({0.3: 0.6, 0.5: 0.6, 0.7: 0.6}, 50, 0.5, 30) == 0.5
    assert choose({0.3: 0.2, 0.9: 0.6}, 50, 0.5, 30) == 0.9  # the default need not be on the grid
    assert choose({0.5: 0.4, 0.8: 0.6}, 29, 0.5, 30) == 0.5  # too few samples to choose


def test_calibration_scores_every_threshold_and_keeps_each_categorys_best(calibration_run, sure_model, tmp_path):
    result = calibrate(recipe(calibration_run, sure_model, tmp_path / "cal"), progress=False)
    # below P both predict every upward surface, above P nothing
    assert result["categories"]["vase"]["values"] == {"0.3": 0.0, "0.5": 0.0, "0.7": 0.0, "0.8": 100.0, "0.9": 100.0}
    assert result["categories"]["book"]["values"] == {"0.3": 33.33, "0.5": 33.33, "0.7": 33.33, "0.8": 0.0, "0.9": 0.0}
    assert result["thresholds"] == {"book": 0.5, "vase": 0.8}  # ties go to the one nearest 0.5
    assert result["all_categories"]["0.5"]["trp"] == 16.67
    assert result["all_categories"]["chosen"]["trp"] == 66.67  # (1/3 + 1) / 2, fitted on these samples
    written = json.loads((tmp_path / "cal" / "thresholds.json").read_text())
    assert written["thresholds"] == result["thresholds"] and written["checkpoint"] == str(sure_model)
    report = (tmp_path / "cal" / "report.md").read_text()
    assert "| vase | 1 | 0.0 | 0.0 | 0.0 | **100.0** | 100.0 |" in report
    assert "end of the grid" not in report  # 0.8 and 0.5 lie inside [0.3, 0.9]

    narrow = calibrate(recipe(calibration_run, sure_model, tmp_path / "narrow", grid=[0.5, 0.8]), progress=False)
    assert narrow["thresholds"] == {"book": 0.5, "vase": 0.8}
    assert "Chosen at the end of the grid: vase;" in (tmp_path / "narrow" / "report.md").read_text()
    too_few = calibrate(recipe(calibration_run, sure_model, tmp_path / "few", min_samples=2), progress=False)
    assert too_few["thresholds"] == {"book": 0.5, "vase": 0.5}


def test_an_eval_method_reads_the_thresholds_of_its_checkpoint(calibration_run, sure_model, tmp_path):
    from spfactory.data import SPDataset
    from spfactory.train.data import Samples

    calibrate(recipe(calibration_run, sure_model, tmp_path / "cal"), progress=False)
    samples = {s["category"]: s for s in Samples(SPDataset(str(calibration_run), split="val"))}
    file = str(tmp_path / "cal" / "thresholds.json")
    method = ClipUNet(ClipUNetParams(checkpoint=str(sure_model), surfaces_only=True, thresholds=file))
    vase, book = method.predict([samples["vase"], samples["book"]])
    assert not vase.any() and np.array_equal(book, samples["book"]["surface"])
    # a mapping works the same, and a category it does not list uses `threshold`
    mapping = ClipUNet(ClipUNetParams(checkpoint=str(sure_model), thresholds={"book": 0.9}, threshold=0.6))
    vase, book = mapping.predict([samples["vase"], samples["book"]])
    assert vase.all() and not book.any()


def test_thresholds_of_another_model_or_mask_are_refused(calibration_run, sure_model, tmp_path):
    calibrate(recipe(calibration_run, sure_model, tmp_path / "cal"), progress=False)
    file = str(tmp_path / "cal" / "thresholds.json")
    other = tmp_path / "other"
    other.symlink_to(sure_model)  # the same files, but not the folder calibrated: resolves the same
    ClipUNet(ClipUNetParams(checkpoint=str(other), surfaces_only=True, thresholds=file))
    import shutil

    copy = shutil.copytree(sure_model, tmp_path / "copy")
    with pytest.raises(EvalError, match="was calibrated for .*sure, not .*copy"):
        ClipUNet(ClipUNetParams(checkpoint=str(copy), surfaces_only=True, thresholds=file))
    with pytest.raises(EvalError, match="calibrated with surfaces_only: true"):
        ClipUNet(ClipUNetParams(checkpoint=str(sure_model), thresholds=file))
    with pytest.raises(EvalError, match="no file .*missing.json; write it with `spfactory calibrate"):
        ClipUNet(ClipUNetParams(checkpoint=str(sure_model), thresholds=str(tmp_path / "missing.json")))
    (tmp_path / "bad.json").write_text('{"thresholds": 0.5}')
    with pytest.raises(EvalError, match="is not a thresholds.json of `spfactory calibrate`"):
        ClipUNet(ClipUNetParams(checkpoint=str(sure_model), thresholds=str(tmp_path / "bad.json")))


def test_recipe_errors_name_the_key(tmp_path):
    base = "name: c\noutput: out/c\ndata: {path: out/sim-calib}\nmodel: {checkpoint: m}\n"
    cases = {
        "calibrate: {maximise: accuracy}\n": "no metric 'accuracy'; the metrics: trp, rsp, rsr",
        "calibrate: {grid: [0.5, 1.5]}\n": "calibrate.grid.1",
        "model: {checkpoint: m, thresholds: {vase: 0.9}}\n": "model.thresholds: calibration chooses them",
    }
    for extra, expected in cases.items():
        path = tmp_path / "recipe.yaml"
        text = base if not extra.startswith("model:") else base.replace("model: {checkpoint: m}\n", "")
        path.write_text(text + extra)
        with pytest.raises(RecipeError, match=expected):
            load_calibrate_recipe(path)


def test_the_command_writes_the_files_and_the_shipped_recipe_is_valid(calibration_run, sure_model, tmp_path):
    from pathlib import Path

    import yaml
    from typer.testing import CliRunner

    from spfactory.cli import app

    path = tmp_path / "calibrate.yaml"
    raw = recipe(calibration_run, sure_model, tmp_path / "cal").model_dump(mode="json")
    path.write_text(yaml.safe_dump(raw))
    done = CliRunner().invoke(app, ["calibrate", str(path), "--set", "calibrate.maximise=rsr"])
    assert done.exit_code == 0, done.output
    assert "RSR per category and threshold" in done.output and (tmp_path / "cal" / "thresholds.json").is_file()
    assert CliRunner().invoke(app, ["validate", str(path)]).exit_code == 0
    missing = CliRunner().invoke(app, ["calibrate", str(path), "--set", f"data.path={tmp_path / 'nowhere'}"])
    assert missing.exit_code == 2 and "data:" in missing.output
    shipped = sorted((Path(__file__).resolve().parents[2] / "recipes").glob("calibrate-*.yaml"))
    assert shipped
    for file in shipped:
        load_calibrate_recipe(file)
