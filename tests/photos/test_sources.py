"""Image decoding, the local image sources and the load stage (through the real engine); LAION: test_laion.py."""

from __future__ import annotations

import json
import os

import numpy as np
import pytest
from PIL import Image

from spfactory.core.components import StageCheckError
from spfactory.core.masks import decode_rle, encode_rle, mask_area, mask_bbox
from spfactory.core.recipe import RecipeError, validate_recipe
from spfactory.core.sample import hashed_key
from spfactory.photos import sources
from spfactory.photos.sources import Load
from spfactory.vision.images import ImageError, ImageParams, decode_image
from tests.photos.conftest import BLUE, RED, encode, halves, near, run_build

# --------------------------------------------------------------------------- images


def test_palette_with_transparency_is_composited_on_white():
    image = Image.new("P", (4, 1))
    image.putpalette([10, 20, 30, 200, 100, 0])
    image.putdata([0, 1, 1, 0])
    data = encode(image, "PNG", transparency=0)  # palette entry 0 is transparent
    pixels = decode_image(data).pixels
    assert pixels.tolist() == [[[255, 255, 255], [200, 100, 0], [200, 100, 0], [255, 255, 255]]]


def test_one_bit_and_sizes():
    pixels = decode_image(encode(Image.new("1", (5, 3), 1), "PNG")).pixels
    assert pixels.shape == (3, 5, 3) and pixels.dtype == np.uint8 and (pixels == 255).all()
    small = decode_image(encode(halves(48, 32), "PNG"), ImageParams(max_side=100))
    assert small.pixels.shape == (32, 48, 3) and small.original_size == (48, 32)  # never enlarged
    shrunk = decode_image(encode(halves(48, 32), "PNG"), ImageParams(max_side=24))
    assert shrunk.pixels.shape == (16, 24, 3) and shrunk.original_size == (48, 32)
    assert tuple(shrunk.pixels[8, 2]) == RED and tuple(shrunk.pixels[8, 21]) == BLUE


def test_jpeg_draft_decoding_keeps_the_picture():
    data = encode(halves(400, 200), "JPEG", quality=95)
    image = decode_image(data, ImageParams(max_side=50))
    assert image.pixels.shape == (25, 50, 3) and image.original_size == (400, 200)
    assert near(image.pixels[12, 5], RED) and near(image.pixels[12, 45], BLUE)


def test_bad_images_raise_image_error_with_reasons(images):
    cases = {
        b"": "empty file (0 bytes)",
        b"GIF89a-not-really": "not an image file Pillow can read (17 bytes starting b'GIF89a-n')",
        encode(Image.new("RGB", (40, 30)), "PNG"): "image is 40x30 = 1,200 pixels, over max_pixels (1,000)",
        encode(
            Image.new("F", (4, 4)), "TIFF"
        ): "32-bit float images are not supported (no agreed range to map to 0..255)",
    }
    for data, reason in cases.items():
        with pytest.raises(ImageError) as error:
            decode_image(data, ImageParams(max_pixels=1000))
        assert error.value.reason == reason
    with pytest.raises(ImageError, match="^truncated or corrupt JPEG image"):
        decode_image(images["truncated.jpg"])


# --------------------------------------------------------------------------- image_folder


