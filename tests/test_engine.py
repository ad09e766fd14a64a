import fcntl
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from typer.testing import CliRunner

import spfactory
from spfactory.cli import app
from spfactory.core import registry
from spfactory.core.components import Stage, StageCheckError, Task, derive_seed
from spfactory.core.executors import BuildWork, LocalExecutor, Work, progress_bar
from spfactory.core.output import OutputConflict, task_marker
from spfactory.core.recipe import recipe_model
from spfactory.core.run import run_recipe
from spfactory.core.sample import SCHEMA_VERSION
from spfactory.data import SPDataset
from tests.conftest import SYNTHETIC_RECIPE, synthetic_recipe

ROOT = Path(__file__).resolve().parents[1]


def manifest(output: Path) -> dict:
    return json.loads((output / "manifest.json").read_text())


def sample_digest(output: Path) -> dict[str, tuple]:
    """key -> (category, target mask bytes) for every sample of a run."""
    return {s["key"]: (s["category"], np.packbits(s["target"]).tobytes()) for s in SPDataset(output, split=None)}


def test_a_run_writes_shards_manifest_stats_and_rejects(synthetic_run):
    m = manifest(synthetic_run)
    stats = json.loads((synthetic_run / "stats.json").read_text())
    rejects = [json.loads(line) for line in (synthetic_run / "rejects.jsonl").read_text().splitlines()]
    assert m["complete"] and stats["tasks"] == {"planned": 4, "finished": 4, "ran": 4, "failed": 0}
    # nothing disappears: every picture is either a sample or a reject
    assert stats["samples"] + stats["rejected"] == 60 == stats["stages"]["source"]["items_out"]
    assert len(rejects) == stats["rejected"] > 0
    assert {r["stage"] for r in rejects} == {"object_area"}
    assert all(r["reason"].startswith("object area below 0.01") for r in rejects)
    assert sum(s["samples"] for s in m["shards"]) == stats["samples"]
    assert m["splits"]["train"] + m["splits"]["val"] == stats["samples"]
    assert all(s["samples"] <= 10 for s in m["shards"])
    assert {s["split"] for s in m["shards"]} == {"train", "val"}
    # the rejected pictures really are the small ones
    for reject in rejects:
        assert min(reject["detail"]["fractions"]) < 0.01


def test_samples_record_provenance_and_split(synthetic_run):
    for sample in SPDataset(synthetic_run, split="val"):
        provenance = sample["meta"]["provenance"]
        assert sample["meta"]["split"] == "val"
        assert provenance["recipe"] == "synthetic-test"
        assert provenance["recipe_hash"] == manifest(synthetic_run)["recipe_hash"]
        assert [s["stage"] for s in provenance["stages"]] == ["draw_tabletop", "object_area"]
        assert provenance["stages"][1]["params"] == {"min_fraction": 0.01, "max_fraction": 0.08}


def test_rerun_keeps_finished_shards_and_redoes_missing_ones(synthetic_run, tmp_path):
    output = tmp_path / "run"
    recipe = synthetic_recipe(output)
    run_recipe(recipe, progress=False)
    first = manifest(output)
    # resume works per task (a task = one group of shard parts): lose one part of the 2nd task
    by_task = {}
    for shard in first["shards"]:
        by_task.setdefault(Path(shard["path"]).name.rsplit("-", 1)[0], []).append(output / shard["path"])
    (kept, *_), (_, victim, *_) = by_task["train-000000"], by_task["train-000001"]
    victim.unlink()
    kept_mtime = kept.stat().st_mtime_ns
    stats = run_recipe(recipe, progress=False)
    assert stats["tasks"]["ran"] == 1
    assert victim.exists() and kept.stat().st_mtime_ns == kept_mtime
    assert manifest(output)["shards"] == first["shards"]


def test_same_recipe_and_seed_give_identical_shards_any_worker_count(synthetic_run, tmp_path):
    output = tmp_path / "two-workers"
    recipe = synthetic_recipe(output, executor={"kind": "local", "workers": 2})
    run_recipe(recipe, progress=False)
    assert manifest(output)["shards"] == manifest(synthetic_run)["shards"]  # checksums included
    # tasks finish in any order, rejects.jsonl follows the plan
    assert (output / "rejects.jsonl").read_text() == (synthetic_run / "rejects.jsonl").read_text()


