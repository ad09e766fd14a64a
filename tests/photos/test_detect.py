import numpy as np
import pytest
import torch
from transformers.models.grounding_dino.modeling_grounding_dino import GroundingDinoObjectDetectionOutput
from transformers.models.owlv2.modeling_owlv2 import Owlv2ObjectDetectionOutput
from transformers.models.owlvit.modeling_owlvit import OwlViTObjectDetectionOutput

from spfactory.core import registry
from spfactory.core.components import StageCheckError, Task
from spfactory.core.recipe import validate_recipe
from spfactory.core.run import run_recipe
from spfactory.core.sample import Reject
from spfactory.photos.detect import select
from spfactory.vision.detectors import Detection, decode_queries, prompt_text
from tests.photos.tiny_models import (
    build_grounding_dino,
    build_owlv2,
    build_owlvit,
    recipe_stages,
    source_sample,
)

TASK = Task("train-000000", "train", [])
DETECTORS = registry.components("detector")
VASE_AND_CLOCK = [("vase", "vase"), ("alarm clock", "alarm clock")]


@pytest.fixture(scope="module")
def models(tmp_path_factory):
    root = tmp_path_factory.mktemp("detectors")
    return {
        "owlv2": build_owlv2(root / "owlv2"),
        "owlvit": build_owlvit(root / "owlvit"),
        "grounding-dino": build_grounding_dino(root / "grounding-dino"),
    }


def logit(p: float) -> float:
    return float(np.log(p / (1 - p)))


# --- model outputs -> pixel boxes, on hand-made outputs ------------------------------------


@pytest.mark.parametrize(
    ("backend", "output_class", "expected"),
    [
        # a 200x100 image: OWLv2 pads it to 200x200, so y spans 200 pixels; OWL-ViT's span the image
        ("owlv2", Owlv2ObjectDetectionOutput, (50, 40, 150, 60)),
        ("owlvit", OwlViTObjectDetectionOutput, (50, 20, 150, 30)),
    ],
)
def test_owl_boxes_become_pixels_of_the_original_image(models, backend, output_class, expected):
    detector = DETECTORS[backend](str(models[backend]), "cpu", VASE_AND_CLOCK)
    logits = torch.tensor([[[logit(0.2), logit(0.8)], [logit(0.1), logit(0.2)]]])  # (image, query, prompt)
    pred_boxes = torch.tensor([[[0.5, 0.25, 0.5, 0.1], [0.5, 0.5, 0.2, 0.2]]])  # cx, cy, w, h
    [found] = detector.decode(output_class(logits=logits, pred_boxes=pred_boxes), [(200, 100)], threshold=0.3)
    [detection] = found  # the second query scores 0.2 at best: below the threshold
    assert detection.category == "alarm clock"  # its best prompt
    assert detection.score == pytest.approx(0.8)
    np.testing.assert_allclose(detection.bbox, expected, atol=1e-4)


def test_grounding_dino_scores_each_prompt_by_its_tokens_and_boxes_span_the_image(models):
    detector = DETECTORS["grounding-dino"](str(models["grounding-dino"]), "cpu", VASE_AND_CLOCK)
    assert prompt_text(["vase", "alarm clock"]) == ("vase. alarm clock.", [(0, 4), (6, 17)])
    # [CLS] v ##a ##s ##e . a ##l ##a ##r ##m c ##l ##o ##c ##k . [SEP]
    assert detector.owner.tolist() == [-1, 0, 0, 0, 0, -1] + [1] * 10 + [-1, -1]
    logits = torch.full((1, 3, 256), -10.0)
    logits[0, 0, 12] = logit(0.9)  # "##l" of clock
    logits[0, 1, 2] = logit(0.6)  # "##a" of vase
    logits[0, 1, 5] = logit(0.99)  # the dot belongs to no prompt
    logits[0, 2, 16:] = 10.0  # the last dot, [SEP] and padding: no prompt either
    pred_boxes = torch.tensor([[[0.5, 0.5, 0.2, 0.4], [0.25, 0.25, 0.5, 0.5], [0.5, 0.5, 1.0, 1.0]]])
    output = GroundingDinoObjectDetectionOutput(logits=logits, pred_boxes=pred_boxes)
    [found] = detector.decode(output, [(200, 100)], threshold=0.3)
    assert [d.category for d in found] == ["alarm clock", "vase"]
    assert [d.score for d in found] == pytest.approx([0.9, 0.6])
    np.testing.assert_allclose(found[0].bbox, (80, 30, 120, 70), atol=1e-4)
    np.testing.assert_allclose(found[1].bbox, (0, 0, 100, 50), atol=1e-4)