def test_image_folder_through_load(tmp_path):
    root = tmp_path / "photos"
    (root / "a" / "b").mkdir(parents=True)
    (root / "z").mkdir()
    (root / "a" / "one.JPG").write_bytes(encode(halves(48, 32), "JPEG", quality=95))
    (root / "a" / "b" / "two.png").write_bytes(encode(Image.new("L", (8, 8), 100), "PNG"))
    (root / "z" / "three.webp").write_bytes(encode(Image.new("RGB", (10, 6), (0, 200, 0)), "WEBP", lossless=True))
    (root / "bad.jpg").write_bytes(b"not really a jpeg")
    (root / "empty.png").write_bytes(b"")
    (root / "notes.txt").write_text("not an image")
    source = {"kind": "image_folder", "root": str(root), "items_per_task": 2, "val_fraction": 0.34}
    run = run_build(tmp_path / "out", source, [{"stage": "load", "max_side": 40}])

    path = lambda rel: os.path.join(str(root), rel)  # noqa: E731
    assert run.reasons("uri") == {
        path("bad.jpg"): "not an image file Pillow can read (17 bytes starting b'not real')",
        path("empty.png"): "empty file (0 bytes)",
    }
    samples = run.by_uri()
    assert sorted(samples) == [path("a/b/two.png"), path("a/one.JPG"), path("z/three.webp")]
    one = samples[path("a/one.JPG")]
    assert one["meta"]["key"] == hashed_key(path("a/one.JPG"))
    assert one["meta"]["source"] == {"kind": "file", "uri": path("a/one.JPG")}
    assert (one["meta"]["width"], one["meta"]["height"]) == (40, 27)
    assert one["meta"]["extra"]["original_size"] == [48, 32] and one["meta"]["extra"]["format"] == "JPEG"
    assert near(one["pixels"][13, 3], RED) and near(one["pixels"][13, 36], BLUE)
    # sorted paths in tasks of 2; the last of 3 tasks is val
    assert [samples[path(p)]["meta"]["split"] for p in ("a/b/two.png", "a/one.JPG", "z/three.webp")] == [
        "train",
        "train",
        "val",
    ]
    assert near(samples[path("z/three.webp")]["pixels"][3, 5], (0, 200, 0))
    assert run.stats["tasks"]["planned"] == 3


def test_load_refuses_sources_it_cannot_read():
    for source, message in [
        ({"kind": "laion_parquet", "path": "x.parquet"}, "fetch them with the `download` stage"),
        ({"kind": "synthetic"}, "makes its own pictures"),
    ]:
        recipe = validate_recipe(
            {"name": "t", "output": "unused", "categories": ["vase"], "source": source, "stages": [{"stage": "load"}]}
        )
        with pytest.raises(StageCheckError, match=message):
            Load(recipe.stages[0], recipe).check()


# --------------------------------------------------------------------------- hf_dataset


def test_hf_imagefolder_through_load(tmp_path):
    data = tmp_path / "data" / "train"
    data.mkdir(parents=True)
    (data / "a.png").write_bytes(encode(Image.new("RGB", (12, 6), (10, 200, 30)), "PNG"))
    (data / "b.jpg").write_bytes(encode(halves(16, 8), "JPEG", quality=95))
    (data / "c.png").write_bytes(encode(Image.new("LA", (5, 5), (50, 0)), "PNG"))  # fully transparent
    source = {
        "kind": "hf_dataset",
        "path": "imagefolder",
        "data_dir": str(tmp_path / "data"),
        "cache_dir": str(tmp_path / "cache"),
        "val_fraction": 0,
    }
    run = run_build(tmp_path / "out", source, [{"stage": "load"}])
    assert run.rejects == []
    by_row = {s["meta"]["extra"]["row"]: s for s in run.samples.values()}
    assert sorted(by_row) == [0, 1, 2]
    sizes = sorted((s["meta"]["width"], s["meta"]["height"]) for s in by_row.values())
    assert sizes == [(5, 5), (12, 6), (16, 8)]
    for row, s in by_row.items():
        assert s["meta"]["source"]["kind"] == "hf" and s["meta"]["source"]["uri"].endswith(f":train:{row}")
        assert s["meta"]["key"] == hashed_key(s["meta"]["source"]["uri"])
    transparent = next(s for s in by_row.values() if s["meta"]["width"] == 5)
    assert near(transparent["pixels"][2, 2], (255, 255, 255), 2)


