import json
import math
import shutil

import numpy as np
import pytest

from spfactory.audit import mask_scores, match, psnr, run_audit, ssim
from spfactory.core.recipe import validate_recipe
from spfactory.export import export_coco


def test_matching_is_greedy_by_score_one_to_one_and_per_category():
    truth = [{"category": "vase", "bbox": [0, 0, 10, 10]}, {"category": "book", "bbox": [20, 20, 30, 30]}]
    predicted = [
        {"category": "vase", "bbox": [0, 0, 10, 12], "score": 0.6},  # IoU 10/12
        {"category": "vase", "bbox": [0, 0, 10, 10], "score": 0.9},  # exact, higher score: wins
        {"category": "vase", "bbox": [20, 20, 30, 30], "score": 0.8},  # right place, wrong category
    ]
    assert match(predicted, truth) == [(1, 0)]


def test_mask_scores_and_image_metrics_on_known_values():
    true = np.zeros((4, 4), bool)
    true[:2, :2] = True
    predicted = np.zeros((4, 4), bool)
    predicted[:2, :] = True
    assert mask_scores(predicted, true) == (0.5, 1.0)
    a = np.full((8, 8, 3), 100, np.uint8)
    b = a.copy()
    b[:4] = 110  # MSE 100 over the top half
    top = np.zeros((8, 8), bool)
    top[:4] = True
    assert psnr(a, b, ~top) == math.inf
    assert psnr(a, b, top) == pytest.approx(10 * math.log10(255**2 / 100))
    assert ssim(a, a, top) == pytest.approx(1.0)


def demo_build_recipe(coco, output, dilation: int) -> dict:
    return {
        "name": "audit-test",
        "output": str(output),
        "categories": ["cushion", "vase", "laptop", "toaster", "trash can", "table lamp"],
        "source": {"kind": "coco", "annotations": str(coco), "items_per_task": 64, "val_fraction": 0},
        "stages": [
            {"stage": "load"},
            {"stage": "detect", "backend": "coco"},
            {"stage": "segment", "backend": "coco", "dilation": dilation, "max_fraction": 1.0},
            {"stage": "inpaint", "backend": "opencv"},
        ],
    }


@pytest.mark.parametrize("dilation", [0, 15])
def test_audit_of_ground_truth_backends_gives_the_known_answers(sim_run, tmp_path, dilation):
    coco = export_coco(sim_run, tmp_path / "coco")
    recipe = validate_recipe(demo_build_recipe(coco, tmp_path / "unused", dilation))
    report = run_audit(recipe, tmp_path / "report", limit=12)
    assert report["errors"] == [] and report["images"] == 12
    # the coco backends ARE the truth: perfect detection; undilated masks the true ones
    assert report["detect"]["precision"] == report["detect"]["recall"] == 1.0
    assert report["segment"]["mean_coverage"] == 1.0
    if dilation == 0:
        # exactly the true masks, but for a same-category object whose box lies inside the
        # target's: the coco backend unions it in (the rule that keeps book clusters whole)
        assert report["segment"]["mean_iou"] >= 0.99
    else:
        assert report["segment"]["mean_iou"] < 0.95
    # outside the hole the pipeline keeps the original, which equals the empty scene up to JPEG
    assert report["inpaint"]["samples"] >= 12
    assert report["inpaint"]["psnr_outside"] > 40 and report["inpaint"]["ssim_outside"] > 0.98
    assert 10 < report["inpaint"]["psnr_inside"] < report["inpaint"]["psnr_outside"]
    assert report["verify"] is None  # no verify stage in this recipe
    assert json.loads((tmp_path / "report" / "audit.json").read_text())["detect"] == report["detect"]
    assert "detection precision / recall" in (tmp_path / "report" / "audit.md").read_text()
    assert (tmp_path / "report" / "examples.png").exists()


def test_an_empty_file_name_outside_the_coco_folder_is_an_error_not_a_read(synthetic_run, tmp_path):
    coco = export_coco(synthetic_run, tmp_path / "coco")
    data = json.loads(coco.read_text())
    outside = tmp_path / "private.jpg"
    shutil.copyfile(tmp_path / "coco" / data["images"][0]["empty_file_name"], outside)  # a readable picture
    data["images"][0]["empty_file_name"] = "../private.jpg"
    coco.write_text(json.dumps(data))
    raw = demo_build_recipe(coco, tmp_path / "unused", dilation=0) | {"categories": ["vase", "book", "laptop"]}
    report = run_audit(validate_recipe(raw), tmp_path / "report", limit=2)
    assert len(report["errors"]) == 1 and "'../private.jpg' is not a relative path inside" in report["errors"][0]
