"""`spfactory train RECIPE`: CLIP-UNet on spfactory shards.

One process (CPU or a GPU) or several with `torchrun --nproc_per_node N -m spfactory train
RECIPE` (DistributedDataParallel; every rank reads its own shards). Training runs for a
number of optimizer updates (`steps`), cycling through the data: every epoch reshuffles,
and all ranks take the same number of steps whatever their share of the shards.

The run folder (`output`):
    recipe.json                      the resolved recipe
    checkpoints/step-0000500/        config.json + model.safetensors + trainer_state.pt
    model/                           the final model (config.json + model.safetensors)
    metrics.jsonl, tensorboard/      loss, learning rate, samples/s, skipped samples, validation
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import shutil
import sys
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import torch
import torch.distributed as dist

from spfactory.core.errors import UserError
from spfactory.data import SPDataset
from spfactory.model import CLIPUNet, save_pretrained
from spfactory.model.checkpoint import load_weights
from spfactory.train.data import (
    TRAIN_UNUSED,
    Samples,
    TrainTransform,
    category_counts,
    category_repeats,
    collate,
)
from spfactory.train.losses import placement_loss, receptacle_loss
from spfactory.train.recipe import TrainRecipe
from spfactory.vision.devices import uses_gpu

STATE = "trainer_state.pt"


class TrainError(UserError, RuntimeError):
    """A training run that cannot start or go on; the message says what to change."""


@dataclass(frozen=True)
class Place:
    """Where this process runs: its rank among `world` processes and its device."""

    rank: int
    world: int
    device: torch.device

    @property
    def main(self) -> bool:
        return self.rank == 0


def place(device: str) -> Place:
    """Join torchrun's process group when there is one (NCCL on GPUs, Gloo on CPUs)."""
    world = int(os.environ.get("WORLD_SIZE", 1))
    use_cuda = uses_gpu(device)
    if device == "cuda" and not torch.cuda.is_available():
        raise TrainError("device cuda was asked for, but torch sees no GPU here; set device: auto or cpu")
    if use_cuda:
        local = int(os.environ.get("LOCAL_RANK", 0))
        torch.cuda.set_device(local)
        target = torch.device("cuda", local)
    else:
        target = torch.device("cpu")
    if world > 1 and not dist.is_initialized():
        dist.init_process_group("nccl" if use_cuda else "gloo")
    rank = dist.get_rank() if dist.is_initialized() else 0
    return Place(rank, dist.get_world_size() if dist.is_initialized() else 1, target)


def amp_dtype(recipe: TrainRecipe, device: torch.device) -> torch.dtype | None:
    if recipe.amp == "off" or (recipe.amp == "auto" and device.type != "cuda"):
        return None
    if recipe.amp == "auto":
        return torch.bfloat16 if torch.cuda.is_bf16_supported() else torch.float16
    if recipe.amp == "fp16" and device.type != "cuda":
        raise TrainError("amp: fp16 needs a GPU (its gradient scaler is CUDA's); on a CPU use bf16 or off")
    return torch.bfloat16 if recipe.amp == "bf16" else torch.float16


def learning_rate(recipe: TrainRecipe, step: int) -> float:
    """Linear warm-up, then constant or cosine to zero at the last step."""
    optim = recipe.optim
    if step < optim.warmup_steps:
        return optim.lr * (step + 1) / optim.warmup_steps
    if optim.schedule == "constant":
        return optim.lr
    progress = (step - optim.warmup_steps) / max(1, recipe.steps - optim.warmup_steps)
    return optim.lr * 0.5 * (1 + math.cos(math.pi * min(1.0, progress)))


def latest_checkpoint(output: Path) -> Path | None:
    found = sorted((output / "checkpoints").glob("step-*/" + STATE))
    return found[-1].parent if found else None


def parameter_groups(model: CLIPUNet, backbone_lr_scale: float) -> list[tuple[list[torch.nn.Parameter], float]]:
    """The trainable parameters in groups, each with the factor on the schedule's lr it trains at: the
    pretrained encoder's own weights (`image_encoder.backbone`, where it has one) at `backbone_lr_scale`,
    everything else at 1."""
    backbone = getattr(model.image_encoder, "backbone", None)
    pretrained = {id(p) for p in backbone.parameters()} if backbone is not None else set()
    trainable = [p for p in model.parameters() if p.requires_grad]
    groups = [
        ([p for p in trainable if id(p) not in pretrained], 1.0),
        ([p for p in trainable if id(p) in pretrained], backbone_lr_scale),
    ]
    return [(params, scale) for params, scale in groups if params]


