"""Executors run tasks: in this process, in a pool of worker processes, or on a Ray cluster.

What they run is a `Work`: a build's tasks (`BuildWork`: the engine's `run_task` with a pipeline
built once per worker) or any other kind (`spfactory query`'s rounds); the same pools, retries on
worker death and progress serve them all. Stages never know which executor runs them."""

from __future__ import annotations

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
import time
import traceback
from collections import Counter, deque
from collections.abc import Callable, Iterator
from concurrent.futures import FIRST_COMPLETED, ThreadPoolExecutor, wait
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
    """One kind of task an executor runs. It is pickled to each worker once per run; there `prepare()`
    builds what its tasks share (a pipeline and its models) before the first, and `run()` runs each task
    (from several threads at once with `tasks_per_worker` above 1)."""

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
    the rest when it ends (a source that reads fewer items than its size, a worker that reports nothing).
    Safe to call from several threads."""

    def __init__(self, bar: tqdm):
        self.bar, self.counted, self._lock = bar, Counter(), threading.Lock()

    def add(self, task: Task, n: int) -> None:
        with self._lock:
            n = min(n, task.size - self.counted[task.id])
            if n > 0:
                self.counted[task.id] += n
                self.bar.update(n)

    def restart(self, task: Task) -> None:
        """A task that will run again from scratch (its worker died): what it reported is taken back."""
        with self._lock:
            self.bar.update(-self.counted.pop(task.id, 0))

    def finish(self, task: Task) -> None:
        self.add(task, task.size)
        with self._lock:
            del self.counted[task.id]


class _Queue:
    """The tasks left to start, for workers that each run up to `per_worker` at once. The tasks of a
    worker that died go back to run alone, each in a worker of its own: a task that kills its worker
    then takes no other down with it, and is recorded as failed after `attempts` deaths."""

    def __init__(self, tasks: list[Task], per_worker: int, attempts: int):
        self.fresh, self.alone, self.tries = deque(tasks), deque(), Counter()
        self.per_worker, self.attempts = per_worker, attempts

    def __bool__(self) -> bool:
        return bool(self.fresh or self.alone)

    def next_for(self, running: list[Task]) -> Task | None:
        """The task a worker now running `running` starts next, if any."""
        if not running and self.alone:
            return self.alone.popleft()
        if self.fresh and len(running) < self.per_worker and not any(t.id in self.tries for t in running):
            return self.fresh.popleft()
        return None

    def lost(self, task: Task) -> bool:
        """`task`'s worker died: whether it has tries left (then it is queued again)."""
        self.tries[task.id] += 1
        if self.tries[task.id] >= self.attempts:
            return False
        self.alone.append(task)
        return True


