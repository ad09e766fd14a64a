"""render-sim end to end: the samples in the shards, checked against the scene they came from."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import cv2
import jsonschema
import numpy as np
import pytest
import webdataset as wds

from spfactory.core.recipe import validate_recipe
from spfactory.core.run import run_recipe
from spfactory.data import SPDataset, shard_paths
from spfactory.sim.catalog import FLOOR, VALID_RECEPTACLES
from spfactory.sim.scenes.sources import scene_source
from tests.conftest import sim_recipe

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def all_samples(sim_run) -> list[dict]:
    return list(SPDataset(sim_run, split=None))


@pytest.fixture(scope="session")
def sim_samples(all_samples) -> list[dict]:
    """The polar views: one object hidden, covering >= 5% of the frame."""
    return [s for s in all_samples if s["meta"]["source"]["viewpoint"]["sampler"] == "polar"]


@pytest.fixture(scope="session")
def frontier_samples(all_samples) -> list[dict]:
    return [s for s in all_samples if s["meta"]["source"]["viewpoint"]["sampler"] == "frontier"]


def backproject(depth: np.ndarray, K: np.ndarray, world_from_camera: np.ndarray, v, u) -> np.ndarray:
    z = depth[v, u]
    points = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z, np.ones_like(z)], -1)
    return (points @ world_from_camera.T)[..., :3]


def base_pixel(sample: dict) -> tuple[int, int] | None:
    """(u, v) where the hidden object's base centre projects, None when out of the frame."""
    K, pose = sample["camera"]["K"], sample["camera"]["world_from_camera"]
    base = np.linalg.inv(pose) @ np.array([*sample["objects"][0]["position"], 1.0])
    u, v = np.round(K[:2, :2] @ (base[:2] / base[2]) + K[:2, 2]).astype(int)
    inside = 0 <= u < sample["meta"]["width"] and 0 <= v < sample["meta"]["height"]
    return (int(u), int(v)) if inside else None


def test_the_run_has_samples_of_both_splits_and_no_shared_scene(sim_run, all_samples, sim_samples):
    stats = json.loads((sim_run / "stats.json").read_text())
    assert stats["samples"] == len(all_samples) and len(sim_samples) > 20
    scenes = {
        split: {s["meta"]["source"]["uri"] for s in sim_samples if s["meta"]["split"] == split}
        for split in ("train", "val")
    }
    assert scenes["train"] and scenes["val"] and not scenes["train"] & scenes["val"]


def test_every_sample_matches_the_schema(sim_run):
    validator = jsonschema.Draft202012Validator(json.loads((ROOT / "schemas" / "sample.schema.json").read_text()))
    for raw in wds.WebDataset(shard_paths(sim_run), shardshuffle=False):
        validator.validate(json.loads(raw["json"]))


def test_targets_cover_at_least_5_percent_and_sit_on_a_valid_receptacle(sim_run, sim_samples):
    recipe = validate_recipe(sim_recipe(sim_run))
    for sample in sim_samples:
        obj = sample["objects"][0]
        assert sample["target"].mean() >= 0.05
        spec = scene_source(recipe).scene(sample["meta"]["source"]["uri"])
        receptacle = next(r for r in sample["receptacles"] if r["id"] == obj["receptacle_id"])
        assert receptacle["category"] in VALID_RECEPTACLES[obj["category"]]
        # the recorded resting place: on one of that receptacle's upward surfaces, within 1 cm
        x, y, z = obj["position"]
        if receptacle["category"] == FLOOR:
            assert abs(z) < 0.01
        else:
            surfaces = spec.receptacle(receptacle["id"]).surfaces
            assert any(abs(z - s.z) < 0.01 and s.contains(x, y) for s in surfaces)


def test_the_spot_under_the_object_is_its_receptacles_upward_surface(sim_samples):
    """Project the object's base into the input image (object removed): the pixel there shows
    the receptacle it stood on, on an upward-facing surface, at the height it stood at."""
    checked = agree = 0
    for sample in sim_samples:
        obj = sample["objects"][0]
        K, pose = sample["camera"]["K"], sample["camera"]["world_from_camera"]
        pixel = base_pixel(sample)
        if pixel is None:
            continue
        u, v = pixel
        checked += 1
        height = backproject(sample["depth"], K, pose, np.array(v), np.array(u))[2]
        agree += (
            sample["receptacle_ids"][v, u] == obj["receptacle_id"]
            and sample["surface"][v, u]
            and abs(height - obj["position"][2]) < 0.02
        )
    assert checked > 20 and agree >= 0.9 * checked, f"{agree} of {checked} agree"


