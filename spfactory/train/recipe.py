"""Train recipes (`spfactory train RECIPE`): YAML validated before any work, like dataset recipes."""

from __future__ import annotations

from pathlib import Path
from typing import Literal

from pydantic import Field, model_validator

from spfactory.core.recipe import Params, read_recipe_yaml, validate_model
from spfactory.data.targets import TargetKind
from spfactory.model.config import ModelConfig
from spfactory.vision.devices import Device


class AffineConfig(Params):
    p: float = Field(0.5, ge=0, le=1, description="probability of a random affine transform")
    degrees: float = Field(10.0, ge=0, le=180, description="rotation drawn from [-degrees, degrees]")
    translate: float = Field(0.1, ge=0, le=1, description="shift drawn from [-translate, translate] x the image size")
    scale: list[float] = Field([0.9, 1.1], min_length=2, max_length=2, description="zoom drawn from [min, max]")

    @model_validator(mode="after")
    def _ordered(self):
        if not 0 < self.scale[0] <= self.scale[1]:
            raise ValueError(f"scale must be [min, max] with 0 < min <= max, got {self.scale}")
        return self


class CropConfig(Params):
    p: float = Field(0.0, ge=0, le=1, description="probability of a random crop, resized back to the full size")
    scale: list[float] = Field(
        [0.4, 1.0], min_length=2, max_length=2, description="the crop's side, a share of the image's, from [min, max]"
    )

    @model_validator(mode="after")
    def _ordered(self):
        if not 0 < self.scale[0] <= self.scale[1] <= 1:
            raise ValueError(f"scale must be [min, max] with 0 < min <= max <= 1, got {self.scale}")
        return self


class BlurConfig(Params):
    p: float = Field(0.2, ge=0, le=1, description="probability of a Gaussian blur")
    sigma: list[float] = Field(
        [0.1, 1.5], min_length=2, max_length=2, description="blur sigma drawn from [min, max], px"
    )


class NoiseConfig(Params):
    p: float = Field(0.2, ge=0, le=1, description="probability of Gaussian pixel noise")
    std: float = Field(0.03, ge=0, le=1, description="noise standard deviation (fraction of 255)")


class JitterConfig(Params):
    p: float = Field(0.8, ge=0, le=1, description="probability of colour jitter")
    brightness: float = Field(0.2, ge=0, le=1, description="brightness factor drawn from 1 +- this")
    contrast: float = Field(0.2, ge=0, le=1, description="contrast factor drawn from 1 +- this")
    saturation: float = Field(0.2, ge=0, le=1, description="saturation factor drawn from 1 +- this")
    hue: float = Field(0.02, ge=0, le=0.5, description="hue shift drawn from +- this (fraction of the colour circle)")


class AugmentConfig(Params):
    crop: CropConfig = CropConfig()
    hflip: float = Field(0.5, ge=0, le=1, description="probability of a horizontal flip")
    affine: AffineConfig = AffineConfig()
    blur: BlurConfig = BlurConfig()
    noise: NoiseConfig = NoiseConfig()
    jitter: JitterConfig = JitterConfig()


class DataConfig(Params):
    path: str | list[str] = Field(
        description="a run's output folder (holding manifest.json), or a list of them (each split from the runs that have it)"
    )
    split: str = Field("train", description="the split to train on")
    val_split: str | None = Field("val", description="the split for the validation loss and IoU (null: none)")
    batch_size: int = Field(16, ge=1, description="samples per step and process (x grad_accum x GPUs per update)")
    workers: int = Field(2, ge=0, description="DataLoader worker processes decoding and augmenting (0: in this one)")
    shuffle_buffer: int = Field(256, ge=1, description="samples held for in-stream shuffling")
    val_batches: int = Field(20, ge=1, description="validation batches per evaluation")
    target: TargetKind | dict[TargetKind, float] = Field(
        "object",
        description="what the model learns to predict: object (the paper's: the hidden object's mask; where it is out "
        "of view, every valid surface in view), placement (every valid surface for the category), geometry (where its "
        "footprint fits), or {kind: weight} to draw one kind per sample",
    )
    category_balance: float = Field(
        0.0,
        ge=0,
        le=1,
        description="see rare categories more often: each training sample comes (n_most / n)^balance times an epoch "
        "on average (n: its category's count in the split, n_most: the most frequent one's); 0: as the data comes, "
        "1: every category equally often, 0.5: halfway on a log scale. The counts come from the shards' JSON at the "
        "start; the copies of a sample enter the shuffle buffer together, so keep data.shuffle_buffer well above the "
        "largest factor",
    )

    @model_validator(mode="after")
    def _some_target(self):
        if isinstance(self.target, dict) and (
            any(w < 0 for w in self.target.values()) or not sum(self.target.values())
        ):
            raise ValueError(f"target weights must be >= 0 and not all 0, got {self.target}")
        return self


