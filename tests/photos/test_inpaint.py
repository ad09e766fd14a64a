"""The inpaint stage: composite, fan-out, multi-object groups, mixture, and each backend with a
real (tiny) model: OpenCV, a scripted LaMa-shaped network, a tiny Stable Diffusion pipeline."""

from __future__ import annotations

import json

import numpy as np
import pytest
import torch

import spfactory.photos.inpaint  # noqa: F401 (registers the inpaint stage and its backends)
from spfactory.core import recipe as recipe_module
from spfactory.core import registry
from spfactory.core.components import Source, StageCheckError, Task
from spfactory.core.engine import Pipeline
from spfactory.core.masks import decode_rle, encode_rle, mask_bbox
from spfactory.core.recipe import Params, RecipeError, validate_recipe
from spfactory.core.run import run_recipe
from spfactory.core.sample import Reject, Sample, hashed_key
from spfactory.data import SPDataset
from spfactory.photos.inpaint import DECOY_MARGIN, blend_weights, composite, hashed_object_key
from spfactory.photos.segment import dilate
from spfactory.vision.inpainters import diffusion_size, pad_to_multiple
from tests.photos.tiny_models import sd_inpaint_pipeline

BACKGROUND = (90, 140, 200)
HEIGHT, WIDTH = 36, 44  # not multiples of 8: LaMa pads, SD resizes
FILL_TOLERANCE = 4  # cv2.inpaint (telea) strays a few levels on a flat image; the objects are 100+ away
TASK = Task("train-000000", "train", [], seed=1234)


# ---- hand-made scenes ------------------------------------------------------------------


def rectangle(top: int, left: int, bottom: int, right: int, shape=(HEIGHT, WIDTH)) -> np.ndarray:
    mask = np.zeros(shape, bool)
    mask[top:bottom, left:right] = True
    return mask


def obj(category: str, mask: np.ndarray) -> dict:
    bbox = mask_bbox(mask) if mask.any() else [0.0, 0.0, 0.0, 0.0]
    return {"category": category, "bbox": bbox, "score": 0.9, "mask": encode_rle(mask), "stage": "segment"}


SCENE = [  # (category, mask, colour): two vases, a book, and a laptop whose mask came out empty
    ("vase", rectangle(4, 4, 12, 12), (220, 30, 30)),
    ("vase", rectangle(20, 6, 30, 14), (30, 200, 40)),
    ("book", rectangle(8, 24, 18, 34), (250, 250, 20)),
    ("laptop", np.zeros((HEIGHT, WIDTH), bool), (0, 0, 0)),
]


def scene_sample(key: str, scene=SCENE) -> Sample:
    """A flat background with each object painted in its colour over its mask."""
    height, width = scene[0][1].shape
    image = np.empty((height, width, 3), np.uint8)
    image[:] = BACKGROUND
    for _, mask, colour in scene:
        image[mask] = colour
    meta = {
        "key": key,
        "width": width,
        "height": height,
        "source": {"kind": "file", "uri": f"hand-made/{key}.jpg"},
        "objects": [obj(category, mask) for category, mask, _ in scene],
        "receptacles": [],
    }
    return Sample(key, meta, {"orig.jpg": image})


class HandMadeParams(Params):
    images: int = 3


class HandMadeSource(Source):
    """Test scaffolding: one task of `images` copies of SCENE, as the segment stage would leave them."""

    name = "hand_made_for_inpaint_test"
    Params = HandMadeParams

    def plan(self) -> list[Task]:
        return [Task("train-000000", "train", list(range(self.params.images)))]

    def read(self, task: Task):
        for index in task.items:
            yield scene_sample(hashed_key("hand-made", index))


@pytest.fixture
def hand_made_source():
    """Registers the test source for one test, then removes it (so the committed schema stays right)."""
    registry.register("source")(HandMadeSource)
    recipe_module.recipe_model.cache_clear()
    yield HandMadeSource.name
    del registry._registry["source"][HandMadeSource.name]
    recipe_module.recipe_model.cache_clear()


