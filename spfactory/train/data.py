"""The data path of training and evaluation: shards -> decoded samples, bad ones skipped and counted.

`Samples` reads the shards `spfactory.data.SPDataset` assigns to this rank and DataLoader
worker (the same seeded shard order and split) and decodes each sample with
`spfactory.data.decode_sample`; a sample that does not decode (a missing file or JSON key, a
corrupt image, no object) becomes a `Skipped(key, reason)` instead of ending the stream, so a
few damaged samples never stop a run and every one is counted."""

from __future__ import annotations

import json
import random
import tarfile
import zlib
from collections import Counter
from collections.abc import Callable, Iterable, Iterator
from typing import NamedTuple

import cv2
import numpy as np
import torch
import webdataset as wds

from spfactory.data import SPDataset, decode_sample
from spfactory.data.decode import category_of
from spfactory.data.targets import TARGET_KINDS, UNLABELLED, receptacle_classes, target_of
from spfactory.train.augment import augment, resize_mask
from spfactory.train.recipe import AugmentConfig

# files a training step never reads: not decoded (receptacles.png is read when the receptacle head is trained)
TRAIN_UNUSED = ("orig.jpg", "depth.png", "receptacles.png", "surface.png", "reachable.png")


class Skipped(NamedTuple):
    key: str
    reason: str


def _reason(error: Exception) -> str:
    if isinstance(error, KeyError):
        return f"missing {error.args[0]!r}"
    return f"{type(error).__name__}: {error}"


def decode_or_skip(raw: dict, drop: tuple[str, ...] = ()) -> dict | Skipped:
    """`decode_sample(raw)`, or why not. A sample without an object has no category to ask about:
    skipped. One whose object is out of view (an empty target, e.g. a frontier view) is kept: it
    teaches that there is no place in this picture."""
    key = str(raw.get("__key__", "?"))
    try:
        sample = decode_sample({k: v for k, v in raw.items() if k not in drop})
    except (KeyError, ValueError, TypeError, IndexError, json.JSONDecodeError, cv2.error) as error:
        return Skipped(key, _reason(error))
    if sample["category"] is None:
        return Skipped(key, "no object (nothing to place)")
    return sample


COUNTED_SAMPLES = 20_000  # category_counts stops at the end of the shard that passes this: seconds, at any scale


def category_counts(shards: list[str], limit: int = COUNTED_SAMPLES) -> Counter:
    """Samples per category in `shards`, from their JSON files only (tarfile seeks past the
    pictures). At the end of the shard that takes it past `limit` samples it stops: the shards are
    read in a seeded random order, so a large run gives an estimate from shards of all its parts
    (and every rank of a distributed run the same one). A shard that cannot be read counts as far
    as it reads (training reports it when it gets there)."""
    counts: Counter = Counter()
    for shard in random.Random(0).sample(shards, len(shards)):
        try:
            with tarfile.open(shard) as tar:
                for member in tar:
                    if member.isfile() and wds.tariterators.base_plus_ext(member.name)[1] == "json":
                        counts[_category_in(tar.extractfile(member).read())] += 1
        except (OSError, EOFError, zlib.error, tarfile.TarError):
            continue
        if counts.total() >= limit:
            break
    counts.pop(None, None)  # samples without an object are skipped in training anyway
    return counts


def _category_in(data: bytes) -> str | None:
    """The category of a sample's JSON; None for none or a broken JSON."""
    try:
        return category_of(json.loads(data))
    except (ValueError, KeyError, TypeError, AttributeError):  # a broken JSON: skipped in training too
        return None


def category_repeats(counts: Counter, balance: float) -> dict[str, float]:
    """How often each category's samples are seen in an epoch: (n_most / n)^balance, where n_most
    is the count of the most frequent category. 1: every category equally often; 0.5: halfway on
    a log scale; 0: as the data comes, so no factors at all ({})."""
    if not counts or balance == 0:
        return {}
    most = max(counts.values())
    return {category: (most / n) ** balance for category, n in sorted(counts.items())}


def repeat_by_category(repeats: dict[str, float], rng: random.Random) -> Callable[[Iterable[dict]], Iterator[dict]]:
    """A webdataset stage: each raw sample, `repeats[category]` times on average (the whole part,
    and once more with the chance of the fraction). A category the count did not meet (it read
    part of a large run) is rare: the largest factor. A sample without a category, or whose JSON
    does not parse, once (`decode_or_skip` reports it); one that parses but then fails to decode
    (a corrupt picture) is skipped, and counted, once per copy."""
    rarest = max(repeats.values(), default=1.0)

    def stage(stream: Iterable[dict]) -> Iterator[dict]:
        for raw in stream:
            category = _category_in(raw.get("json", b""))
            factor = 1.0 if category is None else repeats.get(category, rarest)
            for _ in range(int(factor) + (rng.random() < factor % 1)):
                yield raw

    return stage


