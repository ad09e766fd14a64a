"""The laion_parquet source: pieces planned from the parquet footers, the selection run in each
task's read(), kNN by brute force and through a faiss index; `spfactory query` (test_laion_query.py)."""

from __future__ import annotations

import numpy as np
import pyarrow as pa
import pyarrow.parquet as pq
import pytest

from spfactory.core.recipe import RecipeError, validate_recipe
from spfactory.core.sample import hashed_key
from spfactory.photos import laion as laion_module
from spfactory.photos.laion import LaionParquet, knn_rows

ROWS = [  # url, caption, width, height
    ("http://a/0.jpg", "Cozy LIVING   room with a sofa", 640, 480),
    ("http://a/1.jpg", "bedrooms for sale", 640, 480),
    ("http://a/2.jpg", "a modern kitchen.", 800, 600),
    ("http://a/3.jpg", None, 640, 480),
    ("http://a/4.jpg", "kitchenette", 640, 480),
    (None, "bedroom without a url", 640, 480),
    ("http://a/0.jpg", "the same url again: bedroom", 640, 480),
    ("http://a/7.jpg", "a narrow bedroom", 100, 500),
]


def write_parts(folder, rows, names=("url", "caption", "width", "height"), parts=2, row_group_size=2) -> str:
    folder.mkdir(parents=True, exist_ok=True)
    per_part = -(-len(rows) // parts)
    for part in range(parts):
        chunk = rows[part * per_part : (part + 1) * per_part]
        columns = {name: [row[i] for row in chunk] for i, name in enumerate(names)}
        pq.write_table(pa.table(columns), folder / f"part-{part:05d}.parquet", row_group_size=row_group_size)
    return str(folder)


def recipe_with(executor: dict | None = None, **params):
    return validate_recipe(
        {
            "name": "t",
            "output": "unused",
            "categories": ["vase"],
            "executor": executor or {},
            "source": {"kind": "laion_parquet", **params},
            "stages": [{"stage": "download"}],
        }
    )


def laion(**params) -> LaionParquet:
    recipe = recipe_with(**params)
    return LaionParquet(recipe.source, recipe)


def planned_urls(source: LaionParquet) -> list[str]:
    """What the tasks' read() yields, task after task (as a build's workers would see it)."""
    return [sample.meta["source"]["uri"] for task in source.plan() for sample in source.read(task)]


@pytest.fixture
def small_reads(monkeypatch):
    """Read parquet and embeddings 2 rows at a time, so batching and merging are exercised."""
    monkeypatch.setattr(laion_module, "_ROWS_PER_READ", 2)


def test_caption_queries_run_in_the_tasks(tmp_path, small_reads):
    path = write_parts(tmp_path / "meta", ROWS)
    # a/0 is in both files: a build dedupes within a piece only (spfactory query dedupes across files)
    assert planned_urls(laion(path=path)) == ["http://a/0.jpg", "http://a/2.jpg", "http://a/0.jpg", "http://a/7.jpg"]
    assert planned_urls(laion(path=path, min_width=200)) == ["http://a/0.jpg", "http://a/2.jpg", "http://a/0.jpg"]
    assert planned_urls(laion(path=path, min_height=490)) == ["http://a/2.jpg", "http://a/7.jpg"]
    assert planned_urls(laion(path=path, queries=["kitchen\\w*"], match="regex")) == [
        "http://a/2.jpg",
        "http://a/4.jpg",
    ]
    assert planned_urls(laion(path=path, limit=3)) == ["http://a/0.jpg", "http://a/2.jpg"]  # the first 3 rows
    one_file = write_parts(tmp_path / "one", ROWS, parts=1)
    assert len(planned_urls(laion(path=one_file, queries=[]))) == 6  # every row with a url, a/0 once
    with pytest.raises(RecipeError, match="not a valid regular expression"):
        laion(path=path, queries=["("], match="regex").plan()


def test_tasks_are_row_group_ranges_from_the_footers(tmp_path):
    rows = [(f"http://b/{i}.jpg", "kitchen", 640, 480) for i in range(10)]
    path = write_parts(tmp_path / "meta", rows, parts=1)  # 5 row groups of 2 rows
    source = laion(path=path, items_per_task=3, val_fraction=0.34)
    tasks = source.plan()
    assert [(t.id, t.split) for t in tasks] == [
        ("train-000000", "train"),
        ("train-000001", "train"),
        ("val-000000", "val"),
    ]
    assert [t.items[0]["row_groups"] for t in tasks] == [[0, 2], [2, 4], [4, 5]]
    assert [(t.items[0]["first_row"], t.items[0]["rows"]) for t in tasks] == [(0, 4), (4, 4), (8, 2)]
    assert [t.size for t in tasks] == [4, 4, 2]  # the progress bar counts metadata rows
    assert [s.meta["source"]["uri"] for s in source.read(tasks[2])] == ["http://b/8.jpg", "http://b/9.jpg"]
    assert [[len(t.items[0]["knn"])] for t in tasks] == [[0]] * 3
    assert laion(path=path, items_per_task=3).plan()[0].items == tasks[0].items  # the same plan again: resumable
    limited = laion(path=path, items_per_task=3, limit=5).plan()
    assert [(t.items[0]["row_groups"], t.items[0]["rows"]) for t in limited] == [([0, 2], 4), ([2, 4], 1)]


def test_items_and_samples(tmp_path):
    path = write_parts(tmp_path / "meta", ROWS, parts=1)
    source = laion(path=path)
    [task] = source.plan()
    selected, damaged = source.select(task.items[0])
    rows = selected.to_pylist()
    assert damaged == []
    assert rows[0] == {
        "url": "http://a/0.jpg",
        "caption": "Cozy LIVING   room with a sofa",
        "width": 640,
        "height": 480,
        "similarity": None,
        "row": 0,
    }
    assert [row["row"] for row in rows] == [0, 2, 7]  # row 6 repeats row 0's url
    sample = next(source.read(task))
    assert sample.key == hashed_key("http://a/0.jpg") and sample.files == {}
    assert sample.meta["source"] == {"kind": "url", "uri": "http://a/0.jpg"}
    assert sample.meta["extra"] == {"caption": "Cozy LIVING   room with a sofa", "listed_size": [640, 480]}


def test_column_names_are_configurable_and_checked_at_plan(tmp_path):
    path = write_parts(tmp_path / "meta", ROWS, names=("URL", "TEXT", "W", "H"))
    source = laion(
        path=path, url_column="URL", caption_column="TEXT", width_column="W", height_column="H", min_width=200
    )
    assert planned_urls(source) == ["http://a/0.jpg", "http://a/2.jpg", "http://a/0.jpg"]
    with pytest.raises(RecipeError, match=r"part-00000.parquet has no column \['url', 'caption'\]"):
        laion(path=path).plan()


def test_unreadable_part_is_a_clear_error(tmp_path):
    folder = tmp_path / "meta"
    write_parts(folder, ROWS)
    (folder / "part-00001.parquet").write_bytes(b"not parquet at all")
    with pytest.raises(RecipeError, match="part-00001.parquet is not a readable parquet file"):
        laion(path=str(folder)).plan()
    (folder / ".spfactory").mkdir()  # hidden folders (a query's state) are not data
    pq.write_table(pa.table({"x": [1]}), folder / ".spfactory" / "state.parquet")
    assert laion_module.parquet_files(folder) == [folder / "part-00000.parquet", folder / "part-00001.parquet"]


def test_sizes_listed_as_floats_and_missing_columns_read_as_one_schema(tmp_path):
    folder = tmp_path / "meta"
    folder.mkdir()
    pq.write_table(
        pa.table({"url": ["http://f/0.jpg", "http://f/1.jpg"], "WIDTH": [640.0, float("nan")]}), folder / "a.parquet"
    )
    source = laion(path=str(folder), queries=[], width_column="WIDTH")
    [task] = source.plan()
    rows, _ = source.select(task.items[0])
    assert rows.schema == laion_module.row_schema()  # no caption or height column: nulls of the same types
    assert rows.column("width").to_pylist() == [640, None]
    assert [s.meta["extra"] for s in source.read(task)] == [{}, {}]


# --------------------------------------------------------------------------- kNN, exact

EMBEDDINGS = np.array([[1, 0, 0], [0.9, 0.1, 0], [0, 1, 0], [0, 0.8, 0.2], [0, 0, 1], [-1, 0, 0]], np.float32)
QUERIES = np.array([[2, 0, 0], [0, 1, 0]], np.float32)  # norms differ: cosine does not care


def knn_files(tmp_path, rows: int = 6) -> dict:
    np.save(tmp_path / "emb.npy", EMBEDDINGS[:rows])
    np.save(tmp_path / "queries.npy", QUERIES)
    metadata = write_parts(tmp_path / "knn-meta", [(f"http://k/{i}.jpg", f"picture {i}", 640, 480) for i in range(6)])
    return {
        "embeddings": str(tmp_path / "emb.npy"),
        "query_embeddings": str(tmp_path / "queries.npy"),
        "metadata": metadata,
    }


def test_knn_takes_the_union_of_each_querys_neighbours(tmp_path, small_reads):
    files = knn_files(tmp_path)
    found = knn_rows(laion(knn={**files, "k": 2}).params.knn, 6)
    assert sorted(found) == [0, 1, 2, 3]  # q0 -> rows 0, 1; q1 -> rows 2, 3
    assert found[0] == pytest.approx(1.0) and found[1] == pytest.approx(0.9 / np.hypot(0.9, 0.1))
    assert found[3] == pytest.approx(0.8 / np.hypot(0.8, 0.2))
    strict = laion(knn={**files, "k": 2, "min_similarity": 0.98}).params.knn
    assert sorted(knn_rows(strict, 6)) == [0, 1, 2]
    source = laion(knn={**files, "k": 2})
    assert planned_urls(source) == [f"http://k/{i}.jpg" for i in range(4)]
    assert len(source.plan()) == 2  # only pieces holding a neighbour become tasks


def test_knn_and_captions_together(tmp_path, small_reads):
    files = knn_files(tmp_path)
    captions = write_parts(
        tmp_path / "meta", [("http://k/1.jpg", "a kitchen", 1, 1), ("http://a/9.jpg", "bedroom", 1, 1)]
    )
    source = laion(path=captions, knn={**files, "k": 2})
    samples = [s for task in source.plan() for s in source.read(task)]
    assert [s.meta["source"]["uri"] for s in samples] == [
        "http://k/1.jpg",
        "http://a/9.jpg",
        "http://k/0.jpg",
        "http://k/1.jpg",  # in another file: a build dedupes within each piece
        "http://k/2.jpg",
        "http://k/3.jpg",
    ]
    assert "similarity" not in samples[0].meta["extra"] and samples[2].meta["extra"]["similarity"] == pytest.approx(1)


def test_knn_over_the_captioned_files_themselves_takes_each_row_once(tmp_path, small_reads):
    files = knn_files(tmp_path)  # captions "picture i": no caption matches "picture 4", kNN finds rows 0-3
    source = laion(path=files["metadata"], queries=["picture 4"], knn={**files, "k": 2})
    assert sorted(planned_urls(source)) == [f"http://k/{i}.jpg" for i in range(5)]


def test_knn_misaligned_embeddings_are_refused(tmp_path):
    files = knn_files(tmp_path, rows=5)
    with pytest.raises(RecipeError, match="5 embeddings but 6 metadata rows"):
        laion(knn=files).plan()


# --------------------------------------------------------------------------- kNN, faiss index


def index_folder(tmp_path, factory: str = "IVF16,Flat", metric=None, drop_rows: int = 0, dim: int = 32):
    """A clip-retrieval style index folder: image.index over 3000 random unit vectors and
    metadata/ parts in id order; rows 17, 1234 and 2999 lie near query 0, rows 500 and 501 near query 1."""
    import faiss

    rng = np.random.default_rng(0)
    vectors = rng.normal(size=(3000, dim)).astype(np.float32)
    queries = rng.normal(size=(2, dim)).astype(np.float32)
    queries /= np.linalg.norm(queries, axis=1, keepdims=True)
    for row, query, noise in [(17, 0, 0.02), (1234, 0, 0.05), (2999, 0, 0.08), (500, 1, 0.03), (501, 1, 0.06)]:
        vectors[row] = queries[query] + noise * rng.normal(size=dim)
    vectors /= np.linalg.norm(vectors, axis=1, keepdims=True)
    metric = faiss.METRIC_INNER_PRODUCT if metric is None else metric
    index = faiss.index_factory(dim, factory, metric)
    index.train(vectors)
    index.add(vectors)
    folder = tmp_path / "index"
    folder.mkdir()
    faiss.write_index(index, str(folder / "image.index"))
    urls = [(f"http://i/{i}.jpg", f"photo {i}", 640, 480) for i in range(3000 - drop_rows)]
    write_parts(folder / "metadata", urls, parts=3, row_group_size=500)
    np.save(tmp_path / "queries.npy", queries)
    return {"index": str(folder), "query_embeddings": str(tmp_path / "queries.npy")}, vectors, queries


def test_faiss_index_folder_finds_the_planted_neighbours(tmp_path):
    knn, vectors, queries = index_folder(tmp_path)
    source = laion(knn={**knn, "k": 3, "nprobe": 16}, items_per_task=500)
    samples = [s for task in source.plan() for s in source.read(task)]
    exact = sorted({int(i) for q in queries for i in np.argsort(-(vectors @ q))[:3]})  # nprobe 16 of 16: exhaustive
    assert {17, 500, 501, 1234, 2999} < set(exact) and len(exact) == 6
    assert [s.meta["source"]["uri"] for s in samples] == [f"http://i/{i}.jpg" for i in exact]
    sims = {s.meta["source"]["uri"]: s.meta["extra"]["similarity"] for s in samples}
    assert sims["http://i/17.jpg"] == pytest.approx(float(vectors[17] @ queries[0]), abs=1e-5)
    assert len(source.plan()) == len({i // 500 for i in exact})  # only the 500-row pieces holding a neighbour
    # k=3 for query 1 takes one random row beside 500 and 501; min_similarity keeps the planted ones only
    strict = laion(knn={**knn, "k": 3, "nprobe": 16, "min_similarity": 0.9})
    assert sorted(knn_rows(strict.params.knn, 3000)) == [17, 500, 501, 1234, 2999]


def test_faiss_l2_index_reports_cosines(tmp_path):
    import faiss

    knn, vectors, queries = index_folder(tmp_path, factory="Flat", metric=faiss.METRIC_L2)
    found = knn_rows(laion(knn={**knn, "k": 1}).params.knn, 3000)
    assert sorted(found) == [17, 500]
    assert found[500] == pytest.approx(float(vectors[500] @ queries[1]), abs=1e-5)


def test_faiss_index_errors(tmp_path):
    knn, _, _ = index_folder(tmp_path, drop_rows=1)
    with pytest.raises(RecipeError, match="holds 3000 vectors but its metadata has 2999 rows"):
        laion(knn=knn).plan()
    np.save(tmp_path / "wrong.npy", np.ones((1, 16), np.float32))
    (tmp_path / "meta").mkdir()
    write_parts(tmp_path / "meta", [(f"http://i/{i}.jpg", "", 1, 1) for i in range(3000)], parts=1)
    wrong = {**knn, "query_embeddings": str(tmp_path / "wrong.npy"), "metadata": str(tmp_path / "meta")}
    with pytest.raises(RecipeError, match="32-dimensional vectors but query_embeddings are 16-dimensional"):
        laion(knn=wrong).plan()
    with pytest.raises(RecipeError, match="is not a faiss index"):
        laion(knn={**wrong, "index": str(tmp_path / "wrong.npy")}).plan()
    with pytest.raises(RecipeError, match="give one of `index`"):
        recipe_with(knn={**knn, "embeddings": "x.npy"})
