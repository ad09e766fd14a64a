"""The training data path: resize, tensors, and bad samples skipped and counted, never fatal."""

from __future__ import annotations

import numpy as np
import torch

from spfactory.data import SPDataset
from spfactory.train.data import (
    TRAIN_UNUSED,
    Samples,
    Skipped,
    TrainTransform,
    category_counts,
    category_repeats,
    collate,
)
from tests.eval.handmade import Hand, box, write_run

SHAPE = (32, 48)


def good(i: int, split: str = "train") -> Hand:
    return Hand(f"good{i:02d}", "vase", box(SHAPE, 4 + i % 8, 20, 8, 30), split=split)


def bad_samples() -> list[Hand]:
    return [
        Hand("corrupt-image", "vase", box(SHAPE, 0, 8, 0, 8), split="train", replace={"jpg": b"\xff\xd8 not a jpeg"}),
        Hand("no-image", "vase", box(SHAPE, 0, 8, 0, 8), split="train", drop=("jpg",)),
        Hand("broken-json", "vase", box(SHAPE, 0, 8, 0, 8), split="train", replace={"json": b'{"objects": ['}),
        Hand("no-objects-key", "vase", box(SHAPE, 0, 8, 0, 8), split="train", replace={"json": b'{"width": 48}'}),
        Hand("no-object", "vase", box(SHAPE, 0, 8, 0, 8), split="train", replace={"json": NO_OBJECT}),
    ]


NO_OBJECT = b'{"key": "no-object", "width": 48, "height": 32, "objects": []}'


def test_bad_samples_are_skipped_with_their_reason(tmp_path):
    run = write_run(tmp_path / "run", [good(0), *bad_samples(), good(1)])
    items = list(Samples(SPDataset(run, split="train"), TrainTransform([16, 24], None), drop=TRAIN_UNUSED))
    kept = [i for i in items if not isinstance(i, Skipped)]
    skipped = {i.key: i.reason for i in items if isinstance(i, Skipped)}
    assert [i["key"] for i in kept] == ["good00", "good01"]
    assert set(skipped) == {"corrupt-image", "no-image", "broken-json", "no-objects-key", "no-object"}
    assert skipped["corrupt-image"] == "ValueError: corrupt image data"
    assert skipped["no-image"] == "missing 'png'"  # neither .jpg nor .png: no model input
    assert skipped["no-objects-key"] == "missing 'objects'"
    assert "JSONDecodeError" in skipped["broken-json"]
    assert skipped["no-object"] == "no object (nothing to place)"


def test_an_object_out_of_view_is_a_negative_sample_not_a_bad_one(tmp_path):
    run = write_run(tmp_path / "run", [Hand("out-of-view", "vase", np.zeros(SHAPE, bool), split="train")])
    (item,) = Samples(SPDataset(run, split="train"), TrainTransform(None, None), drop=TRAIN_UNUSED)
    assert not isinstance(item, Skipped) and item["target"].sum() == 0 and item["category"] == "vase"


def test_train_tensors_are_resized_uint8_with_nearest_neighbour_masks(tmp_path):
    run = write_run(tmp_path / "run", [good(i) for i in range(3)])
    items = list(Samples(SPDataset(run, split="train"), TrainTransform([16, 24], None), drop=TRAIN_UNUSED))
    batch = collate([*items, Skipped("x", "why")])
    assert batch["image"].shape == (3, 3, 16, 24) and batch["image"].dtype == torch.uint8
    assert batch["target"].shape == (3, 1, 16, 24) and set(batch["target"].unique().tolist()) <= {0, 1}
    expected = box(SHAPE, 4, 20, 8, 30)[::2, ::2]  # halving with nearest neighbour keeps every other pixel
    assert np.array_equal(batch["target"][0, 0].numpy().astype(bool), expected)
    assert batch["size"] == 3 and batch["skipped"] == [("x", "why")]
    assert collate([Skipped("y", "no")]) == {"skipped": [("y", "no")], "size": 0}


def test_augmentations_repeat_with_the_seed_and_epoch(tmp_path):
    from spfactory.train.recipe import AugmentConfig

    run = write_run(tmp_path / "run", [good(i) for i in range(6)])

    def targets(epoch: int) -> list[np.ndarray]:
        dataset = Samples(SPDataset(run, split="train", seed=4), TrainTransform(None, AugmentConfig()))
        dataset.set_epoch(epoch)
        return [item["target"].numpy() for item in dataset]

    first, again, other = targets(0), targets(0), targets(1)
    assert all(np.array_equal(a, b) for a, b in zip(first, again))
    assert not all(np.array_equal(a, b) for a, b in zip(first, other))


def test_the_recipe_chooses_the_target_and_out_of_view_frames_learn_the_valid_surfaces():
    objects, placement, geometry = (box(SHAPE, 10, 14, 20, 24), box(SHAPE, 12, 20, 0, 48), box(SHAPE, 12, 20, 8, 40))
    sample = {
        "key": "k",
        "image": np.zeros((*SHAPE, 3), np.uint8),
        "category": "vase",
        "target": objects,
        "placement": placement,
        "geometry": geometry,
    }
    rng = np.random.default_rng(0)

    def target(kind, of=sample):
        return TrainTransform(None, None, kind)(of, rng)["target"][0].numpy().astype(bool)

    assert np.array_equal(target("object"), objects)
    assert np.array_equal(target("placement"), placement | objects)
    assert np.array_equal(target("geometry"), geometry | objects)
    out_of_view = {**sample, "target": np.zeros(SHAPE, bool)}
    assert np.array_equal(target("object", out_of_view), placement)  # not "no place": the surfaces in view
    real = {**sample, "placement": None, "geometry": None}  # real images have the object's mask only
    assert np.array_equal(target("placement", real), objects)
    mixed = TrainTransform(None, None, {"object": 1.0, "placement": 3.0})
    kinds = [mixed(sample, rng)["target"].sum().item() == objects.sum() for _ in range(400)]
    assert 0.18 < np.mean(kinds) < 0.32  # object drawn with chance 1/4


