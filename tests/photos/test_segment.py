import json
import tarfile
from pathlib import Path

import numpy as np
import pytest
import torch
from transformers import SamProcessor

import spfactory.photos.detect  # noqa: F401  (registers the detect stages)
from spfactory.core import recipe as recipe_module
from spfactory.core import registry
from spfactory.core.components import Source, StageCheckError, Task
from spfactory.core.masks import decode_rle, encode_rle
from spfactory.core.recipe import validate_recipe
from spfactory.core.run import run_recipe
from spfactory.core.sample import Reject
from spfactory.photos.segment import dilate, finish, ground_truth_mask
from spfactory.vision.segmenters import SamParams, SamSegmenter, best_masks, sam_prompts
from tests.photos.tiny_models import build_owlv2, build_sam, recipe_stages, source_sample

TASK = Task("train-000000", "train", [])


@pytest.fixture(scope="module")
def sam(tmp_path_factory) -> Path:
    return build_sam(tmp_path_factory.mktemp("sam") / "sam")


def box_mask(shape, box) -> np.ndarray:
    mask = np.zeros(shape, bool)
    x0, y0, x1, y1 = box
    mask[y0:y1, x0:x1] = True
    return mask


# --- SAM's pieces, on hand-made tensors ----------------------------------------------------


def test_the_mask_with_the_best_predicted_iou_is_kept():
    pred_masks = torch.arange(2 * 3 * 4, dtype=torch.float32).reshape(2, 3, 2, 2)  # (objects, 3, h, w)
    iou_scores = torch.tensor([[0.1, 0.9, 0.5], [0.7, 0.2, 0.3]])
    chosen = best_masks(pred_masks, iou_scores)
    assert torch.equal(chosen[0], pred_masks[0, 1]) and torch.equal(chosen[1], pred_masks[1, 0])


def test_prompts_are_box_centres_in_the_resized_image(sam):
    # a 60x40 image resized so its longer side is 64: 64x43 (SAM rounds 42.67 up)
    prompts = sam_prompts([(0, 0, 30, 20), (30, 20, 60, 40)], original=(40, 60), resized=(43, 64), with_box=True)
    np.testing.assert_allclose(prompts["input_points"], [[[[16, 10.75]], [[48, 32.25]]]])
    np.testing.assert_allclose(prompts["input_boxes"], [[[0, 0, 32, 21.5], [32, 21.5, 64, 43]]])
    assert prompts["input_labels"].tolist() == [[[1], [1]]]
    assert "input_boxes" not in sam_prompts([(0, 0, 30, 20)], (40, 60), (43, 64), with_box=False)
    # the same numbers as SamProcessor's own scaling of prompts
    processor = SamProcessor(image_processor=SamSegmenter(SamParams(model=str(sam), device="cpu")).processor)
    theirs = processor(images=[np.zeros((40, 60, 3), np.uint8)], input_points=[[[15, 10]]], return_tensors="pt")
    np.testing.assert_allclose(theirs["input_points"][0, 0, 0], [16, 10.75])
    assert theirs["reshaped_input_sizes"].tolist() == [[43, 64]]


def test_low_resolution_masks_come_back_at_the_image_size(sam):
    # The model's 32x32 masks span the padded 64x64 input; the 60x40 image fills its top 64x43.
    # Logits positive above row 16 (of 32) cover y < 32 of the input: y < 32 * 40 / 43 = 29.8 of
    # the image (without cutting the padding off first, it would be y < 20).
    segmenter = SamSegmenter(SamParams(model=str(sam), device="cpu"))
    low = torch.full((1, 32, 32), -5.0)
    low[:, :16] = 5.0
    [mask] = segmenter.to_image_size(low, original=(40, 60), resized=(43, 64))
    assert mask.shape == (40, 60) and mask.dtype == bool
    assert mask[:29].all() and not mask[31:].any()


def test_sam_forward_pass_gives_one_image_sized_mask_per_object(sam):
    rng = np.random.default_rng(0)
    images = [rng.integers(0, 256, (40, 60, 3), dtype=np.uint8), rng.integers(0, 256, (64, 32, 3), dtype=np.uint8)]
    boxes = [[(0, 0, 30, 20), (30, 20, 60, 40)], [(4, 4, 20, 30)]]
    for prompt in ("point", "point+box"):
        masks = SamSegmenter(SamParams(model=str(sam), device="cpu", prompt=prompt)).segment(images, boxes)
        assert [m.shape for m in masks] == [(2, 40, 60), (1, 64, 32)]
        assert all(m.dtype == bool for m in masks)


# --- dilation and the area limit ------------------------------------------------------------


def test_dilation_grows_a_mask_by_a_square():
    dot = box_mask((32, 32), (16, 16, 17, 17))
    assert dilate(dot, 0).sum() == 1 and dilate(dot, 1).sum() == 1
    assert np.array_equal(dilate(dot, 3), box_mask((32, 32), (15, 15, 18, 18)))
    assert np.array_equal(dilate(dot, 15), box_mask((32, 32), (9, 9, 24, 24)))


