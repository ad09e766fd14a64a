import numpy as np
import pytest
import torch

import spfactory.photos.detect  # noqa: F401  (registers the detect stages)
from spfactory.core.components import StageCheckError, Task
from spfactory.core.recipe import validate_recipe
from spfactory.core.run import run_recipe
from spfactory.core.sample import Reject, Verification
from spfactory.photos.verify import verification
from spfactory.vision.detectors import Detection
from tests.photos.tiny_models import build_grounding_dino, build_owlvit, recipe_stages, source_sample

TASK = Task("train-000000", "train", [])
REMOVED = (10.0, 10.0, 30.0, 30.0)


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("verifiers")
    return {"owlvit": build_owlvit(root / "owlvit"), "grounding-dino": build_grounding_dino(root / "grounding-dino")}


def inpainted(key: str, image: np.ndarray, *objects: dict):
    """A sample as the inpaint stage leaves it: the inpainted image in files["jpg"], the removed objects."""
    sample = source_sample(key, image)
    sample.files["jpg"] = image
    sample.meta["objects"] = [dict(o) for o in objects]
    return sample


def removed(category: str = "vase", bbox=REMOVED) -> dict:
    return {"category": category, "bbox": list(bbox), "score": 0.8, "stage": "detect", "model": "m", "mask": {}}


# --- the decision, on hand-made detections -------------------------------------------------


def test_verification_records_the_best_overlap_of_the_same_category():
    detections = [
        Detection("vase", (20, 10, 40, 30), 0.4),  # IoU 200 / 600 = 1/3
        Detection("vase", (12, 10, 32, 30), 0.7),  # IoU 360 / 440 = 0.82
        Detection("book", (10, 10, 30, 30), 0.9),  # the removed box exactly, but another category
    ]
    record = verification(removed(), detections, "owl", 0.5)
    assert record == {"model": "owl", "iou_threshold": 0.5, "max_iou": pytest.approx(360 / 440), "score": 0.7}
    Verification.model_validate(record)
    assert verification(removed(), detections[2:], "owl", 0.5) == {
        "model": "owl",
        "iou_threshold": 0.5,
        "max_iou": 0.0,
        "score": None,
    }


def test_a_removed_object_detected_again_where_it_was_rejects_the_sample(models):
    [stage] = recipe_stages([{"stage": "verify", "backend": "owlvit", "model": str(models["owlvit"])}], ["vase"])
    image = np.zeros((40, 40, 3), np.uint8)
    found_again = stage.judge(inpainted("a", image, removed()), [Detection("vase", (12, 10, 32, 30), 0.7)])
    assert isinstance(found_again, Reject)
    assert found_again.reason == "vase detected again where it was removed (IoU 0.82 >= 0.5, score 0.70)"
    assert found_again.detail["verification"][0]["max_iou"] == pytest.approx(360 / 440)

    nearby = stage.judge(inpainted("b", image, removed()), [Detection("vase", (20, 10, 40, 30), 0.4)])
    [obj] = nearby.meta["objects"]
    assert obj["verification"]["max_iou"] == pytest.approx(1 / 3) and obj["verification"]["score"] == 0.4

    # unlike detect, verify looks past the best 4 boxes of a category
    elsewhere = [Detection("vase", (x, 0, x + 5, 5), 0.9) for x in range(0, 50, 10)]
    weak_but_there = Detection("vase", (10, 10, 30, 30), 0.35)
    assert isinstance(stage.judge(inpainted("c", image, removed()), [*elsewhere, weak_but_there]), Reject)


def test_the_iou_threshold_is_a_parameter(models):
    stages = [{"stage": "verify", "backend": "owlvit", "model": str(models["owlvit"]), "iou_threshold": 0.9}]
    [stage] = recipe_stages(stages, ["vase"])
    result = stage.judge(
        inpainted("a", np.zeros((40, 40, 3), np.uint8), removed()), [Detection("vase", (12, 10, 32, 30), 0.7)]
    )
    assert result.meta["objects"][0]["verification"]["iou_threshold"] == 0.9  # 0.82 passes at 0.9


# --- the real forward path, tiny models ------------------------------------------------------