class Trainer:
    """Builds the model, optimizer and data for a recipe; `update` is one optimizer step."""

    def __init__(self, recipe: TrainRecipe, where: Place | None = None):
        self.recipe = recipe
        self.where = where or place(recipe.device)
        self.output = Path(recipe.output)
        torch.manual_seed(recipe.seed)
        self.model = CLIPUNet(recipe.model).to(self.where.device)
        if recipe.init is not None:  # fine-tuning a trained model; a resumed checkpoint then replaces these weights
            load_weights(self.model, recipe.init)
        self.net: torch.nn.Module = self.model
        if self.where.world > 1:
            ids = [self.where.device.index] if self.where.device.type == "cuda" else None
            self.net = torch.nn.parallel.DistributedDataParallel(self.model, device_ids=ids)
        optim = recipe.optim
        grouped = parameter_groups(self.model, optim.backbone_lr_scale)
        self.lr_scales = [scale for _, scale in grouped]  # kept here: a resumed state replaces the groups
        groups = [{"params": params} for params, _ in grouped]
        if optim.kind == "sgd":
            self.optimizer = torch.optim.SGD(
                groups, lr=optim.lr, momentum=optim.momentum, weight_decay=optim.weight_decay
            )
        else:
            self.optimizer = torch.optim.AdamW(groups, lr=optim.lr, weight_decay=optim.weight_decay)
        self.dtype = amp_dtype(recipe, self.where.device)
        self.scaler = torch.amp.GradScaler("cuda", enabled=self.dtype == torch.float16)
        self.step = 0
        self.epoch = 0
        self.category_factors: dict[str, float] = {}  # data.category_balance's, set when the training data opens

    # --- one update ---------------------------------------------------------------------------

    def update(self, batches: list[dict]) -> dict[str, torch.Tensor]:
        """Forward and backward over `batches` (gradient accumulation), then one optimizer step.
        Each batch weighs by its sample count. Returns the mean loss and its parts, detached."""
        for group, scale in zip(self.optimizer.param_groups, self.lr_scales):
            group["lr"] = learning_rate(self.recipe, self.step) * scale
        device = self.where.device
        total = sum(batch["size"] for batch in batches)
        sums: dict[str, torch.Tensor] = {}
        self.net.train()
        for i, batch in enumerate(batches):
            last = i == len(batches) - 1
            sync = self.net.no_sync() if not last and self.net is not self.model else contextlib.nullcontext()
            images = batch["image"].to(device, non_blocking=True).float().div_(255)
            targets = batch["target"].to(device, non_blocking=True).float()
            weights = self.recipe.loss
            with sync:
                with torch.autocast(device.type, dtype=self.dtype or torch.float32, enabled=self.dtype is not None):
                    out = self.net(images, batch["category"], receptacles=bool(weights.receptacles))
                logits, classes = out if weights.receptacles else (out, None)
                loss, parts = placement_loss(logits, targets, weights.dice, weights.bce)
                if classes is not None:
                    parts["receptacles"] = receptacle_loss(classes, batch["receptacle_classes"].to(device))
                    loss = loss + weights.receptacles * parts["receptacles"]
                    parts["receptacles"] = parts["receptacles"].detach()
                weight = batch["size"] / total
                self.scaler.scale(loss * weight).backward()
            for name, value in {"loss": loss.detach(), **parts}.items():
                sums[name] = sums.get(name, 0) + value * weight
        if self.recipe.optim.grad_clip:
            self.scaler.unscale_(self.optimizer)
            torch.nn.utils.clip_grad_norm_(self.model.parameters(), self.recipe.optim.grad_clip)
        self.scaler.step(self.optimizer)
        self.scaler.update()
        self.optimizer.zero_grad(set_to_none=True)
        self.step += 1
        return sums

    # --- data -----------------------------------------------------------------------------------

    def _dataset(self, split: str, training: bool, rank: int | None = None, world: int | None = None) -> Samples:
        data = self.recipe.data
        paths = data.path if isinstance(data.path, str) else _shard_list(data.path, split)
        try:
            source = SPDataset(
                paths,
                split=split,
                shuffle=training,
                seed=self.recipe.seed,
                shuffle_buffer=data.shuffle_buffer,
                rank=rank,
                world_size=world,
            )
        except FileNotFoundError as error:
            raise TrainError(f"data: {error}") from None
        augment = self.recipe.augment if training else None
        receptacles = bool(self.recipe.loss.receptacles) and training
        transform = TrainTransform(self.recipe.model.input_size, augment, self.recipe.data.target, receptacles)
        drop = tuple(name for name in TRAIN_UNUSED if not (receptacles and name == "receptacles.png"))
        repeats = None
        if training and data.category_balance:
            counts = category_counts(source.shards)
            if not counts:
                raise TrainError(
                    f"data.category_balance: no sample with a category in the {split!r} shards of {data.path}; "
                    "set data.category_balance to 0 or check the shards"
                )
            repeats = self.category_factors = category_repeats(counts, data.category_balance)
            if self.where.main:
                shown = ", ".join(f"{category} x{factor:.2f}" for category, factor in repeats.items())
                print(f"spfactory train: category_balance {data.category_balance}: {shown}", file=sys.stderr)
        return Samples(source, transform, drop=drop, repeats=repeats)

    def _loader(self, dataset: Samples) -> torch.utils.data.DataLoader:
        workers = self.recipe.data.workers
        return torch.utils.data.DataLoader(
            dataset,
            batch_size=self.recipe.data.batch_size,
            num_workers=workers,
            collate_fn=collate,
            pin_memory=self.where.device.type == "cuda",
            prefetch_factor=4 if workers else None,
        )

    def batches(self) -> Iterator[dict]:
        """Training batches forever, one epoch after another (a new shuffle each), empty ones
        (every sample skipped) passed on too so their skips are counted. The data is opened
        here, before the first batch is asked for."""
        dataset = self._dataset(self.recipe.data.split, training=True)
        return self._epochs(dataset, self._loader(dataset))

    def _epochs(self, dataset: Samples, loader: torch.utils.data.DataLoader) -> Iterator[dict]:
        data = self.recipe.data
        while True:
            dataset.set_epoch(self.epoch)
            usable, skipped, examples = 0, 0, []
            for batch in loader:
                usable += batch["size"]
                skipped += len(batch["skipped"])
                examples += batch["skipped"][: 3 - len(examples)]
                yield batch
            if usable == 0 and skipped:
                named = "; ".join(f"{key}: {reason}" for key, reason in examples)
                raise TrainError(
                    f"no usable sample in split {data.split!r} of {data.path} (rank {self.where.rank}): "
                    f"all {skipped} skipped, e.g. {named}"
                )
            if usable == 0:
                raise TrainError(
                    f"rank {self.where.rank} read no samples from split {data.split!r} of {data.path}: it has "
                    "fewer shards than ranks x workers; write smaller shards (shards.max_samples) or use fewer workers"
                )
            self.epoch += 1

    # --- validation -----------------------------------------------------------------------------

    @torch.no_grad()
    def validate(self) -> dict[str, float]:
        """Mean loss and IoU (sigmoid > 0.5) over `val_batches` batches of the validation split."""
        dataset = self._dataset(self.recipe.data.val_split, training=False, rank=0, world=1)
        self.model.eval()
        losses, ious, samples = [], [], 0
        for i, batch in enumerate(self._loader(dataset)):
            if i >= self.recipe.data.val_batches:
                break
            if not batch["size"]:
                continue
            images = batch["image"].to(self.where.device).float().div_(255)
            targets = batch["target"].to(self.where.device).float()
            with torch.autocast(
                self.where.device.type, dtype=self.dtype or torch.float32, enabled=self.dtype is not None
            ):
                logits = self.model(images, batch["category"])
            loss, _ = placement_loss(logits, targets, self.recipe.loss.dice, self.recipe.loss.bce)
            predicted = logits.float() > 0
            inter = (predicted & (targets > 0)).flatten(1).sum(1)
            union = (predicted | (targets > 0)).flatten(1).sum(1)
            losses.append(float(loss) * batch["size"])
            # nothing to find and nothing predicted (an object out of view) is a perfect answer
            ious.extend(torch.where(union > 0, inter / union.clamp(min=1), 1.0).tolist())
            samples += batch["size"]
        self.model.train()
        if not samples:
            return {}
        return {"loss": sum(losses) / samples, "iou": sum(ious) / len(ious), "samples": samples}

    # --- checkpoints ----------------------------------------------------------------------------

    def save_checkpoint(self) -> Path:
        folder = self.output / "checkpoints" / f"step-{self.step:07d}"
        temp = folder.with_name(folder.name + ".tmp")
        shutil.rmtree(temp, ignore_errors=True)
        save_pretrained(self.model, temp, extra={"train": self.provenance()})
        state = {
            "step": self.step,
            "epoch": self.epoch,
            "optimizer": self.optimizer.state_dict(),
            "scaler": self.scaler.state_dict(),
            "torch_rng": torch.get_rng_state(),
        }
        torch.save(state, temp / STATE)
        shutil.rmtree(folder, ignore_errors=True)
        temp.rename(folder)
        for old in sorted((self.output / "checkpoints").glob("step-*[0-9]"))[: -self.recipe.keep_checkpoints]:
            shutil.rmtree(old, ignore_errors=True)
        return folder

    def resume(self, folder: Path) -> None:
        """Continue from a checkpoint: weights, optimizer, step. The data restarts at the next
        epoch (a fresh shuffle), so the sample order differs from an uninterrupted run."""
        load_weights(self.model, folder)
        try:
            state = torch.load(folder / STATE, map_location=self.where.device, weights_only=True)
        except FileNotFoundError:
            raise TrainError(f"resume: {folder} holds no {STATE}: it is a model, not a training checkpoint") from None
        except Exception as error:  # weights_only refuses anything but tensors and plain containers
            raise TrainError(f"resume: {folder / STATE} cannot be loaded safely ({error})") from None
        self.optimizer.load_state_dict(state["optimizer"])
        self.scaler.load_state_dict(state["scaler"])
        torch.set_rng_state(state["torch_rng"].cpu())
        self.step, self.epoch = int(state["step"]), int(state["epoch"]) + 1

    def provenance(self) -> dict:
        return {
            "recipe": self.recipe.name,
            "step": self.step,
            "steps": self.recipe.steps,
            "data": self.recipe.data.path,
            "split": self.recipe.data.split,
            "seed": self.recipe.seed,
            "init": self.recipe.init,
            **({"category_repeats": self.category_factors} if self.category_factors else {}),
        }