@pytest.mark.parametrize("workers", [1, 2])
def test_tasks_run_at_the_same_time_in_a_worker_write_what_one_at_a_time_writes(synthetic_run, tmp_path, workers):
    output = tmp_path / "overlapping"
    recipe = synthetic_recipe(output, executor={"kind": "local", "workers": workers, "tasks_per_worker": 3})
    run_recipe(recipe, progress=False)
    assert manifest(output)["shards"] == manifest(synthetic_run)["shards"]
    assert (output / "rejects.jsonl").read_text() == (synthetic_run / "rejects.jsonl").read_text()


class MeetForTest(Stage):
    """Thread-safe: the first batch of each task waits until every task of the run has one in this stage,
    which only tasks running at the same time can do."""

    name = "meet_for_test"
    thread_safe = True

    def setup(self):
        self.meeting, self.met = threading.Barrier(4, timeout=30), set()

    def process(self, batch, task):
        if task.id not in self.met:
            self.met.add(task.id)
            self.meeting.wait()
        yield from batch


class AloneForTest(Stage):
    """Not thread-safe: records the most batches it was ever given at once (`most`)."""

    name = "alone_for_test"

    def setup(self):
        self.now, self.most, self.counting = 0, 0, threading.Lock()

    def process(self, batch, task):
        with self.counting:
            self.now += 1
            self.most = max(self.most, self.now)
        time.sleep(0.002)  # long enough for another task's batch to come in meanwhile, were it let in
        with self.counting:
            self.now -= 1
        yield from batch


@pytest.fixture
def overlap_stages():
    for stage in (MeetForTest, AloneForTest):
        registry.register("stage")(stage)
    recipe_model.cache_clear()
    yield
    for stage in (MeetForTest, AloneForTest):
        del registry._registry["stage"][stage.name]
    recipe_model.cache_clear()


def test_overlapping_tasks_share_thread_safe_stages_and_take_turns_at_the_others(overlap_stages, tmp_path):
    from spfactory.core.engine import Pipeline

    stages = [SYNTHETIC_RECIPE["stages"][0], {"stage": "meet_for_test"}, {"stage": "alone_for_test"}]
    recipe = synthetic_recipe(tmp_path / "out", stages=stages, executor={"kind": "local", "tasks_per_worker": 4})
    pipeline = Pipeline(recipe)
    work = BuildWork(pipeline, tmp_path / "out")
    tasks = pipeline.plan()
    with progress_bar("t", tasks, [], "item", progress=False) as bar:
        results = {task.id: result for task, result in LocalExecutor(1, tasks_per_worker=4).run(work, tasks, bar)}
    meet, alone = pipeline.stages[1:]
    assert meet.met == {t.id for t in tasks} == set(results)  # all four were in the meeting stage at once
    assert alone.most == 1
    assert all(r.stats["alone_for_test"]["items_out"] == 15 for r in results.values())


def test_render_sim_refuses_tasks_at_the_same_time(tmp_path):
    from spfactory.core.engine import Pipeline
    from spfactory.core.recipe import load_recipe

    recipe = load_recipe(ROOT / "recipes" / "sim-demo.yaml", ["executor.tasks_per_worker=2"])
    with pytest.raises(StageCheckError, match="set executor.tasks_per_worker to 1"):
        Pipeline(recipe).stages[0].check()


def test_another_seed_gives_other_samples(synthetic_run, tmp_path):
    output = tmp_path / "seed8"
    run_recipe(synthetic_recipe(output, seed=8), progress=False)
    theirs, ours = sample_digest(output), sample_digest(synthetic_run)
    common = set(theirs) & set(ours)
    assert common and any(theirs[k] != ours[k] for k in common)


def test_task_seeds_are_stable_and_distinct():
    assert derive_seed(0, "train-000000") == derive_seed(0, "train-000000")
    assert len({derive_seed(0, f"train-{i:06d}") for i in range(100)} | {derive_seed(1, "train-000000")}) == 101


def test_output_of_another_recipe_is_refused_unless_overwrite(synthetic_run, tmp_path):
    output = tmp_path / "run"
    run_recipe(synthetic_recipe(output), progress=False)
    other = synthetic_recipe(output, seed=99)
    with pytest.raises(OutputConflict, match="different recipe"):
        run_recipe(other, progress=False)
    run_recipe(other, overwrite=True, progress=False)
    assert manifest(output)["recipe"]["seed"] == 99


