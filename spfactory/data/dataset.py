"""SPDataset: an iterable torch dataset over a run's shards, split across ranks and workers."""

from __future__ import annotations

import json
import os
import random
import warnings
from pathlib import Path

import numpy as np
import torch
import webdataset as wds

from spfactory.core.paths import inside
from spfactory.data.decode import decode_sample


def shard_paths(output: str | Path, split: str | None = None, missing_ok: bool = False) -> list[str]:
    """The shard files of a run (from its manifest.json), optionally of one split only; a run
    without that split is an error, or no shards with `missing_ok`."""
    output = Path(output)
    manifest_path = output / "manifest.json"
    if not manifest_path.exists():
        raise FileNotFoundError(f"{output} has no manifest.json: is it the output folder of an spfactory run?")
    manifest = json.loads(manifest_path.read_text())
    shards = [s for s in manifest["shards"] if split is None or s["split"] == split]
    if not shards and not missing_ok:
        splits = sorted({s["split"] for s in manifest["shards"]})
        raise FileNotFoundError(f"{output} has no shards for split {split!r}; it has: {', '.join(splits) or 'none'}")
    try:  # a manifest may come with shards from anyone: its paths stay inside the output
        return [str(inside(output, s["path"])) for s in shards]
    except ValueError as error:
        raise ValueError(f"{manifest_path}: shard path {error}") from None


def _rank_and_world(rank: int | None, world_size: int | None) -> tuple[int, int]:
    if (rank is None) != (world_size is None):
        raise ValueError("give both rank and world_size, or neither (then torch.distributed or RANK/WORLD_SIZE)")
    if rank is not None:
        if not 0 <= rank < world_size:
            raise ValueError(f"rank must be in [0, world_size): got rank {rank}, world_size {world_size}")
        return rank, world_size
    if torch.distributed.is_available() and torch.distributed.is_initialized():
        return torch.distributed.get_rank(), torch.distributed.get_world_size()
    return int(os.environ.get("RANK", 0)), int(os.environ.get("WORLD_SIZE", 1))


class SPDataset(torch.utils.data.IterableDataset):
    """Decoded Semantic Placement samples from the shards of an spfactory run.

    Args:
        output: the run's output folder (holding manifest.json), or a list of shard paths.
        split: "train", "val", or None for all.
        shuffle: shuffle the shard order (seeded, per epoch) and samples within a buffer.
        seed: the shuffle seed; call `set_epoch(n)` each epoch for a new order.
        shuffle_buffer: samples held for in-stream shuffling when `shuffle` is on.
        rank, world_size: this process's place in distributed training; by default from
            torch.distributed or the RANK / WORLD_SIZE environment variables.
        as_tensors: float CHW image tensors and 1xHxW masks instead of numpy arrays.

    The output of `load` or `download` alone holds the pictures only: `image_with_object` is set,
    `image` and `target` are None.

    Every rank x worker reads a disjoint subset of whole shards, so one epoch yields each
    sample once overall (ranks get uneven counts when shards do not divide evenly). With
    DataLoader(persistent_workers=True) the workers keep the epoch they started with, so
    `set_epoch` does not reshuffle: use non-persistent workers to reshuffle per epoch."""

    def __init__(
        self,
        output: str | Path | list[str],
        split: str | None = "train",
        shuffle: bool = False,
        seed: int = 0,
        shuffle_buffer: int = 256,
        rank: int | None = None,
        world_size: int | None = None,
        as_tensors: bool = False,
    ):
        super().__init__()
        self.shards = list(output) if isinstance(output, list) else shard_paths(output, split)
        self.shuffle, self.seed, self.shuffle_buffer = shuffle, seed, shuffle_buffer
        self.rank, self.world_size = _rank_and_world(rank, world_size)
        if self.world_size > len(self.shards):
            warnings.warn(
                f"{len(self.shards)} shards for {self.world_size} ranks: some ranks read nothing (and distributed "
                "training waits for them); write smaller shards (shards.max_samples) to spread them",
                stacklevel=2,
            )
        self.as_tensors = as_tensors
        self.epoch = 0

    def set_epoch(self, epoch: int) -> None:
        self.epoch = epoch

    def shards_for(self, worker: int = 0, num_workers: int = 1) -> list[str]:
        """The shards this rank's `worker` reads this epoch."""
        order = list(self.shards)
        if self.shuffle:
            order = [order[i] for i in np.random.default_rng([self.seed, self.epoch]).permutation(len(order))]
        return order[self.rank :: self.world_size][worker::num_workers]

    def __iter__(self):
        info = torch.utils.data.get_worker_info()
        worker, num_workers = (info.id, info.num_workers) if info else (0, 1)
        shards = self.shards_for(worker, num_workers)
        if not shards:
            return
        stream = wds.WebDataset(shards, shardshuffle=False, nodesplitter=None, workersplitter=None, empty_check=False)
        if self.shuffle and self.shuffle_buffer > 1:
            rng = random.Random(f"{self.seed}-{self.epoch}-{self.rank}-{worker}")
            stream = stream.shuffle(self.shuffle_buffer, rng=rng)
        for raw in stream:
            yield decode_sample(raw, self.as_tensors, pictures_only=True)


def collate(samples: list[dict]) -> dict:
    """Batch samples: stack tensors/arrays of equal shape, keep everything else (and mixed
    or missing values, e.g. depth from one run and not another) as lists."""
    batch = {}
    for name in samples[0]:
        values = [s[name] for s in samples]
        first = values[0]
        same = all(type(v) is type(first) and getattr(v, "shape", None) == getattr(first, "shape", 0) for v in values)
        if isinstance(first, torch.Tensor) and same:
            batch[name] = torch.stack(values)
        elif isinstance(first, np.ndarray) and same:
            batch[name] = torch.from_numpy(np.stack(values))
        else:
            batch[name] = values
    return batch