def test_hf_unknown_image_column(tmp_path):
    (tmp_path / "data").mkdir()
    (tmp_path / "data" / "a.png").write_bytes(encode(Image.new("RGB", (4, 4)), "PNG"))
    recipe = validate_recipe(
        {
            "name": "t",
            "output": "unused",
            "categories": ["vase"],
            "source": {
                "kind": "hf_dataset",
                "path": "imagefolder",
                "data_dir": str(tmp_path / "data"),
                "cache_dir": str(tmp_path / "cache"),
                "image_column": "picture",
            },
            "stages": [{"stage": "load"}],
        }
    )
    with pytest.raises(RecipeError, match=r"has no column 'picture'; its columns: \['image'\]"):
        sources.HFDataset(recipe.source, recipe).plan()


# --------------------------------------------------------------------------- coco


def uncompressed_rle(mask: np.ndarray) -> dict:
    """COCO's uncompressed RLE: run lengths over the column-major pixels, starting with zeros."""
    flat = mask.flatten(order="F").astype(np.int8)
    changes = np.flatnonzero(np.diff(np.concatenate([[0], flat, [1 - flat[-1]]])))
    return {"size": list(mask.shape), "counts": np.diff(np.concatenate([[0], changes])).tolist()}


def test_coco_ground_truth_through_load(tmp_path):
    images = tmp_path / "coco" / "images"
    images.mkdir(parents=True)
    (images / "one.jpg").write_bytes(encode(halves(64, 48), "JPEG", quality=95))
    (images / "two.png").write_bytes(encode(Image.new("RGB", (32, 32)), "PNG"))
    (images / "three.jpg").write_bytes(encode(Image.new("RGB", (40, 40)), "JPEG"))
    clock = np.zeros((48, 64), bool)
    clock[30:40, 40:60] = True
    plant = np.zeros((48, 64), bool)
    plant[2:6, 50:53] = True
    coco = {
        "images": [
            {"id": 1, "file_name": "one.jpg", "width": 64, "height": 48},
            {"id": 2, "file_name": "two.png", "width": 32, "height": 32},
            {"id": 3, "file_name": "three.jpg", "width": 50, "height": 50},  # wrong: the file is 40x40
        ],
        "categories": [
            {"id": 1, "name": "vase"},
            {"id": 2, "name": "clock"},  # a prompt of "alarm clock"
            {"id": 3, "name": "couch"},  # not ours
            {"id": 4, "name": "flower pot"},  # mapped by category_map
        ],
        "annotations": [
            {
                "id": 1,
                "image_id": 1,
                "category_id": 1,
                "bbox": [8, 8, 16, 16],
                "segmentation": [[8, 8, 24, 8, 24, 24, 8, 24]],
            },
            {"id": 2, "image_id": 1, "category_id": 2, "bbox": [40, 30, 20, 10], "segmentation": encode_rle(clock)},
            {"id": 3, "image_id": 1, "category_id": 3, "bbox": [0, 0, 5, 5], "segmentation": [[0, 0, 5, 0, 5, 5]]},
            {"id": 4, "image_id": 1, "category_id": 4, "bbox": [50, 2, 3, 4], "segmentation": uncompressed_rle(plant)},
            {"id": 5, "image_id": 1, "category_id": 1, "bbox": [0, 0, 64, 48], "iscrowd": 1, "segmentation": []},
            {"id": 6, "image_id": 2, "category_id": 3, "bbox": [1, 1, 5, 5], "segmentation": []},
            {"id": 7, "image_id": 3, "category_id": 1, "bbox": [1, 1, 5, 5], "segmentation": []},
        ],
    }
    (tmp_path / "coco" / "annotations.json").write_text(json.dumps(coco))
    source = {
        "kind": "coco",
        "annotations": str(tmp_path / "coco" / "annotations.json"),
        "category_map": {"flower pot": "potted plant"},
        "val_fraction": 0,
    }
    categories = ["vase", "alarm clock", "potted plant"]
    run = run_build(tmp_path / "out", source, [{"stage": "load", "max_side": 32}], categories)

    assert run.reasons("uri") == {
        str(images / "three.jpg"): "image is 40x40 but the source lists it as 50x50, so its annotations would not fit "
        "(for photos annotated as stored, ignoring their EXIF orientation, set exif_transpose: false)"
    }
    samples = run.by_uri()
    assert samples[str(images / "two.png")]["meta"]["extra"]["ground_truth"] == []  # flows on: detect rejects it
    one = samples[str(images / "one.jpg")]["meta"]
    assert (one["width"], one["height"]) == (32, 24) and one["source"]["kind"] == "coco"
    assert one["extra"]["coco_image"]["id"] == 1
    truth = {t["category"]: t for t in one["extra"]["ground_truth"]}
    assert sorted(truth) == ["alarm clock", "potted plant", "vase"]  # couch and the crowd vase left out
    # coordinates halved with the picture (64x48 -> 32x24); xywh became xyxy
    assert truth["vase"]["bbox"] == [4, 4, 12, 12] and truth["alarm clock"]["bbox"] == [20, 15, 30, 20]
    vase, clock_mask = decode_rle(truth["vase"]["mask"]), decode_rle(truth["alarm clock"]["mask"])
    assert vase.shape == (24, 32) and mask_bbox(vase) == [4, 4, 12, 12] and vase.sum() == 64
    assert mask_bbox(clock_mask) == [20, 15, 30, 20] and mask_area(truth["alarm clock"]["mask"]) == 50
    assert truth["potted plant"]["bbox"] == [25, 1, 26.5, 3]