def test_a_folder_spfactory_did_not_make_is_refused_even_with_overwrite(tmp_path):
    stranger = tmp_path / "not-ours"
    (stranger / "sub").mkdir(parents=True)
    (stranger / "notes.txt").write_text("keep me")
    (stranger / "sub" / "data.bin").write_bytes(b"\0\1")
    for overwrite in (False, True):
        with pytest.raises(OutputConflict, match="was not made by spfactory") as refusal:
            run_recipe(synthetic_recipe(stranger), overwrite=overwrite, progress=False)
        assert "--overwrite" not in str(refusal.value)
    assert sorted(p.relative_to(stranger).as_posix() for p in stranger.rglob("*")) == [
        "notes.txt",
        "sub",
        "sub/data.bin",
    ]
    assert (stranger / "notes.txt").read_text() == "keep me"


@pytest.mark.slow
def test_kill_9_mid_run_then_rerun_gives_exactly_the_uninterrupted_samples(tmp_path):
    raw = json.loads(json.dumps(SYNTHETIC_RECIPE))
    raw["source"].update(samples=600, samples_per_task=20)
    raw["stages"][0]["size"] = 256  # slow enough to be caught mid-run
    raw["shards"] = {"max_samples": 7}
    recipes = {}
    for name in ("killed", "whole"):
        raw["output"] = str(tmp_path / name)
        recipes[name] = tmp_path / f"{name}.yaml"
        recipes[name].write_text(yaml.safe_dump(raw))
    command = [sys.executable, "-m", "spfactory", "build"]
    subprocess.run([*command, str(recipes["whole"])], check=True, capture_output=True, cwd=ROOT)

    victim = subprocess.Popen([*command, str(recipes["killed"])], cwd=ROOT, stderr=subprocess.DEVNULL)
    markers = tmp_path / "killed" / ".spfactory" / "tasks"
    deadline = time.time() + 120
    while len(list(markers.glob("*.json"))) < 3 and time.time() < deadline:
        time.sleep(0.02)
    os.kill(victim.pid, signal.SIGKILL)
    victim.wait()
    finished = len(list(markers.glob("*.json")))
    assert 3 <= finished < 30, "the run was not caught mid-way"
    shards = tmp_path / "killed" / "shards"
    # a partial tar never carries a final name: every *.tar is complete and listed by a marker
    listed = {Path(s["path"]).name for m in markers.glob("*.json") for s in json.loads(m.read_text())["shards"]}
    for tar in shards.glob("*.tar"):
        task = tar.name.rsplit("-", 1)[0]
        assert tar.name in listed or not (markers / f"{task}.json").exists()

    subprocess.run([*command, str(recipes["killed"])], check=True, capture_output=True, cwd=ROOT)
    assert manifest(tmp_path / "killed")["shards"] == manifest(tmp_path / "whole")["shards"]
    assert sorted(p.name for p in shards.iterdir()) == sorted(p.name for p in (tmp_path / "whole" / "shards").iterdir())
    killed, whole = sample_digest(tmp_path / "killed"), sample_digest(tmp_path / "whole")
    assert (
        killed == whole
        and len(killed)
        == manifest(tmp_path / "whole")["splits"]["train"] + manifest(tmp_path / "whole")["splits"]["val"]
    )
    rejects = (tmp_path / "killed" / "rejects.jsonl").read_text()
    assert rejects == (tmp_path / "whole" / "rejects.jsonl").read_text()


class Faulty(Stage):
    """Test scaffolding: misbehaves on purpose, by picture id (fails, drops, duplicates, breaks the schema)."""

    name = "faulty_for_test"

    def process(self, batch, task):
        for sample in batch:
            picture = int(sample.key.removeprefix("synthetic"))
            if picture % 10 == 1:
                raise RuntimeError(f"cannot handle picture {picture}")
            if picture % 10 == 2:
                continue  # dropped without a Reject
            if picture % 10 == 3:
                yield sample
                yield sample  # the same key twice
            elif picture % 10 == 4:
                del sample.meta["objects"][0]["mask"]  # breaks the sample schema
                yield sample
            elif picture % 10 == 5:  # a key that is a path: out of the folder, or absolute
                sample.key = sample.meta["key"] = ("../" if picture % 20 == 5 else "/") + sample.key
                yield sample
            else:
                yield sample


