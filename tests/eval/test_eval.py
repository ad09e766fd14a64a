"""Evaluation on hand-made samples with known answers: per-sample scores, the Prior+Detector oracle,
the trivial baselines, the report files (the ground-truth row, the per-view table, the category
swap); the real-detector baseline with a tiny OWLv2."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from spfactory.core.recipe import validate_model
from spfactory.eval.methods import PriorDetector, PriorDetectorParams
from spfactory.eval.recipe import EvalRecipe, MetricsConfig, load_eval_recipe
from spfactory.eval.report import asked_for, evaluate, groups_of, score_sample
from tests.eval.handmade import Hand, box, write_run

SHAPE = (40, 40)
TABLE, BED, FLOOR = 1, 2, 3


def room() -> dict:
    """A table (rows 10-25, cols 0-20; its top rows 10-15 face up), a bed (rows 10-25, cols 25-40;
    top rows 10-15) and the floor (rows 25-40, facing up)."""
    ids = np.zeros(SHAPE, np.uint16)
    ids[10:25, 0:20] = TABLE
    ids[10:25, 25:40] = BED
    ids[25:, :] = FLOOR
    surface = np.zeros(SHAPE, bool)
    surface[10:15, 0:20] = surface[10:15, 25:40] = surface[25:, :] = True
    receptacles = [(TABLE, "table"), (BED, "bed"), (FLOOR, "floor")]
    return {"receptacle_ids": ids, "surface": surface, "receptacles": receptacles}


def sample(category: str, target: np.ndarray, key: str = "s") -> dict:
    parts = room()
    return {
        "key": key,
        "image": np.full((*SHAPE, 3), 100, np.uint8),
        "category": category,
        "target": target,
        "receptacle_ids": parts["receptacle_ids"],
        "surface": parts["surface"],
        "receptacles": [{"id": i, "category": c} for i, c in parts["receptacles"]],
    }


VASE_ON_TABLE = box(SHAPE, 4, 14, 5, 12)  # the vase stood on the table: its top rows are above the table


def test_scores_of_a_prediction_on_the_target_and_one_on_the_wrong_receptacle():
    vase = sample("vase", VASE_ON_TABLE)
    right = score_sample(VASE_ON_TABLE, vase, MetricsConfig())
    # TrP: one component, all on the target; RSP/RSR: its upward part (rows 10-13) lies on the table,
    # the only Table 5 receptacle of a vase in view (beds are not)
    assert right == {"trp": 1.0, "rsp": 1.0, "rsr": 1.0, "iou": 1.0, "dice": 1.0, "precision": 1.0, "recall": 1.0}
    on_bed = box(SHAPE, 10, 15, 25, 40)
    wrong = score_sample(on_bed, vase, MetricsConfig())
    assert (wrong["trp"], wrong["rsp"], wrong["rsr"], wrong["iou"]) == (0.0, 0.0, 0.0, 0.0)
    # Table 6 lists beds for books, Table 5 does not; Table 5 lists couches, not beds: a false positive
    book = score_sample(on_bed, sample("book", box(SHAPE, 8, 12, 30, 36)), MetricsConfig())
    assert book["rsp"] == 0.0 and book["rsr"] == 0.0
    # trash cans have no Table 5 receptacle: RSP and RSR are not defined
    can = score_sample(on_bed, sample("trash can", box(SHAPE, 26, 39, 5, 15)), MetricsConfig())
    assert can["rsp"] is None and can["rsr"] is None and can["trp"] == 0.0


GROUND_TRUTH = "Ground truth (the target as prediction)"
SMALL = (120, 160)  # 0.5% of the image: 96 pixels


def test_small_targets_count_for_trp_and_for_rsp_on_their_upward_part():
    # a table whose top (rows 50-60, cols 20-100) faces up; a vase of 40 pixels (rows 45-55, cols
    # 40-44) stood on it: 20 of its pixels (rows 50-55) lie on the table top
    ids = np.zeros(SMALL, np.uint16)
    ids[50:80, 20:100] = TABLE
    vase = {
        "key": "small",
        "image": np.zeros((*SMALL, 3), np.uint8),
        "category": "vase",
        "target": box(SMALL, 45, 55, 40, 44),
        "receptacle_ids": ids,
        "surface": box(SMALL, 50, 60, 20, 100),
        "receptacles": [{"id": TABLE, "category": "table"}],
    }
    exact = score_sample(vase["target"], vase, MetricsConfig())
    # under the image-share rule alone both would be 0: the 40-pixel target and its 20-pixel upward
    # part are under 96 pixels. Here the threshold is the target's (restricted) largest piece.
    assert (exact["trp"], exact["rsp"], exact["rsr"]) == (1.0, 1.0, 1.0)
    # a 20-pixel speck off the target: ignored beside the 40-pixel target or a 200-pixel one (it is
    # under 96 pixels and under the target), a false positive beside a 10-pixel target
    speck = box(SMALL, 5, 9, 140, 145)
    for target, trp in ((vase["target"], 1.0), (box(SMALL, 35, 55, 40, 50), 1.0), (box(SMALL, 45, 47, 40, 45), 0.5)):
        assert score_sample(target | speck, {**vase, "target": target}, MetricsConfig())["trp"] == trp


def test_out_of_view_frames_are_scored_against_the_valid_surfaces_in_view():
    table_top = box(SHAPE, 10, 15, 0, 20)
    frame = {
        **sample("vase", np.zeros(SHAPE, bool)),
        "placement": table_top,
        "meta": {"source": {"viewpoint": {"sampler": "frontier"}}},
    }
    on_it = score_sample(table_top, frame, MetricsConfig())
    assert (on_it["trp"], on_it["iou"], on_it["rsp"]) == (1.0, 1.0, 1.0)
    assert score_sample(np.zeros(SHAPE, bool), frame, MetricsConfig())["trp"] == 0.0  # "nothing" is wrong here
    # the view is named by the objects' own mask, not by the fallback
    assert groups_of(frame)["views"] == "frontier, object out of view"
    in_view = {**frame, "target": VASE_ON_TABLE}
    assert groups_of(in_view)["views"] == "frontier, object in view"
    assert score_sample(table_top, in_view, MetricsConfig())["trp"] == 0.0  # in view: the object is the target
    assert groups_of({**in_view, "meta": {"source": {"viewpoint": {"sampler": "polar"}}}})["views"] == "polar"


def test_prior_detector_oracle_is_the_valid_receptacles_on_upward_surfaces():
    oracle = PriorDetector(PriorDetectorParams(priors="table6", detector="oracle"))
    vase, book, can = (sample(c, VASE_ON_TABLE) for c in ("vase", "book", "trash can"))
    vase_mask, book_mask, can_mask = oracle.predict([vase, book, can])
    assert np.array_equal(vase_mask, box(SHAPE, 10, 15, 0, 20))  # Table 6 vase: table (no bed)
    assert np.array_equal(book_mask, box(SHAPE, 10, 15, 0, 20) | box(SHAPE, 10, 15, 25, 40))  # table and bed
    assert np.array_equal(can_mask, box(SHAPE, 25, 40, 0, 40))  # the LLM's rooms: their floor
    whole = PriorDetector(PriorDetectorParams(priors="table6", surfaces_only=False)).predict([vase])[0]
    assert np.array_equal(whole, box(SHAPE, 10, 25, 0, 20))


def test_centre_ellipse_covers_its_share_of_the_image_around_the_middle():
    from spfactory.eval.methods import Centre, CentreParams

    (mask,) = Centre(CentreParams(fraction=0.2)).predict([{"image": np.zeros((100, 200, 3), np.uint8)}])
    assert abs(mask.mean() - 0.2) < 0.005
    assert np.array_equal(mask, mask[::-1]) and np.array_equal(mask, mask[:, ::-1])  # symmetric about the centre
    assert mask[50, 100] and not mask[0, 0]


def eval_recipe(data, output, methods, **changes) -> EvalRecipe:
    raw = {"name": "eval-test", "output": str(output), "data": {"path": str(data)}, "methods": methods, **changes}
    return validate_model(EvalRecipe, raw, "test")


def handmade_run(folder):
    parts = room()
    image = np.full((*SHAPE, 3), 90, np.uint8)
    common = {"image": image, **parts}
    return write_run(
        folder,
        [
            Hand("vase-view", "vase", VASE_ON_TABLE, **common),
            Hand("cushion-view", "cushion", box(SHAPE, 6, 14, 28, 36), **common),
            Hand("can-view", "trash can", box(SHAPE, 26, 39, 5, 15), **common),
            Hand("bad", "vase", VASE_ON_TABLE, replace={"jpg": b"garbage"}, **common),
        ],
    )


def test_evaluate_writes_the_report_with_the_known_numbers(tmp_path):
    run = handmade_run(tmp_path / "run")
    methods = [
        {"method": "prior_detector"},
        {"method": "empty"},
        {"method": "full"},
        {"method": "surfaces"},
    ]
    report = evaluate(eval_recipe(run, tmp_path / "report", methods, examples={"count": 3}), progress=False)
    assert report["samples"] == 3 and report["skipped"] == 1
    rows = {row["label"]: row for row in report["methods"]}
    oracle = rows["Prior+Detector (oracle, table6)"]
    # vase: the table surface (a 5x20 component, IoT with the vase 28/100 -> a false positive for TrP);
    # cushion: the bed; trash can: the floor. RSP/RSR over vase and cushion: both covered.
    assert oracle["trp"] == 0.0 and oracle["rsp"] == 100.0 and oracle["rsr"] == 100.0
    assert (oracle["n_trp"], oracle["n_rsp"], oracle["n_rsr"]) == (3, 2, 2)
    assert rows["Empty"]["rsp"] == 0.0 and rows["Empty"]["iou"] == 0.0
    assert set(oracle["categories"]) == {"vase", "cushion", "trash can"} and oracle["categories"]["vase"]["n_trp"] == 1
    assert set(oracle["views"]) == {"unknown"}  # hand-made samples name no viewpoint sampler
    # the whole image restricted to upward surfaces is 3 components (table top, bed top, floor): one
    # covers the valid receptacle, two are false positives
    full = rows["Full image"]
    assert full["rsp"] == pytest.approx(100 / 3, abs=0.01) and full["rsr"] == 100.0
    assert full["recall"] == 100.0 and full["iou"] == pytest.approx(100 * np.mean([70, 64, 130]) / 1600, abs=0.01)
    assert rows["All upward surfaces"]["rsp"] == full["rsp"]
    md = (tmp_path / "report" / "report.md").read_text()
    assert "| Prior+Detector (oracle, table6) | 0.0 | 100.0 | 100.0 |" in md
    written = json.loads((tmp_path / "report" / "report.json").read_text())["methods"]
    assert [row["label"] for row in written[:3]] == [GROUND_TRUTH, "Prior+Detector (oracle, table6)", "Empty"]
    grid = cv2.imread(str(tmp_path / "report" / "examples.png"))
    assert grid.shape[0] > 3 * 150 and grid.shape[1] >= 5 * 150  # 3 rows; input + 4 methods


def test_method_selection_and_recipe_errors(tmp_path):
    path = tmp_path / "eval.yaml"
    path.write_text(
        "name: e\noutput: o\ndata: {path: d}\nmethods:\n  - {method: empty}\n  - {method: clip_unet, checkpoint: m}\n"
    )
    chosen = load_eval_recipe(path, methods=["empty", "surfaces"])
    assert [m.method for m in chosen.methods] == ["empty", "surfaces"]
    from spfactory.core.recipe import RecipeError

    with pytest.raises(RecipeError, match="--method oracle: no such method"):
        load_eval_recipe(path, methods=["oracle"])
    path.write_text("name: e\noutput: o\ndata: {path: d}\nmethods: [{method: clip_unet}, {method: vlm}]\n")
    with pytest.raises(RecipeError) as error:
        load_eval_recipe(path)
    assert "methods[0].checkpoint: missing required key" in str(error.value)
    assert "methods[1].prompt: missing required key" in str(error.value)


def test_prior_detector_with_a_real_detector_backend(tmp_path):
    from tests.photos.tiny_models import build_owlv2

    model = build_owlv2(tmp_path / "owlv2")
    vase = sample("vase", VASE_ON_TABLE)
    nothing = PriorDetector(PriorDetectorParams(detector="owlv2", model=str(model), score_threshold=1.0))
    assert not nothing.predict([vase])[0].any()
    everything = PriorDetector(
        PriorDetectorParams(detector="owlv2", model=str(model), score_threshold=0.0, surfaces_only=False)
    )
    categories = set(everything.detector.categories)
    assert {"table", "shelf", "couch", "floor"} <= categories and "sofa" not in categories  # canonical names
    cushion = sample("cushion", VASE_ON_TABLE)
    found = everything.receptacle_masks([cushion])[0]
    assert found and {category for category, _ in found} <= categories
    mask = everything.predict([cushion])[0]
    expected = np.zeros(SHAPE, bool)
    for category, region in found:
        if category in {"couch", "bed", "armchair", "bench"}:  # Table 6 for cushions
            expected |= region
    # random weights: each image patch's box goes to its best prompt, some of them seating
    assert np.array_equal(mask, expected) and mask.any()


def test_clip_unet_method_predicts_images_of_any_sizes_at_their_own_size(tmp_path):
    from spfactory.eval.methods import ClipUNet, ClipUNetParams
    from spfactory.model import CLIPUNet, ModelConfig, save_pretrained
    from tests.model.test_model import TINY

    for input_size in (None, [24, 32]):
        folder = save_pretrained(CLIPUNet(ModelConfig(**TINY, input_size=input_size)), tmp_path / str(input_size))
        method = ClipUNet(ClipUNetParams(checkpoint=str(folder), batch_size=2))
        shapes = [(30, 40), (30, 40), (30, 40), (20, 20)]
        samples = [{"image": np.zeros((*shape, 3), np.uint8), "category": "vase"} for shape in shapes]
        masks = method.predict(samples)
        assert [m.shape for m in masks] == shapes and all(m.dtype == bool for m in masks)


def test_clip_unet_on_upward_surfaces_keeps_its_mask_where_surfaces_face_up(tmp_path):
    import torch

    from spfactory.eval.methods import ClipUNet, ClipUNetParams
    from spfactory.model import CLIPUNet, ModelConfig, save_pretrained
    from tests.model.test_model import TINY

    net = CLIPUNet(ModelConfig(**TINY))
    with torch.no_grad():  # a model that places the vase on every pixel
        net.logit.weight.zero_()
        net.logit.bias.fill_(10.0)
    folder = save_pretrained(net, tmp_path / "everywhere")
    vase = sample("vase", VASE_ON_TABLE)
    everywhere = ClipUNet(ClipUNetParams(checkpoint=str(folder))).predict([vase])[0]
    assert everywhere.all()
    on_surfaces = ClipUNet(ClipUNetParams(checkpoint=str(folder), surfaces_only=True))
    assert np.array_equal(on_surfaces.predict([vase])[0], vase["surface"])  # table top, bed top, floor
    photo = {key: vase[key] for key in ("key", "image", "category", "target")}  # no surface.png, no depth
    assert on_surfaces.predict([photo])[0].all()


def test_save_predictions_writes_every_input_and_mask_losslessly(tmp_path):
    from spfactory.eval.predictions import file_name, read_predictions

    parts = room()
    image = np.full((*SHAPE, 3), 90, np.uint8)
    image[:20] = 200  # not constant, so a lossy copy would show
    run = write_run(
        tmp_path / "run",
        [
            Hand("vase-view", "vase", VASE_ON_TABLE, image=image, **parts),
            Hand("odd key/1", "cushion", box(SHAPE, 6, 14, 28, 36), image=image, **parts),
            Hand("bad", "vase", VASE_ON_TABLE, replace={"jpg": b"garbage"}, **parts),
        ],
    )
    methods = [{"method": "prior_detector"}, {"method": "full", "label": "images"}]
    recipe = eval_recipe(run, tmp_path / "report", methods, save_predictions=True, examples={"count": 0})
    report = evaluate(recipe, progress=False)
    assert report["predictions"]["methods"] == {
        "Prior+Detector (oracle, table6)": "predictions/prior-detector-oracle-table6",
        "images": "predictions/images-2",  # not the inputs' folder
    }
    saved = read_predictions(tmp_path / "report")
    assert sorted(saved.samples) == ["odd key/1", "vase-view"]  # the undecodable sample has no prediction
    assert file_name("odd key/1") == "~odd%20key%2F1.png" and saved.samples["odd key/1"]["file"] == "~odd%20key%2F1.png"
    assert saved.samples["vase-view"] == {
        "key": "vase-view",
        "file": "vase-view.png",
        "category": "vase",
        "width": 40,
        "height": 40,
    }
    # the oracle for a vase: the table's upward surface; for a cushion: the bed's
    assert np.array_equal(saved.mask("Prior+Detector (oracle, table6)", "vase-view"), box(SHAPE, 10, 15, 0, 20))
    assert np.array_equal(saved.mask("Prior+Detector (oracle, table6)", "odd key/1"), box(SHAPE, 10, 15, 25, 40))
    assert saved.mask("images", "vase-view").all()
    stored = cv2.imread(str(saved.image("vase-view")), cv2.IMREAD_UNCHANGED)
    seen = cv2.imdecode(np.frombuffer(cv2.imencode(".jpg", image[..., ::-1])[1], np.uint8), cv2.IMREAD_COLOR)
    assert np.array_equal(stored, seen)  # exactly the pixels the methods saw
    assert not (tmp_path / "report" / "predictions.partial").exists()
    assert "`predictions/` (PNG)" in (tmp_path / "report" / "report.md").read_text()

    # a second run replaces the folder: no mask of a method it no longer has
    evaluate(eval_recipe(run, tmp_path / "report", methods[:1], save_predictions=True), progress=False)
    assert sorted(p.name for p in (tmp_path / "report" / "predictions").iterdir()) == [
        "images",
        "prior-detector-oracle-table6",
        "samples.jsonl",
    ]
    evaluate(eval_recipe(run, tmp_path / "plain", methods[:1]), progress=False)
    with pytest.raises(ValueError, match="saved no predictions; run it again with them"):
        read_predictions(tmp_path / "plain")


def viewed_run(folder):
    """One room seen four times: two polar views (a vase and a cushion in view), a robot's frontier
    view with a book in view, and one with the vase out of view (its placement label: the table top)."""
    common = {"image": np.full((*SHAPE, 3), 90, np.uint8), **room()}
    table_top = box(SHAPE, 10, 15, 0, 20)
    return write_run(
        folder,
        [
            Hand("polar-vase", "vase", VASE_ON_TABLE, viewpoint="polar", **common),
            Hand("polar-cushion", "cushion", box(SHAPE, 6, 14, 28, 36), viewpoint="polar", **common),
            Hand("frontier-book", "book", box(SHAPE, 8, 12, 2, 8), viewpoint="frontier", **common),
            Hand("frontier-away", "vase", np.zeros(SHAPE, bool), placement=table_top, viewpoint="frontier", **common),
        ],
    )


SWAP_METHODS = [{"method": "prior_detector"}, {"method": "centre", "fraction": 0.1}, {"method": "empty"}]


def test_the_report_leads_with_the_ground_truth_and_the_kinds_of_view(tmp_path):
    run = viewed_run(tmp_path / "run")
    report = evaluate(eval_recipe(run, tmp_path / "report", SWAP_METHODS), progress=False)
    truth = report["methods"][0]
    assert (truth["label"], truth["method"]) == (GROUND_TRUTH, "target")
    # every target lies on a valid receptacle's top (the out-of-view one is the table top itself)
    assert (truth["trp"], truth["rsp"], truth["rsr"], truth["iou"]) == (100.0, 100.0, 100.0, 100.0)
    assert report["self_check"] == {
        "method": GROUND_TRUTH,
        "trp": 100.0,
        "rsp": 100.0,
        "trp_at_least": 99.9,
        "holds": True,
    }
    assert {name: v["n_trp"] for name, v in truth["views"].items()} == {
        "polar": 2,
        "frontier, object in view": 1,
        "frontier, object out of view": 1,
    }
    md = (tmp_path / "report" / "report.md").read_text()
    sections = [line for line in md.splitlines() if line.startswith("## ")]
    assert sections == [
        "## Per kind of view (TrP / RSP / RSR)",
        "## All views",
        "## Per category (TrP / RSP / RSR)",
        "## Category swap",
    ]
    headline = md.split("## Per kind of view (TrP / RSP / RSR)\n\n")[1].splitlines()
    assert headline[0] == (
        "| Method | polar (n = 2) | frontier, object in view (n = 1) | frontier, object out of view (n = 1) |"
    )
    assert headline[2] == f"| {GROUND_TRUTH} | 100.0 / 100.0 / 100.0 | 100.0 / 100.0 / 100.0 | 100.0 / 100.0 / 100.0 |"
    # the oracle (Table 6): the table top for vases (TrP 0 in view: the top is not mostly the vase;
    # 100 out of view: the top is the target), the bed top for cushions, table + bed for the book
    # (Table 5 counts the table, not the bed: RSP 50)
    assert headline[3] == (
        "| Prior+Detector (oracle, table6) | 0.0 / 100.0 / 100.0 | 0.0 / 50.0 / 100.0 | 100.0 / 100.0 / 100.0 |"
    )
    check = headline[len(report["methods"]) + 3]
    assert check.startswith("Self-check: the ground truth as prediction (first row) scores TrP 100.0, RSP 100.0;")
    assert "it holds (TrP >= 99.9)" in check


def test_category_swap_asks_every_method_for_each_category(tmp_path):
    run = viewed_run(tmp_path / "run")
    report = evaluate(eval_recipe(run, tmp_path / "report", SWAP_METHODS), progress=False)
    # the data's categories in the catalog's order; every two of them belong on different receptacles
    assert report["category_swap"] == {"samples": 4, "categories": ["cushion", "book", "vase"], "pairs_per_sample": 3}
    rows = {row["label"]: row["category_swap"] for row in report["methods"]}
    assert rows[GROUND_TRUTH] is None  # it does not depend on the asked category
    # the centre ellipse ignores the category: the same mask for every one
    assert rows["Centre ellipse"] == {"iou": 1.0, "move": 0.0, "pairs": 12, "both_empty": 0, "n_iou": 12, "n_move": 12}
    assert rows["Empty"] == {"iou": None, "move": None, "pairs": 12, "both_empty": 12, "n_iou": 0, "n_move": 0}
    # the oracle (Table 6) in every view: cushion -> bed top (75 px, centroid x 32), book -> table + bed
    # tops (175 px, x 19.14), vase -> table top (100 px, x 9.5), all at row 12: IoU 75/175, 100/175 and
    # 0, mean 1/3; centroid moves 12.86 + 9.64 + 22.5 = 45 px over 3 pairs, on a 40 * sqrt(2) diagonal
    oracle = rows["Prior+Detector (oracle, table6)"]
    assert oracle["iou"] == pytest.approx(1 / 3, abs=1e-4)
    assert oracle["move"] == pytest.approx(15 / (40 * np.sqrt(2)), abs=1e-4)
    assert (oracle["pairs"], oracle["both_empty"]) == (12, 0)
    md = (tmp_path / "report" / "report.md").read_text()
    assert "| Centre ellipse | 1.00 | 0.0 | 12 | 0 |" in md and "| Empty | - | - | 12 | 12 |" in md
    assert "| Prior+Detector (oracle, table6) | 0.33 | 26.5 | 12 | 0 |" in md
    assert f"| {GROUND_TRUTH} | - | - | - | - |" in md
    # the picture: samples 0, 2 and 3, each a title, the categories and one row per method (no ground truth)
    picture = cv2.imread(str(tmp_path / "report" / "category_swap.png"))[..., ::-1]
    block, tile = 23 + 23 + 3 * 152, 152
    assert picture.shape == (3 * (block + 6), 132 + 3 * tile, 3)

    def drawn(row: int, column: int) -> np.ndarray:  # method row, category column of the first sample
        y, x = 46 + row * tile, 132 + column * tile
        return picture[y : y + 150, x : x + 150]

    assert np.array_equal(drawn(1, 0), drawn(1, 1)) and np.array_equal(drawn(1, 1), drawn(1, 2))  # the ellipse
    assert not np.array_equal(drawn(0, 0), drawn(0, 2))  # the oracle: bed top, then table top
    assert np.array_equal(drawn(2, 0), cv2.resize(np.full((*SHAPE, 3), 90, np.uint8), (150, 150)))  # empty

    off = evaluate(eval_recipe(run, tmp_path / "report", SWAP_METHODS, category_swap={"samples": 0}), progress=False)
    assert off["category_swap"] is None and all(row["category_swap"] is None for row in off["methods"])
    assert not (tmp_path / "report" / "category_swap.png").exists()
    assert "## Category swap" not in (tmp_path / "report" / "report.md").read_text()


def test_swapped_copies_keep_no_label_of_the_samples_own_category():
    frame = {**sample("vase", VASE_ON_TABLE), "placement": VASE_ON_TABLE, "geometry": VASE_ON_TABLE}
    copy = asked_for(frame, "book")
    assert copy["category"] == "book" and copy["placement"] is copy["geometry"] is copy["reachable"] is None
    assert frame["category"] == "vase" and frame["placement"] is VASE_ON_TABLE  # the sample itself is kept
    assert copy["receptacle_ids"] is frame["receptacle_ids"]  # what the scene holds does not change


def test_the_ground_truth_row_comes_once_and_a_failing_self_check_warns(tmp_path, monkeypatch, capsys):
    run = viewed_run(tmp_path / "run")
    listed = [{"method": "empty"}, {"method": "target", "label": "the target"}]
    report = evaluate(eval_recipe(run, tmp_path / "report", listed), progress=False)
    assert [row["label"] for row in report["methods"]] == ["the target", "Empty"]
    # a target that disagrees with what the metrics score (here: the whole image) must be flagged
    from spfactory.eval.methods import Full, Target

    monkeypatch.setattr(Target, "predict", Full.predict)
    report = evaluate(eval_recipe(run, tmp_path / "report", [{"method": "empty"}]), progress=True)
    assert report["self_check"]["holds"] is False and report["self_check"]["trp"] < 99.9
    assert "WARNING: the self-check fails: the ground truth as prediction scores TrP 0.0" in capsys.readouterr().err
    md = (tmp_path / "report" / "report.md").read_text()
    assert "**WARNING: the self-check fails**: the ground truth as prediction scores TrP " in md
    assert json.loads((tmp_path / "report" / "report.json").read_text())["self_check"]["holds"] is False


def test_every_registered_method_is_a_recipe_choice():
    from spfactory.core import registry

    defs = EvalRecipe.model_json_schema()["$defs"].values()
    choices = {d["properties"]["method"]["const"] for d in defs if "method" in d.get("properties", {})}
    assert choices == set(registry.components("method")) >= {"clip_unet", "prior_detector", "target", "vlm"}


def test_a_registered_metric_is_a_report_column_with_its_header_and_footnote(tmp_path, monkeypatch):
    """Adding a metric is one registered class: the report's tables and footnote follow."""
    from spfactory.core import registry
    from spfactory.eval.metrics import Metric

    monkeypatch.setattr(registry, "_registry", {kind: dict(known) for kind, known in registry._registry.items()})

    @registry.register("metric")
    class Coverage(Metric):
        name, header, column, defined_for = "coverage", "Coverage", 7, "non-empty targets"

        @staticmethod
        def score(scoring):
            return float(scoring.prediction.mean()) if scoring.target.any() else None

    run = handmade_run(tmp_path / "run")
    report = evaluate(eval_recipe(run, tmp_path / "report", [{"method": "full"}]), progress=False)
    full = next(row for row in report["methods"] if row["label"] == "Full image")
    assert (full["coverage"], full["n_coverage"]) == (100.0, 3)
    md = (tmp_path / "report" / "report.md").read_text()
    assert "| Method | TrP | RSP | RSR | IoU | Dice | Precision | Recall | Coverage |" in md
    assert "| Full image | 0.0 | 33.3 | 100.0 |" in md
    assert "RSR over 2 (a valid receptacle surface in view), Coverage over 3 (non-empty targets)." in md


def test_the_examples_header_is_tall_enough_for_every_method_name():
    from spfactory.eval.report import examples_grid

    example = {"sample": sample("vase", VASE_ON_TABLE), "predictions": {}}
    short, long = "CLIP-UNet", "CLIP-UNet 128 homes on upward surfaces, per-category thresholds"
    heights = {}
    for label in (short, long):
        example["predictions"] = {label: VASE_ON_TABLE}
        heights[label] = examples_grid([example], [label]).shape[0]
    # a column is 152 px, 21 characters: the short names take a line of 15 px, the long one 4 ("CLIP-UNet 128
    # homes" / "on upward surfaces," / "per-category" / "thresholds"); a fixed 2 lines cut it after "surfaces,"
    assert heights[long] - heights[short] == 3 * 15