def make_stage(config: dict, seed: int = 0):
    """The inpaint stage as the engine builds it from a recipe (the source only makes it valid)."""
    raw = {"name": "inpaint-test", "seed": seed, "output": "unused", "categories": ["vase", "book", "laptop"]}
    recipe = validate_recipe({**raw, "source": {"kind": "synthetic"}, "stages": [{"stage": "inpaint", **config}]})
    return Pipeline(recipe).stages[0]


def run(stage, samples: list[Sample], task: Task = TASK) -> list[Sample | Reject]:
    stage.setup()
    return list(stage.process(samples, task))


def samples_of(results: list[Sample | Reject]) -> list[Sample]:
    return [r for r in results if isinstance(r, Sample)]


def outside_is_original(output: Sample, hole: np.ndarray) -> bool:
    return np.array_equal(output.files["jpg"][~hole], output.files["orig.jpg"][~hole])


# ---- tiny real models ----------------------------------------------------------------------


class LamaShaped(torch.nn.Module):
    """big-lama's call signature: forward(image Bx3xHxW in [0, 1], mask Bx1xHxW, 1 = hole) -> Bx3xHxW.

    Like big-lama it only takes sides that divide by 8. `fill` zeroes the weights so that it
    paints one known colour."""

    def __init__(self, fill: tuple[float, float, float] | None = None):
        super().__init__()
        torch.manual_seed(0)
        self.encode = torch.nn.Conv2d(4, 8, 3, padding=1)
        self.decode = torch.nn.Conv2d(8, 3, 3, padding=1)
        if fill is not None:
            with torch.no_grad():
                self.decode.weight.zero_()
                self.decode.bias.copy_(torch.logit(torch.tensor(fill)))

    def forward(self, image: torch.Tensor, mask: torch.Tensor) -> torch.Tensor:
        if image.shape[2] % 8 != 0 or image.shape[3] % 8 != 0:
            raise ValueError("sides must divide by 8")
        hidden = torch.relu(self.encode(torch.cat([image * (1 - mask), mask], dim=1)))
        return torch.sigmoid(self.decode(hidden))


@pytest.fixture(scope="module")
def lama_file(tmp_path_factory):
    path = tmp_path_factory.mktemp("lama") / "big-lama.pt"
    torch.jit.save(torch.jit.script(LamaShaped()), str(path))
    return path


@pytest.fixture(scope="module")
def sd_folder(tmp_path_factory):
    folder = tmp_path_factory.mktemp("sd") / "tiny-sd-inpainting"
    sd_inpaint_pipeline().save_pretrained(folder)
    return folder


def sd_config(folder, **changes) -> dict:
    return {"backend": "sd", "model": str(folder), "steps": 2, "resolution": 32, "device": "cpu", **changes}


# ---- composite and OpenCV ----------------------------------------------------------------


def test_composite_keeps_every_pixel_outside_the_hole():
    rng = np.random.default_rng(0)
    original, inpainted = rng.integers(0, 256, (2, 20, 30, 3), dtype=np.uint8)
    hole = rectangle(5, 7, 12, 19, shape=(20, 30))
    out = composite(original, inpainted, hole)
    assert np.array_equal(out[~hole], original[~hole])
    assert np.array_equal(out[hole], inpainted[hole])
    with pytest.raises(ValueError, match="shape"):
        composite(original, inpainted[:10], hole)


@pytest.mark.parametrize("method", ["telea", "ns"])
def test_opencv_fills_a_hole_in_a_flat_image_with_its_colour(method):
    stage = make_stage({"backend": "opencv", "method": method, "radius": 3})
    scene = [("vase", rectangle(10, 12, 24, 26), (220, 30, 30))]
    (output,) = run(stage, [scene_sample("flat", scene)])
    hole = scene[0][1]
    assert np.abs(output.files["jpg"][hole].astype(int) - BACKGROUND).max() <= FILL_TOLERANCE
    assert outside_is_original(output, hole)
    assert output.meta["extra"]["inpaint_backend"] == "opencv"


# ---- fan-out and rejects -------------------------------------------------------------------


