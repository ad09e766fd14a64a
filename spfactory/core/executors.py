"""Executors run tasks: in this process, in a pool of worker processes, or on a Ray cluster.

What they run is a `Work`: a build's tasks (`BuildWork`: the engine's `run_task` with a pipeline
built once per worker) or any other kind (`spfactory query`'s rounds); the same pools, retries on
worker death and progress serve them all. Stages never know which executor runs them."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import threading
import time
import traceback
from collections import Counter, deque
from collections.abc import Callable, Iterator
from dataclasses import asdict
from multiprocessing import connection
from pathlib import Path
from typing import Any

from tqdm import tqdm

from spfactory.core.components import Resources, Stage, Task
from spfactory.core.engine import Pipeline, recipe_from_json, run_task
from spfactory.core.errors import UserError
from spfactory.core.output import RejectLog, TaskResult
from spfactory.core.sample import Reject


class Work:
    """One kind of task an executor runs. It is pickled to each worker once; there `prepare()` builds
    what its tasks share (a pipeline and its models) before the first, and `run()` runs each task."""

    cpus: float = 1.0  # what one worker asks of a Ray cluster

    def prepare(self) -> None:
        pass

    def run(self, task: Task, on_items: Callable[[int], None]) -> Any:
        """Run `task`, reporting progress (in units of `task.size`) to `on_items`; its result."""
        raise NotImplementedError

    def failed(self, task: Task, reason: str) -> Any:
        """The result of a task whose worker process died in every attempt."""
        raise NotImplementedError

    def ray_needs(self, model_actors: int) -> dict[str, float]:
        """The CPUs and GPUs of the actors `start_on_ray` starts beside the runners."""
        return {}

    def start_on_ray(self, ray, model_actors: int, options: dict) -> list:
        """Start the actors the work needs on a Ray cluster besides its runners (before them: the runners
        are sent this work with their handles); those actors, stopped when the run ends."""
        return []


def progress_bar(name: str, tasks: list[Task], done: list[Task], unit: str, progress: bool) -> tqdm:
    """A bar over the sizes of `tasks`, `done` (those finished earlier) already counted."""
    described = f"{name} ({len(tasks)} tasks" + (f", {len(done)} already done)" if done else ")")
    total, initial = sum(t.size for t in tasks), sum(t.size for t in done)
    return tqdm(total=total, initial=initial, unit=unit, desc=described, disable=not progress, dynamic_ncols=True)


class _Progress:
    """Each task adds exactly its `size` to the bar: what its worker reports as it goes (at most that),
    the rest when it ends (a source that reads fewer items than its size, a worker that reports nothing)."""

    def __init__(self, bar: tqdm):
        self.bar, self.counted = bar, Counter()

    def add(self, task: Task, n: int) -> None:
        n = min(n, task.size - self.counted[task.id])
        if n > 0:
            self.counted[task.id] += n
            self.bar.update(n)

    def finish(self, task: Task) -> None:
        self.add(task, task.size)
        del self.counted[task.id]


class Executor:
    """Runs a work's tasks and yields (task, result) as each finishes, counting them on a progress bar."""

    def run(self, work: Work, tasks: list[Task], bar: tqdm) -> Iterator[tuple[Task, Any]]:
        if not tasks:
            return
        progress = _Progress(bar)
        for task, result in self._results(work, tasks, progress):
            progress.finish(task)
            yield task, result

    def _results(self, work: Work, tasks: list[Task], progress: _Progress) -> Iterator[tuple[Task, Any]]:
        raise NotImplementedError


