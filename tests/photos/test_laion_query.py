"""`spfactory query`: a laion_parquet selection run as tasks, deduplicated exactly across files by
URL buckets, resumable, and read back by laion_parquet as its `path`."""

from __future__ import annotations

import json

import pyarrow.parquet as pq
import pytest
from typer.testing import CliRunner

from spfactory.cli import app
from spfactory.core.output import STATE_DIR, OutputConflict
from spfactory.core.recipe import RecipeError
from spfactory.photos import query as query_module
from spfactory.photos.laion import LaionParquet, parquet_files
from spfactory.photos.query import run_query
from tests.photos.conftest import run_build
from tests.photos.test_laion import ROWS, knn_files, recipe_with, write_parts


def read_output(out) -> list[dict]:
    rows = [row for part in parquet_files(out) for row in pq.read_table(part).to_pylist()]
    return sorted(rows, key=lambda row: (row["origin_file"], row["origin_row"]))


def many_rows(files: int = 3, per_file: int = 40) -> list[tuple]:
    """Rows over several files where every 4th URL is listed again in the next file."""
    rows = []
    for f in range(files):
        for i in range(per_file):
            number = f * per_file + i
            if f and i % 4 == 0:
                number -= per_file  # the same URL as a row of the previous file
            rows.append((f"http://m/{number}.jpg", f"kitchen number {number}" if number % 3 else "garden", 640, 480))
    return rows


def test_query_dedupes_across_files_and_is_read_back(tmp_path):
    path = write_parts(tmp_path / "meta", ROWS)
    recipe = recipe_with(path=path, items_per_task=2)
    summary = run_query(recipe, tmp_path / "urls", progress=False)
    rows = read_output(tmp_path / "urls")
    part0 = str(tmp_path / "meta" / "part-00000.parquet")
    part1 = str(tmp_path / "meta" / "part-00001.parquet")
    assert [(r["url"], r["origin_file"], r["origin_row"]) for r in rows] == [
        ("http://a/0.jpg", part0, 0),  # its first occurrence; row 2 of part 1 repeats it
        ("http://a/2.jpg", part0, 2),
        ("http://a/7.jpg", part1, 3),
    ]
    assert rows[0]["caption"] == "Cozy LIVING   room with a sofa" and rows[0]["width"] == 640
    assert rows[0]["similarity"] is None
    assert summary["selected"] == 3 and summary["duplicates"] == 1 and summary["rows_scanned"] == 8
    assert summary["pieces"] == 4 and summary["rejected"] == 0
    one_file = recipe_with(path=write_parts(tmp_path / "one", ROWS, parts=1))  # a/0 twice in one piece
    assert run_query(one_file, tmp_path / "one-urls", progress=False)["duplicates"] == 1

    build = recipe_with(path=str(tmp_path / "urls"), queries=["nothing matches this"])  # every row is taken
    source = LaionParquet(build.source, build)
    uris = sorted(s.meta["source"]["uri"] for task in source.plan() for s in source.read(task))
    assert uris == ["http://a/0.jpg", "http://a/2.jpg", "http://a/7.jpg"]
    with_knn = recipe_with(path=str(tmp_path / "urls"), knn=knn_files(tmp_path))
    with pytest.raises(RecipeError, match="holds the kNN rows already: set source.knn to null"):
        LaionParquet(with_knn.source, with_knn).plan()


def test_query_with_knn_keeps_the_similarity(tmp_path):
    files = knn_files(tmp_path)
    recipe = recipe_with(path=files["metadata"], queries=["picture 4"], knn={**files, "k": 2})
    run_query(recipe, tmp_path / "urls", progress=False)
    rows = read_output(tmp_path / "urls")
    assert [r["url"] for r in rows] == [f"http://k/{i}.jpg" for i in range(5)]
    assert rows[0]["similarity"] == pytest.approx(1.0) and rows[4]["similarity"] is None  # row 4: its caption
    build = recipe_with(path=str(tmp_path / "urls"))
    source = LaionParquet(build.source, build)
    samples = {s.meta["source"]["uri"]: s for task in source.plan() for s in source.read(task)}
    assert samples["http://k/0.jpg"].meta["extra"]["similarity"] == pytest.approx(1.0)


def test_interrupted_query_resumes_with_nothing_lost_or_duplicated(tmp_path, monkeypatch):
    monkeypatch.setattr(query_module, "ROWS_PER_BUCKET", 30)  # 120 rows: 4 buckets
    path = write_parts(tmp_path / "meta", many_rows(), parts=3, row_group_size=10)
    recipe = recipe_with(path=path, items_per_task=10, queries=["kitchen"])
    out = tmp_path / "urls"
    first = run_query(recipe, out, progress=False)
    expected = read_output(out)
    urls = [r["url"] for r in expected]
    assert len(urls) == len(set(urls)) == first["selected"] and first["duplicates"] > 0
    assert len(first["parts"]) == 4
    wanted = {u for u, c, _, _ in many_rows() if "kitchen" in c}
    assert set(urls) == wanted
    # a run killed mid-way: a select marker and a dedupe marker (with its part) gone, a stray temp file
    (out / STATE_DIR / "select" / "000005.json").unlink()
    (out / STATE_DIR / "dedupe" / "00002.json").unlink()
    (out / first["parts"][1]).unlink()
    (out / "part-00003.parquet.tmp").write_bytes(b"partial")
    again = run_query(recipe, out, progress=False)
    assert read_output(out) == expected and again == first
    changed = recipe_with(path=path, items_per_task=10, queries=["garden"])
    with pytest.raises(OutputConflict, match="different recipe"):
        run_query(changed, out, progress=False)
    run_query(changed, out, overwrite=True, progress=False)
    assert {r["url"] for r in read_output(out)} == {u for u, c, _, _ in many_rows() if c == "garden"}