def _shard_list(paths: list[str], split: str) -> list[str]:
    """The split's shards of every run in `paths` that has that split (a train-only render,
    val_scenes 0, joins runs that hold the val split); TrainError when none has it."""
    from spfactory.data import shard_paths

    try:
        shards = [shard for path in paths for shard in shard_paths(path, split, missing_ok=True)]
    except FileNotFoundError as error:
        raise TrainError(f"data: {error}") from None
    if not shards:
        raise TrainError(f"data: none of {', '.join(paths)} has shards for split {split!r}")
    return shards


class Log:
    """metrics.jsonl and TensorBoard, written by rank 0."""

    def __init__(self, output: Path, enabled: bool):
        self.enabled = enabled
        if not enabled:
            return
        from torch.utils.tensorboard import SummaryWriter

        self.lines = open(output / "metrics.jsonl", "a")  # noqa: SIM115 (open for the whole run)
        self.board = SummaryWriter(str(output / "tensorboard"))

    def write(self, step: int, split: str, values: dict[str, float]) -> None:
        """One line {"step", "split": train|val, values...}; TensorBoard tags <split>/<name>."""
        if not self.enabled or not values:
            return
        self.lines.write(json.dumps({"step": step, "split": split, **values}) + "\n")
        self.lines.flush()
        for name, value in values.items():
            self.board.add_scalar(f"{split}/{name}", value, step)

    def close(self) -> None:
        if self.enabled:
            self.lines.close()
            self.board.close()


