"""The engine: a recipe's source plans tasks, each task's items flow through the stages, and
the survivors are written to that task's shards.

A task is one slice of the input and one group of output shards. When a task finishes, a
marker file records its shards, rejects and stats; a re-run skips tasks with a marker and
redoes the rest from scratch, so a killed run resumes with no duplicates and no holes.
`run_task` is all an executor calls: it runs the same in this process, a process pool or a
Ray worker."""

from __future__ import annotations

import contextlib
import fcntl
import hashlib
import json
import os
import time
from collections import defaultdict
from collections.abc import Callable, Iterable, Iterator
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any, ClassVar

import spfactory
from spfactory.core import centroids, registry
from spfactory.core.recipe import Params, recipe_hash, validate_recipe
from spfactory.core.sample import SCHEMA_VERSION, Reject, Sample
from spfactory.core.shards import ShardWriter

STATE_DIR = ".spfactory"  # inside the output folder: the recipe it was made by, task markers


@dataclass(frozen=True)
class Resources:
    """What a stage needs, so executors can place it (GPU stages on GPU workers)."""

    cpus: float = 1
    gpus: float = 0
    batch_size: int = 1
    model: bool = False  # loads a model in setup(): the ray executor serves it from a pool of actors


@dataclass
class Task:
    id: str  # also the shard name prefix: "<split>-<index>"
    split: str
    items: list[Any]  # JSON-serialisable descriptions of the input, read by the source
    seed: int = 0


class Source:
    """Plans the tasks of a run and reads each task's items."""

    name: ClassVar[str]
    Params: ClassVar[type[Params]] = Params
    simulator: ClassVar[bool] = False  # run by `spfactory render-sim` rather than `build`

    def __init__(self, params: Params, recipe):
        self.params, self.recipe = params, recipe

    def plan(self) -> list[Task]:
        raise NotImplementedError

    def read(self, task: Task) -> Iterator[Any]:
        yield from task.items


class StageCheckError(ValueError):
    """A stage cannot run as configured (a missing model, say); the message says what to pass."""


class Stage:
    """One step: a batch of items in, the survivors (or `Reject`s) out.

    `setup()` runs once per worker process before its first task (load models there)."""

    name: ClassVar[str]
    backend: ClassVar[str | None] = None
    Params: ClassVar[type[Params]] = Params
    resources: ClassVar[Resources] = Resources()

    def __init__(self, params: Params, recipe):
        self.params, self.recipe = params, recipe
        # seconds by part of the work (e.g. build / render / label), added up by the stage;
        # the engine reports each task's share in stats.json under the stage's `parts`
        self.timings: dict[str, float] = defaultdict(float)

    def check(self) -> None:
        """Cheap checks run once before any task, in the main process (e.g. that a model
        path exists); raise `StageCheckError` with what to pass instead."""

    def setup(self) -> None:
        pass

    def process(self, batch: list[Any], task: Task) -> Iterable[Any]:
        raise NotImplementedError

    def provenance(self) -> dict:
        params = self.params.model_dump(mode="json", exclude={"stage", "backend"})
        return {"stage": self.name, "backend": self.backend, "params": params}


def chunk_tasks(items: list, per_task: int, val_fraction: float) -> list[Task]:
    """Cut items into tasks of `per_task`; the last `val_fraction` of the tasks form the val split
    (whole tasks, so a shard never mixes splits)."""
    chunks = [items[i : i + per_task] for i in range(0, len(items), per_task)]
    n_val = round(len(chunks) * val_fraction)
    tasks, counters = [], {"train": 0, "val": 0}
    for i, chunk in enumerate(chunks):
        split = "val" if i >= len(chunks) - n_val else "train"
        tasks.append(Task(f"{split}-{counters[split]:06d}", split, chunk))
        counters[split] += 1
    return tasks


def derive_seed(seed: int, *parts: object) -> int:
    """A 63-bit seed from the recipe seed and a name (a task id), stable across runs and machines."""
    digest = hashlib.sha256(json.dumps([seed, *map(str, parts)]).encode()).digest()
    return int.from_bytes(digest[:8], "little") >> 1