class LocalExecutor(Executor):
    """Tasks in this process (`workers` 1) or in a pool of worker processes.

    In a pool, a worker that dies (a segfault in a native library, `os._exit`, the OOM killer)
    takes only its own task with it: a fresh worker replaces it and the task is tried again, up
    to `attempts` times in all, and then recorded as failed while the run goes on. An interrupted
    run (Ctrl-C) stops its workers; the tasks not started are never sent."""

    def __init__(self, workers: int, attempts: int = 3):
        self.workers, self.attempts = workers, attempts

    def _results(self, work, tasks, progress) -> Iterator[tuple[Task, Any]]:
        if self.workers == 1:
            work.prepare()
            for task in tasks:
                yield task, work.run(task, lambda n, task=task: progress.add(task, n))
            return
        # spawn, not fork: simulator and model libraries do not survive a fork reliably
        context = multiprocessing.get_context("spawn")
        todo, tries = deque(tasks), Counter()
        workers = [_Worker(context, work) for _ in range(min(self.workers, len(tasks)))]
        try:
            while todo or any(w.task for w in workers):
                for i, worker in enumerate(workers):
                    if worker.task is None and todo:
                        if (
                            worker.dead or not worker.process.is_alive()
                        ):  # a fresh one for a dead one, once there is work
                            worker.stop()
                            workers[i] = worker = _Worker(context, work)
                        worker.start(todo.popleft())
                busy = [w for w in workers if w.task]
                ready = set(connection.wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
                for worker in busy:
                    if not {worker.conn, worker.process.sentinel} & ready:
                        continue
                    task = worker.task
                    try:
                        result = worker.receive(progress)
                    except (EOFError, OSError):  # it died mid-task (OSError: in the middle of a message)
                        # its pipe can close before the process is reaped, while is_alive() still says yes
                        worker.task, worker.dead = None, True
                        tries[task.id] += 1
                        if tries[task.id] < self.attempts:
                            todo.appendleft(task)
                        else:
                            reason = f"its worker process died in each of {self.attempts} attempts ({worker.death()})"
                            yield task, work.failed(task, reason)
                    else:
                        if worker.task is None:
                            yield task, result
        finally:
            for worker in workers:
                worker.stop()


class _Worker:
    """One worker process with a pipe of its own for tasks, progress and results: a death is pinned
    on the task it was running, and leaves no lock held that other workers need."""

    def __init__(self, context, work: Work):
        self.conn, theirs = context.Pipe()
        self.process = context.Process(target=_serve, args=(work, theirs))
        self.process.start()
        theirs.close()  # only the worker holds its end: its death reads as end-of-file here
        self.task: Task | None = None
        self.dead = False

    def start(self, task: Task) -> None:
        self.task = task
        with contextlib.suppress(OSError):  # it just died: receive() finds out, and the task is tried again
            self.conn.send(task)

    def receive(self, progress: _Progress) -> Any:
        """What the worker sent: progress (onto the bar), then its task's result (`task` is None once it
        came) or the task's error, raised here; EOFError or OSError when the process died."""
        while self.conn.poll():
            kind, value, remote = self.conn.recv()
            if kind == "items":
                progress.add(self.task, value)
                continue
            self.task = None
            if kind == "error":
                value.add_note(f"in the worker process:\n{remote}")
                raise value
            return value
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
        else:  # stopped mid-task (the run failed or was interrupted): its partial output is redone next time
            self.process.terminate()
        self.process.join(10)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


def _serve(work: Work, conn) -> None:
    """A worker process: prepares the work once, then runs the tasks it is sent until None comes."""
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    prepared = False
    while True:
        try:
            task = conn.recv()
        except EOFError:  # the parent is gone
            return
        if task is None:
            return
        try:
            if not prepared:
                work.prepare()
                prepared = True
            result = work.run(task, lambda n: conn.send(("items", n, None)))
            conn.send(("done", result, None))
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
    """Tasks on `workers` runner actors of a Ray cluster, each preparing the work once (a build also
    serves each model stage from a pool of actors: `BuildWork`). The output folder must be on storage
    every node sees.

    An actor whose process dies is restarted by Ray and its call tried again, up to `attempts`
    tries; a task whose runner died in every try is recorded as failed, and a fresh runner goes on.
    When the run ends, or is interrupted, its actors are stopped: nothing computes on."""

    def __init__(self, workers: int, address: str | None, model_actors: int, attempts: int = 3):
        self.workers, self.address, self.model_actors, self.attempts = workers, address, model_actors, attempts

    def _results(self, work, tasks, progress) -> Iterator[tuple[Task, Any]]:
        import ray

        if not ray.is_initialized():
            ray.init(address=self.address, log_to_driver=False, configure_logging=False)
        options = {"max_restarts": self.attempts - 1, "max_task_retries": self.attempts - 1}
        count = min(self.workers, len(tasks))
        needed = work.ray_needs(self.model_actors)
        _check_fits(ray, {"CPU": count * work.cpus + needed.get("CPU", 0.0), "GPU": needed.get("GPU", 0.0)})
        actors = work.start_on_ray(ray, self.model_actors, options)
        runner = ray.remote(num_cpus=work.cpus, **options)(_Runner)
        idle = [runner.remote(work) for _ in range(count)]
        actors += idle
        todo, running = deque(tasks), {}
        try:
            while todo or running:
                while idle and todo:
                    actor, task = idle.pop(), todo.popleft()
                    running[actor.run.remote(task)] = (actor, task)
                (done,), _ = ray.wait(list(running), num_returns=1)
                actor, task = running.pop(done)
                try:
                    result = ray.get(done)
                except ray.exceptions.RayActorError:  # a fresh runner: that one has no restarts left
                    ray.kill(actor, no_restart=True)
                    actor = runner.remote(work)
                    actors.append(actor)
                    result = work.failed(
                        task, f"its Ray worker process died in every try Ray made (at most {self.attempts})"
                    )
                idle.append(actor)
                yield task, result
        finally:
            for actor in actors:
                ray.kill(actor, no_restart=True)


def _check_fits(ray, needed: dict[str, float]) -> None:
    """Refuse a layout the cluster cannot hold: Ray would wait for it forever, silently."""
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


class _Runner:
    """A Ray actor running a work's tasks, prepared once (lazily: an error there is the task's error)."""

    def __init__(self, work: Work):
        self.work, self.prepared = work, False

    def run(self, task: Task) -> Any:
        if not self.prepared:
            self.work.prepare()
            self.prepared = True
        return self.work.run(task, lambda n: None)


class BuildWork(Work):
    """A build's tasks: `run_task` with the recipe's pipeline, built once per worker (in this process, the
    one given). On Ray, every stage that loads a model (`resources.model`) runs in its own pool of
    `model_actors` actors, each asking for the CPUs and GPUs the stage declares and loading the model
    once; the runners run the other stages and send batches to the pools."""

    def __init__(self, pipeline: Pipeline, output: Path):
        self.recipe_json = pipeline.recipe.model_dump(mode="json")
        self.hash, self.output = pipeline.hash, Path(output)
        self.cpus = max([1.0, *(s.resources.cpus for s in pipeline.stages if not s.resources.model)])
        self.models: dict[int, Resources] = {i: s.resources for i, s in enumerate(pipeline.stages) if s.resources.model}
        self.pools: dict[int, list] = {}  # on Ray: model stage index -> its actors
        self.pipeline: Pipeline | None = pipeline

    def __getstate__(self) -> dict:
        return {**self.__dict__, "pipeline": None}  # a worker builds its own: stages with models do not travel

    def prepare(self) -> None:
        if self.pipeline is None:
            self.pipeline = Pipeline(recipe_from_json(self.recipe_json))
        for index, actors in self.pools.items():
            self.pipeline.stages[index] = _PooledStage(self.pipeline.stages[index], actors, offset=os.getpid())

    def run(self, task: Task, on_items: Callable[[int], None]) -> TaskResult:
        return run_task(self.pipeline, task, self.output, on_items=on_items)

    def failed(self, task: Task, reason: str) -> TaskResult:
        """A task that made nothing: a reject says why, and no marker is written, so a re-run tries it again."""
        rejects = RejectLog(self.output, task.id)
        rejects.append(asdict(Reject(task.id, reason, {"items": len(task.items)}, stage="worker")))
        return TaskResult(task.id, self.hash, [], rejects.close(), {}, failed=reason)

    def ray_needs(self, model_actors: int) -> dict[str, float]:
        return {
            "CPU": sum(model_actors * r.cpus for r in self.models.values()),
            "GPU": sum(model_actors * r.gpus for r in self.models.values()),
        }

    def start_on_ray(self, ray, model_actors: int, options: dict) -> list:
        self.pools = {
            index: [
                ray.remote(num_cpus=r.cpus, num_gpus=r.gpus, **options)(_StageActor).remote(self.recipe_json, index)
                for _ in range(model_actors)
            ]
            for index, r in self.models.items()
        }
        return [actor for actors in self.pools.values() for actor in actors]


class _StageActor:
    """One model stage, set up (model loaded) once, serving batches from task runners."""

    def __init__(self, recipe_json: dict, index: int):
        self.stage = Pipeline(recipe_from_json(recipe_json)).stages[index]
        self.stage.setup()

    def process(self, batch: list, task: Task) -> list:
        return list(self.stage.process(batch, task))


class _PooledStage:
    """Stands in for a model stage inside a task runner: its batches go to the stage's actors, in turn
    (starting at `offset`, so runners spread over the pool)."""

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


def executor_for(config) -> Executor:
    if config.kind == "ray":
        return RayExecutor(config.workers, config.address, config.model_actors, config.task_attempts)
    return LocalExecutor(config.workers, config.task_attempts)