@pytest.fixture
def faulty_stage():
    registry.register("stage")(Faulty)
    recipe_model.cache_clear()
    yield
    del registry._registry["stage"]["faulty_for_test"]
    recipe_model.cache_clear()


def test_faulty_stages_become_rejects_with_reasons_and_the_run_goes_on(faulty_stage, tmp_path):
    output = tmp_path / "faulty"
    stages = [{"stage": "draw_tabletop", "size": 32}, {"stage": "faulty_for_test"}]
    stats = run_recipe(synthetic_recipe(output, stages=stages), progress=False)
    rejects = [json.loads(line) for line in (output / "rejects.jsonl").read_text().splitlines()]
    reasons = {int(r["key"].rsplit("synthetic", 1)[1]): r for r in rejects}
    assert stats["samples"] + stats["rejected"] == 60 + 6  # pictures x3 give a second copy of a key
    for picture, reject in reasons.items():
        path = ("../" if picture % 20 == 5 else "/") + f"synthetic{picture:08d}"
        expected = {
            1: ("faulty_for_test", f"RuntimeError: cannot handle picture {picture}"),
            2: ("faulty_for_test", "dropped without a reason"),
            3: ("write", f"duplicate key 'synthetic{picture:08d}': a sample with this key was already written"),
            5: ("write", f"invalid sample: key '{path}' is not a plain file name: a key has no '/', "),
        }.get(picture % 10)
        if expected:
            assert (reject["stage"], reject["reason"][: len(expected[1])]) == expected
        else:
            assert picture % 10 == 4 and reject["stage"] == "write" and reject["reason"].startswith("invalid sample")
    assert {p % 10 for p in reasons} == {1, 2, 3, 4, 5}
    keys = [s["key"] for s in SPDataset(output, split=None)]
    assert len(keys) == len(set(keys)) == 60 - 6 * 4  # every x1, x2, x4 and x5 is gone; x3 kept once
    assert not list(tmp_path.glob("*synthetic*")) and not list(output.glob("*synthetic*"))


def test_a_damaged_marker_or_shard_makes_its_task_run_again(synthetic_run, tmp_path):
    output = tmp_path / "run"
    recipe = synthetic_recipe(output)
    run_recipe(recipe, progress=False)
    first = manifest(output)
    (output / ".spfactory" / "tasks" / "train-000001.json").write_text('{"task": "train-0')  # truncated
    with open(output / first["shards"][0]["path"], "ab") as shard:
        shard.write(b"garbage")
    stats = run_recipe(recipe, progress=False)
    assert stats["tasks"]["ran"] == 2
    assert manifest(output)["shards"] == first["shards"]


def test_each_task_streams_its_rejects_to_a_file_and_rejects_jsonl_joins_them_in_plan_order(synthetic_run, tmp_path):
    tasks, parts = ("train-000000", "train-000001", "train-000002", "val-000000"), []  # the plan's order
    for task in tasks:
        recorded = json.loads(task_marker(synthetic_run, task).read_text())["rejects"]  # no rejects, only their file
        file = synthetic_run / ".spfactory" / "rejects" / f"{task}.jsonl"
        lines = [json.loads(line) for line in file.read_text().splitlines()]
        assert recorded == {
            "path": f".spfactory/rejects/{task}.jsonl",
            "count": len(lines),
            "bytes": file.stat().st_size,
        }
        assert [list(line) for line in lines] == [["task", "key", "reason", "detail", "stage"]] * len(lines)
        assert {line["task"] for line in lines} <= {task}
        parts.append(file.read_text())
    expected = "".join(parts)
    assert expected == (synthetic_run / "rejects.jsonl").read_text()

    # a task whose rejects file is lost or altered is redone, and its file replaced, not added to
    output = tmp_path / "run"
    recipe = synthetic_recipe(output)
    run_recipe(recipe, progress=False)
    (output / ".spfactory" / "rejects" / "train-000000.jsonl").unlink()
    with open(output / ".spfactory" / "rejects" / "val-000000.jsonl", "a") as altered:
        altered.write('{"task": "val-000000", "key": "stray"}\n')
    stats = run_recipe(recipe, progress=False)
    assert stats["tasks"]["ran"] == 2 and stats["rejected"] == len(expected.splitlines())
    assert (output / "rejects.jsonl").read_text() == expected
    assert sorted(p.name for p in (output / ".spfactory" / "rejects").iterdir()) == [f"{t}.jsonl" for t in tasks]


