"""Executors run tasks: in this process, in a pool of worker processes, or on a Ray cluster.

All call the engine's `run_task` with a `Pipeline` built (and set up) once per worker;
stages never know which executor runs them."""

from __future__ import annotations

import multiprocessing
import os
import queue
import threading
import time
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from dataclasses import asdict
from pathlib import Path

from tqdm import tqdm

from spfactory.core.engine import Pipeline, Task, TaskResult, recipe_from_json, run_task


class Executor:
    """Runs tasks and yields their results as they finish, with a progress bar over items."""

    def run(self, recipe, tasks: list[Task], output: Path, progress: bool, skipped: int = 0) -> Iterator[TaskResult]:
        if not tasks:
            return
        bar = tqdm(
            total=sum(len(t.items) for t in tasks),
            unit="item",
            desc=f"{recipe.name} ({len(tasks)} tasks" + (f", {skipped} already done)" if skipped else ")"),
            disable=not progress,
            dynamic_ncols=True,
        )
        samples = 0
        with bar:
            for result in self._results(recipe, tasks, output, bar):
                samples += result.samples
                bar.set_postfix(samples=samples, refresh=False)
                yield result

    def _results(self, recipe, tasks: list[Task], output: Path, bar: tqdm) -> Iterator[TaskResult]:
        raise NotImplementedError


class LocalExecutor(Executor):
    def __init__(self, workers: int):
        self.workers = workers

    def _results(self, recipe, tasks, output, bar) -> Iterator[TaskResult]:
        if self.workers == 1:
            pipeline = Pipeline(recipe)
            for task in tasks:
                yield run_task(pipeline, task, output, on_items=bar.update)
            return
        # spawn, not fork: simulator and model libraries do not survive a fork reliably
        context = multiprocessing.get_context("spawn")
        ticks = context.Queue()
        recipe_json = recipe.model_dump(mode="json")
        with ProcessPoolExecutor(
            self.workers, mp_context=context, initializer=_init_worker, initargs=(recipe_json, ticks)
        ) as pool:
            pending = {pool.submit(_run_in_worker, asdict(task), str(output)) for task in tasks}
            while pending:
                finished, pending = wait(pending, timeout=0.2, return_when=FIRST_COMPLETED)
                _drain(ticks, bar)
                for future in finished:
                    yield TaskResult(**{k: v for k, v in future.result().items() if k != "samples"})
            _drain(ticks, bar)


def _drain(ticks, bar) -> None:
    while True:
        try:
            bar.update(ticks.get_nowait())
        except queue.Empty:
            return


_worker_pipeline: Pipeline | None = None
_worker_ticks = None


def _init_worker(recipe_json: dict, ticks) -> None:
    global _worker_pipeline, _worker_ticks
    _worker_pipeline = Pipeline(recipe_from_json(recipe_json))
    _worker_ticks = ticks
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()


def _exit_with_parent(parent: int) -> None:
    """A killed run must not leave its workers computing on: leave when the parent is gone."""
    while os.getppid() == parent:
        time.sleep(1)
    os._exit(1)


def _run_in_worker(task: dict, output: str) -> dict:
    result = run_task(_worker_pipeline, Task(**task), Path(output), on_items=_worker_ticks.put)
    return asdict(result)


class RayExecutor(Executor):
    """Tasks on a Ray cluster: `workers` actors each hold the pipeline (models set up once per
    actor) and ask for the most CPUs and GPUs any stage declares. The output folder must be
    on storage every node sees."""

    def __init__(self, workers: int, address: str | None):
        self.workers, self.address = workers, address

    def _results(self, recipe, tasks, output, bar) -> Iterator[TaskResult]:
        import ray
        from ray.util import ActorPool

        if not ray.is_initialized():
            ray.init(address=self.address, log_to_driver=False, configure_logging=False)
        pipeline = Pipeline(recipe)
        cpus = max([1.0, *(s.resources.cpus for s in pipeline.stages)])
        gpus = max([0.0, *(s.resources.gpus for s in pipeline.stages)])
        actor = ray.remote(num_cpus=cpus, num_gpus=gpus)(_PipelineActor)
        recipe_json = recipe.model_dump(mode="json")
        pool = ActorPool([actor.remote(recipe_json) for _ in range(min(self.workers, len(tasks)))])
        sizes = {t.id: len(t.items) for t in tasks}
        for result in pool.map_unordered(lambda a, t: a.run.remote(asdict(t), str(output)), tasks):
            bar.update(sizes[result["task"]])
            yield TaskResult(**{k: v for k, v in result.items() if k != "samples"})


class _PipelineActor:
    def __init__(self, recipe_json: dict):
        self.pipeline = Pipeline(recipe_from_json(recipe_json))

    def run(self, task: dict, output: str) -> dict:
        return asdict(run_task(self.pipeline, Task(**task), Path(output)))


def executor_for(config) -> Executor:
    if config.kind == "ray":
        return RayExecutor(config.workers, config.address)
    return LocalExecutor(config.workers)
