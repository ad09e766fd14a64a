"""The `laion_parquet` source: image URLs from LAION-style metadata parquet, selected by caption
queries and/or the nearest neighbours of query embeddings (brute force over a `.npy`, or a faiss
index as LAION and clip-retrieval publish them).

The driver plans from the parquet footers only: a task is a piece of one file (a range of whole
row groups), so planning costs the same whatever the files hold. The caption match, the size
limits and the removal of duplicate URLs run in the task's `read()`, on the executor's workers.
A build removes duplicates within each piece; `spfactory query` (spfactory.photos.query) removes
them exactly across all files and writes the selection, which this source reads back as `path`.
"""

from __future__ import annotations

import re
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Literal

import numpy as np
from pydantic import Field, model_validator

from spfactory.core.components import Task, chunk_tasks
from spfactory.core.recipe import Params, RecipeError
from spfactory.core.registry import register
from spfactory.core.sample import Reject
from spfactory.photos.sources import SplitParams, UrlSource, new_sample

if TYPE_CHECKING:  # pyarrow takes a quarter of a second to import: only reading parquet needs it
    import pyarrow as pa

PAPER_QUERIES = ["living room", "bedroom", "kitchen"]  # what the paper retrieved from LAION
_ROWS_PER_READ = 65536  # parquet rows (and embedding rows) held in memory at a time
SIMILARITY = "similarity"  # the kNN cosine column of a query's output (read back as such)
QUERY_SUMMARY = "query.json"  # in a finished `spfactory query` output: `path` then takes every row


class KnnParams(Params):
    index: str | None = Field(
        None,
        description="faiss index: a file, or a clip-retrieval / autofaiss index folder holding image.index "
        "(and its metadata/ parts, whose rows in sorted file order are the index ids)",
    )
    embeddings: str | None = Field(
        None, description="instead of an index: .npy file of N x D embeddings, searched exactly (small sets)"
    )
    metadata: str | None = Field(
        None, description="parquet file or folder of parts with the N rows; default: the index folder's metadata/"
    )
    query_embeddings: str = Field(description=".npy file of Q x D query embeddings (e.g. CLIP text of the queries)")
    k: int = Field(100, ge=1, description="neighbours taken per query")
    min_similarity: float | None = Field(None, ge=-1, le=1, description="drop neighbours with a lower cosine")
    nprobe: int | None = Field(
        None, ge=1, description="IVF indexes: clusters searched per query (default: the index's)"
    )

    @model_validator(mode="after")
    def _one_set(self):
        if (self.index is None) == (self.embeddings is None):
            raise ValueError("give one of `index` (a faiss index) or `embeddings` (a .npy searched exactly)")
        if self.metadata is None and self.embeddings is not None:
            raise ValueError("`embeddings` needs `metadata`: the parquet rows the embeddings belong to")
        return self

    def metadata_path(self) -> Path:
        if self.metadata is not None:
            return Path(self.metadata)
        if not Path(self.index).is_dir():
            raise RecipeError(f"source.knn.metadata: {self.index} is an index file, not a folder: give `metadata`")
        return Path(self.index) / "metadata"


class LaionParams(SplitParams):
    path: str | None = Field(None, description="LAION-style metadata: a parquet file or a folder of parts")
    items_per_task: int = Field(
        256,
        ge=1,
        description="metadata rows per task, in whole row groups of one file (a bigger row group is one task); "
        "`spfactory query` writes row groups of this many selected rows, so a build from its output gets "
        "this many images per task",
    )
    val_fraction: float = Field(
        0.1, ge=0, le=1, description="share of tasks (the last pieces, in file order) in the val split"
    )
    limit: int | None = Field(None, ge=1, description="scan only the first this many metadata rows (a trial run)")
    url_column: str = Field("url", description="column of image URLs")
    caption_column: str = Field("caption", description="column of captions (matched against `queries`)")
    width_column: str = Field("width", description="column of image widths (used by min_width)")
    height_column: str = Field("height", description="column of image heights (used by min_height)")
    queries: list[str] = Field(PAPER_QUERIES, description="keep rows whose caption matches one of these; [] keeps all")
    match: Literal["words", "regex"] = Field(
        "words", description="words: whole words, any case, any spacing; regex: RE2 expressions, any case"
    )
    min_width: int | None = Field(None, ge=1, description="drop images listed as narrower than this")
    min_height: int | None = Field(None, ge=1, description="drop images listed as lower than this")
    knn: KnnParams | None = Field(None, description="also take the nearest neighbours of query embeddings")

    @model_validator(mode="after")
    def _something_to_read(self):
        if self.path is None and self.knn is None:
            raise ValueError("give `path` (metadata parquet), `knn` (an embedding index), or both")
        return self