def test_two_runs_on_one_folder_are_refused(tmp_path):
    output = tmp_path / "busy"
    recipe = synthetic_recipe(output)
    run_recipe(recipe, progress=False)
    with open(output / ".spfactory" / "lock", "w") as lock:
        fcntl.flock(lock, fcntl.LOCK_EX)
        with pytest.raises(OutputConflict, match="another spfactory run is writing"):
            run_recipe(recipe, progress=False)


def test_overwrite_starts_again_and_the_description_does_not_matter(tmp_path):
    output = tmp_path / "run"
    run_recipe(synthetic_recipe(output), progress=False)
    assert run_recipe(synthetic_recipe(output, description="typo fixed"), progress=False)["tasks"]["ran"] == 0
    assert run_recipe(synthetic_recipe(output), overwrite=True, progress=False)["tasks"]["ran"] == 4
    with pytest.raises(OutputConflict, match=r"changed: seed, stages\.0\.size"):
        stages = [{"stage": "draw_tabletop", "size": 32}, SYNTHETIC_RECIPE["stages"][1]]
        run_recipe(synthetic_recipe(output, seed=1, stages=stages), progress=False)


def test_a_resume_by_another_spfactory_version_is_refused(tmp_path):
    output = tmp_path / "run"
    recipe = synthetic_recipe(output)
    run_recipe(recipe, progress=False)
    marker = output / ".spfactory" / "tasks" / "train-000001.json"
    data = json.loads(marker.read_text())
    assert (data["spfactory_version"], data["schema_version"]) == (spfactory.__version__, SCHEMA_VERSION)
    for made_by, named in (({"spfactory_version": "0.0.9"}, "spfactory 0.0.9"), ({}, "an spfactory that recorded no")):
        older = {k: v for k, v in data.items() if k not in ("spfactory_version", "schema_version")}
        marker.write_text(json.dumps({**older, **made_by}))
        with pytest.raises(OutputConflict, match=f"holds shards made by {named}") as refusal:
            run_recipe(recipe, progress=False)
        assert str(refusal.value).endswith(
            "Pass --overwrite to delete it and start again, or choose a new output folder."
        )
    assert run_recipe(recipe, overwrite=True, progress=False)["tasks"]["ran"] == 4


@pytest.mark.slow  # worker processes start: about 5-15 s on 2 cores
def test_overwrite_is_refused_while_a_run_writes_the_output(fault_stages, tmp_path):
    output = tmp_path / "busy"
    gate = {"stage": "gate_for_test", "reached": str(tmp_path / "reached"), "opens": str(tmp_path / "open")}
    recipe = tmp_path / "busy.yaml"
    recipe.write_text(
        yaml.safe_dump({**SYNTHETIC_RECIPE, "output": str(output), "stages": [gate, *SYNTHETIC_RECIPE["stages"]]})
    )
    first = subprocess.Popen(
        [sys.executable, "-m", "spfactory", "build", str(recipe)],
        cwd=ROOT,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
    )
    try:
        deadline = time.time() + 60
        while not (tmp_path / "reached").exists() and time.time() < deadline:
            time.sleep(0.02)
        assert (tmp_path / "reached").exists(), first.stderr.read().decode() if first.poll() is not None else "no start"
        second = CliRunner().invoke(app, ["build", str(recipe), "--overwrite"])
        assert second.exit_code == 2 and "another spfactory run is writing to" in second.output, second.output
        (tmp_path / "open").touch()
        _, errors = first.communicate(timeout=60)
    finally:
        first.kill()
    assert first.returncode == 0, errors.decode()[-2000:]
    stats = json.loads((output / "stats.json").read_text())
    assert manifest(output)["complete"] and stats["samples"] + stats["rejected"] == 60  # the first run lost nothing


def crashing_recipe(output, tmp_path, executor: str) -> dict:
    """The synthetic recipe on 2 workers of `executor`, 2 tries a task, behind a stage whose worker
    segfaults on train-000001 every time and exits at once on val-000000 the first time."""
    crash = {
        "stage": "crash_for_test",
        "segfault": ["train-000001"],
        "exit_once": {"val-000000": str(tmp_path / "once")},
    }
    executor = {"kind": executor, "workers": 2, "task_attempts": 2}
    return synthetic_recipe(output, stages=[crash, *SYNTHETIC_RECIPE["stages"]], executor=executor)