def _starting_point(recipe: TrainRecipe, output: Path) -> Path | None:
    """The checkpoint to resume from, or None for a fresh start."""
    if recipe.resume not in (None, "auto"):
        folder = Path(recipe.resume)
        if not (folder / STATE).is_file():
            raise TrainError(f"resume: {folder} is not a training checkpoint (no {STATE} in it)")
        return folder
    latest = latest_checkpoint(output)
    if latest is not None and recipe.resume is None:
        raise TrainError(
            f"{output} already holds checkpoints ({latest.name}); set resume: auto to continue, "
            "or train into another output (or pass --overwrite to start again)"
        )
    return latest


def train(recipe: TrainRecipe, progress: bool = True, overwrite: bool = False) -> dict:
    """Run a train recipe to the end (resuming when there is a checkpoint); returns a summary (of the run
    that trained it, with `already_trained`, when it had been trained to the end before)."""
    output = Path(recipe.output)
    where = place(recipe.device)
    if where.device.type == "cpu" and recipe.cpu_threads:
        torch.set_num_threads(recipe.cpu_threads)
    if overwrite and where.main and output.exists():
        shutil.rmtree(output)
    _barrier(where)
    start = _starting_point(recipe, output)
    output.mkdir(parents=True, exist_ok=True)
    trainer = Trainer(recipe, where)
    if start is not None:
        trainer.resume(start)
    finished = output / "summary.json"
    if trainer.step >= recipe.steps and finished.is_file():  # nothing left to do: that run's summary stands
        return {**json.loads(finished.read_text()), "rank": where.rank, "already_trained": True}
    if where.main:
        (output / "recipe.json").write_text(json.dumps(recipe.model_dump(mode="json"), indent=1) + "\n")
    log = Log(output, where.main)
    summary = {"rank": where.rank, "resumed_from": str(start) if start else None, "start_step": trainer.step}
    try:
        summary |= _loop(trainer, log, progress and where.main)
    finally:
        log.close()
    if where.main:
        save_pretrained(trainer.model, output / "model", extra={"train": trainer.provenance()})
        (output / "summary.json").write_text(json.dumps(summary, indent=1) + "\n")
    _barrier(where)
    return summary


