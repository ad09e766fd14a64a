import cv2
import numpy as np
from typer.testing import CliRunner

from spfactory.cli import app
from spfactory.data import SPDataset
from spfactory.show import TARGET_COLOUR, TILE_HEIGHT, make_gallery, overlay_target, pick_samples
from tests.photos.conftest import BLUE, RED, encode, halves, near, run_build


def test_gallery_writes_a_sheet_tiles_and_a_page(synthetic_run):
    sheet, page = make_gallery(synthetic_run, count=6, seed=1)
    image = cv2.imread(str(sheet))
    assert image is not None and image.shape[0] > 100 and image.shape[1] > 300
    tiles = sorted((synthetic_run / "gallery" / "tiles").glob("*.png"))
    assert len(tiles) == 6
    text = page.read_text()
    assert all(f'tiles/{t.name}"' in text for t in tiles)


def test_pick_is_seeded_and_uniform_without_repeats(synthetic_run):
    a = [s["key"] for s in pick_samples(synthetic_run, None, 5, seed=2)]
    b = [s["key"] for s in pick_samples(synthetic_run, None, 5, seed=2)]
    c = [s["key"] for s in pick_samples(synthetic_run, None, 5, seed=3)]
    assert a == b and a != c and len(set(a)) == 5


def test_target_overlay_tints_exactly_the_target_interior():
    image = np.full((20, 20, 3), 100, np.uint8)
    target = np.zeros((20, 20), bool)
    target[5:15, 5:15] = True
    out = overlay_target(image, target)
    inner = out[7:13, 7:13].reshape(-1, 3)
    expected = (0.45 * 100 + 0.55 * TARGET_COLOUR).astype(np.uint8)
    assert (inner == expected).all()
    assert (out[0:3, 0:3] == 100).all()  # away from the target: untouched


def test_gallery_of_a_split_shows_only_that_split(synthetic_run):
    keys = {s["key"] for s in SPDataset(synthetic_run, split="val")}
    assert {s["key"] for s in pick_samples(synthetic_run, "val", 100, 0)} == keys


def test_a_load_only_output_is_read_and_shown(tmp_path):
    """`build` with `load` (or `download`) alone writes the pictures only: no input without the
    object, no masks. Valid shards: read and shown as they are."""
    root = tmp_path / "photos"
    root.mkdir()
    (root / "a.png").write_bytes(encode(halves(48, 32), "PNG"))
    (root / "b.png").write_bytes(encode(halves(20, 40), "PNG"))
    output = run_build(
        tmp_path / "out", {"kind": "image_folder", "root": str(root), "val_fraction": 0}, [{"stage": "load"}]
    ).output
    samples = sorted(SPDataset(output, split=None), key=lambda s: s["meta"]["source"]["uri"])
    assert [s["image_with_object"].shape for s in samples] == [(32, 48, 3), (40, 20, 3)]
    assert all(s["image"] is None and s["target"] is None and s["objects"] == [] for s in samples)
    assert near(samples[0]["image_with_object"][16, 2], RED) and near(samples[0]["image_with_object"][16, 45], BLUE)
    tensors = next(iter(SPDataset(output, split=None, as_tensors=True)))
    assert tensors["image_with_object"].shape[0] == 3 and tensors["image"] is None
    result = CliRunner().invoke(app, ["show", str(output)])
    assert result.exit_code == 0, result.output
    tiles = sorted((output / "gallery" / "tiles").glob("*.png"))
    assert len(tiles) == 2 and {cv2.imread(str(t)).shape[0] for t in tiles} == {22 + TILE_HEIGHT}


def test_the_gallery_draws_where_the_runs_targets_lie(synthetic_run):
    import json

    targets = json.loads((synthetic_run / "stats.json").read_text())["targets"]
    assert targets["objects"] == sum(map(sum, targets["centroids"])) > 0
    _, page = make_gallery(synthetic_run, count=2)
    picture = cv2.imread(str(page.parent / "centroids.png"))
    assert picture is not None and picture.shape[0] > 10 * 30 and 'src="centroids.png"' in page.read_text()
    # the brightest cell of the heat map is the most counted one
    counts = np.asarray(targets["centroids"])
    row, column = np.unravel_index(counts.argmax(), counts.shape)
    grey = cv2.cvtColor(picture[24:], cv2.COLOR_BGR2GRAY).astype(float)
    cell = lambda r, c: grey[r * 40 + 28 : r * 40 + 38, c * 40 + 28 : c * 40 + 38].mean()  # noqa: E731 (away from the text)
    if counts.min() < counts.max():
        low = np.unravel_index(counts.argmin(), counts.shape)
        assert cell(row, column) != cell(*low)