def test_one_sample_per_object_removes_only_that_object():
    stage = make_stage({"backend": "opencv"})
    results = run(stage, [scene_sample("room")])
    samples = samples_of(results)
    (reject,) = [r for r in results if isinstance(r, Reject)]
    assert [s.key for s in samples] == [hashed_key("room", "obj", i) for i in range(3)]
    assert reject.key == hashed_key("room", "obj", 3)
    assert reject.reason == "the object's mask is empty after decoding"
    assert reject.detail == {"image_key": "room", "object_index": 3}
    original = scene_sample("room")
    for index, sample in enumerate(samples):
        hole = SCENE[index][1]
        assert sample.meta["key"] == sample.key
        assert sample.meta["objects"] == [original.meta["objects"][index]]
        assert sample.meta["extra"]["removed"] == {"targets": [index], "distractors": []}
        assert sample.meta["extra"]["image_key"] == "room"
        assert np.array_equal(sample.files["orig.jpg"], original.files["orig.jpg"])
        assert outside_is_original(sample, hole)  # the other objects are still there
        assert np.abs(sample.files["jpg"][hole].astype(int) - BACKGROUND).max() <= FILL_TOLERANCE
    samples[0].meta["objects"][0]["score"] = 0.1  # outputs share no dicts with each other
    assert samples[1].meta["objects"][0]["score"] == 0.9


def test_bad_input_is_rejected_with_a_reason():
    stage = make_stage({"backend": "opencv"})
    no_image = Sample("a", {"objects": []}, {})
    no_objects = scene_sample("b")
    no_objects.meta["objects"] = []
    broken = scene_sample("c")
    broken.meta["objects"][0]["mask"] = None
    broken.meta["objects"][1]["mask"] = encode_rle(np.ones((10, 10), bool))
    broken.meta["objects"][2]["mask"] = {"size": [HEIGHT, WIDTH], "counts": "\x01not rle"}
    results = run(stage, [no_image, no_objects, broken])
    reasons = {r.key: r.reason for r in results}
    assert all(isinstance(r, Reject) for r in results)
    assert "no decoded RGB image" in reasons["a"]
    assert reasons["b"] == "the image has no objects to remove"
    assert "has no mask" in reasons[hashed_key("c", "obj", 0)]
    assert reasons[hashed_key("c", "obj", 1)] == "the object's mask is 10x10, the image 44x36"
    assert "cannot be decoded" in reasons[hashed_key("c", "obj", 2)]
    assert "empty" in reasons[hashed_key("c", "obj", 3)]


# ---- multi-object samples ------------------------------------------------------------------

GROUP_SCENE = [
    ("vase", rectangle(2, 2, 8, 8), (220, 30, 30)),
    ("book", rectangle(2, 24, 8, 30), (250, 250, 20)),
    ("vase", rectangle(20, 4, 28, 12), (30, 200, 40)),
    ("laptop", rectangle(20, 28, 30, 40), (10, 10, 10)),
]


def test_a_multi_object_sample_removes_a_same_category_pair_and_distractors():
    stage = make_stage({"backend": "opencv", "multi_object": 1.0})
    results = run(stage, [scene_sample("room", GROUP_SCENE)])
    assert all(isinstance(r, Sample) for r in results) and len(results) == 5
    group = results[4]
    removed = group.meta["extra"]["removed"]
    assert removed["targets"] == [0, 2]  # the only same-category pair
    assert removed["distractors"] in ([1], [3], [1, 3])
    assert group.key == hashed_object_key("room", 0, 2, "distractors", *removed["distractors"])
    assert [o["category"] for o in group.meta["objects"]] == ["vase", "vase"]
    assert [o["category"] for o in group.meta["extra"]["distractors"]] == [
        GROUP_SCENE[i][0] for i in removed["distractors"]
    ]
    hole = np.logical_or.reduce([GROUP_SCENE[i][1] for i in removed["targets"] + removed["distractors"]])
    assert outside_is_original(group, hole)
    assert np.abs(group.files["jpg"][hole].astype(int) - BACKGROUND).max() <= FILL_TOLERANCE
    again = run(make_stage({"backend": "opencv", "multi_object": 1.0}), [scene_sample("room", GROUP_SCENE)])
    assert again[4].key == group.key and np.array_equal(again[4].files["jpg"], group.files["jpg"])
    images = [scene_sample(f"room{i}", GROUP_SCENE) for i in range(40)]
    picked = {tuple(r.meta["extra"]["removed"]["distractors"]) for r in run(stage, images)}
    assert picked == {(), (1,), (3,), (1, 3)}  # () for the single-object samples


