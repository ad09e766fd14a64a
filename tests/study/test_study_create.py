"""`spfactory study create`: the seeded design (images, assignments, overlay orders), the overlays, the
tokens, and the refusals (missing predictions listed, clashing labels, bad sizes)."""

from __future__ import annotations

import json
import shutil
import sqlite3
from collections import Counter

import cv2
import numpy as np
import pytest
from typer.testing import CliRunner

from spfactory.cli import app
from spfactory.eval.predictions import read_predictions
from spfactory.eval.report import PREDICTION_COLOUR, overlay
from spfactory.study.create import create_study
from spfactory.study.design import StudyError, assign
from spfactory.study.store import Store
from tests.study.conftest import LABELS, handmade_samples, run_eval


@pytest.mark.parametrize(("items", "per", "ratings"), [(10, 4, 2), (12, 5, 3), (7, 7, 1), (20, 20, 3), (9, 2, 5)])
def test_assignments_cover_every_image_and_never_repeat_one(items, per, ratings):
    assignments = assign(items, per, ratings, np.random.default_rng(0))
    assert len(assignments) == -(-items * ratings // per)
    assert all(len(a) == per and len(set(a)) == per for a in assignments)
    counts = Counter(i for a in assignments for i in a)
    assert set(counts) == set(range(items))
    assert all(ratings <= c <= ratings + 1 for c in counts.values())
    assert assignments == assign(items, per, ratings, np.random.default_rng(0))


def test_create_makes_the_design_overlays_and_tokens(study_eval, tmp_path):
    study = create_study([study_eval], tmp_path / "study", images=10, per_annotator=4, ratings=2, seed=3)
    assert study.methods == LABELS and len(study.items) == 10 and len(study.assignments) == 5
    saved = read_predictions(study_eval)
    assert len({item["key"] for item in study.items}) == 10 and {i["key"] for i in study.items} <= set(saved.samples)
    for assignment in study.assignments:
        assert len(set(assignment["items"])) == 4
        assert all(sorted(order) == list(range(5)) for order in assignment["orders"])
    orders = [tuple(o) for a in study.assignments for o in a["orders"]]
    assert len(set(orders)) > 1  # the overlays' order changes from image to image

    for index, item in enumerate(study.items):
        image = cv2.imread(str(study.image_path(index)))
        assert np.array_equal(image, cv2.imread(str(saved.image(item["key"]))))
        for m, label in enumerate(LABELS):
            drawn = cv2.imread(str(study.overlay_path(index, m)))
            expected = overlay(image[..., ::-1], saved.mask(label, item["key"]), PREDICTION_COLOUR)[..., ::-1]
            assert np.array_equal(drawn, expected), label
        empty = cv2.imread(str(study.overlay_path(index, LABELS.index("Empty"))))
        assert np.array_equal(empty, image)  # nothing suggested, nothing drawn

    store = Store(study.answers_path)
    tokens = store.tokens()
    assert sorted(tokens.values()) == list(range(5))
    assert all(len(token) >= 32 for token in tokens) and store.admin_token() not in tokens
    with sqlite3.connect(study.answers_path) as db:
        assert db.execute("PRAGMA journal_mode").fetchone()[0] == "wal"
    assert "token" not in (study.folder / "study.json").read_text()  # the design holds no secret

    again = create_study([study_eval], tmp_path / "again", images=10, per_annotator=4, ratings=2, seed=3)
    assert (again.items, again.assignments) == (study.items, study.assignments)
    assert set(Store(again.answers_path).tokens()).isdisjoint(tokens)  # fresh tokens every time
    other = create_study([study_eval], tmp_path / "other", images=10, per_annotator=4, ratings=2, seed=4)
    assert other.assignments != study.assignments


def test_methods_from_several_eval_folders_and_a_chosen_subset(study_eval, tmp_path):
    samples = handmade_samples(12)
    second = run_eval(tmp_path / "second", samples, [{"method": "full", "label": "Whole picture"}])
    study = create_study(
        [study_eval, second], tmp_path / "study", images=6, per_annotator=3, methods=["Whole picture", "Empty"]
    )
    assert study.methods == ["Whole picture", "Empty"]
    sources = {m["label"]: m["eval"] for m in json.loads((study.folder / "study.json").read_text())["methods"]}
    assert sources == {"Whole picture": str(second.resolve()), "Empty": str(study_eval.resolve())}


def test_create_refuses_bad_input_and_says_what_to_do(study_eval, tmp_path):
    # another eval of the same samples that stopped at 5 of them (data.limit): its method lacks the rest
    limited = run_eval(tmp_path / "limited", handmade_samples(12), [{"method": "full", "label": "Limited"}], limit=5)
    with pytest.raises(StudyError) as error:
        create_study([study_eval, limited], tmp_path / "s1", images=12, per_annotator=4)
    message = str(error.value)
    assert message.startswith(
        "some of the 12 chosen images have no prediction from some methods:\n  Limited: 7 of them: "
    )
    assert all(f"view-{i:02d}" in message for i in range(5, 12)) and "view-00" not in message
    assert "Prior+Detector" not in message  # only the method that lacks some is listed
    assert message.endswith("or leave those methods out with --method")
    assert not (tmp_path / "s1").exists() and not (tmp_path / "s1.partial").exists()

    cases = [
        ({"evals": [study_eval, study_eval]}, "method 'Prior+Detector' is in both"),
        ({"evals": [tmp_path]}, "no report.json; is it the `output` of an eval recipe"),
        ({"methods": ["Nope"]}, "--method 'Nope': not in the eval folders; they have: 'Prior+Detector', 'Centre'"),
        ({"methods": ["Full"]}, "a study ranks 2 to 26 methods; the eval folders give 1: Full"),
        ({"images": 13}, "--images 13: the eval folders hold only 12 samples"),
        ({"images": 3, "per_annotator": 4}, "--per-annotator 4 is more than the study's 3 images"),
        ({"ratings": 0}, "--ratings must be at least 1, got 0"),
    ]
    for changes, expected in cases:
        arguments = {"images": 8, "per_annotator": 4, **changes}
        evals = arguments.pop("evals", [study_eval])
        with pytest.raises(StudyError) as error:
            create_study(evals, tmp_path / "s2", **arguments)
        assert expected in str(error.value), (changes, str(error.value))
        assert not (tmp_path / "s2").exists()

    create_study([study_eval], tmp_path / "s3", images=8, per_annotator=4)
    with pytest.raises(
        StudyError, match="s3 already exists and holds 0 answers: choose another --out, or pass --overwrite"
    ):
        create_study([study_eval], tmp_path / "s3", images=8, per_annotator=4)
    with pytest.raises(StudyError, match="no prediction from some methods"):  # refused before --overwrite deletes
        create_study([study_eval, limited], tmp_path / "s3", images=12, per_annotator=4, overwrite=True)
    assert len(json.loads((tmp_path / "s3" / "study.json").read_text())["items"]) == 8
    assert len(create_study([study_eval], tmp_path / "s3", images=6, per_annotator=3, overwrite=True).items) == 6

    damaged = tmp_path / "damaged"
    shutil.copytree(study_eval, damaged)
    for mask in (damaged / "predictions" / "centre").iterdir():
        mask.write_bytes(b"not a png")
    with pytest.raises(StudyError, match=r"centre/view-\d\d.png: not a readable PNG mask; evaluate again"):
        create_study([damaged], tmp_path / "s4", images=6, per_annotator=3)
    assert not (tmp_path / "s4").exists() and not (tmp_path / "s4.partial").exists()
    # --overwrite that fails half-way keeps the old study and its answers
    Store(tmp_path / "s3" / "answers.sqlite").save_answer(0, 0, 0, LABELS, 1.0, size=3)
    with pytest.raises(StudyError, match="not a readable PNG mask"):
        create_study([damaged], tmp_path / "s3", images=6, per_annotator=3, overwrite=True)
    assert len(Store(tmp_path / "s3" / "answers.sqlite").all_answers()) == 1
    assert not (tmp_path / "s3.partial").exists()

    # --overwrite never deletes a folder that is not a study
    (tmp_path / "notes").mkdir()
    (tmp_path / "notes" / "keep.txt").write_text("mine")
    with pytest.raises(StudyError, match="notes is not empty and holds no study"):
        create_study([study_eval], tmp_path / "notes", images=6, per_annotator=3, overwrite=True)
    assert (tmp_path / "notes" / "keep.txt").read_text() == "mine"


def test_cli_create_prints_the_study_and_exits_2_on_bad_input(study_eval, tmp_path):
    runner = CliRunner()
    done = runner.invoke(
        app, ["study", "create", str(study_eval), "--out", str(tmp_path / "s"), "--images", "8", "--per-annotator", "4"]
    )
    assert done.exit_code == 0, done.output
    assert (
        "8 images, 5 methods (Prior+Detector, Centre, Full, Surfaces, Empty), 6 assignments of 4 images" in done.output
    )
    assert f"serve it with: spfactory study serve {tmp_path / 's'}" in done.output
    done = runner.invoke(app, ["study", "create", str(study_eval), "--out", str(tmp_path / "t"), "--images", "99"])
    assert done.exit_code == 2 and done.output.startswith("spfactory: --images 99") and "Traceback" not in done.output


def test_create_reads_nothing_outside_the_eval_folders(study_eval, tmp_path):
    """An eval folder may come from someone else: its index and report.json name files in it only."""
    outside = tmp_path / "private.png"
    cv2.imwrite(str(outside), np.zeros((40, 40, 3), np.uint8))
    hostile = tmp_path / "hostile"
    shutil.copytree(study_eval, hostile)
    index = hostile / "predictions" / "samples.jsonl"
    lines = [json.loads(line) for line in index.read_text().splitlines()]
    lines[0]["file"] = "../../../private.png"  # from predictions/images/: the file above
    index.write_text("".join(json.dumps(line) + "\n" for line in lines))
    with pytest.raises(StudyError, match=r"samples.jsonl: sample 'view-00': '../../../private.png' is not a file name"):
        create_study([hostile], tmp_path / "s1", images=12, per_annotator=4)
    shutil.copyfile(study_eval / "predictions" / "samples.jsonl", index)
    report = json.loads((hostile / "report.json").read_text())
    report["predictions"]["images"] = str(tmp_path)  # absolute: the folder holding private.png
    (hostile / "report.json").write_text(json.dumps(report))
    with pytest.raises(StudyError, match=r"report.json: predictions: '/.*' is not a relative path inside"):
        create_study([hostile], tmp_path / "s2", images=12, per_annotator=4)
    assert not (tmp_path / "s1").exists() and not (tmp_path / "s2").exists()