def _loop(trainer: Trainer, log: Log, progress: bool) -> dict:
    recipe, where = trainer.recipe, trainer.where
    batches = trainer.batches() if trainer.step < recipe.steps else iter(())
    bar = _progress(recipe.steps, trainer.step) if progress else None
    window = _window()
    losses: dict[str, torch.Tensor] = {}
    totals = {"samples": 0, "skipped": 0}
    first_loss = last_loss = None
    reasons_shown = 0
    started = time.perf_counter()
    while trainer.step < recipe.steps:
        group = []
        while len(group) < recipe.grad_accum:
            waited = time.perf_counter()
            batch = next(batches)
            window["wait"] += time.perf_counter() - waited
            window["skipped"] += len(batch["skipped"])
            for key, reason in batch["skipped"][: max(0, 5 - reasons_shown)]:
                print(f"spfactory train: skipped {key}: {reason}", file=sys.stderr)
                reasons_shown += 1
            if batch["size"]:
                group.append(batch)
                window["samples"] += batch["size"]
        parts = trainer.update(group)
        window["updates"] += 1
        for name, value in parts.items():
            losses[name] = losses.get(name, 0) + value
        step = trainer.step
        if step % recipe.log_every == 0 or step == recipe.steps:
            counts = _all_sum(where, [window["samples"], window["skipped"]])
            seconds = time.perf_counter() - window["start"]
            values = {name: float(total) / window["updates"] for name, total in losses.items()}
            values |= {
                "lr": trainer.optimizer.param_groups[0]["lr"],
                "samples_per_s": counts[0] / seconds,
                "data_wait": window["wait"] / seconds,
                "skipped": counts[1],
                "epoch": trainer.epoch,
            }
            log.write(step, "train", values)
            totals["samples"] += counts[0]
            totals["skipped"] += counts[1]
            first_loss = values["loss"] if first_loss is None else first_loss
            last_loss = values["loss"]
            if bar is not None:
                bar.set_postfix(loss=f"{values['loss']:.3f}", samples_s=f"{values['samples_per_s']:.0f}")
            losses = {}
            window = _window()
        if recipe.data.val_split and ((recipe.eval_every and step % recipe.eval_every == 0) or step == recipe.steps):
            if where.main:
                log.write(step, "val", trainer.validate())
            _barrier(where)
        if step % recipe.checkpoint_every == 0 or step == recipe.steps:
            if where.main:
                trainer.save_checkpoint()
            _barrier(where)
        if bar is not None:
            bar.update(1)
    if bar is not None:
        bar.close()
    return {
        "steps": trainer.step,
        "first_loss": first_loss,
        "last_loss": last_loss,
        "samples": totals["samples"],
        "skipped": totals["skipped"],
        "seconds": round(time.perf_counter() - started, 1),
    }


def _window() -> dict:
    """What one logging window counts."""
    return {"updates": 0, "samples": 0, "skipped": 0, "wait": 0.0, "start": time.perf_counter()}


def _progress(total: int, initial: int):
    from tqdm import tqdm

    return tqdm(total=total, initial=initial, desc="train", unit="step", dynamic_ncols=True)


def _barrier(where: Place) -> None:
    if where.world > 1:
        dist.barrier()


def _all_sum(where: Place, values: list[float]) -> list[float]:
    if where.world == 1:
        return values
    tensor = torch.tensor(values, dtype=torch.float64, device=where.device)
    dist.all_reduce(tensor)
    return tensor.tolist()