class LossConfig(Params):
    dice: float = Field(1.0, ge=0, description="weight of the soft Dice loss (the paper's loss)")
    bce: float = Field(0.0, ge=0, description="weight of binary cross-entropy on the logits")
    receptacles: float = Field(
        0.0,
        ge=0,
        description="weight of the receptacle head's cross-entropy (which receptacle each pixel shows; needs "
        "model.receptacle_head and samples with receptacles.png)",
    )

    @model_validator(mode="after")
    def _some_loss(self):
        if self.dice == 0 and self.bce == 0:
            raise ValueError("at least one of loss.dice and loss.bce must be positive")
        return self


class OptimConfig(Params):
    kind: Literal["sgd", "adamw"] = Field("sgd", description="sgd (the paper: momentum 0.9, wd 5e-4) or adamw")
    lr: float = Field(3e-4, gt=0, description="peak learning rate")
    momentum: float = Field(0.9, ge=0, lt=1, description="sgd momentum")
    weight_decay: float = Field(5e-4, ge=0, description="weight decay")
    schedule: Literal["constant", "cosine"] = Field("constant", description="after warm-up: constant, or cosine to 0")
    warmup_steps: int = Field(0, ge=0, description="linear warm-up steps")
    grad_clip: float | None = Field(None, gt=0, description="clip the gradient norm to this (null: no clipping)")
    backbone_lr_scale: float = Field(
        1.0,
        gt=0,
        description="the pretrained image encoder's own weights (clip, efficientnet_lite when fine-tuned) train at "
        "lr times this; the usual fine-tune keeps them near their pretrained values with 0.1",
    )


class TrainRecipe(Params):
    """A training recipe (docs/train-eval.md: Train recipe reference)."""

    name: str = Field(description="recipe name, recorded in the checkpoints")
    description: str = ""
    seed: int = Field(0, description="model init, data order and augmentations derive from this")
    output: str = Field(description="run folder: checkpoints/, model/, metrics.jsonl, tensorboard/")
    device: Device = Field("auto", description="auto (CUDA when available), cpu or cuda; torchrun: one GPU per rank")
    cpu_threads: int | None = Field(
        None,
        ge=1,
        description="torch threads on a CPU (null: one per core); 1 is far faster when other work shares the cores",
    )
    steps: int = Field(ge=1, description="optimizer updates to train for")
    grad_accum: int = Field(1, ge=1, description="batches whose gradients add up to one update")
    amp: Literal["auto", "off", "bf16", "fp16"] = Field(
        "auto", description="mixed precision: auto (bf16, else fp16, on GPU; off on CPU), off, bf16 or fp16"
    )
    log_every: int = Field(10, ge=1, description="steps between metric lines (metrics.jsonl, TensorBoard)")
    eval_every: int | None = Field(None, ge=1, description="steps between validation passes (null: at the end only)")
    checkpoint_every: int = Field(500, ge=1, description="steps between checkpoints")
    keep_checkpoints: int = Field(3, ge=1, description="the latest checkpoints kept")
    resume: str | None = Field(
        "auto", description="auto: continue from the latest checkpoint in output; a checkpoint folder; null: never"
    )
    init: str | None = Field(
        None,
        description="fine-tune a trained model: start from the weights of this model folder (e.g. "
        "out/train-sim/model; its architecture must be the recipe's model), with a fresh optimizer, schedule "
        "and step count (null: a new model)",
    )
    data: DataConfig
    model: ModelConfig = ModelConfig()
    augment: AugmentConfig = AugmentConfig()
    loss: LossConfig = LossConfig()
    optim: OptimConfig = OptimConfig()

    @model_validator(mode="after")
    def _head_for_its_loss(self):
        if self.loss.receptacles and not self.model.receptacle_head:
            raise ValueError("loss.receptacles trains the receptacle head: set model.receptacle_head: true")
        return self


def load_train_recipe(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> TrainRecipe:
    return validate_model(TrainRecipe, read_recipe_yaml(path, overrides), str(path))