def test_coco_masks_at_full_size(tmp_path):
    square = sources._coco_rle([[8, 8, 24, 8, 24, 24, 8, 24]], 64, 48)
    assert square["size"] == [48, 64] and mask_area(square) == 256 and mask_bbox(decode_rle(square)) == [8, 8, 24, 24]
    plant = np.zeros((48, 64), bool)
    plant[2:6, 50:53] = True
    assert (decode_rle(sources._coco_rle(uncompressed_rle(plant), 64, 48)) == plant).all()
    assert sources._coco_rle([], 64, 48) is None
    assert sources._coco_rle([[1, 2, 3, 4]], 64, 48) is None  # two points: no area (and no crash)


def test_coco_malformed_annotation_is_refused_before_any_work(tmp_path):
    coco = {
        "images": [{"id": 1, "file_name": "a.jpg", "width": 8, "height": 8}],
        "categories": [{"id": 1, "name": "vase"}],
        "annotations": [
            {
                "id": 9,
                "image_id": 1,
                "category_id": 1,
                "bbox": [0, 0, 1, 1],
                "segmentation": {"size": [8, 8], "counts": [1, "x"]},
            }
        ],
    }
    (tmp_path / "a.json").write_text(json.dumps(coco))
    recipe = validate_recipe(
        {
            "name": "t",
            "output": "unused",
            "categories": ["vase"],
            "source": {"kind": "coco", "annotations": str(tmp_path / "a.json")},
            "stages": [{"stage": "load"}],
        }
    )
    with pytest.raises(RecipeError, match="annotation 9: cannot read it"):
        sources.CocoSource(recipe.source, recipe).plan()


def test_coco_category_map_must_name_recipe_categories(tmp_path):
    (tmp_path / "a.json").write_text(json.dumps({"images": [], "annotations": [], "categories": []}))
    recipe = validate_recipe(
        {
            "name": "t",
            "output": "unused",
            "categories": ["vase"],
            "source": {"kind": "coco", "annotations": str(tmp_path / "a.json"), "category_map": {"pot": "plant"}},
            "stages": [{"stage": "load"}],
        }
    )
    with pytest.raises(RecipeError, match=r"\['plant'\] are not among the recipe's categories"):
        sources.CocoSource(recipe.source, recipe).plan()