@dataclass
class StageStats:
    items_in: int = 0
    items_out: int = 0
    rejected: int = 0
    seconds: float = 0.0
    parts: dict[str, float] = field(default_factory=dict)  # the stage's own split of its time


@dataclass
class TaskResult:
    task: str
    recipe_hash: str
    shards: list[dict]
    rejects: list[dict]
    stats: dict[str, dict]
    # what made the task's shards: a resume by another version is refused (see finished_results)
    spfactory_version: str = spfactory.__version__
    schema_version: int = SCHEMA_VERSION
    failed: str | None = None  # why the task made nothing (its worker died every attempt); never marked done
    seconds: float = 0.0
    targets: dict = field(default_factory=centroids.empty)  # where the written samples' targets lie
    samples: int = field(init=False)

    def __post_init__(self):
        self.samples = sum(s["samples"] for s in self.shards)


class Pipeline:
    """A recipe's source and stages, built and set up once per worker."""

    def __init__(self, recipe):
        self.recipe = recipe
        self.hash = recipe_hash(recipe)
        self.source = registry.lookup("source", recipe.source.kind)(recipe.source, recipe)
        self.stages = [
            registry.lookup("stage", config.stage, getattr(config, "backend", None))(config, recipe)
            for config in recipe.stages
        ]
        self.provenance = {
            "recipe": recipe.name,
            "recipe_hash": self.hash,
            "spfactory_version": spfactory.__version__,
            "stages": [stage.provenance() for stage in self.stages],
        }
        self._set_up = False

    def setup(self) -> None:
        if not self._set_up:
            for stage in self.stages:
                stage.setup()
            self._set_up = True

    def plan(self) -> list[Task]:
        tasks = self.source.plan()
        ids = [t.id for t in tasks]
        if len(set(ids)) != len(ids):
            raise RuntimeError(f"source {self.source.name!r} planned duplicate task ids")
        for task in tasks:
            task.seed = derive_seed(self.recipe.seed, task.id)
        return tasks


class _Timed:
    """An iterator that adds up the time spent producing its items."""

    def __init__(self, items: Iterable):
        self._items, self.seconds = iter(items), 0.0

    def __iter__(self):
        return self

    def __next__(self):
        start = time.perf_counter()
        try:
            return next(self._items)
        finally:
            self.seconds += time.perf_counter() - start


def _batched(items: Iterable, size: int) -> Iterator[list]:
    batch = []
    for item in items:
        batch.append(item)
        if len(batch) == size:
            yield batch
            batch = []
    if batch:
        yield batch


def item_key(item: Any) -> str:
    """The key a reject of `item` is recorded under: a Sample's key, a source item's "key"."""
    if isinstance(item, Sample):
        return item.key
    if isinstance(item, dict) and "key" in item:
        return str(item["key"])
    return str(item)


def _run_stage(stage: Stage, items: Iterable, task: Task, stats: StageStats, rejects: list) -> Iterator:
    """Run a stage over batches, streaming its results (a simulator stage yields thousands of
    samples per scene); a batch that fails becomes rejects, after what it already yielded."""

    def reject(result: Reject) -> None:
        result.stage = result.stage or stage.name
        rejects.append(asdict(result))
        stats.rejected += 1

    for batch in _batched(items, stage.resources.batch_size):
        stats.items_in += len(batch)
        produced = 0
        try:
            for result in stage.process(batch, task):
                produced += 1
                if isinstance(result, Reject):
                    reject(result)
                else:
                    stats.items_out += 1
                    yield result
        except Exception as error:  # one bad batch must not end the run: record it and go on
            reason = f"{type(error).__name__}: {error}"
            if produced:
                reason += f" (after {produced} results of this batch, which were kept)"
            for item in batch:
                reject(Reject(item_key(item), reason))
            continue
        if not produced:  # nothing may disappear silently, even when a stage forgets to say why
            for item in batch:
                reject(Reject(item_key(item), "dropped without a reason"))