class Executor:
    """Runs a work's tasks and yields (task, result) as each finishes, counting them on a progress bar.
    A worker runs up to `tasks_per_worker` tasks at once, each in a thread of its own. Used as a context
    manager, an executor keeps its workers between runs (`spfactory query`'s two rounds start them once)."""

    def __init__(self, workers: int, attempts: int = 3, tasks_per_worker: int = 1):
        self.workers, self.attempts, self.tasks_per_worker = workers, attempts, tasks_per_worker

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def close(self) -> None:
        """Stop the workers kept between runs."""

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
    takes only its own tasks with it: a fresh worker replaces it and each task is tried again
    (alone), up to `attempts` times in all, and then recorded as failed while the run goes on. An
    interrupted run (Ctrl-C) stops its workers; the tasks not started are never sent."""

    def __init__(self, workers: int, attempts: int = 3, tasks_per_worker: int = 1):
        super().__init__(workers, attempts, tasks_per_worker)
        self._kept: list[_Worker] | None = None  # inside `with`: the pool, between runs

    def __enter__(self):
        self._kept = []
        return self

    def close(self) -> None:
        for worker in self._kept or []:
            worker.stop()
        self._kept = None

    def _results(self, work, tasks, progress) -> Iterator[tuple[Task, Any]]:
        if self.workers == 1:
            yield from _in_threads(_Prepared(work), tasks, self.tasks_per_worker, progress)
            return
        # spawn, not fork: simulator and model libraries do not survive a fork reliably
        context = spawn_context(one_worker="executor.workers: 1")
        queue = _Queue(tasks, self.tasks_per_worker, self.attempts)
        workers = self._kept if self._kept is not None else []
        cores = cores_per_worker(self.workers)

        def fresh() -> _Worker:
            return _Worker(context, self.tasks_per_worker, cores)

        workers += [fresh() for _ in range(min(self.workers, len(tasks)) - len(workers))]
        try:
            while queue or any(w.tasks for w in workers):
                for i, worker in enumerate(workers):
                    while (task := queue.next_for(list(worker.tasks.values()))) is not None:
                        if not worker.tasks and (worker.dead or not worker.process.is_alive()):
                            worker.stop()  # a fresh one for a dead one, once there is work
                            workers[i] = worker = fresh()
                        worker.start(task, work)
                busy = [w for w in workers if w.tasks]
                ready = set(connection.wait([w.conn for w in busy] + [w.process.sentinel for w in busy]))
                for worker in busy:
                    if not {worker.conn, worker.process.sentinel} & ready:
                        continue
                    try:
                        yield from worker.receive(progress)
                    except (EOFError, OSError):  # it died mid-task (OSError: in the middle of a message)
                        # its pipe can close before the process is reaped, while is_alive() still says yes
                        lost, worker.tasks, worker.dead = list(worker.tasks.values()), {}, True
                        for task in lost:
                            progress.restart(task)
                            if not queue.lost(task):
                                reason = (
                                    f"its worker process died in each of {self.attempts} attempts ({worker.death()})"
                                )
                                yield task, work.failed(task, reason)
        finally:  # inside `with`, the workers that ended idle and alive are kept for the next run
            keep = [w for w in workers if self._kept is not None and not (w.tasks or w.dead)]
            for worker in workers:
                if worker not in keep:
                    worker.stop()
            if self._kept is not None:
                self._kept[:] = keep


def _in_threads(runner: _Prepared, tasks: list[Task], at_once: int, progress: _Progress) -> Iterator[tuple[Task, Any]]:
    """Tasks run in this process, up to `at_once` at a time in threads, in order as each finishes; the
    first error ends the run once the tasks already running have finished."""
    if at_once == 1:  # in the calling thread: some native libraries want it
        for task in tasks:
            yield task, runner.run(task, lambda n, task=task: progress.add(task, n))
        return
    todo, running = deque(tasks), {}
    with ThreadPoolExecutor(at_once, thread_name_prefix="task") as threads:
        while todo or running:
            while todo and len(running) < at_once:
                task = todo.popleft()
                running[threads.submit(runner.run, task, lambda n, task=task: progress.add(task, n))] = task
            done, _ = wait(running, return_when=FIRST_COMPLETED)
            for future in done:
                yield running.pop(future), future.result()


class _Prepared:
    """A work that prepares itself before its first task (so an error there is that task's error), once,
    however many threads run its tasks."""

    def __init__(self, work: Work):
        self.work, self._prepared, self._lock = work, False, threading.Lock()

    def run(self, task: Task, on_items: Callable[[int], None] = lambda n: None) -> Any:
        with self._lock:
            if not self._prepared:
                self.work.prepare()
                self._prepared = True
        return self.work.run(task, on_items)


class _Worker:
    """One worker process with a pipe of its own for tasks, progress and results: a death is pinned
    on the tasks it was running, and leaves no lock held that other workers need."""

    def __init__(self, context, tasks_at_once: int, cores: int):
        self.conn, theirs = context.Pipe()
        self.process = context.Process(target=_serve, args=(theirs, tasks_at_once, cores))
        self.process.start()
        theirs.close()  # only the worker holds its end: its death reads as end-of-file here
        self.tasks: dict[str, Task] = {}  # running, by id
        self.work: Work | None = None  # the work it was last sent
        self.dead = False

    def start(self, task: Task, work: Work) -> None:
        self.tasks[task.id] = task
        with contextlib.suppress(OSError):  # it just died: receive() finds out, and the task is tried again
            if self.work is not work:
                self.conn.send(work)
                self.work = work
            self.conn.send(task)

    def receive(self, progress: _Progress) -> list[tuple[Task, Any]]:
        """What the worker sent: progress (onto the bar), and the tasks that finished with their results,
        or a task's error, raised here; EOFError or OSError when the process died."""
        finished = []
        while self.conn.poll():
            kind, task_id, value, remote = self.conn.recv()
            if kind == "items":
                progress.add(self.tasks[task_id], value)
                continue
            task = self.tasks.pop(task_id)
            if kind == "error":
                value.add_note(f"in the worker process:\n{remote}")
                raise value
            finished.append((task, value))
        if not finished and not self.process.is_alive():  # dead, and something it started holds its pipe open
            raise EOFError
        return finished

    def death(self) -> str:
        self.process.join(5)
        code = self.process.exitcode
        return f"killed by {signal.Signals(-code).name}" if code is not None and code < 0 else f"exit code {code}"

    def stop(self) -> None:
        if not self.tasks:
            with contextlib.suppress(OSError):
                self.conn.send(None)
        else:  # stopped mid-task (the run failed or was interrupted): its partial output is redone next time
            self.process.terminate()
        self.process.join(10)
        if self.process.is_alive():
            self.process.kill()
            self.process.join()
        self.conn.close()


class SpawnError(UserError, RuntimeError):
    """Worker processes cannot start from this main script."""


def spawn_context(one_worker: str):
    """multiprocessing's spawn context, once its worker processes can start: each one first runs this
    process's main script again, from its file. A script read from stdin (`python -`) names a file
    that is not there, so every worker would die at start (and a `multiprocessing.Pool` would start
    new ones for ever): refuse with what to do instead. `one_worker` is the recipe setting that runs
    without workers."""
    main = sys.modules.get("__main__")
    path = getattr(main, "__file__", None)
    if getattr(main, "__spec__", None) is None and path is not None:  # spawn reruns it by path
        if not os.path.isabs(path):
            path = os.path.join(multiprocessing.process.ORIGINAL_DIR or os.getcwd(), path)
        if not os.path.isfile(path):
            raise SpawnError(
                f"worker processes cannot start: each one first runs your main script again from its file, "
                f"and {path!r} is no file (a script read from stdin?). Save the script to a file and run "
                f"`python your_script.py`, or use one process: {one_worker}."
            )
    return multiprocessing.get_context("spawn")


def cores_per_worker(workers: int) -> int:
    """Each of `workers` processes' share of this machine's cores."""
    return max(1, (os.cpu_count() or 1) // workers)


def use_cores(cores: int) -> None:
    """Size this process's native thread pools (OpenMP: torch, Arrow) to `cores`, unless the user set
    OMP_NUM_THREADS: processes that each take every core slow one another down (a CLIP-UNet forward
    with 2 torch threads beside another busy process on 2 cores: 0.79 s, with 1 thread: 0.04 s)."""
    os.environ.setdefault("OMP_NUM_THREADS", str(cores))
    torch = sys.modules.get("torch")
    if torch is not None:  # loaded before this call: tell it directly
        # OpenMP's syntax: one count per nesting level, "4" or "4,2"; one that is not a count gets the share
        outer = os.environ["OMP_NUM_THREADS"].split(",")[0].strip()
        torch.set_num_threads(int(outer) if outer.isdigit() and int(outer) > 0 else cores)


def _serve(conn, tasks_at_once: int, cores: int) -> None:
    """A worker process: runs the tasks it is sent (up to `tasks_at_once` at a time, in threads) until
    None comes, each with the work sent before it (prepared before its first task). The thread pools of
    the native libraries it loads (Arrow, torch, OpenMP) get its share of the cores, `cores`, as Ray
    gives each actor its num_cpus: workers that each take every core slow one another down."""
    use_cores(cores)  # before the work's modules load
    threading.Thread(target=_exit_with_parent, args=(os.getppid(),), daemon=True).start()
    runner, sending = None, threading.Lock()

    def send(kind: str, task: Task, value: Any, remote: str | None = None) -> None:
        with sending:  # one message at a time on the pipe
            conn.send((kind, task.id, value, remote))

    def run(runner: _Prepared, task: Task) -> None:
        try:
            send("done", task, runner.run(task, lambda n: send("items", task, n)))
        except Exception as error:
            try:
                send("error", task, error, traceback.format_exc())
            except Exception:  # an error that does not pickle
                send("error", task, RuntimeError(f"{type(error).__name__}: {error}"), traceback.format_exc())

    threads = ThreadPoolExecutor(tasks_at_once, thread_name_prefix="task") if tasks_at_once > 1 else None
    while True:
        try:
            task = conn.recv()
        except EOFError:  # the parent is gone
            return
        if task is None:
            return
        if isinstance(task, Work):  # sent between runs only: no task of the previous work is running
            runner = _Prepared(task)
            continue
        if threads is None:  # in the main thread: some native libraries want it
            run(runner, task)
        else:  # the parent sends no more than tasks_at_once before their results
            threads.submit(run, runner, task)


def _exit_with_parent(parent: int) -> None:
    """A killed run must not leave its workers computing on: leave when the parent is gone."""
    while os.getppid() == parent:
        time.sleep(1)
    os._exit(1)


class RayExecutor(Executor):
    """Tasks on `workers` runner actors of a Ray cluster, each preparing the work once (a build also
    serves each model stage from a pool of actors: `BuildWork`). The output folder must be on storage
    every node sees.

    A runner whose process dies is replaced by a fresh one, and each task it was running is tried
    again alone, up to `attempts` tries in all; then it is recorded as failed and the run goes on.
    When the run ends, or is interrupted, its actors are stopped: nothing computes on."""

    def __init__(
        self, workers: int, address: str | None, model_actors: int, attempts: int = 3, tasks_per_worker: int = 1
    ):
        super().__init__(workers, attempts, tasks_per_worker)
        self.address, self.model_actors = address, model_actors

    def _results(self, work, tasks, progress) -> Iterator[tuple[Task, Any]]:
        import ray

        if not ray.is_initialized():
            ray.init(address=self.address, log_to_driver=False, configure_logging=False)
        count = min(self.workers, len(tasks))
        needed = work.ray_needs(self.model_actors)
        _check_fits(ray, {"CPU": count * work.cpus + needed.get("CPU", 0.0), "GPU": needed.get("GPU", 0.0)})
        # model actors are restarted by Ray (their calls carry no task of their own); runners by this loop
        model_options = {"max_restarts": self.attempts - 1, "max_task_retries": self.attempts - 1}
        actors = work.start_on_ray(ray, self.model_actors, model_options)
        runner = ray.remote(num_cpus=work.cpus, max_concurrency=self.tasks_per_worker)(_Prepared)
        runners = [runner.remote(work) for _ in range(count)]
        actors += runners
        queue = _Queue(tasks, self.tasks_per_worker, self.attempts)
        running: dict = {}  # the call -> (its runner's place, the runner, the task)

        def on(place: int) -> list[Task]:
            return [task for i, _, task in running.values() if i == place]

        try:
            while queue or running:
                for place, actor in enumerate(runners):
                    while (task := queue.next_for(on(place))) is not None:
                        running[actor.run.remote(task)] = (place, actor, task)
                (done,), _ = ray.wait(list(running), num_returns=1)
                place, actor, task = running.pop(done)
                try:
                    result = ray.get(done)
                except ray.exceptions.RayActorError:
                    if runners[place] is actor:  # the first of its calls to tell: a fresh runner in its place
                        ray.kill(actor, no_restart=True)
                        runners[place] = runner.remote(work)
                        actors.append(runners[place])
                    if not queue.lost(task):
                        yield task, work.failed(task, f"its Ray worker process died in each of {self.attempts} tries")
                    continue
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
        return RayExecutor(
            config.workers, config.address, config.model_actors, config.task_attempts, config.tasks_per_worker
        )
    return LocalExecutor(config.workers, config.task_attempts, config.tasks_per_worker)