def objects_sample(*boxes):
    sample = source_sample("objects", np.zeros((40, 50, 3), np.uint8))  # 2000 pixels
    sample.meta["objects"] = [
        {"category": "vase", "bbox": list(box), "score": 0.9, "stage": "detect", "model": "m"} for box in boxes
    ]
    return sample


def test_masks_are_dilated_filtered_by_area_and_stored_as_rle():
    params = recipe_stages([{"stage": "segment", "backend": "coco", "dilation": 3}], ["vase"])[0].params
    small, large = box_mask((40, 50), (0, 0, 8, 8)), box_mask((40, 50), (10, 10, 30, 30))
    sample = objects_sample((0, 0, 8, 8), (10, 10, 30, 30), (40, 0, 45, 5))
    result = finish(sample, [small, large, np.zeros((40, 50), bool)], params)
    [kept] = result.meta["objects"]
    # 8x8 dilated by 3x3 grows a pixel on each side: 9x9 at the image corner, 81 / 2000 = 4%
    assert np.array_equal(decode_rle(kept["mask"]), box_mask((40, 50), (0, 0, 9, 9)))
    assert kept["bbox"] == [0, 0, 8, 8]  # the detector's box is kept
    dropped = result.meta["extra"]["segment_dropped"]
    assert [d["reason"] for d in dropped] == ["mask covers 24.2% of the image, more than 10%", "no mask"]


def test_an_image_with_no_object_left_is_rejected_with_the_reason():
    params = recipe_stages([{"stage": "segment", "backend": "coco", "dilation": 0}], ["vase"])[0].params
    large, empty = box_mask((40, 50), (0, 0, 30, 30)), np.zeros((40, 50), bool)
    all_large = finish(objects_sample((0, 0, 30, 30), (0, 0, 30, 30)), [large, large], params)
    assert isinstance(all_large, Reject)
    assert all_large.reason == "every object mask covers more than 10% of the image"
    assert finish(objects_sample((0, 0, 1, 1)), [empty], params).reason == "no mask"
    mixed = finish(objects_sample((0, 0, 1, 1), (0, 0, 30, 30)), [empty, large], params)
    assert mixed.reason == "no object left: 1 without a mask, 1 with a mask covering more than 10% of the image"
    assert [d["reason"] for d in mixed.detail["dropped"]][0] == "no mask"


# --- ground truth ---------------------------------------------------------------------------


def test_ground_truth_masks_are_matched_by_category_and_box():
    shape = (40, 50)
    vase, other_vase = box_mask(shape, (0, 0, 10, 10)), box_mask(shape, (30, 0, 40, 10))
    books = [box_mask(shape, (10, 20, 15, 40)), box_mask(shape, (14, 20, 20, 40))]
    truth = [
        {"category": "vase", "bbox": [0, 0, 10, 10], "mask": encode_rle(vase)},
        {"category": "vase", "bbox": [30, 0, 40, 10], "mask": encode_rle(other_vase)},
        {"category": "cushion", "bbox": [0, 0, 10, 10], "mask": encode_rle(box_mask(shape, (1, 1, 9, 9)))},
        {"category": "book", "bbox": [10, 20, 15, 40], "mask": encode_rle(books[0])},
        {"category": "book", "bbox": [14, 20, 20, 40], "mask": encode_rle(books[1])},
        {"category": "laptop", "bbox": [20, 0, 30, 10]},  # no mask
    ]

    def mask_for(category, bbox, match_iou=0.5):
        return ground_truth_mask({"category": category, "bbox": bbox}, truth, shape, match_iou)

    assert np.array_equal(mask_for("vase", [1, 0, 11, 10]), vase)  # IoU 9/11 with the first vase only
    assert np.array_equal(mask_for("book", [10, 20, 20, 40]), books[0] | books[1])  # a merged cluster
    assert mask_for("vase", [0, 20, 10, 30]) == "no ground-truth object matches its box"
    assert mask_for("laptop", [20, 0, 30, 10]) == "its ground truth has no mask"
    small = {"category": "vase", "bbox": [0, 0, 10, 10], "mask": encode_rle(np.ones((20, 25), bool))}
    wrong_size = ground_truth_mask({"category": "vase", "bbox": [0, 0, 10, 10]}, [small], shape, 0.5)
    assert wrong_size == "ground-truth mask of size [20, 25] does not match the image (40x50)"


# --- runs through the engine, with a source of hand-made images -------------------------------

