"""Executors run tasks: in this process, in a pool of worker processes, or on a Ray cluster.

All call the engine's `run_task` with a `Pipeline` built (and set up) once per worker;
stages never know which executor runs them."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
import traceback
from collections import Counter, deque
from collections.abc import Iterator
from dataclasses import asdict
from multiprocessing import connection
from pathlib import Path

from tqdm import tqdm

from spfactory.core.components import Stage, Task
from spfactory.core.engine import Pipeline, recipe_from_json, run_task
from spfactory.core.errors import UserError
from spfactory.core.output import RejectLog, TaskResult
from spfactory.core.recipe import recipe_hash
from spfactory.core.sample import Reject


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
    """Tasks in this process (`workers` 1) or in a pool of worker processes.

    In a pool, a worker that dies (a segfault in a native library, `os._exit`, the OOM killer)
    takes only its own task with it: a fresh worker replaces it and the task is tried again, up
    to `attempts` times in all, and then recorded as failed while the run goes on."""

    def __init__(self, workers: int, attempts: int = 3):
        self.workers, self.attempts = workers, attempts

    def _results(self, recipe, tasks, output, bar) -> Iterator[TaskResult]:
        if self.workers == 1:
            pipeline = Pipeline(recipe)
            for task in tasks:
                yield run_task(pipeline, task, output, on_items=bar.update)
            return
        # spawn, not fork: simulator and model libraries do not survive a fork reliably
        context = multiprocessing.get_context("spawn")
        recipe_json = recipe.model_dump(mode="json")
        todo, tries = deque(tasks), Counter()
        workers = [_Worker(context, recipe_json) for _ in range(min(self.workers, len(tasks)))]
        try:
            while todo or any(w.task for w in workers):
                for i, worker in enumerate(workers):
                    if worker.task is None and todo:
                        if (
                            worker.dead or not worker.process.is_alive()
                        ):  # a fresh one for a dead one, once there is work
                            worker.stop()
                            workers[i] = worker = _Worker(context, recipe_json)
                        worker.start(todo.popleft(), output)
                busy = [w for w in workers if w.task]
                ready = set(connection.wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
                for worker in busy:
                    if not {worker.conn, worker.process.sentinel} & ready:
                        continue
                    task = worker.task
                    try:
                        result = worker.receive(bar)
                    except (EOFError, OSError):  # it died mid-task (OSError: in the middle of a message)
                        # its pipe can close before the process is reaped, while is_alive() still says yes
                        worker.task, worker.dead = None, True
                        tries[task.id] += 1
                        if tries[task.id] < self.attempts:
                            todo.appendleft(task)
                        else:
                            reason = f"its worker process died in each of {self.attempts} attempts ({worker.death()})"
                            yield failed_result(recipe, task, output, reason)
                    else:
                        if result is not None:
                            yield result
        finally:
            for worker in workers:
                worker.stop()


def failed_result(recipe, task: Task, output: Path, reason: str) -> TaskResult:
    """A task that made nothing: a reject says why, and no marker is written, so a re-run tries it again."""
    rejects = RejectLog(output, task.id)
    rejects.append(asdict(Reject(task.id, reason, {"items": len(task.items)}, stage="worker")))
    return TaskResult(task.id, recipe_hash(recipe), [], rejects.close(), {}, failed=reason)


class _Worker:
    """One worker process with a pipe of its own for tasks, progress and results: a death is pinned
    on the task it was running, and leaves no lock held that other workers need."""

    def __init__(self, context, recipe_json: dict):
        self.conn, theirs = context.Pipe()
        self.process = context.Process(target=_serve, args=(recipe_json, theirs))
        self.process.start()
        theirs.close()  # only the worker holds its end: its death reads as end-of-file here
        self.task: Task | None = None
        self.dead = False

    def start(self, task: Task, output: Path) -> None:
        self.task = task
        with contextlib.suppress(OSError):  # it just died: receive() finds out, and the task is tried again
            self.conn.send((asdict(task), str(output)))

    def receive(self, bar: tqdm) -> TaskResult | None:
        """What the worker sent: progress (onto `bar`), then its task's result (None while it runs)
        or the task's error, raised here; EOFError or OSError when the process died."""
        while self.conn.poll():
            kind, value, remote = self.conn.recv()
            if kind == "items":
                bar.update(value)
                continue
            self.task = None
            if kind == "error":
                value.add_note(f"in the worker process:\n{remote}")
                raise value
            return TaskResult(**{k: v for k, v in value.items() if k != "samples"})
        if not self.process.is_alive():  # dead, and something it started holds its end of the pipe open
            raise EOFError
        return None

    def death(self) -> str:
        self.process.join(5)
        code = self.process.exitcode
        return f"killed by {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit code {code}"

    def stop(self) -> None:
        if self.task is None:
            with contextlib.suppress(OSError):
                self.conn.send(None)
        else:  # stopped mid-task (the run failed or was interrupted): its partial tars are redone next time
            self.process.terminate()
        self.process.join(10)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


def _serve(recipe_json: dict, conn) -> None:
    """A worker process: builds the pipeline once, then runs the tasks it is sent until None comes."""
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    pipeline = None
    while True:
        try:
            message = conn.recv()
        except EOFError:  # the parent is gone
            return
        if message is None:
            return
        task, output = message
        try:
            pipeline = pipeline or Pipeline(recipe_from_json(recipe_json))
            result = run_task(pipeline, Task(**task), Path(output), on_items=lambda n: conn.send(("items", n, None)))
            conn.send(("done", asdict(result), None))
        except Exception as error:
            try:
                conn.send(("error", error, traceback.format_exc()))
            except Exception:  # an error that does not pickle
                conn.send(("error", RuntimeError(f"{type(error).__name__}: {error}"), traceback.format_exc()))