SMALL_SCENE = [("vase", (1, 1, 5, 5)), ("vase", (9, 1, 14, 6)), ("book", (2, 9, 8, 15))]


def test_multi_object_samples_come_at_the_configured_rate_and_need_a_pair_and_a_distractor():
    stage = make_stage({"backend": "opencv", "multi_object": 0.3, "radius": 1})
    small = [(c, rectangle(*box, shape=(16, 16)), (0, 0, 0)) for c, box in SMALL_SCENE]
    results = run(stage, [scene_sample(f"image{i}", small) for i in range(400)])
    groups = [r for r in results if r.meta["extra"]["removed"]["distractors"]]
    assert len(results) - len(groups) == 400 * 3
    assert 0.3 - 0.07 < len(groups) / 400 < 0.3 + 0.07
    no_pair = [SCENE[0], SCENE[2]]  # a vase and a book
    no_distractor = SCENE[:2]  # two vases, nothing else
    always = make_stage({"backend": "opencv", "multi_object": 1.0})
    assert len(run(always, [scene_sample("x", no_pair), scene_sample("y", no_distractor)])) == 4


# ---- mitigations of the inpainting shortcut ------------------------------------------------

DECOY_SCENE = [  # a vase and a book on a 40 x 48 background; the laptop's mask is empty (no box either)
    ("vase", rectangle(4, 4, 12, 10, shape=(40, 48)), (220, 30, 30)),
    ("book", rectangle(24, 32, 32, 42, shape=(40, 48)), (250, 250, 20)),
    ("laptop", np.zeros((40, 48), bool), (0, 0, 0)),
]


def test_decoy_holes_have_the_object_shape_keep_off_every_object_are_recorded_and_are_not_targets():
    stage = make_stage({"backend": "opencv", "radius": 2, "decoys": 2})
    results = run(stage, [scene_sample(f"room{i}", DECOY_SCENE) for i in range(20)])
    outputs = samples_of(results)
    assert len(outputs) == 40  # 2 usable objects per image; the empty mask is a reject as before
    objects = np.logical_or.reduce([mask for _, mask, _ in DECOY_SCENE])
    for output in outputs:
        (target,) = output.meta["objects"]  # the SP target is the removed object alone
        target_mask = decode_rle(target["mask"])
        decoys = [decode_rle(d["mask"]) for d in output.meta["extra"]["decoys"]]
        assert len(decoys) == 2
        hole = target_mask | np.logical_or.reduce(decoys)
        assert outside_is_original(output, hole)
        for decoy, record in zip(decoys, output.meta["extra"]["decoys"]):
            assert decoy.sum() == target_mask.sum()  # the removed object's shape, moved
            assert not (decoy & objects).any()  # never over an object of the image
            assert record["bbox"] == mask_bbox(decoy)
            assert not (dilate(decoy, 2 * DECOY_MARGIN + 1) & objects).any()  # nor beside one
            # filled like the object's hole: the background
            assert np.abs(output.files["jpg"][decoy].astype(int) - BACKGROUND).max() <= FILL_TOLERANCE
        for a, b in [(a, b) for i, a in enumerate(decoys) for b in decoys[i + 1 :]]:
            assert not (dilate(a, 2 * DECOY_MARGIN + 1) & b).any()  # decoys keep apart too
    again = samples_of(
        run(make_stage({"backend": "opencv", "radius": 2, "decoys": 2}), [scene_sample("room0", DECOY_SCENE)])
    )
    assert again[0].meta["extra"]["decoys"] == outputs[0].meta["extra"]["decoys"]  # drawn from key and seed
    places = {json.dumps(o.meta["extra"]["decoys"][0]["bbox"]) for o in outputs}
    assert len(places) > 10  # and they move from image to image