def test_the_receptacle_map_names_what_each_pixel_shows_and_survives_augmentation():
    from spfactory.data.targets import RECEPTACLE_CLASSES, UNLABELLED, receptacle_classes
    from spfactory.train.recipe import AugmentConfig

    ids = np.zeros(SHAPE, np.uint16)
    ids[20:, :] = 9  # the floor (render-sim gives it the id after the receptacles')
    ids[5:15, 10:30] = 4  # a sofa: the canonical class is couch
    sample = {
        "key": "k",
        "image": np.zeros((*SHAPE, 3), np.uint8),
        "category": "cushion",
        "target": np.zeros(SHAPE, bool),
        "receptacle_ids": ids,
        "receptacles": [{"id": 4, "category": "Sofa"}, {"id": 9, "category": "floor"}],
    }
    classes = receptacle_classes(sample)
    assert classes[10, 20] == RECEPTACLE_CLASSES.index("couch") and classes[25, 0] == RECEPTACLE_CLASSES.index("floor")
    assert classes[0, 0] == 0  # a wall: no receptacle
    assert (receptacle_classes({**sample, "receptacle_ids": None}) == UNLABELLED).all()  # real images
    shift = AugmentConfig(
        hflip=0.0,
        affine={"p": 1.0, "degrees": 0, "translate": 0.25, "scale": [1.0, 1.0]},
        blur={"p": 0},
        noise={"p": 0},
        jitter={"p": 0},
    )
    out = TrainTransform(None, shift, "object", receptacles=True)(sample, np.random.default_rng(3))
    moved = out["receptacle_classes"][0].numpy()
    assert set(np.unique(moved)) <= {
        0,
        RECEPTACLE_CLASSES.index("couch"),
        RECEPTACLE_CLASSES.index("floor"),
        UNLABELLED,
    }
    assert (moved == UNLABELLED).any(), "pixels shifted in from outside the picture are unlabelled, not 'no receptacle'"
    couch = np.argwhere(moved == RECEPTACLE_CLASSES.index("couch"))
    (y0, x0), (y1, x1) = couch.min(0), couch.max(0)
    assert len(couch) == (y1 - y0 + 1) * (x1 - x0 + 1) and y1 - y0 < 10 and x1 - x0 < 20  # moved whole, a rectangle


def books_and_vases(books: int, vases: int) -> list[Hand]:
    mask = box(SHAPE, 4, 20, 8, 30)
    return [Hand(f"book{i:02d}", "book", mask, split="train") for i in range(books)] + [
        Hand(f"vase{i:02d}", "vase", mask, split="train") for i in range(vases)
    ]


def test_category_counts_read_the_json_and_stop_after_the_limit(tmp_path):
    run = write_run(tmp_path / "run", [*bad_samples(), *books_and_vases(2, 8)])
    # of the 5 bad samples, the two vases whose JSON reads (a corrupt image, no image) count; a broken
    # JSON, one without an 'objects' key and one without an object do not, nor stop the count
    assert category_counts(SPDataset(run, split="train").shards) == {"vase": 8 + 2, "book": 2}
    run = write_run(tmp_path / "shards", books_and_vases(0, 12), per_shard=4)
    assert category_counts(SPDataset(run, split="train").shards, limit=5).total() == 8  # two whole shards of three


def test_category_balance_repeats_rare_categories_in_the_epoch(tmp_path):
    assert category_repeats({"vase": 8, "book": 2}, 1.0) == {"book": 4.0, "vase": 1.0}
    assert category_repeats({"vase": 8, "book": 2}, 0.5) == {"book": 2.0, "vase": 1.0}
    assert category_repeats({"vase": 8, "book": 2}, 0.0) == {}
    run = write_run(tmp_path / "run", books_and_vases(3, 5))
    source = SPDataset(run, split="train", shuffle=True, shuffle_buffer=16)
    keys = [item["key"] for item in Samples(source, TrainTransform(None, None), repeats={"book": 2.0, "vase": 1.0})]
    assert sorted(keys) == sorted([f"book{i:02d}" for i in range(3)] * 2 + [f"vase{i:02d}" for i in range(5)])
    # a fraction: each sample once or twice, twice with that chance (40 books at 1.25: 50 expected)
    run = write_run(tmp_path / "many", books_and_vases(40, 0))
    keys = [
        item["key"]
        for item in Samples(SPDataset(run, split="train"), TrainTransform(None, None), repeats={"book": 1.25})
    ]
    assert set(keys) == {f"book{i:02d}" for i in range(40)} and max(keys.count(k) for k in keys) == 2
    assert 42 <= len(keys) <= 58
    # a category the count did not meet takes the largest factor; a broken JSON and no object, once
    run = write_run(tmp_path / "unmet", [*books_and_vases(1, 1), *bad_samples()[2:]])
    items = list(Samples(SPDataset(run, split="train"), TrainTransform(None, None), repeats={"book": 3.0}))
    keys = [item.key if isinstance(item, Skipped) else item["key"] for item in items]
    assert sorted(keys) == sorted(["book00"] * 3 + ["vase00"] * 3 + ["broken-json", "no-objects-key", "no-object"])