def _exit_with_parent(parent: int) -> None:
    """A killed run must not leave its workers computing on: leave when the parent is gone."""
    while os.getppid() == parent:
        time.sleep(1)
    os._exit(1)


class RayExecutor(Executor):
    """Tasks on a Ray cluster. Every stage that loads a model (`resources.model`) runs in its
    own pool of `model_actors` actors, each asking for the CPUs and GPUs the stage declares and
    loading the model once; `workers` task runners run the other stages and send batches to the
    pools. The output folder must be on storage every node sees.

    An actor whose process dies is restarted by Ray and its call tried again, up to `attempts`
    tries; a task whose runner died in every try is recorded as failed, and a fresh runner goes on."""

    def __init__(self, workers: int, address: str | None, model_actors: int, attempts: int = 3):
        self.workers, self.address, self.model_actors, self.attempts = workers, address, model_actors, attempts

    def _results(self, recipe, tasks, output, bar) -> Iterator[TaskResult]:
        import ray

        if not ray.is_initialized():
            ray.init(address=self.address, log_to_driver=False, configure_logging=False)
        pipeline = Pipeline(recipe)
        recipe_json = recipe.model_dump(mode="json")
        retries = {"max_restarts": self.attempts - 1, "max_task_retries": self.attempts - 1}
        pools = {
            index: [
                ray.remote(num_cpus=stage.resources.cpus, num_gpus=stage.resources.gpus, **retries)(_StageActor).remote(
                    recipe_json, index
                )
                for _ in range(self.model_actors)
            ]
            for index, stage in enumerate(pipeline.stages)
            if stage.resources.model
        }
        cpus = max([1.0, *(s.resources.cpus for s in pipeline.stages if not s.resources.model)])
        count = min(self.workers, len(tasks))
        _check_fits(ray, {"CPU": count * cpus, "GPU": 0.0}, pipeline, self.model_actors)
        runner = ray.remote(num_cpus=cpus, **retries)(_TaskRunner)
        idle = [runner.remote(recipe_json, pools, i) for i in range(count)]
        todo, running = deque(tasks), {}
        while todo or running:
            while idle and todo:
                actor, task = idle.pop(), todo.popleft()
                running[actor.run.remote(asdict(task), str(output))] = (actor, task)
            (done,), _ = ray.wait(list(running), num_returns=1)
            actor, task = running.pop(done)
            try:
                result = TaskResult(**{k: v for k, v in ray.get(done).items() if k != "samples"})
            except ray.exceptions.RayActorError:  # a fresh runner: that one has no restarts left
                ray.kill(actor, no_restart=True)
                actor = runner.remote(recipe_json, pools, len(idle) + len(running))
                reason = f"its Ray worker process died in every try Ray made (at most {self.attempts})"
                result = failed_result(recipe, task, output, reason)
            idle.append(actor)
            bar.update(len(task.items))
            yield result


def _check_fits(ray, needed: dict[str, float], pipeline: Pipeline, model_actors: int) -> None:
    """Refuse a layout the cluster cannot hold: Ray would wait for it forever, silently."""
    for stage in pipeline.stages:
        if stage.resources.model:
            needed["CPU"] += model_actors * stage.resources.cpus
            needed["GPU"] += model_actors * stage.resources.gpus
    have = ray.cluster_resources()
    short = {k: (v, have.get(k, 0.0)) for k, v in needed.items() if v > have.get(k, 0.0)}
    if short:
        wanted = ", ".join(f"{v:g} {k} (the cluster has {h:g})" for k, (v, h) in short.items())
        raise RayLayoutError(
            f"this recipe on Ray needs {wanted}: executor.workers task runners plus executor.model_actors "
            "actors per model stage. Lower executor.workers or executor.model_actors, or add nodes."
        )


class RayLayoutError(UserError, RuntimeError):
    """The Ray cluster cannot hold the runners and model actors a recipe asks for."""


class _StageActor:
    """One model stage, set up (model loaded) once, serving batches from task runners."""

    def __init__(self, recipe_json: dict, index: int):
        self.stage = Pipeline(recipe_from_json(recipe_json)).stages[index]
        self.stage.setup()

    def process(self, batch: list, task: Task) -> list:
        return list(self.stage.process(batch, task))


class _PooledStage:
    """Stands in for a model stage inside a task runner: its batches go to the stage's actors."""

    def __init__(self, stage: Stage, actors: list, offset: int):
        self.name, self.backend, self.resources = stage.name, stage.backend, stage.resources
        self.timings: dict[str, float] = {}  # the actors' own split of their time stays with them
        self._actors, self._turn = actors, offset

    def setup(self) -> None:
        pass  # the actors hold the model

    def process(self, batch: list, task: Task) -> list:
        import ray

        self._turn += 1
        return ray.get(self._actors[self._turn % len(self._actors)].process.remote(batch, task))


class _TaskRunner:
    def __init__(self, recipe_json: dict, pools: dict[int, list], number: int):
        self.pipeline = Pipeline(recipe_from_json(recipe_json))
        for index, actors in pools.items():
            self.pipeline.stages[index] = _PooledStage(self.pipeline.stages[index], actors, number)

    def run(self, task: dict, output: str) -> dict:
        return asdict(run_task(self.pipeline, Task(**task), Path(output)))


def executor_for(config) -> Executor:
    if config.kind == "ray":
        return RayExecutor(config.workers, config.address, config.model_actors, config.task_attempts)
    return LocalExecutor(config.workers, config.task_attempts)