def stage_labels(stages: list[Stage]) -> list[str]:
    """Names for the stats of each stage: its name, numbered when a recipe uses it twice."""
    labels = []
    for stage in stages:
        count = sum(1 for label in labels if label.split("#")[0] == stage.name)
        labels.append(stage.name if count == 0 else f"{stage.name}#{count + 1}")
    return labels


def task_marker(output: Path, task_id: str) -> Path:
    return output / STATE_DIR / "tasks" / f"{task_id}.json"


def run_task(
    pipeline: Pipeline, task: Task, output: Path, on_items: Callable[[int], None] = lambda n: None
) -> TaskResult:
    """Run one task from scratch and write its shards and marker. Safe to repeat."""
    start = time.perf_counter()
    output = Path(output)
    for stale in (output / "shards").glob(f"{task.id}-*.tar*"):
        stale.unlink()  # left by an earlier attempt of this task that did not finish
    pipeline.setup()
    rejects: list[dict] = []
    stats = {"source": StageStats(items_in=len(task.items))}

    def counted_source():
        for item in pipeline.source.read(task):
            stats["source"].items_out += 1
            on_items(1)
            yield item

    labels = stage_labels(pipeline.stages)
    parts_before = [dict(stage.timings) for stage in pipeline.stages]
    timed = [_Timed(counted_source())]
    for stage, label in zip(pipeline.stages, labels):
        stats[label] = StageStats()
        timed.append(_Timed(_run_stage(stage, timed[-1], task, stats[label], rejects)))

    limits = pipeline.recipe.shards
    writer = ShardWriter(output, "shards", task.id, task.split, limits.max_samples, int(limits.max_megabytes * 1e6))
    stats["write"] = StageStats()
    written: set[str] = set()
    targets = centroids.empty()
    writing_started = time.perf_counter()
    for sample in timed[-1]:
        sample: Sample
        stats["write"].items_in += 1
        sample.meta.setdefault("split", task.split)
        sample.meta["provenance"] = pipeline.provenance
        problem = (
            f"duplicate key {sample.key!r}: a sample with this key was already written"
            if sample.key in written
            else None
        )
        if problem is None:
            try:
                writer.write(sample)
            except (ValueError, TypeError) as error:  # a sample that breaks the schema, or will not encode
                problem = f"invalid sample: {error}"
        if problem:
            rejects.append(asdict(Reject(sample.key, problem, stage="write")))
            stats["write"].rejected += 1
        else:
            written.add(sample.key)
            centroids.add(targets, sample.meta)
            stats["write"].items_out += 1
    shards = [asdict(s) for s in writer.close()]
    stats["write"].seconds = time.perf_counter() - writing_started - timed[-1].seconds

    stats["source"].seconds = timed[0].seconds
    for label, before, after in zip(labels, timed, timed[1:]):
        stats[label].seconds = after.seconds - before.seconds  # exclusive of upstream
    for stage, label, start_parts in zip(pipeline.stages, labels, parts_before):
        stats[label].parts = {k: v - start_parts.get(k, 0.0) for k, v in stage.timings.items()}
    result = TaskResult(
        task.id, pipeline.hash, shards, rejects, {k: asdict(v) for k, v in stats.items()}, targets=targets
    )
    result.seconds = time.perf_counter() - start
    _write_json_atomic(task_marker(output, task.id), asdict(result))
    return result


def _write_json_atomic(path: Path, data: Any) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "w") as f:
        json.dump(data, f, indent=1)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


class OutputConflict(RuntimeError):
    """The output folder is not this run's to write: someone else's files, the output of another
    recipe or spfactory version, or a run writing it now."""