def damage_row_group(file, group: int) -> None:
    """Zero the bytes of one row group's column chunks, keeping the footer: the plan reads it, the task fails."""
    chunks = pq.read_metadata(file).row_group(group)
    data = bytearray(file.read_bytes())
    for c in range(chunks.num_columns):
        column = chunks.column(c)
        start = min(o for o in (column.dictionary_page_offset, column.data_page_offset) if o is not None)
        data[start : start + column.total_compressed_size] = bytes(column.total_compressed_size)
    file.write_bytes(bytes(data))


def test_a_damaged_row_group_is_a_reject_and_the_rest_goes_on(tmp_path):
    path = write_parts(tmp_path / "meta", ROWS, row_group_size=2)  # 2 files of 2 row groups, one piece each
    damaged = tmp_path / "meta" / "part-00001.parquet"
    damage_row_group(damaged, 0)  # rows 4-5: a/4 (kitchenette: no match) and a row with no url
    recipe = recipe_with(path=path, items_per_task=4)
    summary = run_query(recipe, tmp_path / "urls", progress=False)
    [reject] = [json.loads(line) for line in (tmp_path / "urls" / "rejects.jsonl").read_text().splitlines()]
    assert reject["stage"] == "query" and reject["reason"].startswith(f"cannot read {damaged} row group 0: ")
    # row group 1 of the damaged file was still read: a/7 selected, a/0 again a duplicate
    assert [r["url"] for r in read_output(tmp_path / "urls")] == ["http://a/0.jpg", "http://a/2.jpg", "http://a/7.jpg"]
    assert summary["rejected"] == 1 and summary["duplicates"] == 1

    # a build: the damaged row group is the source's reject, the rest of its task goes on to the stages
    refused = "http://127.0.0.1:9"  # nothing listens on port 9: every download fails at once, with a reason
    rows = [(url and url.replace("http://a", refused), *rest) for url, *rest in ROWS]
    path = write_parts(tmp_path / "local", rows, row_group_size=2)
    damaged = tmp_path / "local" / "part-00001.parquet"
    damage_row_group(damaged, 0)
    download = {"stage": "download", "allow_private_addresses": True, "retries": 0, "retry_pass": False}
    source = {"kind": "laion_parquet", "path": path, "items_per_task": 4, "val_fraction": 0}
    run = run_build(tmp_path / "build", source, [download])
    assert run.stats["tasks"] == {"planned": 2, "finished": 2, "ran": 2, "failed": 0}
    by_stage = {}
    for r in run.rejects:
        by_stage.setdefault(r["stage"], []).append(r)
    [from_source] = by_stage.pop("source")
    assert from_source["task"] == "train-000001" and from_source["key"] == str(damaged)
    assert from_source["reason"].startswith(f"cannot read {damaged} row group 0: ")
    assert from_source["detail"] == {"file": str(damaged), "row_groups": [0, 1]}
    assert sorted(r["detail"]["url"] for r in by_stage.pop("download")) == [
        f"{refused}/{i}.jpg"
        for i in (0, 0, 2, 7)  # a/0 is in both pieces: a build dedupes within a piece
    ]
    assert by_stage == {} and run.stats["stages"]["source"]["rejected"] == 1


@pytest.mark.slow
def test_worker_processes_write_what_one_process_writes(tmp_path):
    path = write_parts(tmp_path / "meta", many_rows(), parts=3, row_group_size=10)
    outputs = []
    for workers in (1, 2):
        recipe = recipe_with(path=path, items_per_task=20, executor={"kind": "local", "workers": workers})
        run_query(recipe, tmp_path / f"urls-{workers}", progress=False)
        outputs.append(read_output(tmp_path / f"urls-{workers}"))
    assert outputs[0] == outputs[1] and len(outputs[0]) > 0


def test_query_command(tmp_path):
    path = write_parts(tmp_path / "meta", ROWS)
    recipe = tmp_path / "laion.yaml"
    recipe.write_text(
        json.dumps(
            {
                "name": "q",
                "output": str(tmp_path / "out"),
                "categories": ["vase"],
                "source": {"kind": "laion_parquet", "path": path},
                "stages": [{"stage": "download"}],
            }
        )
    )
    result = CliRunner().invoke(app, ["query", str(recipe), "--out", str(tmp_path / "urls")])
    assert result.exit_code == 0, result.output
    assert "3 rows selected (1 duplicate URLs removed) from 8 rows in 2 pieces" in result.output
    folder = {"kind": "image_folder", "root": str(tmp_path)}
    result = CliRunner().invoke(app, ["query", str(recipe), "--out", "x", "--set", f"source={json.dumps(folder)}"])
    assert result.exit_code == 2 and "runs a laion_parquet source's query; this recipe's source is 'image_folder'" in (
        result.output
    )
    result = CliRunner().invoke(
        app, ["query", str(recipe), "--out", str(tmp_path / "urls"), "--set", "source.path=nope"]
    )
    assert result.exit_code == 2 and "no parquet file at nope" in result.output


@pytest.mark.slow
def test_ray_writes_what_the_local_executor_writes(tmp_path):
    import ray

    path = write_parts(tmp_path / "meta", many_rows(), parts=3, row_group_size=10)
    local = recipe_with(path=path, items_per_task=20)
    run_query(local, tmp_path / "local", progress=False)
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
    try:
        on_ray = recipe_with(path=path, items_per_task=20, executor={"kind": "ray", "workers": 2})
        run_query(on_ray, tmp_path / "ray", progress=False)
    finally:
        ray.shutdown()
    assert read_output(tmp_path / "ray") == read_output(tmp_path / "local")