RNG = np.random.default_rng(0)
IMAGES = {
    "two-vases": RNG.integers(0, 256, (48, 64, 3), dtype=np.uint8),
    "big-book": RNG.integers(0, 256, (40, 40, 3), dtype=np.uint8),
    "no-truth": RNG.integers(0, 256, (32, 48, 3), dtype=np.uint8),
}
TRUTH = {
    "two-vases": [
        {"category": "vase", "bbox": [4, 4, 12, 16], "mask": encode_rle(box_mask((48, 64), (4, 4, 12, 16)))},
        {"category": "vase", "bbox": [40, 30, 50, 40], "mask": encode_rle(box_mask((48, 64), (40, 30, 50, 40)))},
    ],
    "big-book": [{"category": "book", "bbox": [0, 0, 30, 30], "mask": encode_rle(box_mask((40, 40), (0, 0, 30, 30)))}],
    "no-truth": None,
}


class HandMadeImages(Source):
    """One task of the images above, as a local-file source would give them."""

    name = "segment_test_images"

    def plan(self) -> list[Task]:
        return [Task("train-000000", "train", list(IMAGES))]

    def read(self, task: Task):
        for key in task.items:
            yield source_sample(key, IMAGES[key], TRUTH[key])


@pytest.fixture
def hand_made_source():
    registry.register("source")(HandMadeImages)
    recipe_module.recipe_model.cache_clear()  # the recipe model is built from the registered components
    yield
    del registry._registry["source"][HandMadeImages.name]
    recipe_module.recipe_model.cache_clear()


def run(output: Path, stages: list[dict], categories: list[str]) -> tuple[dict, list[dict], dict]:
    """Run a recipe over the hand-made images: (meta of each written sample by key, rejects, stats)."""
    raw = {"name": "segment-test", "output": str(output), "categories": categories}
    stats = run_recipe(
        validate_recipe({**raw, "source": {"kind": HandMadeImages.name}, "stages": stages}), progress=False
    )
    written = {}
    for shard in sorted((output / "shards").glob("*.tar")):
        with tarfile.open(shard) as tar:
            for member in tar.getmembers():
                if member.name.endswith(".json"):
                    meta = json.loads(tar.extractfile(member).read())
                    written[meta["key"]] = meta
    rejects = [json.loads(line) for line in (output / "rejects.jsonl").read_text().splitlines()]
    return written, rejects, stats


def test_coco_detect_and_segment_end_to_end(tmp_path, hand_made_source):
    stages = [{"stage": "detect", "backend": "coco"}, {"stage": "segment", "backend": "coco", "dilation": 3}]
    written, rejects, stats = run(tmp_path / "run", stages, ["vase", "book"])
    assert list(written) == ["two-vases"]
    objects = written["two-vases"]["objects"]
    assert [(o["category"], o["bbox"], o["score"], o["model"]) for o in objects] == [
        ("vase", [4, 4, 12, 16], None, "coco-ground-truth"),
        ("vase", [40, 30, 50, 40], None, "coco-ground-truth"),
    ]
    # the ground-truth masks, dilated by a 3x3 square
    assert np.array_equal(decode_rle(objects[0]["mask"]), box_mask((48, 64), (3, 3, 13, 17)))
    assert np.array_equal(decode_rle(objects[1]["mask"]), box_mask((48, 64), (39, 29, 51, 41)))
    assert {(r["key"], r["stage"], r["reason"]) for r in rejects} == {
        ("big-book", "segment", "every object mask covers more than 10% of the image"),
        (
            "no-truth",
            "detect",
            "no meta['extra']['ground_truth']: the coco backend needs a source that knows the objects (a COCO file)",
        ),
    }
    assert stats["samples"] == 1 and stats["rejected"] == 2


def test_tiny_owlv2_and_sam_end_to_end(tmp_path, hand_made_source, sam):
    owlv2 = build_owlv2(tmp_path / "owlv2")
    stages = [
        {"stage": "detect", "backend": "owlv2", "model": str(owlv2), "score_threshold": 0.0, "batch_size": 2},
        {"stage": "segment", "backend": "sam", "model": str(sam), "dilation": 0, "max_fraction": 1.0, "batch_size": 2},
    ]
    written, rejects, stats = run(tmp_path / "run", stages, ["vase"])
    # every image is written (the shard writer validated each against the sample schema), each with
    # the 4 best of the tiny OWLv2's boxes (it has one in every patch cell) and a mask for each
    assert sorted(written) == sorted(IMAGES) and rejects == []
    for key, meta in written.items():
        assert len(meta["objects"]) == 4
        for o in meta["objects"]:
            assert o["stage"] == "detect" and o["model"] == str(owlv2)
            assert tuple(o["mask"]["size"]) == IMAGES[key].shape[:2] and decode_rle(o["mask"]).any()


def test_a_missing_sam_model_stops_the_run_before_anything_is_written(tmp_path, hand_made_source):
    output = tmp_path / "run"
    stages = [{"stage": "detect", "backend": "coco"}, {"stage": "segment", "backend": "sam", "model": "./no/such/sam"}]
    with pytest.raises(StageCheckError, match="stage segment \\(backend sam\\).*'./no/such/sam' does not exist"):
        run(output, stages, ["vase"])
    assert not output.exists()