@register("source")
class LaionParquet(UrlSource):
    """Image URLs from LAION-style metadata parquet: rows whose caption matches the queries,
    together with (optionally) the nearest neighbours of query embeddings. Each task is a piece of
    one file; a URL listed twice in a piece is taken once (`spfactory query` dedupes across files)."""

    name = "laion_parquet"
    Params = LaionParams

    def plan(self) -> list[Task]:
        tasks = chunk_tasks(self.pieces(), 1, self.params.val_fraction)
        for task in tasks:
            task.size = task.items[0]["rows"]  # the progress bar counts metadata rows
        return tasks

    def pieces(self) -> list[dict]:
        """The pieces to read, in file order: {"file", "row_groups": [first, stop), "first_row", "rows"
        (to read), "take" (rows whose caption matches, "captions"; every row, "all"; only the kNN
        rows, "knn"), "knn": [[row in file, cosine], ...]}."""
        p = self.params
        self.check_queries()
        files: dict[Path, dict] = {}  # one entry per file, however many of path / knn.metadata name it
        if p.path is not None:
            selection = (Path(p.path) / QUERY_SUMMARY).is_file()
            if selection and p.knn is not None:
                raise RecipeError(
                    f"source.path: {p.path} is the output of `spfactory query`, which holds the kNN rows already: "
                    "set source.knn to null"
                )
            for file in parquet_files(p.path):
                files[file.resolve()] = {"file": str(file), "take": "all" if selection else "captions", "knn": []}
        if p.knn is not None:
            metadata = [(file, _footer(file)) for file in parquet_files(p.knn.metadata_path())]
            chosen = knn_rows(p.knn, sum(footer.num_rows for _, footer in metadata))
            rows = np.array(sorted(chosen), np.int64)
            offset = 0
            for file, footer in metadata:
                mine = rows[(rows >= offset) & (rows < offset + footer.num_rows)]
                entry = files.setdefault(file.resolve(), {"file": str(file), "take": "knn", "knn": []})
                entry["knn"] = [[int(r - offset), chosen[int(r)]] for r in mine]
                offset += footer.num_rows
        pieces, budget = [], p.limit
        for entry in files.values():
            footer = _footer(Path(entry["file"]))
            self._check_columns(entry, footer.schema.to_arrow_schema().names)
            for piece in _row_group_ranges(footer, p.items_per_task):
                if budget is not None:
                    piece["rows"] = min(piece["rows"], budget)
                    budget -= piece["rows"]
                lo, hi = piece["first_row"], piece["first_row"] + piece["rows"]
                knn = [pair for pair in entry["knn"] if lo <= pair[0] < hi]
                if entry["take"] != "knn" or knn:
                    pieces.append({"file": entry["file"], **piece, "take": entry["take"], "knn": knn})
                if budget == 0:
                    return pieces
        return pieces

    def _check_columns(self, entry: dict, present: list[str]) -> None:
        p = self.params
        limits = [c for c, m in ((p.width_column, p.min_width), (p.height_column, p.min_height)) if m is not None]
        captions = [p.caption_column] if entry["take"] == "captions" and p.queries else []
        missing = [c for c in [p.url_column, *captions, *limits] if c not in present]
        if missing:
            raise RecipeError(
                f"source: {entry['file']} has no column {missing} (it has {present}); set the *_column keys"
            )

    def read(self, task: Task) -> Iterator:
        for piece in task.items:
            rows, damaged = self.select(piece)
            for groups, reason in damaged:  # damaged after planning: the rest of the piece goes on
                yield Reject(piece["file"], reason, {"file": piece["file"], "row_groups": groups}, stage="source")
            for row in rows.to_pylist():
                extra = {name: row[name] for name in ("caption", SIMILARITY) if row[name] is not None}
                if row["width"] and row["height"]:
                    extra["listed_size"] = [row["width"], row["height"]]
                yield new_sample("url", row["url"], **extra)

    def select(self, piece: dict) -> tuple[pa.Table, list[tuple[list[int], str]]]:
        """The piece's selected rows, each URL once (its first row in the piece), and its damaged row groups."""
        rows, damaged = self.matching(piece)
        return first_of_each_url(rows), damaged

    def matching(self, piece: dict) -> tuple[pa.Table, list[tuple[list[int], str]]]:
        """The piece's rows the query selects (`row_schema()`; `row` is the row number in its file), and the
        row groups that could not be read: ([first, stop), why) each, their rows left out."""
        import pyarrow as pa
        import pyarrow.compute as pc
        import pyarrow.parquet as pq

        p = self.params
        first, stop = piece["row_groups"]
        try:
            parquet = pq.ParquetFile(piece["file"])
        except (pa.ArrowException, OSError) as error:  # its footer was readable at planning
            return row_schema().empty_table(), [([first, stop], unreadable(piece["file"], first, stop, error))]
        present = parquet.schema_arrow.names
        names = {p.url_column: "url", p.caption_column: "caption", p.width_column: "width", p.height_column: "height"}
        columns = [c for c in dict.fromkeys([*names, SIMILARITY]) if c in present]
        knn_rows_, knn_sims = (np.array(v) for v in zip(*piece["knn"])) if piece["knn"] else (np.zeros(0),) * 2
        caption_filter = self._caption_filter() if piece["take"] == "captions" else None
        limits = [(c, m) for c, m in ((p.width_column, p.min_width), (p.height_column, p.min_height)) if m is not None]

        def match(batch: pa.RecordBatch, offset: int) -> pa.Table:
            """The selected rows of a batch whose first row is row `offset` of the file."""
            near = np.zeros(len(batch), bool)
            similarity = np.full(len(batch), np.nan)
            lo, hi = np.searchsorted(knn_rows_, [offset, offset + len(batch)])
            near[knn_rows_[lo:hi].astype(np.int64) - offset] = True
            similarity[knn_rows_[lo:hi].astype(np.int64) - offset] = knn_sims[lo:hi]
            mask = pa.array(near)
            if piece["take"] != "knn":
                mask = pc.or_(mask, caption_filter(batch) if caption_filter else pa.array(np.ones(len(batch), bool)))
            mask = pc.and_(mask, pc.is_valid(batch.column(p.url_column)))
            for column, minimum in limits:
                mask = pc.and_(mask, pc.greater_equal(batch.column(column), minimum))
            mask = pc.fill_null(mask, False)
            table = pa.Table.from_batches([batch]).filter(mask)
            picked = np.flatnonzero(mask.to_numpy(zero_copy_only=False))
            rows, sims = pa.array(picked + offset, pa.int64()), pa.array(similarity[picked], from_pandas=True)
            if SIMILARITY in table.column_names:  # a query's output read back: its cosines where kNN gave none
                sims = pc.coalesce(sims, table.column(SIMILARITY).cast(pa.float64()))
            out = {n: table.column(c) if c in table.column_names else pa.nulls(len(table)) for c, n in names.items()}
            for size in ("width", "height"):  # some LAION releases list sizes as floats, a few of them NaN
                if pa.types.is_floating(out[size].type):
                    whole = pc.round(out[size])
                    out[size] = pc.if_else(pc.is_finite(whole), whole, pa.scalar(None, whole.type))
            return pa.table({**out, SIMILARITY: sims, "row": rows}).cast(row_schema())

        kept, damaged, offset, left = [], [], piece["first_row"], piece["rows"]
        for group in range(first, stop):  # a row group at a time: a damaged one costs its own rows only
            if left == 0:
                break
            rows = min(parquet.metadata.row_group(group).num_rows, left)
            try:
                batches = parquet.iter_batches(_ROWS_PER_READ, row_groups=[group], columns=columns)
                selected, start = [], offset
                for batch in batches:
                    batch = batch.slice(0, offset + rows - start)
                    selected.append(match(batch, start))
                    start += len(batch)
                    if start == offset + rows:
                        break
                kept += selected
            except (pa.ArrowException, OSError) as error:
                damaged.append(([group, group + 1], unreadable(piece["file"], group, group + 1, error)))
            offset, left = offset + rows, left - rows
        return (pa.concat_tables(kept) if kept else row_schema().empty_table()), damaged

    def caption_pattern(self) -> str | None:
        """The RE2 expression (matched in any case) a caption must match; None: every caption."""
        p = self.params
        if not p.queries:
            return None
        if p.match == "words":
            words = [r"\s+".join(re.escape(word) for word in query.split()) for query in p.queries]
            return r"\b(?:" + "|".join(words) + r")\b"
        return "|".join(f"(?:{query})" for query in p.queries)

    def _caption_filter(self):
        p, pattern = self.params, self.caption_pattern()
        if pattern is None:
            return None
        import pyarrow as pa
        import pyarrow.compute as pc

        def keep(batch: pa.RecordBatch) -> pa.Array:
            try:
                return pc.match_substring_regex(batch.column(p.caption_column), pattern, ignore_case=True)
            except pa.ArrowInvalid as error:
                raise RecipeError(f"source.queries: not a valid regular expression: {error}") from None

        return keep

    def check_queries(self) -> None:
        """Refuse an invalid regular expression before any task runs."""
        import pyarrow as pa

        keep = self._caption_filter()
        if keep is not None:
            keep(pa.record_batch({self.params.caption_column: pa.array([""])}))


