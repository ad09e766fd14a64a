"""Training benchmarks, each a ratio measured side by side in this script:

1. the data path against the model: samples/s the trainer's loader delivers (shards -> decode ->
   resize -> augment -> batches, its DataLoader workers) over samples/s one training step consumes
   (goal >= 2: the loader is not the bottleneck);
2. the trainer's step (`Trainer.update`) against a bare PyTorch loop (forward, soft Dice, backward,
   AdamW step) on the same model and the same batches (goal >= 0.9 of the bare loop's speed);
3. `data.category_balance`'s start-up count (`category_counts`: each sample's JSON, the pictures
   skipped) against one bare webdataset pass over the same shards reading every file (goal: the
   count costs less than that one pass; a run reads its data many times).

Data: synthetic 160x160 pictures (the `synthetic` source), resized to the 120x160 of
recipes/train-sim.yaml, whose model (frozen EfficientNet-Lite0, MiniLM text) and batch size this uses.
Timed rounds alternate between the two sides of a ratio and the medians are compared, so a
neighbour's load on a shared machine hits both sides alike."""

from __future__ import annotations

import statistics
import sys
import tempfile
import time
from itertools import cycle
from pathlib import Path

import torch
import webdataset as wds

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from spfactory.core.recipe import validate_recipe  # noqa: E402
from spfactory.core.run import run_recipe  # noqa: E402
from spfactory.data import shard_paths  # noqa: E402
from spfactory.train.data import category_counts  # noqa: E402
from spfactory.train.losses import soft_dice  # noqa: E402
from spfactory.train.recipe import load_train_recipe  # noqa: E402
from spfactory.train.trainer import Trainer  # noqa: E402


def synthetic_data(output: Path, samples: int) -> Path:
    recipe = {
        "name": "bench-train-data",
        "output": str(output),
        "categories": ["vase", "book", "laptop", "cushion"],
        "shards": {"max_samples": 100},
        "source": {"kind": "synthetic", "samples": samples, "samples_per_task": 100, "val_fraction": 0.0},
        "stages": [{"stage": "draw_tabletop", "size": 160}],
    }
    run_recipe(validate_recipe(recipe), progress=False)
    return output


def loader_rate(trainer: Trainer, batches: int) -> float:
    """Samples/s out of the trainer's DataLoader (after the workers' first batch)."""
    stream = trainer.batches()
    next(stream)
    start, count = time.perf_counter(), 0
    for _ in range(batches):
        count += next(stream)["size"]
    return count / (time.perf_counter() - start)


def bare_step(model: torch.nn.Module, optimizer: torch.optim.Optimizer, batch: dict) -> None:
    images = batch["image"].float().div_(255)
    loss = soft_dice(model(images, batch["category"]), batch["target"].float())
    loss.backward()
    optimizer.step()
    optimizer.zero_grad(set_to_none=True)


def step_times(trainer: Trainer, batches: list[dict], rounds: int, steps: int) -> tuple[float, float]:
    """Median seconds per step: the trainer's `update` and the bare loop, alternating rounds."""
    recipe = trainer.recipe
    trainable = [p for p in trainer.model.parameters() if p.requires_grad]
    bare_optimizer = torch.optim.AdamW(trainable, lr=recipe.optim.lr, weight_decay=recipe.optim.weight_decay)
    ours, bare = [], []
    feed = cycle(batches)
    for _ in range(2):  # warm-up: allocator, text cache, optimizer state
        trainer.update([next(feed)])
        bare_step(trainer.model, bare_optimizer, next(feed))
    for _ in range(rounds):
        start = time.perf_counter()
        for _ in range(steps):
            trainer.update([next(feed)])
        ours.append((time.perf_counter() - start) / steps)
        trainer.model.train()
        start = time.perf_counter()
        for _ in range(steps):
            bare_step(trainer.model, bare_optimizer, next(feed))
        bare.append((time.perf_counter() - start) / steps)
    return statistics.median(ours), statistics.median(bare)


def count_times(shards: list[str], rounds: int) -> tuple[float, float]:
    """Median seconds: `category_counts` over the shards, and a bare webdataset pass reading them."""
    counted, read = [], []
    for _ in range(rounds):
        start = time.perf_counter()
        category_counts(shards)
        counted.append(time.perf_counter() - start)
        start = time.perf_counter()
        for _ in wds.WebDataset(shards, shardshuffle=False, empty_check=False):
            pass
        read.append(time.perf_counter() - start)
    return statistics.median(counted), statistics.median(read)


def run(samples: int = 600, rounds: int = 5, steps: int = 6) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        data = synthetic_data(Path(tmp) / "data", samples)
        recipe = load_train_recipe(
            ROOT / "recipes" / "train-sim.yaml",
            [f"data.path={data}", f"output={Path(tmp) / 'run'}", "data.val_split=null", "device=cpu"],
        )
        torch.set_num_threads(recipe.cpu_threads or torch.get_num_threads())
        trainer = Trainer(recipe)
        loader = loader_rate(trainer, batches=20)
        stream = trainer.batches()
        batches = [next(stream) for _ in range(4)]
        ours, bare = step_times(trainer, batches, rounds, steps)
        counted, read = count_times(shard_paths(data, "train"), rounds)
    batch = recipe.data.batch_size
    consumed = batch / ours
    return {
        "batch_size": batch,
        "input_size": recipe.model.input_size,
        "loader_workers": recipe.data.workers,
        "torch_threads": torch.get_num_threads(),
        "loader_samples_per_s": round(loader, 1),
        "model_samples_per_s": round(consumed, 1),
        "loader_over_model": round(loader / consumed, 2),
        "step_seconds": {"trainer": round(ours, 4), "bare_pytorch": round(bare, 4)},
        "trainer_vs_bare": round(bare / ours, 3),
        "category_count_seconds": {"category_counts": round(counted, 4), "webdataset_pass": round(read, 4)},
        "category_count_over_one_pass": round(counted / read, 3),
    }


if __name__ == "__main__":
    import json

    print(json.dumps(run(), indent=1))