def test_with_and_without_images_are_equal_away_from_the_object(all_samples):
    for sample in all_samples:
        # JPEG works on 16x16 blocks (4:2:0): blocks with no object pixel encode identically
        near = cv2.dilate(sample["target"].astype(np.uint8), np.ones((33, 33), np.uint8)) > 0
        difference = np.abs(sample["image"].astype(int) - sample["image_with_object"]).max(-1)
        assert difference[~near].max() <= 2
        if sample["target"].any():
            assert difference[sample["target"]].mean() > 3  # and the object really is gone


def test_depth_is_consistent_with_the_camera_pose(all_samples):
    for sample in all_samples:
        floor_id = (
            next(r["id"] for r in sample["receptacles"] if r["category"] == FLOOR)
            if any(r["category"] == FLOOR for r in sample["receptacles"])
            else None
        )
        if floor_id is None:
            continue
        v, u = np.nonzero(sample["receptacle_ids"] == floor_id)
        z = backproject(sample["depth"], sample["camera"]["K"], sample["camera"]["world_from_camera"], v, u)[:, 2]
        assert np.abs(z).max() < 0.01
        assert sample["surface"][v, u].mean() > 0.99  # the floor faces up


def test_same_recipe_and_seed_give_the_same_keys_and_masks(sim_run, all_samples, tmp_path):
    again = tmp_path / "again"
    run_recipe(validate_recipe(sim_recipe(again)), progress=False)
    first = {s["key"]: np.packbits(s["target"]).tobytes() for s in all_samples}
    second = {s["key"]: np.packbits(s["target"]).tobytes() for s in SPDataset(again, split=None)}
    assert first == second


def test_without_a_render_device_render_sim_says_how_to_get_one(tmp_path):
    recipe = tmp_path / "sim.yaml"
    recipe.write_text(json.dumps(sim_recipe(tmp_path / "out")))
    env = {**os.environ, "VK_ICD_FILENAMES": str(tmp_path / "no-such-driver.json")}
    done = subprocess.run(
        [sys.executable, "-m", "spfactory", "render-sim", str(recipe)],
        capture_output=True,
        text=True,
        env=env,
        cwd=ROOT,
    )
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert "no Vulkan render device" in done.stderr and "make setup" in done.stderr
    assert not (tmp_path / "out").exists()  # refused before any work