def test_threshold_and_boxes_outside_the_image():
    scores = np.array([[0.31, 0.1], [0.3, 0.0], [0.0, 0.9], [0.8, 0.0]])
    pred_boxes = np.array([[0.5, 0.5, 0.2, 0.2]] * 3 + [[0.5, 0.9, 0.2, 0.1]])  # the last lies below y = 0.5
    frame, image = (100, 100), (100, 50)  # a 100x50 image padded to a square
    found = decode_queries(scores, pred_boxes, ["vase", "book"], frame, image, threshold=0.3)
    assert [(d.category, d.score) for d in found] == [("vase", 0.31), ("book", 0.9)]  # above 0.3, not at it
    assert found[0].bbox == pytest.approx((40, 40, 60, 50))  # clipped at the image's bottom edge


# --- which boxes are kept, on hand-made detections -------------------------------------------


def test_non_maximum_suppression_and_the_limit_per_category():
    vases = [
        Detection("vase", (x, 0, x + 10, 10), score)
        for x, score in zip(range(0, 60, 10), [0.4, 0.9, 0.5, 0.8, 0.6, 0.7])
    ]
    duplicate = Detection("vase", (11, 0, 21, 10), 0.85)  # IoU 9/11 with the 0.9 one
    lamp_on_it = Detection("table lamp", (10, 0, 20, 10), 0.3)  # other categories do not suppress
    kept = select([*vases, duplicate, lamp_on_it], ["book"], 0.0, nms_iou=0.5, max_per_category=4)
    assert [(d.category, d.score) for d in kept] == [
        ("vase", 0.9),
        ("vase", 0.8),
        ("vase", 0.7),
        ("vase", 0.6),
        ("table lamp", 0.3),
    ]


def test_overlapping_books_merge_into_one_box():
    books = [
        Detection("book", (0, 0, 10, 30), 0.5),
        Detection("book", (8, 0, 18, 30), 0.7),  # overlaps the first
        Detection("book", (16, 2, 25, 28), 0.4),  # overlaps the second
        Detection("book", (40, 0, 50, 30), 0.6),  # on its own
    ]
    vases = [Detection("vase", (0, 40, 10, 50), 0.5), Detection("vase", (1, 40, 11, 50), 0.6)]
    kept = select(books + vases, ["book"], 0.0, nms_iou=0.5, max_per_category=4)
    assert kept == [
        Detection("book", (0, 0, 25, 30), 0.7),  # the union, with the best score
        Detection("book", (40, 0, 50, 30), 0.6),
        Detection("vase", (1, 40, 11, 50), 0.6),  # not a merge category: suppressed instead
    ]
    # a higher merge_iou keeps slightly overlapping books apart (IoU 2x30 / 540 = 0.11)
    assert len(select(books, ["book"], 0.2, nms_iou=0.5, max_per_category=4)) == 4


# --- the real forward path, tiny models ------------------------------------------------------


