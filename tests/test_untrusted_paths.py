"""Keys, file names and paths read from data that others made never become paths outside the
folder they belong to: shards with `../` and absolute member names, a manifest or a COCO file
naming files outside their folder, a picture whose name is a path."""

from __future__ import annotations

import io
import json
import tarfile
from pathlib import Path

import cv2
import numpy as np
import pytest
from PIL import Image
from typer.testing import CliRunner

from spfactory.cli import app
from spfactory.core.masks import encode_rle
from spfactory.core.paths import inside, safe_name
from spfactory.data import SPDataset
from spfactory.export import export_coco
from spfactory.show import make_gallery
from tests.photos.conftest import encode, run_build

PROVENANCE = {"recipe": "theirs", "recipe_hash": "0", "spfactory_version": "0", "stages": []}


def foreign_output(folder: Path, keys: list[str]) -> Path:
    """An output folder made elsewhere: a manifest and one tar whose samples (valid ones: both
    images, an object with its mask) are keyed by `keys`, member names as they come."""
    picture = cv2.imencode(".jpg", np.full((16, 16, 3), 120, np.uint8))[1].tobytes()
    mask = np.zeros((16, 16), bool)
    mask[4:8, 4:8] = True
    objects = [{"category": "vase", "bbox": [4, 4, 8, 8], "mask": encode_rle(mask), "stage": "test"}]
    (folder / "shards").mkdir(parents=True)
    with tarfile.open(folder / "shards" / "train-000000-000.tar", "w") as tar:
        for key in keys:
            meta = {"key": key, "width": 16, "height": 16, "split": "train", "objects": objects}
            meta |= {"source": {"kind": "file", "uri": "x.jpg"}, "provenance": PROVENANCE}
            for ext, data in (("jpg", picture), ("orig.jpg", picture), ("json", json.dumps(meta).encode())):
                member = tarfile.TarInfo(f"{key}.{ext}")
                member.size = len(data)
                tar.addfile(member, io.BytesIO(data))
    shards = [{"path": "shards/train-000000-000.tar", "split": "train", "samples": len(keys)}]
    (folder / "manifest.json").write_text(json.dumps({"recipe": {"categories": ["vase"]}, "shards": shards}))
    return folder


def files_under(folder: Path) -> set[Path]:
    return {p for p in folder.rglob("*") if p.is_file()}


def test_export_coco_and_show_keep_the_files_of_path_keys_in_their_folders(tmp_path):
    absolute = str(tmp_path / "absolute" / "evil")
    keys = ["../../escaped", "../up/one", absolute, "plain"]
    output = foreign_output(tmp_path / "a" / "b" / "theirs", keys)
    before = files_under(tmp_path)
    coco = tmp_path / "a" / "b" / "coco"
    export_coco(output, coco)
    make_gallery(output)
    for new in files_under(tmp_path) - before:
        assert new.is_relative_to(coco) or new.is_relative_to(output / "gallery"), new
    names = {safe_name(key) for key in keys}
    assert names == {"~..%2F..%2Fescaped", "~..%2Fup%2Fone", "~" + absolute.replace("/", "%2F"), "plain"}
    assert {p.name for p in (coco / "images").iterdir()} == {f"{n}.jpg" for n in names}
    assert {p.name for p in (coco / "empty").iterdir()} == {f"{n}.jpg" for n in names}
    assert {p.name for p in (output / "gallery" / "tiles").iterdir()} == {f"{n}.png" for n in names}
    exported = json.loads((coco / "annotations.json").read_text())["images"]
    assert sorted(image["spfactory_key"] for image in exported) == sorted(keys)  # the keys themselves kept
    page = (output / "gallery" / "index.html").read_text()
    assert 'src="tiles/~..%252F..%252Fescaped.png"' in page  # the URL of that file name
    assert not (tmp_path / "absolute").exists()


def test_a_manifest_naming_shards_outside_its_output_is_refused(tmp_path):
    elsewhere = foreign_output(tmp_path / "elsewhere", ["sample"])
    output = tmp_path / "theirs"
    output.mkdir()
    for path in ("../elsewhere/shards/train-000000-000.tar", str(elsewhere / "shards" / "train-000000-000.tar")):
        manifest = {"recipe": {"categories": ["vase"]}, "shards": [{"path": path, "split": "train", "samples": 1}]}
        (output / "manifest.json").write_text(json.dumps(manifest))
        with pytest.raises(ValueError, match="shard path .* is not a relative path inside"):
            SPDataset(output, split=None)
        result = CliRunner().invoke(app, ["show", str(output)])
        assert result.exit_code == 2 and "is not a relative path inside" in result.output
        assert not (elsewhere / "gallery").exists() and not (output / "gallery").exists()


def test_coco_file_names_outside_the_images_folder_are_rejected(tmp_path):
    images = tmp_path / "coco" / "images"
    (images / "sub").mkdir(parents=True)
    picture = encode(Image.new("RGB", (8, 8), (10, 200, 10)), "PNG")
    for path in (images / "sub" / "ok.png", tmp_path / "coco" / "secret.png", tmp_path / "absolute.png"):
        path.write_bytes(picture)  # the two outside it are real images: only the path is wrong
    names = ["sub/ok.png", "../secret.png", str(tmp_path / "absolute.png")]
    coco = {"images": [{"id": i, "file_name": n, "width": 8, "height": 8} for i, n in enumerate(names)]}
    (tmp_path / "coco" / "annotations.json").write_text(json.dumps(coco | {"annotations": [], "categories": []}))
    source = {"kind": "coco", "annotations": str(tmp_path / "coco" / "annotations.json"), "val_fraction": 0}
    run = run_build(tmp_path / "out", source, [{"stage": "load"}])
    assert [s["meta"]["extra"]["coco_image"]["file_name"] for s in run.samples.values()] == ["sub/ok.png"]
    assert sorted(r["reason"] for r in run.rejects) == sorted(
        f"file_name {name!r} is not a relative path inside {images}" for name in names[1:]
    )


def test_predict_writes_inside_its_output_whatever_the_picture_is_called(tmp_path):
    from spfactory.eval.predict import predict_images
    from spfactory.model import CLIPUNet, ModelConfig, save_pretrained
    from tests.model.test_model import TINY

    model = save_pretrained(CLIPUNet(ModelConfig(**TINY)), tmp_path / "model")
    pictures = tmp_path / "pictures"
    pictures.mkdir()
    for name in ("..png", "room.png"):  # the stem of "..png" is ".": once a path to the output itself
        cv2.imwrite(str(pictures / name), np.full((24, 32, 3), 90, np.uint8))
    out = tmp_path / "out" / "predict"
    before = files_under(tmp_path)
    results = predict_images(model, [pictures], "vase", out)
    assert all(r.error is None for r in results) and len(results) == 2
    new = files_under(tmp_path) - before
    assert {p.relative_to(out).as_posix() for p in new} == {
        "~..mask.png",
        "~..overlay.png",
        "room.mask.png",
        "room.overlay.png",
    }


def test_safe_names_are_one_name_each_and_never_shared():
    keys = [
        "plain-key_1",
        "a b",
        "../x",
        "/etc/passwd",
        ".",
        "..",
        "",
        "~plain",
        "a/b",
        "a%2Fb",
        "k" * 300,
        "tab\there",
    ]
    names = [safe_name(k) for k in keys]
    assert names[:2] == ["plain-key_1", "a b"] and len(set(names)) == len(names)
    for name in names:
        assert inside("/out", name).parent == Path("/out") and len(name) <= 200 and name not in ("", ".", "..")