@pytest.mark.slow  # worker processes start: about 5-15 s on 2 cores
def test_a_worker_that_dies_takes_only_its_task_which_is_tried_again_then_failed(fault_stages, synthetic_run, tmp_path):
    output = tmp_path / "crashing"
    stats = run_recipe(crashing_recipe(output, tmp_path, "local"), progress=False)
    assert stats["tasks"] == {"planned": 4, "finished": 3, "ran": 4, "failed": 1}
    assert (tmp_path / "once").exists()  # val-000000's first worker died, its second attempt ran
    rejects = [json.loads(line) for line in (output / "rejects.jsonl").read_text().splitlines()]
    failed = [r for r in rejects if r["stage"] == "worker"]
    assert failed == [
        {
            "task": "train-000001",
            "key": "train-000001",
            "reason": "its worker process died in each of 2 attempts (killed by SIGSEGV)",
            "detail": {"items": 15},
            "stage": "worker",
        }
    ]
    # every other task made exactly what a run without crashes makes; the failed one is tried again next time
    lost = {f"synthetic{i:08d}" for i in range(15, 30)}
    assert sample_digest(output) == {k: v for k, v in sample_digest(synthetic_run).items() if k not in lost}
    assert not manifest(output)["complete"] and not task_marker(output, "train-000001").exists()


def test_the_progress_bar_counts_each_tasks_size_which_its_total_is_made_of(tmp_path):
    from spfactory.core.engine import Pipeline
    from spfactory.core.executors import BuildWork
    from spfactory.core.recipe import validate_recipe
    from tests.photos.test_laion import write_parts

    def counts(recipe, output) -> tuple[list[int], list[int]]:
        """Each task's size, and the bar's count after each task."""
        pipeline = Pipeline(recipe)
        tasks = pipeline.plan()
        with progress_bar("t", tasks, [], "item", progress=True) as bar:
            after = [bar.n for _ in LocalExecutor(1).run(BuildWork(pipeline, output), tasks, bar)]
            assert bar.total == sum(t.size for t in tasks)
        return [t.size for t in tasks], after

    assert counts(synthetic_recipe(tmp_path / "synthetic"), tmp_path / "synthetic") == ([15] * 4, [15, 30, 45, 60])
    # laion_parquet: a task is one piece of metadata rows; its source yields only the rows it selects
    rows = [(f"http://127.0.0.1:9/{i}.jpg", "kitchen" if i % 2 else "garden", 640, 480) for i in range(10)]
    source = {"kind": "laion_parquet", "path": write_parts(tmp_path / "meta", rows, parts=1, row_group_size=3)}
    recipe = validate_recipe(
        {
            "name": "t",
            "output": str(tmp_path / "laion"),
            "categories": ["vase"],
            "source": {**source, "queries": ["kitchen"], "items_per_task": 3},
            "stages": [{"stage": "download", "allow_private_addresses": True, "retries": 0, "retry_pass": False}],
        }
    )
    assert counts(recipe, tmp_path / "laion") == ([3, 3, 3, 1], [3, 6, 9, 10])


class Squares(Work):
    """Test scaffolding: any work an executor runs (not a build): a task's items squared, after a moment;
    the worker of the task "dies" ends itself at once, every time."""

    def run(self, task, on_items):
        if task.id == "dies":
            os._exit(3)
        on_items(len(task.items))
        time.sleep(0.3)  # still running when a task beside it in the worker kills the worker
        return [x * x for x in task.items]

    def failed(self, task, reason):
        return reason


def square_tasks() -> list[Task]:
    """The one that dies first: with 2 tasks a worker, it starts beside t0."""
    return [Task("dies", "", [0])] + [Task(f"t{i}", "", [i, i + 1]) for i in range(4)]


def run_squares(executor) -> dict:
    tasks = square_tasks()
    with progress_bar("squares", tasks, [], "item", progress=True) as bar:
        results = {task.id: result for task, result in executor.run(Squares(), tasks, bar)}
        assert bar.n == bar.total == 9
    return results