@pytest.mark.parametrize("backend", ["owlvit", "grounding-dino"])
def test_an_image_that_was_not_inpainted_fails_and_an_empty_one_passes(models, backend):
    model = str(models[backend])
    [detect] = recipe_stages(
        [{"stage": "detect", "backend": backend, "model": model, "score_threshold": 0.0}], ["vase"]
    )
    [strict, blind] = recipe_stages(
        [
            {"stage": "verify", "backend": backend, "model": model, "score_threshold": 0.0},
            {"stage": "verify", "backend": backend, "model": model, "score_threshold": 1.0},  # finds nothing
        ],
        ["vase"],
    )
    for stage in (detect, strict, blind):
        stage.check()
        stage.setup()
    rng = np.random.default_rng(1)
    images = [rng.integers(0, 256, (48, 64, 3), dtype=np.uint8), rng.integers(0, 256, (64, 48, 3), dtype=np.uint8)]
    detected = list(detect.process([source_sample(f"s{i}", im) for i, im in enumerate(images)], TASK))
    # "inpainting" that changed nothing: the detected objects are all still there
    unchanged = [inpainted(s.key, s.files["orig.jpg"], *s.meta["objects"]) for s in detected]
    rejected = list(strict.process(unchanged, TASK))
    assert len(rejected) == 2
    for result in rejected:
        assert isinstance(result, Reject) and "vase detected again where it was removed (IoU 1.00" in result.reason
        assert all(v["max_iou"] == pytest.approx(1.0) for v in result.detail["verification"])
    unchanged = [inpainted(s.key, s.files["orig.jpg"], *s.meta["objects"]) for s in detected]
    passed = list(blind.process(unchanged, TASK))
    assert [s.key for s in passed] == ["s0", "s1"]
    for result in passed:
        for obj in result.meta["objects"]:
            assert obj["verification"] == {"model": model, "iou_threshold": 0.5, "max_iou": 0.0, "score": None}


def test_samples_without_an_inpainted_image_or_objects_are_rejected(models):
    [stage] = recipe_stages([{"stage": "verify", "backend": "owlvit", "model": str(models["owlvit"])}], ["vase"])
    stage.setup()
    no_image = source_sample("no-image", np.zeros((32, 32, 3), np.uint8))
    no_objects = inpainted("no-objects", np.zeros((32, 32, 3), np.uint8))
    first, second = stage.process([no_image, no_objects], TASK)
    assert (first.key, first.reason) == ("no-image", "no image files['jpg']")
    assert (second.key, second.reason) == (
        "no-objects",
        "no removed object to verify (the inpaint stage runs before verify)",
    )


# --- checks before any work -------------------------------------------------------------------


def verify_recipe(output, **verify) -> dict:
    return {
        "name": "verify-check",
        "output": str(output),
        "categories": ["vase"],
        "source": {"kind": "synthetic", "samples": 2},
        "stages": [{"stage": "draw_tabletop", "size": 32}, {"stage": "verify", "backend": "grounding-dino", **verify}],
    }


def test_a_missing_model_stops_the_run_before_anything_is_written(tmp_path):
    output = tmp_path / "run"
    with pytest.raises(StageCheckError, match=r"stage verify \(backend grounding-dino\): model folder"):
        run_recipe(validate_recipe(verify_recipe(output, model="~/models/no-such-dino")), progress=False)
    assert not output.exists()


@pytest.mark.skipif(torch.cuda.is_available(), reason="checks the error on a machine without a GPU")
def test_asking_for_cuda_without_a_gpu_is_a_check_error(tmp_path, models):
    recipe = validate_recipe(verify_recipe(tmp_path / "run", model=str(models["grounding-dino"]), device="cuda"))
    with pytest.raises(StageCheckError, match="device cuda was asked for, but torch sees no GPU here"):
        run_recipe(recipe, progress=False)


def test_defaults(tmp_path):
    verify = validate_recipe(verify_recipe(tmp_path)).stages[1]
    assert (verify.model, verify.iou_threshold, verify.score_threshold) == (
        "IDEA-Research/grounding-dino-tiny",
        0.5,
        0.3,
    )
    assert not hasattr(verify, "max_per_category")