def patch_grid(frame: tuple[int, int], image: tuple[int, int]) -> list[tuple]:
    """The boxes of the tiny OWL models (see tiny_models): a 4x4 grid of cells over the frame, each
    centred on its cell's lower-right corner, clipped to the image, kept when at least 1 px a side."""
    cells = []
    for row in range(4):
        for col in range(4):
            x0, x1 = (col + 0.5) / 4 * frame[0], (col + 1.5) / 4 * frame[0]
            y0, y1 = (row + 0.5) / 4 * frame[1], (row + 1.5) / 4 * frame[1]
            x0, x1, y0, y1 = min(x0, image[0]), min(x1, image[0]), min(y0, image[1]), min(y1, image[1])
            if x1 - x0 >= 1 and y1 - y0 >= 1:
                cells.append((x0, y0, x1, y1))
    return sorted(cells)


@pytest.mark.parametrize("backend", ["owlv2", "owlvit"])
def test_owl_forward_pass_gives_boxes_in_original_pixels(models, backend):
    detector = DETECTORS[backend](str(models[backend]), "cpu", [("vase", "vase"), ("book", "book")])
    wide, tall = np.zeros((40, 60, 3), np.uint8), np.full((64, 32, 3), 200, np.uint8)
    found = detector.detect([wide, tall], threshold=0.0)
    for detections, (width, height) in zip(found, [(60, 40), (32, 64)]):
        side = max(width, height)
        frame = (side, side) if backend == "owlv2" else (width, height)
        boxes = sorted(d.bbox for d in detections)
        np.testing.assert_allclose(boxes, patch_grid(frame, (width, height)), atol=0.01)
        assert all(isinstance(d.score, float) and 0 <= d.score <= 1 for d in detections)
        assert {d.category for d in detections} <= {"vase", "book"}
    # OWLv2: the wide image's bottom row of cells lies in the padding (y >= 52.5 of 60) and is gone
    assert len(found[0]) == (12 if backend == "owlv2" else 16)


@pytest.mark.parametrize("backend", ["owlv2", "owlvit", "grounding-dino"])
def test_detect_stage_appends_objects_for_a_batch(models, backend):
    [stage] = recipe_stages(
        [
            {
                "stage": "detect",
                "backend": backend,
                "model": str(models[backend]),
                "score_threshold": 0.0,
                "batch_size": 3,
            }
        ],
        ["vase", "book"],
    )
    assert stage.resources.batch_size == 3 and stage.resources.gpus == 0
    stage.check()
    stage.setup()
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (h, w, 3), dtype=np.uint8) for h, w in [(48, 64), (64, 40), (50, 50)]]
    gray = source_sample("gray", np.zeros((32, 32), np.uint8))
    results = list(stage.process([source_sample(f"s{i}", im) for i, im in enumerate(images)] + [gray], TASK))
    assert isinstance(results[0], Reject) and results[0].key == "gray" and "HxWx3 uint8" in results[0].reason
    for sample, image in zip(results[1:], images):
        objects = sample.meta["objects"]
        assert objects, "score_threshold 0 keeps boxes"
        for category in ("vase", "book"):
            assert len([o for o in objects if o["category"] == category]) <= 4
        for o in objects:
            assert set(o) == {"category", "bbox", "score", "stage", "model"}
            assert o["stage"] == "detect" and o["model"] == str(models[backend]) and 0 <= o["score"] <= 1
            x0, y0, x1, y1 = o["bbox"]
            assert 0 <= x0 < x1 <= image.shape[1] and 0 <= y0 < y1 <= image.shape[0]
    assert stage.provenance()["model"] == str(models[backend])


def test_an_image_without_detections_is_rejected(models):
    [stage] = recipe_stages(
        [{"stage": "detect", "backend": "owlvit", "model": str(models["owlvit"]), "score_threshold": 1.0}],
        ["vase", "book"],
    )
    stage.setup()
    [result] = stage.process([source_sample("empty", np.zeros((32, 32, 3), np.uint8))], TASK)
    assert isinstance(result, Reject)
    assert result.reason == "no detection of vase, book above score 1.0"