@pytest.mark.slow  # worker processes start: about 5-15 s on 2 cores
@pytest.mark.parametrize("tasks_per_worker", [1, 2])
def test_the_local_pool_runs_any_work_and_pins_a_worker_death_on_its_task(tasks_per_worker):
    # with 2 a worker, t0 dies with "dies" the first time, and then runs alone
    assert run_squares(LocalExecutor(2, attempts=2, tasks_per_worker=tasks_per_worker)) == {
        **{f"t{i}": [i * i, (i + 1) ** 2] for i in range(4)},
        "dies": "its worker process died in each of 2 attempts (exit code 3)",
    }


STDIN_RUN = """
from spfactory.core.recipe import validate_recipe
from spfactory.core.run import run_recipe
recipe = validate_recipe({{
    "name": "stdin", "seed": 1, "output": {output!r}, "categories": ["vase"],
    "source": {{"kind": "synthetic", "samples": 20, "samples_per_task": 10}},
    "executor": {{"workers": {workers}}},
    "stages": [{{"stage": "draw_tabletop", "size": 64}}],
}})
print(run_recipe(recipe, progress=False)["samples"])
"""


@pytest.mark.slow  # two interpreters start
def test_a_script_read_from_stdin_runs_in_one_process_and_is_told_why_not_in_workers(tmp_path):
    """Spawned workers first rerun the main script from its file, and stdin has none: each would die
    at start, three times per task. The run is refused at once instead, saying what to do."""

    def run(workers: int) -> subprocess.CompletedProcess:
        script = STDIN_RUN.format(output=str(tmp_path / "run"), workers=workers)
        return subprocess.run(
            [sys.executable, "-"], input=script, capture_output=True, text=True, cwd=tmp_path, timeout=120
        )

    refused = run(2)
    assert refused.returncode != 0
    last_line = refused.stderr.strip().splitlines()[-1]
    assert last_line.startswith("spfactory.core.executors.SpawnError: worker processes cannot start")
    assert "Save the script to a file" in last_line and "executor.workers: 1" in last_line
    assert "FileNotFoundError" not in refused.stderr  # no worker was started to die
    assert not list((tmp_path / "run").glob("**/*.tar"))
    alone = run(1)
    assert alone.returncode == 0, alone.stderr
    assert int(alone.stdout.split()[-1]) > 0  # the same run, into the same folder, in one process


class Offset(Work):
    """Test scaffolding: each task's item plus `offset`, the worker process that computed it, and the
    threads its native libraries were given."""

    def __init__(self, offset: int):
        self.offset = offset

    def run(self, task, on_items):
        return os.getpid(), task.items[0] + self.offset, os.environ["OMP_NUM_THREADS"]


@pytest.mark.parametrize(("yours", "threads"), [(None, "1"), ("2", "2"), ("2,1", "2"), ("all", "1")])
def test_use_cores_sizes_torch_to_its_share_unless_you_set_it(yours, threads):
    """A nested OpenMP setting gives torch its outer count; one that is no count, the share."""
    import subprocess
    import sys

    env = {k: v for k, v in os.environ.items() if k != "OMP_NUM_THREADS"}
    if yours:
        env["OMP_NUM_THREADS"] = yours
    code = (
        "import os, torch; torch.set_num_threads(3); from spfactory.core.executors import use_cores; "
        "use_cores(1); print(torch.get_num_threads(), os.environ['OMP_NUM_THREADS'])"
    )
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, check=True).stdout
    assert out.split() == [threads, yours or "1"]  # torch loaded first is told too; your setting stays


@pytest.mark.slow  # worker processes start
def test_an_executor_used_as_a_context_keeps_its_workers_between_runs_of_other_work():
    tasks = [Task(f"t{i}", "", [i]) for i in range(4)]
    with LocalExecutor(2) as executor:
        runs = []
        for offset in (0, 100):
            with progress_bar("offsets", tasks, [], "item", progress=False) as bar:
                runs.append({task.id: result for task, result in executor.run(Offset(offset), tasks, bar)})
    pids = [{pid for pid, _, _ in run.values()} for run in runs]
    assert len(pids[0]) == 2 and pids[0] == pids[1]  # the same two processes ran both
    assert [sorted(value for _, value, _ in run.values()) for run in runs] == [[0, 1, 2, 3], [100, 101, 102, 103]]
    share = os.environ.get("OMP_NUM_THREADS", str(max(1, os.cpu_count() // 2)))  # yours, or half the cores
    assert {threads for run in runs for _, _, threads in run.values()} == {share}
    for pid in pids[0]:  # stopped when the block ended
        with pytest.raises(ProcessLookupError):
            os.kill(pid, 0)