def test_a_decoy_that_cannot_fit_is_left_out():
    full = [("vase", rectangle(0, 0, 30, 30, shape=(32, 32)), (220, 30, 30))]  # no room for a second one
    (output,) = run(make_stage({"backend": "opencv", "decoys": 2}), [scene_sample("big", full)])
    assert "decoys" not in output.meta["extra"]
    assert outside_is_original(output, full[0][1])


def test_feathering_blends_the_fill_over_a_band_and_keeps_the_picture_beyond_it():
    hole = rectangle(10, 10, 20, 20, shape=(30, 30))
    weights = blend_weights(hole, 4)
    assert (weights[hole] == 1).all()
    assert weights[10, 20] == pytest.approx(0.8) and weights[10, 23] == pytest.approx(0.2)  # the hole ends at 19
    assert (weights[10, 24:] == 0).all() and (weights[:6] == 0).all()
    assert blend_weights(hole, 0) is hole  # no feather: the boolean hole, a hard edge
    original = np.zeros((30, 30, 3), np.uint8)
    filled = np.full((30, 30, 3), 100, np.uint8)
    out = composite(original, filled, weights)
    assert (out[hole] == 100).all() and out[10, 20, 0] == 80 and out[10, 23, 0] == 20
    assert np.array_equal(out[weights == 0], original[weights == 0])
    stage = make_stage({"backend": "opencv", "radius": 3, "feather": 3})
    scene = [("vase", rectangle(10, 12, 24, 26), (220, 30, 30))]
    (output,) = run(stage, [scene_sample("flat", scene)])
    band = blend_weights(scene[0][1], 3) > 0
    assert outside_is_original(output, band)
    assert np.abs(output.files["jpg"][band].astype(int) - BACKGROUND).max() <= FILL_TOLERANCE


# ---- mixture -------------------------------------------------------------------------------


def mixture(lama, sd, seed: int = 0, **changes):
    choices = [
        {"backend": "lama", "model": str(lama), "weight": 0.6, "device": "cpu"},
        {**sd_config(sd), "weight": 0.4},
    ]
    return make_stage({"backend": "mixture", "choices": choices, **changes}, seed=seed)


def test_mixture_picks_backends_in_proportion_and_deterministically(lama_file, sd_folder):
    keys = [hashed_key("image", i) for i in range(4000)]
    choices = np.array([mixture(lama_file, sd_folder).choose(k) for k in keys])
    assert abs((choices == 0).mean() - 0.6) < 0.03
    assert np.array_equal(choices, [mixture(lama_file, sd_folder).choose(k) for k in keys])
    reseeded = np.array([mixture(lama_file, sd_folder, seed=1).choose(k) for k in keys])
    assert abs((reseeded == 0).mean() - 0.6) < 0.03 and (reseeded != choices).any()
    thirds = [{"backend": "opencv", "weight": w, "method": m} for w, m in ((1, "telea"), (1, "ns"), (2, "telea"))]
    picked = np.array([make_stage({"backend": "mixture", "choices": thirds}).choose(k) for k in keys[:2000]])
    assert np.allclose(np.bincount(picked, minlength=3) / 2000, [0.25, 0.25, 0.5], atol=0.04)


def test_mixture_choices_are_validated(tmp_path):
    with pytest.raises(RecipeError, match=r"choices\[0\]: each choice needs a `backend`, one of: lama, opencv, sd"):
        make_stage({"backend": "mixture", "choices": [{"backend": "lamma", "model": "x", "weight": 1}]})
    with pytest.raises(RecipeError, match=r"choices\[0\]\.weight: input should be greater than 0"):
        make_stage({"backend": "mixture", "choices": [{"backend": "opencv", "weight": 0}]})
    with pytest.raises(RecipeError, match=r"choices\[0\]\.model: missing required key"):
        make_stage({"backend": "mixture", "choices": [{"backend": "lama", "weight": 1}]})