# --- ground truth ---------------------------------------------------------------------------


def test_coco_backend_copies_ground_truth_boxes():
    truth = [
        {"category": "vase", "bbox": [0, 0, 10, 10]},
        {"category": "chair", "bbox": [20, 20, 30, 30]},  # not a recipe category
        {"category": "book", "bbox": [40, 0, 50, 30]},
        {"category": "book", "bbox": [48, 0, 58, 30]},  # overlaps the previous book
        *({"category": "vase", "bbox": [x, 40, x + 5, 45]} for x in range(0, 50, 10)),  # 6 vases in all
        {"category": "vase", "bbox": [5, 5, 5, 9]},  # no area
    ]
    [stage] = recipe_stages([{"stage": "detect", "backend": "coco"}], ["vase", "book"])
    image = np.zeros((64, 64, 3), np.uint8)
    samples = [
        source_sample("gt", image, truth),
        source_sample("chairs", image, truth[1:2]),
        source_sample("none", image),
    ]
    found, chairs, none = stage.process(samples, TASK)
    objects = [(o["category"], o["bbox"], o["score"], o["model"]) for o in found.meta["objects"]]
    assert objects == [
        ("vase", [0.0, 0.0, 10.0, 10.0], None, "coco-ground-truth"),
        ("vase", [0.0, 40.0, 5.0, 45.0], None, "coco-ground-truth"),
        ("vase", [10.0, 40.0, 15.0, 45.0], None, "coco-ground-truth"),
        ("vase", [20.0, 40.0, 25.0, 45.0], None, "coco-ground-truth"),  # at most 4, in file order
        ("book", [40.0, 0.0, 58.0, 30.0], None, "coco-ground-truth"),  # the two books, merged
    ]
    assert chairs.reason == "no ground-truth object of vase, book"
    assert "no meta['extra']['ground_truth']" in none.reason


# --- checks before any work -------------------------------------------------------------------


def detect_recipe(output, **detect) -> dict:
    return {
        "name": "detect-check",
        "output": str(output),
        "categories": ["vase"],
        "source": {"kind": "synthetic", "samples": 2},
        "stages": [{"stage": "draw_tabletop", "size": 32}, {"stage": "detect", "backend": "owlv2", **detect}],
    }


def test_a_missing_model_folder_stops_the_run_before_anything_is_written(tmp_path):
    output = tmp_path / "run"
    recipe = validate_recipe(detect_recipe(output, model=str(tmp_path / "no-such-model")))
    with pytest.raises(StageCheckError, match="does not exist; pass a folder written by save_pretrained"):
        run_recipe(recipe, progress=False)
    assert not output.exists()


def test_model_folders_that_are_not_the_backends_model(tmp_path, models):
    (tmp_path / "empty").mkdir()
    with pytest.raises(StageCheckError, match="holds no config.json"):
        run_recipe(validate_recipe(detect_recipe(tmp_path / "a", model=str(tmp_path / "empty"))), progress=False)
    with pytest.raises(StageCheckError, match="is a 'owlvit' model; this backend needs 'owlv2'"):
        run_recipe(validate_recipe(detect_recipe(tmp_path / "b", model=str(models["owlvit"]))), progress=False)
    with pytest.raises(StageCheckError, match=r"prompts given for categories not in the recipe: \['book'\]"):
        recipe = detect_recipe(tmp_path / "c", model=str(models["owlv2"]), prompts={"book": ["novel"]})
        run_recipe(validate_recipe(recipe), progress=False)
    assert not any((tmp_path / name).exists() for name in "abc")


def test_defaults_in_the_recipe(tmp_path):
    recipe = validate_recipe(detect_recipe(tmp_path))
    detect = recipe.stages[1]
    assert detect.model == "google/owlv2-base-patch16-ensemble"
    assert (detect.score_threshold, detect.max_per_category, detect.merge_categories) == (0.3, 4, ["book"])
