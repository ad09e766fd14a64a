"""A whole run: build the pipeline, check its stages, plan, claim the output folder, hand the
pending tasks to the recipe's executor and finalise the folder from the task markers."""

from __future__ import annotations

from pathlib import Path

from spfactory.core.components import Task
from spfactory.core.engine import Pipeline
from spfactory.core.executors import BuildWork, executor_for, progress_bar
from spfactory.core.output import claim_output, finalize, finished_results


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
    results = finished_results(output, tasks, pipeline.hash)
    pending = [t for t in tasks if t.id not in results]
    for leftover in (output / "shards").glob("*.tmp"):
        leftover.unlink()  # partial tars of a killed run: their tasks are pending again
    if pending:
        done = [t for t in tasks if t.id in results]
        with progress_bar(recipe.name, tasks, done, "item", progress) as bar:
            samples = sum(r.samples for r in results.values())
            for _, result in executor_for(recipe.executor).run(BuildWork(pipeline, output), pending, bar):
                results[result.task] = result
                samples += result.samples
                bar.set_postfix(samples=samples, refresh=False)
    return finalize(output, recipe, tasks, results, ran=len(pending))
