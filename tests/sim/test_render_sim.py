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

from spfactory.core.engine import run_recipe
from spfactory.core.recipe import validate_recipe
from spfactory.data import SPDataset, shard_paths
from spfactory.sim.catalog import FLOOR, VALID_RECEPTACLES
from spfactory.sim.stages import scene_for
from tests.conftest import sim_recipe

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="session")
def sim_samples(sim_run) -> list[dict]:
    return list(SPDataset(sim_run, split=None))


def backproject(depth: np.ndarray, K: np.ndarray, world_from_camera: np.ndarray, v, u) -> np.ndarray:
    z = depth[v, u]
    points = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z, np.ones_like(z)], -1)
    return (points @ world_from_camera.T)[..., :3]


def test_the_run_has_samples_of_both_splits_and_no_shared_scene(sim_run, sim_samples):
    stats = json.loads((sim_run / "stats.json").read_text())
    assert stats["samples"] == len(sim_samples) > 30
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
        spec = scene_for(recipe, sample["meta"]["source"]["uri"])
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
        base = np.linalg.inv(pose) @ np.array([*obj["position"], 1.0])
        u, v = np.round(K[:2, :2] @ (base[:2] / base[2]) + K[:2, 2]).astype(int)
        if not (0 <= u < sample["meta"]["width"] and 0 <= v < sample["meta"]["height"]):
            continue
        checked += 1
        height = backproject(sample["depth"], K, pose, np.array(v), np.array(u))[2]
        agree += (
            sample["receptacle_ids"][v, u] == obj["receptacle_id"]
            and sample["surface"][v, u]
            and abs(height - obj["position"][2]) < 0.02
        )
    assert checked > 20 and agree >= 0.9 * checked, f"{agree} of {checked} agree"


def test_with_and_without_images_are_equal_away_from_the_object(sim_samples):
    for sample in sim_samples:
        # JPEG works on 16x16 blocks (4:2:0): blocks with no object pixel encode identically
        near = cv2.dilate(sample["target"].astype(np.uint8), np.ones((33, 33), np.uint8)) > 0
        difference = np.abs(sample["image"].astype(int) - sample["image_with_object"]).max(-1)
        assert difference[~near].max() <= 2
        assert difference[sample["target"]].mean() > 3  # and the object really is gone


def test_depth_is_consistent_with_the_camera_pose(sim_samples):
    for sample in sim_samples:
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


def test_same_recipe_and_seed_give_the_same_keys_and_masks(sim_run, sim_samples, tmp_path):
    again = tmp_path / "again"
    run_recipe(validate_recipe(sim_recipe(again)), progress=False)
    first = {s["key"]: np.packbits(s["target"]).tobytes() for s in sim_samples}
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


def test_export_coco_writes_what_pycocotools_reads(sim_run, sim_samples, tmp_path):
    from pycocotools.coco import COCO

    from spfactory.export import export_coco

    coco = COCO(str(export_coco(sim_run, tmp_path / "coco")))
    by_key = {s["key"]: s for s in sim_samples}
    assert len(coco.imgs) == len(sim_samples)
    names = {c["id"]: c["name"] for c in coco.cats.values()}
    assert len(coco.anns) > len(coco.imgs)  # some views show other objects too
    for image in coco.imgs.values():
        sample = by_key[image["spfactory_key"]]
        annotation, *others = coco.imgToAnns[image["id"]]
        assert annotation["spfactory_target"] and not any(o["spfactory_target"] for o in others)
        assert len(others) == len(sample["meta"]["extra"]["other_objects"])
        for other in others:  # the other objects in view are not where the target was
            assert not (coco.annToMask(other).astype(bool) & sample["target"]).any()
        assert names[annotation["category_id"]] == sample["category"]
        assert np.array_equal(coco.annToMask(annotation).astype(bool), sample["target"])
        x, y, w, h = annotation["bbox"]
        assert [x, y, x + w, y + h] == sample["objects"][0]["bbox"]
        picture = cv2.imread(str(tmp_path / "coco" / "images" / image["file_name"]))[..., ::-1]
        assert np.array_equal(picture, sample["image_with_object"])  # copied, not re-encoded
        empty = cv2.imread(str(tmp_path / "coco" / image["empty_file_name"]))[..., ::-1]
        assert np.array_equal(empty, sample["image"])