@contextlib.contextmanager
def claim_output(recipe, output: Path, overwrite: bool) -> Iterator[None]:
    """Hold `output` for this recipe while the run writes it.

    A folder spfactory did not make is refused whatever `overwrite` says. Then the lock is
    taken, before anything is deleted, so a folder another run is writing is refused too; only
    then is an output of another recipe refused or, with `overwrite`, emptied."""
    state = output / STATE_DIR / "recipe.json"
    if output.exists() and not state.exists() and any(p.name != STATE_DIR for p in output.iterdir()):
        raise OutputConflict(
            f"{output} exists and was not made by spfactory (it has no {STATE_DIR}/recipe.json), so spfactory "
            "neither writes into it nor deletes it. Choose another output folder, or an empty one."
        )
    lock_path = output / STATE_DIR / "lock"
    lock_path.parent.mkdir(parents=True, exist_ok=True)
    with open(lock_path, "a") as lock:
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            raise OutputConflict(
                f"another spfactory run is writing to {output}; wait for it, or stop it (--overwrite does not "
                "replace an output while a run writes it)"
            ) from None
        current = recipe_hash(recipe)
        if overwrite:
            _empty(output, keep=lock_path)
        elif state.exists():
            try:
                previous = json.loads(state.read_text())
            except ValueError:
                raise OutputConflict(
                    f"{state} is damaged, so spfactory cannot tell which recipe made {output}. "
                    "Pass --overwrite to delete the folder and start again."
                ) from None
            if previous["recipe_hash"] != current:
                changed = _changed_keys(previous["recipe"], recipe.model_dump(mode="json"))
                raise OutputConflict(
                    f"{output} holds the output of a different recipe ({previous['name']!r}; changed: "
                    f"{', '.join(changed) or 'the recipe'}). Choose another output folder, "
                    "or pass --overwrite to delete it and start again."
                )
        recorded = {"name": recipe.name, "recipe_hash": current, "recipe": recipe.model_dump(mode="json")}
        _write_json_atomic(state, recorded)
        yield


def _empty(output: Path, keep: Path) -> None:
    """Delete all `output` holds but `keep`, the lock this run holds (a new lock file would let a
    second run in beside this one)."""
    for path in sorted(output.rglob("*"), reverse=True):  # a folder's contents before the folder
        if path not in (keep, keep.parent):
            path.rmdir() if path.is_dir() and not path.is_symlink() else path.unlink()


def _changed_keys(old: Any, new: Any, path: str = "") -> list[str]:
    """Dotted paths where two resolved recipes differ (what made an output 'different')."""
    if isinstance(old, dict) and isinstance(new, dict):
        keys = [k for k in {**old, **new} if k not in ("output", "executor", "description")]
        return [c for k in keys for c in _changed_keys(old.get(k), new.get(k), f"{path}{k}.")]
    if isinstance(old, list) and isinstance(new, list) and len(old) == len(new):
        return [c for i, (a, b) in enumerate(zip(old, new)) for c in _changed_keys(a, b, f"{path}{i}.")]
    return [path.rstrip(".")] if old != new else []


def finished_results(output: Path, tasks: list[Task], current_hash: str) -> dict[str, TaskResult]:
    """The tasks whose marker is readable and whose shards are all there at their recorded size."""
    done = {}
    for task in tasks:
        marker = task_marker(output, task.id)
        if not marker.exists():
            continue
        try:
            data = json.loads(marker.read_text())
            data.pop("samples")
            # (absent from markers written before they recorded the versions)
            made_by = data.get("spfactory_version"), data.get("schema_version")
            result = TaskResult(**data)
        except (ValueError, KeyError, TypeError, AttributeError):  # a damaged marker: redo the task
            marker.unlink()
            continue
        if made_by != (spfactory.__version__, SCHEMA_VERSION):
            version, schema = made_by
            maker = f"spfactory {version}" if version else "an spfactory that recorded no version"
            raise OutputConflict(
                f"{output} holds shards made by {maker} (sample format {schema or 1}), and this is spfactory "
                f"{spfactory.__version__} (sample format {SCHEMA_VERSION}): resuming would mix samples of both in "
                "one dataset. Pass --overwrite to delete it and start again, or choose a new output folder."
            )
        intact = all(
            (output / s["path"]).exists() and (output / s["path"]).stat().st_size == s["bytes"] for s in result.shards
        )
        if result.recipe_hash == current_hash and intact:
            done[task.id] = result
    return done