# ---- LaMa ----------------------------------------------------------------------------------


def test_lama_pads_to_multiples_of_8_crops_back_and_keeps_the_outside(lama_file):
    stage = make_stage({"backend": "lama", "model": str(lama_file), "device": "cpu", "batch_size": 2})
    results = run(stage, [scene_sample("room")])
    samples = samples_of(results)
    assert len(samples) == 3
    image = scene_sample("room").files["orig.jpg"]
    network = torch.jit.load(str(lama_file))
    for index, sample in enumerate(samples):
        hole = SCENE[index][1]
        assert sample.files["jpg"].shape == (HEIGHT, WIDTH, 3) and sample.files["jpg"].dtype == np.uint8
        assert outside_is_original(sample, hole)
        # the network's own output inside the hole, padded here with torch's reflection
        x = torch.from_numpy(image).permute(2, 0, 1)[None].float() / 255
        m = torch.from_numpy(hole)[None, None].float()
        pad = (0, -WIDTH % 8, 0, -HEIGHT % 8)
        with torch.no_grad():
            expected = network(
                torch.nn.functional.pad(x, pad, mode="reflect"), torch.nn.functional.pad(m, pad, mode="reflect")
            )
        expected = (expected[0, :, :HEIGHT, :WIDTH].permute(1, 2, 0).numpy() * 255).round().astype(int)
        assert np.abs(sample.files["jpg"][hole].astype(int) - expected[hole]).max() <= 1
        assert not np.array_equal(sample.files["jpg"][hole], image[hole])


def test_lama_paints_what_the_network_outputs(tmp_path):
    path = tmp_path / "fill.pt"
    torch.jit.save(torch.jit.script(LamaShaped(fill=(0.2, 0.4, 0.6))), str(path))
    stage = make_stage({"backend": "lama", "model": str(path), "device": "cpu"})
    (output,) = run(stage, [scene_sample("one", SCENE[:1])])
    assert np.array_equal(np.unique(output.files["jpg"][SCENE[0][1]], axis=0), [[51, 102, 153]])


def test_padding_reflects_at_the_bottom_and_right():
    array = np.arange(15).reshape(3, 5)
    padded = pad_to_multiple(array, 4)
    assert padded.shape == (4, 8)
    assert np.array_equal(padded[:3, :5], array)
    assert np.array_equal(padded[3], array[1, [0, 1, 2, 3, 4, 3, 2, 1]])


# ---- Stable Diffusion ----------------------------------------------------------------------


def test_diffusion_size_scales_the_longer_side_and_rounds_to_8():
    assert diffusion_size(300, 400, 512) == (384, 512)
    assert diffusion_size(10, 1000, 512) == (8, 512)
    assert diffusion_size(36, 44, None) == (32, 48)


def test_tiny_stable_diffusion_through_the_stage(sd_folder):
    stage = make_stage({**sd_config(sd_folder), "batch_size": 2})
    results = run(stage, [scene_sample("room")])
    samples = samples_of(results)
    assert len(samples) == 3
    image = scene_sample("room").files["orig.jpg"]
    for index, sample in enumerate(samples):
        hole = SCENE[index][1]
        assert sample.files["jpg"].shape == image.shape  # 36x44 -> 24x32 for diffusion -> back
        assert outside_is_original(sample, hole)
        assert not np.array_equal(sample.files["jpg"][hole], image[hole])
    again = samples_of(run(make_stage(sd_config(sd_folder)), [scene_sample("room")]))  # batch 1 this time
    for first, second in zip(samples, again):
        assert np.abs(first.files["jpg"].astype(int) - second.files["jpg"]).max() <= 2  # seeded per sample
    other_task = samples_of(run(stage, [scene_sample("room")], Task("train-000001", "train", [], seed=99)))
    assert not np.array_equal(other_task[0].files["jpg"], samples[0].files["jpg"])


# ---- checks and a whole run ----------------------------------------------------------------


