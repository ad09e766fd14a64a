import json

import numpy as np
import pytest
import webdataset as wds
from pydantic import ValidationError

from spfactory.core.masks import encode_rle
from spfactory.core.sample import SCHEMA_VERSION, Sample
from spfactory.core.shards import ShardWriter, sha256_of

PROVENANCE = {"recipe": "t", "recipe_hash": "0", "spfactory_version": "0", "stages": []}


def make_sample(i: int, size: int = 16) -> Sample:
    rng = np.random.default_rng(i)
    mask = np.zeros((size, size), bool)
    mask[2:6, 3 : 4 + i % 5] = True
    meta = {
        "key": f"s{i:04d}",
        "width": size,
        "height": size,
        "split": "train",
        "source": {"kind": "file", "uri": f"img{i}.png"},
        "objects": [{"category": "vase", "bbox": [3, 2, 4 + i % 5, 6], "mask": encode_rle(mask), "stage": "test"}],
        "provenance": PROVENANCE,
    }
    image = rng.integers(0, 255, (size, size, 3), dtype=np.uint8)
    depth = rng.integers(0, 65535, (size, size), dtype=np.uint16)
    return Sample(f"s{i:04d}", meta, {"png": image, "depth.png": depth})


def test_parts_roll_over_at_max_samples_and_checksums_match(tmp_path):
    writer = ShardWriter(tmp_path, "shards", "train-000000", "train", max_samples=3, max_bytes=10**9)
    for i in range(7):
        writer.write(make_sample(i))
    shards = writer.close()
    assert [s.samples for s in shards] == [3, 3, 1]
    assert [s.path for s in shards] == [f"shards/train-000000-{p:03d}.tar" for p in range(3)]
    for shard in shards:
        path = tmp_path / shard.path
        assert shard.sha256 == sha256_of(path)
        assert shard.bytes == path.stat().st_size
    assert not list(tmp_path.rglob("*.tmp"))


def test_parts_roll_over_at_max_bytes(tmp_path):
    same = [make_sample(0) for _ in range(5)]  # equal sizes, distinct keys
    for i, sample in enumerate(same):
        sample.key = sample.meta["key"] = f"s{i:04d}"
    sizing = ShardWriter(tmp_path / "a", "shards", "t", "train", max_samples=100, max_bytes=10**9)
    size = sizing.write(same[0])
    sizing.close()
    writer = ShardWriter(tmp_path / "b", "shards", "t", "train", max_samples=100, max_bytes=2 * size)
    for sample in same:
        writer.write(sample)
    assert [s.samples for s in writer.close()] == [2, 2, 1]


def test_lossless_files_read_back_exactly_with_plain_webdataset(tmp_path):
    writer = ShardWriter(tmp_path, "shards", "t", "train", max_samples=100, max_bytes=10**9)
    samples = [make_sample(i) for i in range(3)]
    for sample in samples:
        writer.write(sample)
    (shard,) = writer.close()
    read = list(wds.WebDataset(str(tmp_path / shard.path), shardshuffle=False).decode("rgb8"))
    assert [r["__key__"] for r in read] == ["s0000", "s0001", "s0002"]
    for original, back in zip(samples, read):
        assert np.array_equal(back["png"], original.files["png"])
        assert back["json"] == {**original.meta, "schema_version": SCHEMA_VERSION}


def test_the_same_samples_give_byte_identical_shards(tmp_path):
    digests = []
    for run in ("a", "b"):
        writer = ShardWriter(tmp_path / run, "shards", "t", "train", max_samples=100, max_bytes=10**9)
        for i in range(3):
            writer.write(make_sample(i))
        digests.append(writer.close()[0].sha256)
    assert digests[0] == digests[1]


def test_a_sample_that_breaks_the_schema_is_refused(tmp_path):
    writer = ShardWriter(tmp_path, "shards", "t", "train", max_samples=100, max_bytes=10**9)
    bad = make_sample(0)
    del bad.meta["objects"][0]["mask"]
    with pytest.raises(ValidationError, match="mask"):
        writer.write(bad)


def test_the_json_is_the_validated_sample_with_its_schema_version_and_nothing_added(tmp_path):
    writer = ShardWriter(tmp_path, "shards", "t", "train", max_samples=100, max_bytes=10**9)
    sample = make_sample(1)
    sample.meta["objects"][0]["score"] = None  # set, though to the default: kept
    writer.write(sample)
    (shard,) = writer.close()
    (written,) = wds.WebDataset(str(tmp_path / shard.path), shardshuffle=False)
    meta = json.loads(written["json"])
    assert meta["schema_version"] == SCHEMA_VERSION == 1
    assert meta == {**sample.meta, "schema_version": 1}  # no defaults filled in: no receptacles, camera, extra
    assert meta["objects"][0]["bbox"] == [3.0, 2.0, 5.0, 6.0] and "receptacles" not in meta


def test_keys_that_are_paths_or_break_the_format_are_refused(tmp_path):
    writer = ShardWriter(tmp_path, "shards", "t", "train", max_samples=100, max_bytes=10**9)
    for key in ("../escape", "/etc/escape", "a/b", "a\\b", "with.dot", ".hidden", "~mark", "", "tab\there", "k" * 201):
        bad = make_sample(0)
        bad.key = bad.meta["key"] = key
        with pytest.raises(ValueError, match="is not a plain file name"):
            writer.write(bad)
    assert writer.close() == [] and not list(tmp_path.rglob("*.tar*"))