def finalize(output: Path, pipeline: Pipeline, tasks: list[Task], results: dict[str, TaskResult], ran: int) -> dict:
    """Write rejects.jsonl, stats.json and manifest.json from the task markers, in plan order."""
    ordered = [results[t.id] for t in tasks if t.id in results]
    failed = [result for result in ordered if result.failed]
    with open(output / "rejects.jsonl.tmp", "w") as f:
        for result in ordered:
            for reject in result.rejects:
                f.write(json.dumps({"task": result.task, **reject}) + "\n")
    os.replace(output / "rejects.jsonl.tmp", output / "rejects.jsonl")

    totals: dict[str, dict] = {}
    for result in ordered:
        for name, numbers in result.stats.items():
            into = totals.setdefault(name, {})
            for key, value in numbers.items():
                if isinstance(value, dict):  # a stage's parts
                    for part, seconds in value.items():
                        into.setdefault(key, {}).setdefault(part, 0.0)
                        into[key][part] += seconds
                else:
                    into[key] = into.get(key, 0) + value
    targets = centroids.empty()
    for result in ordered:
        centroids.merge(targets, result.targets)
    stats = {
        "tasks": {"planned": len(tasks), "finished": len(ordered) - len(failed), "ran": ran, "failed": len(failed)},
        "samples": sum(r.samples for r in ordered),
        "rejected": sum(len(r.rejects) for r in ordered),
        "stages": totals,
        "targets": {**targets, "centre_share": centroids.centre_share(targets)},
    }
    _write_json_atomic(output / "stats.json", stats)

    versions = {"spfactory": spfactory.__version__, **_library_versions()}
    shards = [shard for result in ordered for shard in result.shards]
    splits: dict[str, int] = {}
    for shard in shards:
        splits[shard["split"]] = splits.get(shard["split"], 0) + shard["samples"]
    manifest = {
        "recipe": pipeline.recipe.model_dump(mode="json"),
        "recipe_hash": pipeline.hash,
        "complete": len(ordered) == len(tasks) and not failed,
        "versions": versions,
        "splits": splits,
        "shards": shards,
    }
    _write_json_atomic(output / "manifest.json", manifest)
    return stats


def _library_versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    found = {}
    for name in ("numpy", "webdataset", "pycocotools", "opencv-python-headless", "sapien", "trimesh", "torch"):
        try:
            found[name] = version(name)
        except PackageNotFoundError:
            pass
    return found


def run_recipe(recipe, overwrite: bool = False, progress: bool = True) -> dict:
    """Run (or resume) a validated recipe; returns the run's stats."""

    output = Path(recipe.output)
    pipeline = Pipeline(recipe)
    for stage in pipeline.stages:
        stage.check()  # before anything is written
    tasks = pipeline.plan()
    with claim_output(recipe, output, overwrite):  # two runs writing one folder would delete each other's parts
        return _run_tasks(recipe, pipeline, tasks, output, progress)


def _run_tasks(recipe, pipeline: Pipeline, tasks: list[Task], output: Path, progress: bool) -> dict:
    from spfactory.core.executors import executor_for

    results = finished_results(output, tasks, pipeline.hash)
    pending = [t for t in tasks if t.id not in results]
    for leftover in (output / "shards").glob("*.tmp"):
        leftover.unlink()  # partial tars of a killed run: their tasks are pending again
    executor = executor_for(recipe.executor)
    for result in executor.run(recipe, pending, output, progress=progress, skipped=len(results)):
        results[result.task] = result
    return finalize(output, pipeline, tasks, results, ran=len(pending))


def recipe_from_json(data: dict):
    return validate_recipe(data, origin="<recipe sent to a worker>")