def unreadable(file: str, first: int, stop: int, error: Exception) -> str:
    """Why row groups [first, stop) of a file could not be read, on one line (Arrow's messages span several)."""
    groups = f"row group {first}" if stop == first + 1 else f"row groups {first}-{stop - 1}"
    return f"cannot read {file} {groups}: {' '.join(str(error).split()).rstrip('.')}"


def row_schema() -> pa.Schema:
    """What `LaionParquet.select` returns, whatever types the metadata's columns have."""
    import pyarrow as pa

    return pa.schema(
        [("url", pa.string()), ("caption", pa.string()), ("width", pa.int64()), ("height", pa.int64())]
        + [(SIMILARITY, pa.float64()), ("row", pa.int64())]
    )


def first_of_each_url(table: pa.Table) -> pa.Table:
    """The rows of `table` whose URL no earlier row has (vectorised: no Python loop over rows)."""
    import pyarrow as pa

    if len(table) == 0:
        return table
    numbered = table.append_column("_i", pa.array(np.arange(len(table))))
    first = numbered.group_by("url", use_threads=False).aggregate([("_i", "min")]).column("_i_min")
    return table.take(np.sort(first.to_numpy()))


def _footer(file: Path):
    import pyarrow as pa
    import pyarrow.parquet as pq

    try:
        return pq.read_metadata(file)
    except (pa.ArrowInvalid, OSError) as error:
        raise RecipeError(f"source: {file} is not a readable parquet file: {error}") from None


