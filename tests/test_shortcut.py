"""The inpainting shortcut audit: the inpainted twin of a sim run, and the 2 x 2 table and its gap."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
import webdataset as wds

from spfactory.core.masks import decode_rle, encode_rle, mask_bbox
from spfactory.core.recipe import validate_recipe
from spfactory.core.shards import encode_file, sha256_of
from spfactory.data import SPDataset
from spfactory.shortcut import inpainted_twin, shortcut_gap, shortcut_markdown, shortcut_table

HEIGHT, WIDTH = 48, 64
BACKGROUND = (90, 140, 200)
JPEG_TOLERANCE = 25  # the images are JPEG (quality 95) twice over; the colours here are 100+ apart


def box(top: int, left: int, bottom: int, right: int) -> np.ndarray:
    mask = np.zeros((HEIGHT, WIDTH), bool)
    mask[top:bottom, left:right] = True
    return mask


VASE, OTHER_VASE, BOOK = box(8, 8, 18, 16), box(30, 10, 40, 18), box(26, 40, 38, 54)


def sim_sample(key: str, targets: list[np.ndarray], others: list[np.ndarray]) -> dict:
    """A render-sim sample: the true empty view (jpg) and the view with its targets (orig.jpg); the
    other objects are in both."""
    empty = np.empty((HEIGHT, WIDTH, 3), np.uint8)
    empty[:] = BACKGROUND
    for other in others:
        empty[other] = (250, 250, 20)
    with_object = empty.copy()
    for target in targets:
        with_object[target] = (220, 30, 30)
    obj = lambda category, mask: {"category": category, "bbox": mask_bbox(mask), "mask": encode_rle(mask)}  # noqa: E731
    meta = {
        "schema_version": 1,
        "key": key,
        "width": WIDTH,
        "height": HEIGHT,
        "split": "val",
        "source": {"kind": "sim", "uri": "room-0000", "viewpoint": {"sampler": "frontier"}},
        "category": "vase",
        "objects": [obj("vase", t) for t in targets],
        "receptacles": [],
        "extra": {"other_objects": [obj("book", o) for o in others]},
    }
    placement = (box(20, 0, 48, 64) * 255).astype(np.uint8)
    files = {"jpg": empty, "orig.jpg": with_object, "json": meta, "placement.png": placement}
    return {"__key__": key, **{ext: encode_file(ext, value) for ext, value in files.items()}}


@pytest.fixture
def sim_run(tmp_path):
    run = tmp_path / "sim"
    (run / "shards").mkdir(parents=True)
    samples = [
        sim_sample("two-vases", [VASE, OTHER_VASE], [BOOK]),  # every instance is hidden: one hole for both
        sim_sample("out-of-view", [], [BOOK]),  # no target in view: nothing to remove
    ]
    path = run / "shards" / "val-000000.tar"
    with wds.TarWriter(str(path)) as writer:
        for sample in samples:
            writer.write(sample)
    shard = {"path": "shards/val-000000.tar", "split": "val", "samples": 2, "sha256": sha256_of(path)}
    (run / "manifest.json").write_text(json.dumps({"recipe": {"categories": ["vase", "book"]}, "shards": [shard]}))
    return run, {s["__key__"]: s for s in samples}


def build_recipe(**inpaint):
    return validate_recipe(
        {
            "name": "twin-test",
            "seed": 0,
            "output": "unused",
            "categories": ["vase", "book"],
            "source": {"kind": "coco", "annotations": "unused/annotations.json"},
            "stages": [
                {"stage": "load"},
                {"stage": "detect", "backend": "coco"},
                {"stage": "segment", "backend": "coco", "dilation": 3, "max_fraction": 1.0},
                {"stage": "inpaint", "backend": "opencv", "radius": 3, **inpaint},
            ],
        }
    )


def rgb(data: bytes) -> np.ndarray:
    return cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)[..., ::-1].astype(int)


def test_the_twin_has_the_sim_runs_keys_and_labels_and_an_inpainted_input(sim_run, tmp_path):
    run, originals = sim_run
    summary = inpainted_twin(run, build_recipe(decoys=1), tmp_path / "twin")
    assert (summary["inpainted"], summary["copied"], summary["failed"], summary["decoys"]) == (1, 1, 0, 1)
    twin = read_samples(tmp_path / "twin/shards/val-000000.tar")
    assert [s["__key__"] for s in twin] == ["two-vases", "out-of-view"]
    inpainted, copied = twin
    original = originals["out-of-view"]
    assert all(copied[ext] == original[ext] for ext in ("jpg", "orig.jpg", "json", "placement.png"))  # as it was
    original = originals["two-vases"]
    assert inpainted["orig.jpg"] == original["orig.jpg"] and inpainted["placement.png"] == original["placement.png"]
    meta, sim_meta = json.loads(inpainted["json"]), json.loads(original["json"])
    record = meta["extra"].pop("inpainted")
    assert meta == sim_meta  # the same targets and labels: only the input image differs
    assert record["recipe"] == "twin-test" and record["inpaint_backend"] == "opencv"
    (decoy,) = [decode_rle(d["mask"]) for d in record["decoys"]]
    image = rgb(inpainted["jpg"])
    both = VASE | OTHER_VASE
    assert np.abs(image[both] - BACKGROUND).max() <= JPEG_TOLERANCE  # both vases are gone
    book = box(28, 42, 36, 52)  # inside its edges (JPEG blurs colour edges)
    assert np.abs(image[book] - (250, 250, 20)).max() <= JPEG_TOLERANCE  # it stays, as in the true empty view
    assert not (decoy & (both | BOOK)).any()  # the decoy holds no object
    assert (
        decoy.sum()
        == (cv2.dilate(VASE.astype(np.uint8), np.ones((3, 3))) > 0).sum()
        + (cv2.dilate(OTHER_VASE.astype(np.uint8), np.ones((3, 3))) > 0).sum()
    )  # the shape of the (dilated) hole
    manifest = json.loads((tmp_path / "twin/manifest.json").read_text())
    assert manifest["shards"][0]["samples"] == 2
    assert manifest["shards"][0]["sha256"] == sha256_of(tmp_path / "twin/shards/val-000000.tar")
    decoded = list(SPDataset(tmp_path / "twin", split="val", rank=0, world_size=1))  # readers take it as any run
    assert decoded[0]["target"].sum() == both.sum() and decoded[1]["target"].sum() == 0


def test_the_twin_needs_an_inpaint_stage(sim_run, tmp_path):
    recipe = build_recipe()
    recipe.stages.pop()
    with pytest.raises(Exception, match="needs a recipe with an inpaint stage"):
        inpainted_twin(sim_run[0], recipe, tmp_path / "twin")


def report(name: str, scores: dict[str, float | None], views: dict[str, dict] | None = None) -> dict:
    row = {"label": "CLIP-UNet probe", "method": "clip_unet", **scores, "views": views or {}}
    target = {"label": "Ground truth", "method": "target", "trp": 100.0, "rsp": 98.0, "rsr": 90.0, "iou": 100.0}
    return {"name": name, "samples": 10, "methods": [{**target, "views": {}}, row]}


def scores(trp, rsp, rsr=50.0, iou=20.0) -> dict:
    return {"trp": trp, "rsp": rsp, "rsr": rsr, "iou": iou}


def test_the_gap_from_known_scores():
    assert shortcut_gap(scores(80.0, 70.0), scores(20.0, 57.5, rsr=None)) == {
        "trp": 60.0,
        "rsp": 12.5,
        "rsr": None,
        "iou": 0.0,
    }


def test_the_table_the_gap_and_the_goal():
    polar = "polar"
    reports = {
        ("empty", "empty"): report("ee", scores(30.0, 60.0), {polar: scores(10.0, 50.0)}),
        ("empty", "inpainted"): report("ei", scores(29.0, 59.0)),
        ("inpainted", "empty"): report("ie", scores(20.0, 57.0), {polar: scores(5.0, 40.0)}),
        ("inpainted", "inpainted"): report("ii", scores(80.0, 70.0), {polar: scores(90.0, 80.0)}),
    }
    table = shortcut_table(reports)
    assert table["cells"]["inpainted/inpainted"]["all"] == scores(80.0, 70.0)
    assert table["gap"]["all"] == {"trp": 60.0, "rsp": 13.0, "rsr": 0.0, "iou": 0.0}
    assert table["gap"][polar] == {"trp": 85.0, "rsp": 40.0, "rsr": 0.0, "iou": 0.0}
    assert table["gap"]["frontier, object in view"] == dict.fromkeys(("trp", "rsp", "rsr", "iou"))  # not in these
    assert table["deficit_on_empty"]["trp"] == 10.0 and table["deficit_on_empty"]["rsp"] == 3.0
    assert table["goal"] == {"points": 5.0, "met": False}  # TrP is 10 points behind
    text = shortcut_markdown(table, reports[("empty", "empty")])
    assert "| inpainted / inpainted | 80.0 / 70.0 / 50.0 / 20.0 |" in text
    assert "Ground truth (either input)" in text and "**not met**" in text
    reports[("inpainted", "empty")] = report("ie", scores(26.0, 57.0))
    assert shortcut_table(reports)["goal"]["met"]  # 4 and 3 points behind
    reports[("inpainted", "empty")] = report("ie", scores(26.0, None))
    assert not shortcut_table(reports)["goal"]["met"]  # an undefined score cannot meet it


def read_samples(shard) -> list[dict]:
    return list(wds.WebDataset(str(shard), shardshuffle=False, empty_check=False))


def test_an_interrupted_twin_redoes_only_the_shards_without_an_intact_marker(sim_run, tmp_path, monkeypatch):
    import spfactory.shortcut as shortcut

    run, _ = sim_run
    recipe = build_recipe(decoys=1)
    first = inpainted_twin(run, recipe, tmp_path / "twin")
    shard = tmp_path / "twin/shards/val-000000.tar"
    made, samples = shard.read_bytes(), read_samples(shard)
    (tmp_path / "twin/twin.json").unlink()  # killed before the run's summary
    (tmp_path / "twin/manifest.json").unlink()
    redone = []
    real = shortcut._twin_shard
    monkeypatch.setattr(shortcut, "_twin_shard", lambda *a: redone.append(a[1]["path"]) or real(*a))
    assert inpainted_twin(run, recipe, tmp_path / "twin") == first  # the same counts, from the marker
    assert redone == [] and shard.read_bytes() == made
    shard.write_bytes(made[:1000])  # a shard cut short: its marker no longer counts
    assert inpainted_twin(run, recipe, tmp_path / "twin") == first
    assert redone == ["shards/val-000000.tar"] and read_samples(shard) == samples  # (the tar headers' times differ)
    other = build_recipe(decoys=0)  # another recipe: the twin is made again
    assert inpainted_twin(run, other, tmp_path / "twin")["decoys"] == 0
    assert redone == ["shards/val-000000.tar"] * 2
