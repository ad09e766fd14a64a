import io
import json
import tarfile
from pathlib import Path

import datasets
import jsonschema
import numpy as np
import pytest
import torch
import webdataset as wds

from spfactory.core.masks import decode_rle
from spfactory.data import SampleFormatError, SPDataset, collate, shard_paths
from spfactory.synthetic import DrawTabletop
from tests.conftest import synthetic_recipe

ROOT = Path(__file__).resolve().parents[1]


def all_keys(output) -> list[str]:
    return [s["key"] for s in SPDataset(output, split=None)]


def test_decoded_samples_equal_what_was_drawn(synthetic_run):
    recipe = synthetic_recipe(synthetic_run)
    drawer = DrawTabletop(recipe.stages[0], recipe)
    for sample in SPDataset(synthetic_run, split="train"):
        picture = int(sample["key"].removeprefix("synthetic"))
        drawn = drawer.draw(picture, None)
        assert np.array_equal(sample["target"], decode_rle(drawn.meta["objects"][0]["mask"]))
        assert np.array_equal(sample["receptacle_ids"], drawn.files["receptacles.png"])
        assert np.array_equal(sample["surface"], drawn.files["surface.png"] > 0)
        assert sample["category"] == drawn.meta["objects"][0]["category"]
        # JPEG is lossy: near, not equal
        assert np.abs(sample["image"].astype(int) - drawn.files["jpg"]).mean() < 3
        assert sample["image"].shape == (64, 64, 3) and sample["image"].dtype == np.uint8


def test_every_written_sample_matches_the_committed_schema(synthetic_run):
    schema = json.loads((ROOT / "schemas" / "sample.schema.json").read_text())
    validator = jsonschema.Draft202012Validator(schema)
    count = 0
    for raw in wds.WebDataset(shard_paths(synthetic_run), shardshuffle=False):
        validator.validate(json.loads(raw["json"]))
        count += 1
    assert count == json.loads((synthetic_run / "stats.json").read_text())["samples"]


def test_dataloader_workers_and_ranks_read_each_sample_once(synthetic_run):
    everything = all_keys(synthetic_run)
    seen = []
    for rank in range(2):
        dataset = SPDataset(synthetic_run, split=None, shuffle=True, seed=3, rank=rank, world_size=2, as_tensors=True)
        loader = torch.utils.data.DataLoader(dataset, batch_size=4, num_workers=2, collate_fn=collate)
        for batch in loader:
            assert batch["image"].dtype == torch.float32 and batch["image"].shape[1:] == (3, 64, 64)
            assert batch["target"].shape[1:] == (1, 64, 64)
            seen += batch["key"]
    assert sorted(seen) == sorted(everything) and len(set(seen)) == len(seen)


def test_shard_shuffle_is_seeded_and_changes_with_epoch(synthetic_run):
    a = SPDataset(synthetic_run, split=None, shuffle=True, seed=1)
    b = SPDataset(synthetic_run, split=None, shuffle=True, seed=1)
    assert a.shards_for() == b.shards_for()
    orders = set()
    for epoch in range(6):
        a.set_epoch(epoch)
        orders.add(tuple(a.shards_for()))
    assert len(orders) > 1 and all(sorted(o) == sorted(a.shards) for o in orders)
    a.set_epoch(0)
    assert [s["key"] for s in a] == [s["key"] for s in b]  # the in-stream shuffle is seeded too
    assert [s["key"] for s in a] != all_keys(synthetic_run)


def test_plain_webdataset_reads_the_shards(synthetic_run):
    read = list(wds.WebDataset(shard_paths(synthetic_run, "train"), shardshuffle=False).decode("rgb8"))
    first = read[0]
    assert first["jpg"].shape == (64, 64, 3)
    meta = first["json"]
    assert decode_rle(meta["objects"][0]["mask"]).any()
    assert len(read) == json.loads((synthetic_run / "manifest.json").read_text())["splits"]["train"]


def test_hugging_face_datasets_reads_the_shards(synthetic_run):
    table = datasets.load_dataset(
        "webdataset", data_files={"train": shard_paths(synthetic_run, "train")}, split="train"
    )
    assert len(table) == json.loads((synthetic_run / "manifest.json").read_text())["splits"]["train"]
    row = table[0]
    assert np.asarray(row["jpg"]).shape == (64, 64, 3)
    assert row["json"]["objects"][0]["category"] in {"vase", "book", "laptop"}
    assert sorted(table["__key__"]) == sorted(s["key"] for s in SPDataset(synthetic_run, split="train"))


def test_collate_keeps_mixed_or_missing_values_as_lists():
    a = {"image": torch.zeros(3, 4, 4), "depth": torch.zeros(1, 4, 4)}
    b = {"image": torch.ones(3, 4, 4), "depth": None}
    batch = collate([a, b])
    assert batch["image"].shape == (2, 3, 4, 4)
    assert batch["depth"][1] is None and isinstance(batch["depth"], list)


def test_rank_and_world_size_are_checked(synthetic_run):
    with pytest.raises(ValueError, match="give both rank and world_size"):
        SPDataset(synthetic_run, split=None, rank=1)
    with pytest.raises(ValueError, match=r"rank must be in \[0, world_size\)"):
        SPDataset(synthetic_run, split=None, rank=3, world_size=2)
    with pytest.warns(UserWarning, match="some ranks read nothing"):
        SPDataset(synthetic_run, split=None, rank=0, world_size=50)


def rewritten_shard(shard: str, folder: Path, change) -> str:
    """A copy of `shard` with `change(meta)` applied to every sample's JSON."""
    out = folder / Path(shard).name
    with tarfile.open(shard) as source, tarfile.open(out, "w") as target:
        for member in source.getmembers():
            data = source.extractfile(member).read()
            if member.name.endswith(".json"):
                meta = json.loads(data)
                change(meta)
                data = json.dumps(meta).encode()
            member.size = len(data)
            target.addfile(member, io.BytesIO(data))
    return str(out)


def test_readers_check_the_sample_format_version(synthetic_run, tmp_path):
    shard = shard_paths(synthetic_run, "val")[0]
    assert {json.loads(raw["json"])["schema_version"] for raw in wds.WebDataset(shard, shardshuffle=False)} == {1}
    newer = rewritten_shard(shard, tmp_path, lambda meta: meta.update(schema_version=2))
    with pytest.raises(
        SampleFormatError, match=r"is in sample format version 2, and this spfactory \(.*\) reads version 1"
    ):
        next(iter(SPDataset([newer])))
    (tmp_path / "older").mkdir()
    older = rewritten_shard(shard, tmp_path / "older", lambda meta: meta.pop("schema_version"))  # before it was written
    assert [s["key"] for s in SPDataset([older])] == [s["key"] for s in SPDataset([shard])]