def _row_group_ranges(footer, rows_per_piece: int) -> Iterator[dict]:
    """Consecutive whole row groups adding up to at least `rows_per_piece` rows (the last: what is left)."""
    first, first_row, rows = 0, 0, 0
    for group in range(footer.num_row_groups):
        rows += footer.row_group(group).num_rows
        if rows >= rows_per_piece or group == footer.num_row_groups - 1:
            yield {"row_groups": [first, group + 1], "first_row": first_row, "rows": rows}
            first, first_row, rows = group + 1, first_row + rows, 0


def parquet_files(path: str | Path) -> list[Path]:
    """The parquet file at `path`, or the parts under the folder in sorted order; files and folders
    whose names start with . or _ are not data (Spark's and Hive's rule; a query keeps its state there)."""
    path = Path(path)
    if path.is_dir():
        files = [
            p for p in path.rglob("*.parquet") if not any(n.startswith((".", "_")) for n in p.relative_to(path).parts)
        ]
    else:
        files = [path] if path.is_file() else []
    if not files:
        raise RecipeError(f"source: no parquet file at {path}")
    return sorted(files)


def knn_rows(knn: KnnParams, listed: int) -> dict[int, float]:
    """Metadata row -> best cosine similarity, for the union of every query's `k` nearest rows;
    `listed` is how many metadata rows there are (the index must hold exactly as many vectors)."""
    queries = np.atleast_2d(np.load(knn.query_embeddings)).astype(np.float32)
    queries /= np.maximum(np.linalg.norm(queries, axis=1, keepdims=True), 1e-12)
    sims, rows = _search_index(knn, queries, listed) if knn.index else _search_exact(knn, queries, listed)
    chosen: dict[int, float] = {}
    for row, sim in zip(rows.ravel().tolist(), sims.ravel().tolist()):
        if row >= 0 and (knn.min_similarity is None or sim >= knn.min_similarity):
            chosen[row] = max(sim, chosen.get(row, -1.0))
    return chosen