class Samples(torch.utils.data.IterableDataset):
    """Decoded samples (or `Skipped`) of a run's split, mapped through `transform(sample, rng)`.

    `rng` is a numpy generator seeded by (seed, epoch, rank, worker): augmentations repeat
    exactly for the same seed and epoch. With `repeats` ({category: factor},
    `category_repeats`), samples of rare categories come more than once an epoch, each copy
    augmented afresh; the copies are repeated before the shuffle buffer, so they spread out
    within it (a buffer many times the largest factor keeps them apart)."""

    def __init__(
        self,
        source: SPDataset,
        transform: Callable[[dict, np.random.Generator], dict] | None = None,
        drop: tuple[str, ...] = (),
        repeats: dict[str, float] | None = None,
    ):
        super().__init__()
        self.source, self.transform, self.drop, self.repeats = source, transform, drop, repeats or {}

    def set_epoch(self, epoch: int) -> None:
        self.source.set_epoch(epoch)

    def __iter__(self) -> Iterator[dict | Skipped]:
        info = torch.utils.data.get_worker_info()
        worker, workers = (info.id, info.num_workers) if info else (0, 1)
        source = self.source
        shards = source.shards_for(worker, workers)
        if not shards:
            return
        stream = wds.WebDataset(
            shards,
            shardshuffle=False,
            nodesplitter=None,
            workersplitter=None,
            empty_check=False,
            handler=wds.warn_and_continue,  # a damaged tar: warn, go on with the next
        )
        seed = f"{source.seed}-{source.epoch}-{source.rank}-{worker}"
        if self.repeats:
            stream = stream.compose(repeat_by_category(self.repeats, random.Random(f"repeat-{seed}")))
        if source.shuffle and source.shuffle_buffer > 1:
            stream = stream.shuffle(source.shuffle_buffer, rng=random.Random(seed))
        rng = np.random.default_rng([source.seed, source.epoch, source.rank, worker])
        for raw in stream:
            sample = decode_or_skip(raw, self.drop)
            if isinstance(sample, Skipped) or self.transform is None:
                yield sample
                continue
            try:
                yield self.transform(sample, rng)
            except (ValueError, cv2.error) as error:
                yield Skipped(sample["key"], _reason(error))


def resize(image: np.ndarray, masks: list[np.ndarray], size: list[int] | None) -> tuple[np.ndarray, list[np.ndarray]]:
    """To [height, width]: the image with area/linear interpolation, masks nearest-neighbour."""
    if size is None or tuple(image.shape[:2]) == tuple(size):
        return image, masks
    height, width = size
    shrink = height < image.shape[0]
    image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA if shrink else cv2.INTER_LINEAR)
    return image, [resize_mask(m, (width, height)) for m in masks]


class TrainTransform:
    """Pick the target, resize to the model's input size, augment; uint8 tensors (cheap to send
    from workers). `target` is a target kind or {kind: weight}: each sample draws one kind. With
    `receptacles`, the receptacle class map travels along (`receptacle_classes`)."""

    def __init__(
        self,
        size: list[int] | None,
        config: AugmentConfig | None,
        target: str | dict[str, float] = "object",
        receptacles: bool = False,
    ):
        self.size, self.config, self.receptacles = size, config, receptacles
        weights = {target: 1.0} if isinstance(target, str) else {k: float(w) for k, w in target.items() if w > 0}
        self.kinds = [k for k in TARGET_KINDS if k in weights]
        self.chances = np.array([weights[k] for k in self.kinds]) / sum(weights.values())

    def __call__(self, sample: dict, rng: np.random.Generator) -> dict:
        kind = self.kinds[0] if len(self.kinds) == 1 else self.kinds[rng.choice(len(self.kinds), p=self.chances)]
        masks = [target_of(sample, kind)] + ([receptacle_classes(sample)] if self.receptacles else [])
        image, masks = resize(sample["image"], masks, self.size)
        if self.config is not None:
            # pixels the crop or warp leaves without a source: unlabelled, not "no receptacle"
            labels = [*masks[:1], *(m.astype(np.int16) - UNLABELLED for m in masks[1:])]
            image, labels = augment(image, labels, self.config, rng)
            masks = [*labels[:1], *((m + UNLABELLED).astype(np.uint8) for m in labels[1:])]
        out = {
            "key": sample["key"],
            "image": torch.from_numpy(np.ascontiguousarray(image)).permute(2, 0, 1),
            "target": torch.from_numpy(np.ascontiguousarray(masks[0]).astype(np.uint8))[None],
            "category": sample["category"],
        }
        if self.receptacles:
            out["receptacle_classes"] = torch.from_numpy(np.ascontiguousarray(masks[1]))[None]
        return out


def collate(items: list[dict | Skipped]) -> dict:
    """Stack the good samples; the skipped ones travel as (key, reason) so the trainer counts them."""
    good = [item for item in items if not isinstance(item, Skipped)]
    batch = {"skipped": [tuple(item) for item in items if isinstance(item, Skipped)], "size": len(good)}
    if not good:
        return batch
    shapes = {tuple(item["image"].shape) for item in good}
    if len(shapes) > 1:
        raise ValueError(
            f"samples of different sizes in one batch ({sorted(shapes)}): set model.input_size to [height, width]"
        )
    batch["image"] = torch.stack([item["image"] for item in good])
    batch["target"] = torch.stack([item["target"] for item in good])
    batch["category"] = [item["category"] for item in good]
    if "receptacle_classes" in good[0]:
        batch["receptacle_classes"] = torch.stack([item["receptacle_classes"] for item in good])
    batch["key"] = [item["key"] for item in good]
    return batch
