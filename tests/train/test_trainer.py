"""The trainer on small real data: the loss falls, checkpoints resume, bad samples are counted."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest
import torch

from spfactory.core.recipe import RecipeError, validate_model
from spfactory.model import ModelError
from spfactory.model.checkpoint import from_pretrained
from spfactory.train import Trainer, TrainError, train
from spfactory.train.recipe import TrainRecipe, load_train_recipe
from tests.eval.handmade import write_run
from tests.train.test_train_data import bad_samples, books_and_vases, good

ROOT = Path(__file__).resolve().parents[2]
TINY_MODEL = {
    "input_size": [32, 32],
    "image_encoder": {"kind": "small", "channels": [8, 16, 16, 16]},
    "text_encoder": {"kind": "learned", "categories": ["vase", "book", "laptop"], "dim": 8},
    "decoder": [16, 16, 8, 8],
    "head": [8],
}


def recipe(output: Path, shards: Path, **changes) -> TrainRecipe:
    raw = {
        "name": "train-test",
        "output": str(output),
        "device": "cpu",
        "cpu_threads": 1,  # robust on shared cores (see docs/benchmarks.md: two threads crawl when others are busy)
        "steps": 40,
        "log_every": 5,
        "checkpoint_every": 20,
        "data": {"path": str(shards), "batch_size": 8, "workers": 0, "val_batches": 2},
        "model": TINY_MODEL,
        "optim": {"kind": "adamw", "lr": 0.01, "weight_decay": 0.0},
        "augment": {"affine": {"p": 0.0}},
    }
    for key, value in changes.items():
        raw[key] = {**raw[key], **value} if isinstance(value, dict) and key in raw else value
    return validate_model(TrainRecipe, raw, "test")


def lines(output: Path, split: str = "train") -> list[dict]:
    return [json.loads(line) for line in (output / "metrics.jsonl").read_text().splitlines() if f'"{split}"' in line]


def test_the_loss_falls_and_the_run_folder_is_complete(synthetic_run, tmp_path):
    out = tmp_path / "run"
    summary = train(recipe(out, synthetic_run, data={"workers": 2}), progress=False)
    losses = [line["loss"] for line in lines(out)]
    assert len(losses) == 8 and summary["steps"] == 40
    assert sum(losses[-2:]) < 0.92 * sum(losses[:2])
    # epochs end in part-filled batches (one per loader worker): at most 8 samples per update
    assert summary["skipped"] == 0 and 40 * 4 < summary["samples"] <= 40 * 8
    assert [line["step"] for line in lines(out, "val")] == [40]
    assert sorted(p.name for p in (out / "checkpoints").iterdir()) == ["step-0000020", "step-0000040"]
    assert list((out / "tensorboard").glob("events.out.tfevents.*"))
    model = from_pretrained(out / "model")
    assert model.config.input_size == [32, 32]
    assert json.loads((out / "model" / "config.json").read_text())["train"]["step"] == 40


def test_resume_continues_from_the_latest_checkpoint(synthetic_run, tmp_path):
    out = tmp_path / "run"
    first = recipe(out, synthetic_run, steps=6, checkpoint_every=3, keep_checkpoints=1)
    train(first, progress=False)
    assert [p.name for p in (out / "checkpoints").iterdir()] == ["step-0000006"]
    saved = from_pretrained(out / "checkpoints" / "step-0000006").state_dict()
    longer = recipe(out, synthetic_run, steps=9, checkpoint_every=3)
    resumed = Trainer(longer)
    resumed.resume(out / "checkpoints" / "step-0000006")
    assert resumed.step == 6 and resumed.epoch >= 1
    assert all(torch.equal(saved[k], v) for k, v in resumed.model.state_dict().items() if k in saved)
    assert resumed.optimizer.state_dict()["state"]  # AdamW moments came back too
    summary = train(longer, progress=False)
    assert summary["start_step"] == 6 and summary["steps"] == 9
    assert [line["step"] for line in lines(out)] == [5, 6, 9]
    written = {name: (out / name).stat().st_mtime_ns for name in ("summary.json", "model/config.json")}
    again = train(longer, progress=False)  # finished: nothing to do, and nothing rewritten
    assert again == {**summary, "already_trained": True}  # the run that did the training
    assert {name: (out / name).stat().st_mtime_ns for name in written} == written


def test_a_changed_model_or_no_resume_is_refused(synthetic_run, tmp_path):
    out = tmp_path / "run"
    train(recipe(out, synthetic_run, steps=2, checkpoint_every=2), progress=False)
    wider = recipe(out, synthetic_run, steps=4, model={"decoder": [32, 16, 8, 8]})
    with pytest.raises(ModelError, match=r"decoder: \[16, 16, 8, 8\] in the checkpoint, \[32, 16, 8, 8\] asked"):
        train(wider, progress=False)
    with pytest.raises(TrainError, match="already holds checkpoints"):
        train(recipe(out, synthetic_run, steps=4, resume=None), progress=False)
    assert train(recipe(out, synthetic_run, steps=2, resume=None), progress=False, overwrite=True)["start_step"] == 0


def test_bad_samples_are_counted_and_gradient_accumulation_runs(tmp_path):
    run = write_run(tmp_path / "data", [good(i) for i in range(12)] + bad_samples() + [good(20, "val")])
    out = tmp_path / "run"
    model = {**TINY_MODEL, "text_encoder": {"kind": "learned", "categories": ["vase"], "dim": 4}}
    summary = train(
        recipe(
            out,
            run,
            steps=4,
            grad_accum=2,
            log_every=1,
            checkpoint_every=4,
            model=model,
            data={"batch_size": 4, "shuffle_buffer": 1},  # shard order: batches are g0-3, g4-7, g8-11, 4 bad, 1 bad
        ),
        progress=False,
    )
    # 4 updates x 2 batches of 4 good samples; the 5 bad ones were read (and skipped) in epochs 1 and 2
    assert summary["samples"] == 32 and summary["skipped"] == 10
    assert [line["step"] for line in lines(out)] == [1, 2, 3, 4]
    assert sum(line["skipped"] for line in lines(out)) == 10
    assert lines(out, "val")[0]["samples"] == 1


def test_category_balance_is_counted_from_the_training_split_and_kept_with_the_model(tmp_path, capsys):
    run = write_run(tmp_path / "data", [*books_and_vases(2, 8), good(0, "val")])
    out = tmp_path / "run"
    summary = train(recipe(out, run, steps=4, log_every=1, data={"category_balance": 1.0}), progress=False)
    assert "category_balance 1.0: book x4.00, vase x1.00" in capsys.readouterr().err
    # an epoch is 8 vases + 4 x 2 books = 16 samples: two batches of 8 (without the balance: 8, then 2)
    assert summary["samples"] == 4 * 8 and [line["epoch"] for line in lines(out)] == [0, 0, 1, 1]
    assert json.loads((out / "model" / "config.json").read_text())["train"]["category_repeats"] == {
        "book": 4.0,
        "vase": 1.0,
    }


def test_category_balance_without_categories_is_a_clear_error(tmp_path):
    run = write_run(tmp_path / "data", [*bad_samples()[3:], good(0, "val")])  # no 'objects' key, no object
    with pytest.raises(TrainError, match="data.category_balance: no sample with a category in the 'train' shards"):
        train(recipe(tmp_path / "run", run, steps=2, data={"category_balance": 0.5}), progress=False)


def test_mixed_precision_runs_the_same_step(synthetic_run, tmp_path):
    # bf16 autocast on the CPU here; on a GPU `auto` picks bf16 (or fp16 with a gradient scaler)
    summary = train(recipe(tmp_path / "bf16", synthetic_run, steps=2, amp="bf16", log_every=1), progress=False)
    assert summary["steps"] == 2 and all(line["loss"] > 0 for line in lines(tmp_path / "bf16"))
    with pytest.raises(TrainError, match="fp16 needs a GPU"):
        train(recipe(tmp_path / "fp16", synthetic_run, steps=2, amp="fp16"), progress=False)


def test_no_usable_data_is_a_clear_error(tmp_path):
    run = write_run(tmp_path / "data", [*bad_samples(), good(0, "val")])
    with pytest.raises(TrainError, match=r"no usable sample in split 'train' .* all 5 skipped, e.g. \S+: "):
        train(recipe(tmp_path / "run", run, steps=2), progress=False)
    with pytest.raises(TrainError, match="has no manifest.json"):
        train(recipe(tmp_path / "run2", tmp_path / "nothing", steps=2), progress=False)


def test_a_train_only_run_joins_a_list_of_runs(tmp_path):
    """data.path as a list: each split's shards come from the runs that have it (a render with
    val_scenes 0 adds training data); a split that no run has is a clear error."""
    with_val = write_run(tmp_path / "a", [good(0), good(1), good(2, "val"), good(3, "val")])
    train_only = write_run(tmp_path / "b", [good(4), good(5), good(6)])
    out = tmp_path / "run"
    paths = [str(with_val), str(train_only)]
    summary = train(recipe(out, with_val, steps=2, log_every=1, data={"path": paths, "batch_size": 5}), progress=False)
    assert summary["samples"] == 10  # 5 train samples of the two runs per step
    assert [line["samples"] for line in lines(out, "val")] == [2]  # val: the first run's 2 samples
    with pytest.raises(TrainError, match=rf"none of {train_only} has shards for split 'val'"):
        train(recipe(tmp_path / "run2", train_only, steps=2, data={"path": [str(train_only)]}), progress=False)


def test_recipe_errors_name_the_key(tmp_path):
    path = tmp_path / "r.yaml"
    path.write_text("name: x\noutput: o\nsteps: 0\ndata: {path: d, batch_size: many}\noptim: {kind: lbfgs}\n")
    with pytest.raises(RecipeError) as error:
        load_train_recipe(path)
    message = str(error.value)
    assert "3 problems" in message and "steps:" in message and "data.batch_size:" in message
    assert "optim.kind:" in message
    assert load_train_recipe(ROOT / "recipes" / "train-sim-demo.yaml", ["steps=7"]).steps == 7


@pytest.mark.slow
def test_torchrun_two_ranks_on_cpu(synthetic_run, tmp_path):
    out = tmp_path / "ddp"
    raw = recipe(out, synthetic_run, steps=4, log_every=2, checkpoint_every=4).model_dump(mode="json")
    raw["data"]["val_split"] = None
    path = tmp_path / "ddp.yaml"
    path.write_text(json.dumps(raw))
    env = {**os.environ, "OMP_NUM_THREADS": "1"}
    command = [sys.executable, "-m", "torch.distributed.run", "--nproc_per_node", "2", "-m", "spfactory"]
    result = subprocess.run([*command, "train", str(path)], capture_output=True, text=True, env=env, timeout=240)
    assert result.returncode == 0, result.stderr[-2000:]
    assert "trained steps 0-4" in result.stdout  # rank 0 reports once
    assert result.stdout.count("trained steps") == 1
    assert [line["step"] for line in lines(out)] == [2, 4]
    summary = json.loads((out / "summary.json").read_text())
    # summed across ranks: more than one rank's 4 updates x 8 could hold (epochs end in part-filled batches)
    assert 4 * 8 < summary["samples"] <= 4 * 8 * 2


def test_the_receptacle_head_learns_what_the_pixels_show(tmp_path):
    import numpy as np

    from tests.eval.handmade import Hand

    samples = []
    for i in range(16):  # a table (id 1) on the left or the right, the floor (id 2) below
        ids = np.zeros((32, 32), np.uint16)
        ids[24:] = 2
        ids[8:20, (0, 16)[i % 2] : (16, 32)[i % 2]] = 1
        image = np.where((ids == 1)[..., None], 200, np.where((ids == 2)[..., None], 60, 120)).astype(np.uint8)
        samples.append(
            Hand(
                f"t{i:02d}",
                "vase",
                ids == 1,
                image=np.repeat(image, 3, 2),
                receptacles=[(1, "table"), (2, "floor")],
                receptacle_ids=ids,
                split="train",
            )
        )
    run = write_run(tmp_path / "data", samples)
    head = {**TINY_MODEL, "receptacle_head": True}
    out = tmp_path / "run"
    train(
        recipe(out, run, steps=60, model=head, loss={"dice": 1.0, "receptacles": 1.0}, data={"val_split": None}),
        progress=False,
    )
    losses = [line["receptacles"] for line in lines(out)]
    assert losses[-1] < 0.5 * losses[0]
    with pytest.raises(RecipeError, match="receptacle_head"):
        validate_model(TrainRecipe, {**recipe(out, run).model_dump(), "loss": {"receptacles": 1.0}}, "test")


def test_a_fine_tuned_backbone_trains_at_its_share_of_the_lr(synthetic_run, tmp_path):
    lite = {"kind": "efficientnet_lite", "frozen": False, "channels": [8, 8, 16, 16]}
    run = recipe(
        tmp_path / "tune",
        synthetic_run,
        model={"image_encoder": lite, "input_size": [64, 64]},
        optim={"backbone_lr_scale": 0.1},
    )
    trainer = Trainer(run)
    stem, logit = trainer.model.image_encoder.backbone._conv_stem.weight, trainer.model.logit.weight
    stem_before, logit_before = stem.detach().clone(), logit.detach().clone()
    images = torch.randint(0, 256, (2, 3, 64, 64), dtype=torch.uint8)
    targets = torch.zeros(2, 64, 64)
    targets[:, 20:40, 10:30] = 1
    trainer.update([{"image": images, "target": targets, "category": ["vase", "book"], "size": 2}])
    assert [group["lr"] for group in trainer.optimizer.param_groups] == pytest.approx([0.01, 0.001])
    # AdamW's first step moves each weight by about lr (weight decay 0): the backbone's by a tenth of the rest's
    assert (stem - stem_before).abs().max().item() == pytest.approx(0.001, rel=0.05)
    assert (logit - logit_before).abs().max().item() == pytest.approx(0.01, rel=0.05)
    frozen = Trainer(recipe(tmp_path / "frozen", synthetic_run, model={"image_encoder": {**lite, "frozen": True}}))
    assert len(frozen.optimizer.param_groups) == 1  # nothing of the backbone trains: one group, as before


def test_init_fine_tunes_a_trained_model_with_a_fresh_optimizer_and_schedule(synthetic_run, tmp_path):
    first = tmp_path / "first"
    train(recipe(first, synthetic_run, steps=4, checkpoint_every=4), progress=False)
    trained = from_pretrained(first / "model").state_dict()
    fresh = Trainer(recipe(tmp_path / "fresh", synthetic_run))
    started = Trainer(recipe(tmp_path / "tuned", synthetic_run, init=str(first / "model")))
    assert started.step == 0 and not started.optimizer.state_dict()["state"]
    assert all(torch.equal(trained[k], v) for k, v in started.model.state_dict().items() if k in trained)
    assert not all(torch.equal(trained[k], v) for k, v in fresh.model.state_dict().items() if k in trained)
    summary = train(recipe(tmp_path / "tuned", synthetic_run, steps=3, init=str(first / "model")), progress=False)
    assert summary["start_step"] == 0 and summary["steps"] == 3
    provenance = json.loads((tmp_path / "tuned" / "model" / "config.json").read_text())["train"]
    assert provenance["init"] == str(first / "model") and provenance["step"] == 3
    with pytest.raises(ModelError, match=r"decoder: \[16, 16, 8, 8\] in the checkpoint, \[32, 16, 8, 8\] asked"):
        Trainer(recipe(tmp_path / "wider", synthetic_run, init=str(first / "model"), model={"decoder": [32, 16, 8, 8]}))
    with pytest.raises(ModelError, match="no such folder"):
        Trainer(recipe(tmp_path / "missing", synthetic_run, init=str(tmp_path / "nope")))