def test_render_sim_refuses_a_non_simulator_recipe(tmp_path):
    from tests.conftest import SYNTHETIC_RECIPE

    recipe = tmp_path / "synthetic.yaml"
    recipe.write_text(json.dumps(SYNTHETIC_RECIPE))
    done = subprocess.run(
        [sys.executable, "-m", "spfactory", "render-sim", str(recipe)], capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode == 2 and "spfactory build" in done.stderr


def test_export_coco_writes_what_pycocotools_reads(sim_run, all_samples, tmp_path):
    from pycocotools.coco import COCO

    from spfactory.export import export_coco

    coco = COCO(str(export_coco(sim_run, tmp_path / "coco")))
    by_key = {s["key"]: s for s in all_samples}
    assert len(coco.imgs) == len(all_samples)
    names = {c["id"]: c["name"] for c in coco.cats.values()}
    assert len(coco.anns) > len(coco.imgs)  # some views show other objects too
    for image in coco.imgs.values():
        sample = by_key[image["spfactory_key"]]
        annotations = coco.imgToAnns[image["id"]]
        targets = [a for a in annotations if a["spfactory_target"]]
        others = [a for a in annotations if not a["spfactory_target"]]
        assert annotations[: len(targets)] == targets  # the targets come first
        assert len(targets) == len(sample["objects"]) and len(others) == len(sample["meta"]["extra"]["other_objects"])
        for other in others:  # the other objects in view are not where the target was
            assert not (coco.annToMask(other).astype(bool) & sample["target"]).any()
        for annotation, obj in zip(targets, sample["objects"]):
            assert names[annotation["category_id"]] == sample["category"]
            assert np.array_equal(coco.annToMask(annotation).astype(bool), obj["mask"])
            x, y, w, h = annotation["bbox"]
            assert [x, y, x + w, y + h] == obj["bbox"]
        picture = cv2.imread(str(tmp_path / "coco" / "images" / image["file_name"]))[..., ::-1]
        assert np.array_equal(picture, sample["image_with_object"])  # copied, not re-encoded
        empty = cv2.imread(str(tmp_path / "coco" / image["empty_file_name"]))[..., ::-1]
        assert np.array_equal(empty, sample["image"])


# -- placement labels -----------------------------------------------------------------------------


def test_placement_labels_nest_and_lie_on_valid_receptacles(all_samples):
    for sample in all_samples:
        placement, fits, reach = sample["placement"], sample["geometry"], sample["reachable"]
        assert not (fits & ~placement).any() and not (reach & ~placement).any()
        assert not (placement & ~sample["surface"]).any(), "placement is on upward-facing pixels only"
        categories = {r["id"]: r["category"] for r in sample["receptacles"]}
        valid = VALID_RECEPTACLES[sample["category"]]
        on = {categories[i] for i in np.unique(sample["receptacle_ids"][placement])}
        assert on <= set(valid), f"{sample['key']}: placement on {on - set(valid)}"


def test_target_pixels_on_the_surface_back_project_to_the_objects_resting_height(sim_samples):
    """Where the object stood, the input image shows its receptacle's surface: those target
    pixels back-project to the height the object rested at (within 2 cm)."""
    checked = 0
    for sample in sim_samples:
        obj = sample["objects"][0]
        under = sample["target"] & sample["placement"]
        if under.sum() < 20:
            continue
        checked += 1
        v, u = np.nonzero(under)
        z = backproject(sample["depth"], sample["camera"]["K"], sample["camera"]["world_from_camera"], v, u)[:, 2]
        on_level = np.abs(z - obj["position"][2]) < 0.02
        assert on_level.mean() > 0.9, f"{sample['key']}: {on_level.mean():.2f} of the pixels at the object's height"
    assert checked > 10


def test_the_object_fits_where_it_stood(sim_samples):
    """The footprint-fit label, checked against physics: where an object came to rest, its
    footprint fits (when that spot is in view)."""
    checked = fits = 0
    for sample in sim_samples:
        pixel = base_pixel(sample)
        if pixel is None:
            continue
        u, v = pixel
        if not sample["placement"][v, u]:
            continue
        checked += 1
        fits += bool(sample["geometry"][v, u])
    assert checked > 10 and fits >= 0.85 * checked, f"fits at {fits} of {checked} resting spots"


def test_frontier_views_keep_every_frame_and_record_the_coverage_reached(frontier_samples):
    assert frontier_samples
    for sample in frontier_samples:
        viewpoint = sample["meta"]["source"]["viewpoint"]
        assert viewpoint["run_coverage"] >= 0.9
        assert sample["category"] == sample["meta"]["category"]
        assert all(o["category"] == sample["category"] for o in sample["objects"])
    # no coverage filter: frames with the category out of sight are kept, with an empty target
    assert any(not s["target"].any() for s in frontier_samples)
    frames = {(s["meta"]["source"]["uri"], s["meta"]["source"]["viewpoint"]["frame"]) for s in frontier_samples}
    assert len(frames) == len(frontier_samples)  # one category per frame in this recipe


def test_polar_views_hide_every_instance_and_put_the_object_anywhere_in_the_frame(sim_run, sim_samples):
    errors = []
    for sample in sim_samples:
        others = sample["meta"]["extra"]["other_objects"]
        assert all(o["category"] != sample["category"] for o in others), "another instance stayed in view"
        assert sample["objects"][0]["category"] == sample["category"]
        # the camera was aimed so that the object's centre lands at the recorded offset (share of the half-frame)
        x0, y0, x1, y1 = sample["objects"][0]["bbox"]
        width, height = sample["meta"]["width"], sample["meta"]["height"]
        centre = np.array([(x0 + x1) / width - 1, (y0 + y1) / height - 1])
        errors.append(np.abs(centre - sample["meta"]["source"]["viewpoint"]["aim_offset"]).max())
    assert np.quantile(errors, 0.8) < 0.3, "targets land where the cameras were aimed (up to the box's cut at the edge)"
    targets = json.loads((sim_run / "stats.json").read_text())["targets"]
    assert targets["objects"] >= len(sim_samples) and sum(map(sum, targets["centroids"])) == targets["objects"]
    assert targets["centre_share"] < 0.25, "target centres spread over the frame, not in the middle"


def test_frames_are_asked_about_the_categories_they_show_first():
    from types import SimpleNamespace

    from spfactory.sim.scene import object_label
    from spfactory.sim.views.stage import RenderViews, ViewsParams

    labels = np.zeros((20, 20), np.int32)
    labels[:5, :5] = object_label(3)  # 25 pixels of the vase (object 3): in view
    labels[10, 10] = object_label(1)  # one pixel of a cushion: a speck, not in view
    by_category = {c: [SimpleNamespace(id=i)] for i, c in ((1, "cushion"), (2, "laptop"), (3, "vase"), (4, "book"))}
    frontier = {"categories_per_frame": 1, "prefer_in_view": True}
    stage = RenderViews(ViewsParams(frontier=frontier), recipe=None)
    for seed in range(5):
        assert stage._frame_categories(by_category, labels, np.random.default_rng(seed)) == ["vase"]
    stage.params.frontier.categories_per_frame = 2
    drawn = {tuple(stage._frame_categories(by_category, labels, np.random.default_rng(s))) for s in range(20)}
    assert all("vase" in pair and len(pair) == 2 for pair in drawn) and len(drawn) >= 2
    stage.params.frontier.prefer_in_view = False
    drawn = {tuple(stage._frame_categories(by_category, labels, np.random.default_rng(s))) for s in range(20)}
    assert any("vase" not in pair for pair in drawn)
