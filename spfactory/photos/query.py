"""`spfactory query`: a `laion_parquet` source's selection alone (captions and/or kNN), written as
parquet parts that `laion_parquet` reads back as its `path`: run the query once, build many times.

Two rounds of tasks, on the recipe's executor (local processes or Ray):

  select   one task per piece of the metadata (the tasks `spfactory build` would run): the
           selected rows, each URL once per piece, go to .spfactory/select/<piece>.arrow, one record
           batch per URL bucket (a hash of the URL), rows in file order within it.
  dedupe   one task per bucket: its batch from every piece, in plan order, keeping each URL's
           first (file, row) occurrence, written as part-<bucket>.parquet in row groups of
           `items_per_task` rows (so a build from it gets that many images per task).

Every URL lands in one bucket, so the duplicates across all files are removed exactly, and no
process holds more than one bucket. Each task writes its file, then its marker; a rerun skips
tasks with a marker, so an interrupted query resumes, and `--overwrite` starts it again.
"""

from __future__ import annotations

import functools
import hashlib
import json
import math
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from tqdm import tqdm

from spfactory.core.errors import UserError
from spfactory.core.output import STATE_DIR, claim_output, write_json_atomic
from spfactory.photos.laion import QUERY_SUMMARY, LaionParams, LaionParquet, first_of_each_url, unreadable

ROWS_PER_BUCKET = 4_000_000  # metadata rows per URL bucket: a dedupe task holds at most this many


class QueryError(UserError, RuntimeError):
    """A query that cannot run: not a laion_parquet recipe, or its workers died."""


def run_query(recipe, out: Path, overwrite: bool = False, progress: bool = True) -> dict:
    """Run (or resume) the query of a validated recipe into `out`; returns its summary."""
    if recipe.source.kind != LaionParquet.name:
        raise QueryError(
            f"spfactory query runs a laion_parquet source's query; this recipe's source is {recipe.source.kind!r}"
        )
    out = Path(out)
    source = LaionParquet(recipe.source, recipe)
    pieces = source.pieces()
    buckets = max(1, math.ceil(sum(piece["rows"] for piece in pieces) / ROWS_PER_BUCKET))
    source_text = json.dumps(recipe.source.model_dump(mode="json", exclude={"kind"}))
    state = out / STATE_DIR
    with claim_output(recipe, out, overwrite):
        selected = _round(
            recipe,
            "select",
            [(source_text, piece, str(_piece_file(state, i)), buckets) for i, piece in enumerate(pieces)],
            [_piece_file(state, i).with_suffix(".json") for i in range(len(pieces))],
            sum(piece["rows"] for piece in pieces),
            lambda marker: marker["scanned"],
            progress,
        )
        parts = _round(
            recipe,
            "dedupe",
            [
                (source_text, [str(_piece_file(state, i)) for i in range(len(pieces))], selected, b, str(out))
                for b in range(buckets)
            ],
            [state / "dedupe" / f"{b:05d}.json" for b in range(buckets)],
            buckets,
            lambda marker: 1,
            progress,
        )
        rejects = [reject for marker in selected for reject in marker["rejects"]]
        with open(out / "rejects.jsonl", "w") as f:
            f.writelines(json.dumps(reject) + "\n" for reject in rejects)
        summary = {
            "pieces": len(pieces),
            "rows_scanned": sum(marker["scanned"] for marker in selected),
            "selected": sum(marker["rows"] for marker in parts),
            "duplicates": sum(marker["duplicates"] for marker in selected + parts),  # within and across pieces
            "rejected": len(rejects),
            "parts": [marker["part"] for marker in parts if marker["part"]],
        }
        write_json_atomic(out / QUERY_SUMMARY, summary)
    return summary


def _piece_file(state: Path, index: int) -> Path:
    return state / "select" / f"{index:06d}.arrow"


def _round(recipe, name: str, calls: list[tuple], markers: list[Path], total: int, size, progress: bool) -> list[dict]:
    """Run `name`'s calls whose marker is missing; every marker's contents, in call order."""
    done = {i: marker for i, marker in enumerate(map(_finished, markers)) if marker is not None}
    pending = [i for i in range(len(calls)) if i not in done]
    function = {"select": _select_task, "dedupe": _dedupe_task}[name]
    with tqdm(
        total=total,
        initial=sum(size(marker) for marker in done.values()),
        unit="row" if name == "select" else "bucket",
        desc=f"query {name} ({len(calls)} tasks" + (f", {len(done)} already done)" if done else ")"),
        disable=not progress,
        dynamic_ncols=True,
    ) as bar:
        for i, marker in _run_calls(recipe.executor, function, [(i, calls[i]) for i in pending]):
            write_json_atomic(markers[i], marker)
            done[i] = marker
            bar.update(size(marker))
    return [done[i] for i in range(len(calls))]


def _finished(marker: Path) -> dict | None:
    """A task's marker, if it is there and the file it wrote is too, at its recorded size."""
    if not marker.exists():
        return None
    try:
        done = json.loads(marker.read_text())
    except ValueError:  # damaged (a full disk): the task is redone
        return None
    written = Path(done["file"]) if done["file"] else None
    return done if written is None or (written.is_file() and written.stat().st_size == done["bytes"]) else None