def test_check_says_which_model_to_pass(tmp_path, sd_folder):
    with pytest.raises(StageCheckError, match="Pass model: /path/to/big-lama.pt"):
        make_stage({"backend": "lama", "model": str(tmp_path / "missing.pt")}).check()
    with pytest.raises(StageCheckError, match="no pipeline folder at .*Pass model: a local diffusers folder"):
        make_stage({"backend": "sd", "model": str(tmp_path / "missing")}).check()
    with pytest.raises(StageCheckError, match="not a diffusers pipeline folder"):
        make_stage({"backend": "sd", "model": str(tmp_path)}).check()
    with pytest.raises(StageCheckError, match="stage inpaint \\(lama\\)"):
        mixture(tmp_path / "missing.pt", sd_folder).check()
    with pytest.raises(StageCheckError, match="could not find the pipeline 'owner/no-such-pipeline' on the hub"):
        make_stage({"backend": "sd", "model": "owner/no-such-pipeline"}).check()  # a hub id it cannot find
    make_stage(sd_config(sd_folder)).check()


def test_a_run_with_a_missing_model_stops_before_writing(tmp_path, hand_made_source):
    raw = whole_recipe(tmp_path / "out", hand_made_source, {"backend": "lama", "model": str(tmp_path / "no.pt")})
    with pytest.raises(StageCheckError):
        run_recipe(validate_recipe(raw), progress=False)
    assert not (tmp_path / "out").exists()


def whole_recipe(output, source: str, inpaint: dict) -> dict:
    return {
        "name": "inpaint-run",
        "seed": 3,
        "output": str(output),
        "categories": ["vase", "book", "laptop"],
        "source": {"kind": source, "images": 3},
        "stages": [{"stage": "inpaint", **inpaint}],
    }


def test_a_whole_run_of_the_paper_mixture_writes_valid_samples(tmp_path, hand_made_source, lama_file, sd_folder):
    choices = [{"backend": "lama", "model": str(lama_file), "weight": 0.6}, {**sd_config(sd_folder), "weight": 0.4}]
    raw = whole_recipe(
        tmp_path / "out", hand_made_source, {"backend": "mixture", "choices": choices, "multi_object": 1}
    )
    stats = run_recipe(validate_recipe(raw), progress=False)
    assert stats["samples"] == 3 * 4 and stats["rejected"] == 3  # 3 objects + 1 group each; the empty laptop
    rejects = [json.loads(line) for line in (tmp_path / "out" / "rejects.jsonl").read_text().splitlines()]
    assert {(r["stage"], r["reason"]) for r in rejects} == {("inpaint", "the object's mask is empty after decoding")}

    stage = make_stage({k: v for k, v in raw["stages"][0].items() if k != "stage"}, seed=3)
    image_keys = [hashed_key("hand-made", i) for i in range(3)]
    expected = {hashed_object_key(k, i): [i] for k in image_keys for i in range(3)}
    expected |= {hashed_object_key(k, 0, 1, "distractors", 2): [0, 1] for k in image_keys}
    written = {s["key"]: s for s in SPDataset(tmp_path / "out", split=None)}
    assert written.keys() == expected.keys()
    for key, sample in written.items():
        extra = sample["meta"]["extra"]
        assert extra["inpaint_backend"] == ["lama", "sd"][stage.choose(key)]
        assert extra["removed"]["targets"] == expected[key]
        assert np.array_equal(sample["target"], np.logical_or.reduce([SCENE[i][1] for i in expected[key]]))
        removed = np.logical_or.reduce([SCENE[i][1] for i in expected[key] + extra["removed"]["distractors"]])
        difference = np.abs(sample["image"].astype(int) - sample["image_with_object"])
        # the same pixels outside the hole up to JPEG (the tiny models alone change them by tens of levels)
        assert difference[~removed].mean() < 8
    backends = {s["meta"]["extra"]["inpaint_backend"] for s in written.values()}
    assert backends == {"lama", "sd"}


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without a GPU")
def test_asking_for_a_gpu_on_a_machine_without_one_fails_the_check(lama_file):
    with pytest.raises(StageCheckError, match="device cuda was asked for, but torch sees no GPU"):
        make_stage({"backend": "lama", "model": str(lama_file), "device": "cuda"}).check()