def _search_index(knn: KnnParams, queries: np.ndarray, listed: int) -> tuple[np.ndarray, np.ndarray]:
    import faiss

    path = Path(knn.index) / "image.index" if Path(knn.index).is_dir() else Path(knn.index)
    if not path.is_file():
        raise RecipeError(f"source.knn.index: no faiss index at {path}")
    try:  # memory-mapped where the index type allows it: LAION's indexes are hundreds of GB
        index = faiss.read_index(str(path), faiss.IO_FLAG_MMAP | faiss.IO_FLAG_READ_ONLY)
    except RuntimeError:
        try:
            index = faiss.read_index(str(path))
        except RuntimeError as error:
            raise RecipeError(f"source.knn.index: {path} is not a faiss index: {error}") from None
    if index.ntotal != listed:
        raise RecipeError(
            f"source.knn: the index {path} holds {index.ntotal} vectors but its metadata has {listed} rows; "
            "they must be aligned (row i of the metadata parts, in sorted file order, is index id i)"
        )
    if index.d != queries.shape[1]:
        raise RecipeError(
            f"source.knn: the index {path} holds {index.d}-dimensional vectors but query_embeddings are "
            f"{queries.shape[1]}-dimensional"
        )
    if knn.nprobe is not None:
        faiss.ParameterSpace().set_index_parameter(index, "nprobe", knn.nprobe)
    scores, rows = index.search(queries, min(knn.k, index.ntotal))
    if index.metric_type == faiss.METRIC_L2:  # squared distance between unit vectors = 2 - 2 cos
        scores = 1 - scores / 2
    return scores, rows


def _search_exact(knn: KnnParams, queries: np.ndarray, listed: int) -> tuple[np.ndarray, np.ndarray]:
    embeddings = np.load(knn.embeddings, mmap_mode="r")  # memory-mapped: read in chunks below
    if embeddings.ndim != 2 or queries.shape[1] != embeddings.shape[1]:
        raise RecipeError(
            f"source.knn: embeddings {embeddings.shape} and query_embeddings {queries.shape} "
            "must be N x D and Q x D with the same D"
        )
    if listed != len(embeddings):
        raise RecipeError(f"source.knn: {len(embeddings)} embeddings but {listed} metadata rows; they must be aligned")
    k = min(knn.k, len(embeddings))
    best = np.full((len(queries), 0), -np.inf, np.float32)
    best_rows = np.zeros((len(queries), 0), np.int64)
    for start in range(0, len(embeddings), _ROWS_PER_READ):
        chunk = np.asarray(embeddings[start : start + _ROWS_PER_READ], np.float32)
        chunk = chunk / np.maximum(np.linalg.norm(chunk, axis=1, keepdims=True), 1e-12)
        sims = np.concatenate([best, queries @ chunk.T], axis=1)
        rows = np.concatenate(
            [best_rows, np.broadcast_to(np.arange(start, start + len(chunk)), (len(queries), len(chunk)))], axis=1
        )
        top = np.argpartition(-sims, k - 1, axis=1)[:, :k] if sims.shape[1] > k else np.argsort(-sims, axis=1)
        best, best_rows = np.take_along_axis(sims, top, 1), np.take_along_axis(rows, top, 1)
    return best, best_rows