def _run_calls(config, function: Callable, calls: list[tuple[int, tuple]]) -> Iterator[tuple[int, dict]]:
    """(index, result) of each call as it finishes: in this process, a pool of `workers` processes,
    or as Ray tasks (at most `workers` at a time)."""
    if not calls:
        return
    if config.kind == "ray":
        import ray

        if not ray.is_initialized():
            ray.init(address=config.address, log_to_driver=False, configure_logging=False)
        remote = ray.remote(num_cpus=1, max_retries=config.task_attempts - 1)(function)
        todo, running = list(calls), {}
        try:
            while todo or running:
                while todo and len(running) < config.workers:
                    i, args = todo.pop(0)
                    running[remote.remote(*args)] = i
                (ready,), _ = ray.wait(list(running), num_returns=1)
                yield running.pop(ready), ray.get(ready)
        finally:  # interrupted: leave no task computing on the cluster
            for ref in running:
                ray.cancel(ref)
    elif config.workers == 1 or len(calls) == 1:
        for i, args in calls:
            yield i, function(*args)
    else:
        import multiprocessing
        from concurrent.futures import ProcessPoolExecutor, as_completed
        from concurrent.futures.process import BrokenProcessPool

        context = multiprocessing.get_context("spawn")  # as the build's workers: no fork of loaded libraries
        pool = ProcessPoolExecutor(min(config.workers, len(calls)), mp_context=context)
        futures = {pool.submit(function, *args): i for i, args in calls}
        try:
            for future in as_completed(futures):
                yield futures[future], future.result()
        except BrokenProcessPool:
            raise QueryError(
                "a query worker process died (killed, or out of memory); run the same command again: "
                "the finished tasks are kept"
            ) from None
        finally:  # interrupted: the tasks not started are dropped, not run to the end
            pool.shutdown(cancel_futures=True)


@functools.cache
def _source(source_text: str) -> LaionParquet:
    """The source from its parameters alone: a worker then starts without loading every component."""
    return LaionParquet(LaionParams.model_validate_json(source_text), None)


def bucket_of(url: str, buckets: int) -> int:
    """A URL's bucket: the same in every process and on every machine (unlike hash())."""
    return int.from_bytes(hashlib.sha1(url.encode()).digest()[:8], "little") % buckets


def _select_task(source_text: str, piece: dict, path: str, buckets: int) -> dict:
    """One piece's selected rows into `path`, an Arrow IPC file with one record batch per bucket (its
    footer is a list of offsets, so a dedupe task reads its batch of each of thousands of pieces
    without parsing a parquet footer per row group); its marker."""
    import pyarrow as pa
    import pyarrow.compute as pc

    try:
        listed = _source(source_text).matching(piece)
    except (pa.ArrowException, OSError) as error:  # a damaged part: recorded, and the query goes on
        return {
            "scanned": piece["rows"],
            "rows": 0,
            "duplicates": 0,
            "groups": {},
            "rejects": [{"key": piece["file"], "reason": unreadable(piece, error), "stage": "query"}],
            "file": None,
        }
    rows = first_of_each_url(listed)
    rows = rows.append_column("origin_file", pa.array([piece["file"]] * len(rows), pa.string()))
    rows = rows.append_column(
        "bucket", pa.array([bucket_of(url, buckets) for url in rows.column("url").to_pylist()], pa.int32())
    )
    rows = rows.take(pc.sort_indices(rows, [("bucket", "ascending"), ("row", "ascending")])).combine_chunks()
    groups = {}
    tmp = Path(path + ".tmp")
    tmp.parent.mkdir(parents=True, exist_ok=True)
    with pa.OSFile(str(tmp), "wb") as sink, pa.ipc.new_file(sink, rows.schema) as writer:
        bucket_column = rows.column("bucket").to_numpy()
        for bucket in np.unique(bucket_column).tolist():
            start, stop = np.searchsorted(bucket_column, [bucket, bucket + 1])
            groups[str(bucket)] = len(groups)
            writer.write_batch(rows.slice(start, stop - start).to_batches()[0])
    tmp.replace(path)
    marker = {"scanned": piece["rows"], "rows": len(rows), "duplicates": len(listed) - len(rows), "groups": groups}
    return {**marker, "rejects": [], **_written(path)}


def _dedupe_task(source_text: str, pieces: list[str], markers: list[dict], bucket: int, out: str) -> dict:
    """Bucket `bucket` of every piece, each URL once (its first occurrence in plan order), into a part."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    batches = [
        pa.ipc.open_file(pa.memory_map(path)).get_batch(marker["groups"][str(bucket)])
        for path, marker in zip(pieces, markers)
        if str(bucket) in marker["groups"]
    ]
    if not batches:
        return {"rows": 0, "duplicates": 0, "part": None, "file": None}
    rows = pa.Table.from_batches(batches)
    unique = first_of_each_url(rows)
    p = _source(source_text).params
    # the recipe's own column names, so the same recipe reads the output back (`--set source.path=...`)
    names = {"url": p.url_column, "caption": p.caption_column, "width": p.width_column, "height": p.height_column}
    unique = unique.drop_columns(["bucket"])
    unique = unique.rename_columns([{**names, "row": "origin_row"}.get(c, c) for c in unique.column_names])
    part = Path(out) / f"part-{bucket:05d}.parquet"
    tmp = part.with_name(part.name + ".tmp")
    pq.write_table(unique, tmp, row_group_size=p.items_per_task)
    tmp.replace(part)
    return {"rows": len(unique), "duplicates": len(rows) - len(unique), "part": part.name, **_written(part)}


def _written(path: str | Path) -> dict:
    return {"file": str(path), "bytes": Path(path).stat().st_size}
