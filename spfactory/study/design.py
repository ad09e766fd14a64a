"""A study's design, `<study>/study.json`: the methods, the images, and the assignments (which images
each annotator ranks, and in which order each image's overlays are shown). Written once by
`spfactory study create`; the server, the export and the report only read it.

    <study>/
      study.json                 this design (no secrets)
      images/<item>.png          each image as the methods saw it
      overlays/<item>-<m>.png    method m's mask drawn over it
      answers.sqlite             tokens and answers (spfactory/study/store.py)"""

from __future__ import annotations

import json
import string
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from spfactory.core.errors import UserError

DESIGN = "study.json"
ANSWERS = "answers.sqlite"
LETTERS = string.ascii_uppercase  # overlays are shown as A, B, C, ...: one key each


class StudyError(UserError, ValueError):
    """A study that cannot be made, served or reported; the message says what to change."""


def image_file(item: int) -> str:
    return f"images/{item:05d}.png"


def overlay_file(item: int, method: int) -> str:
    return f"overlays/{item:05d}-{method}.png"


@dataclass(frozen=True)
class Study:
    folder: Path
    name: str
    methods: list[str]  # labels
    items: list[dict]  # key, category, width, height
    assignments: list[dict]  # items: [item index, ...], orders: [[method index, ...] in display order, ...]

    @property
    def answers_path(self) -> Path:
        return self.folder / ANSWERS

    def image_path(self, item: int) -> Path:
        return self.folder / image_file(item)

    def overlay_path(self, item: int, method: int) -> Path:
        return self.folder / overlay_file(item, method)

    def letters(self) -> list[str]:
        return list(LETTERS[: len(self.methods)])


def load_study(folder: str | Path) -> Study:
    folder = Path(folder)
    path = folder / DESIGN
    if not path.is_file():
        raise StudyError(f"{folder}: not a study (no {DESIGN}); make one with `spfactory study create`")
    try:
        design = json.loads(path.read_text())
        return Study(
            folder=folder,
            name=design["name"],
            methods=[m["label"] for m in design["methods"]],
            items=design["items"],
            assignments=design["assignments"],
        )
    except (ValueError, KeyError, TypeError) as error:  # json.JSONDecodeError is a ValueError
        raise StudyError(
            f"{path}: damaged ({type(error).__name__}: {error}); `spfactory study create` writes it, do not edit it"
        ) from None


def assign(items: int, per_annotator: int, ratings: int, rng: np.random.Generator) -> list[list[int]]:
    """Assignments of `per_annotator` distinct items each, so that every item is in at least
    `ratings` of them (the last pass over the items is cut short where the slots run out, so a few
    items get one rating more). Passes are shuffled permutations of the items laid end to end and
    cut into assignments; where an assignment straddles two passes, the items it already holds are
    moved after the ones that complete it, so no assignment holds an item twice."""
    if per_annotator > items:
        raise StudyError(f"{per_annotator} images per annotator, but the study has only {items}")
    count = -(-items * ratings // per_annotator)
    assignments: list[list[int]] = []
    current: list[int] = []
    while len(assignments) < count:
        order = [int(i) for i in rng.permutation(items)]
        held = set(current)
        fresh = [i for i in order if i not in held]
        need = per_annotator - len(current)
        order = fresh[:need] + [i for i in order if i in held] + fresh[need:]
        for item in order:
            current.append(item)
            if len(current) == per_annotator:
                assignments.append(current)
                current = []
                if len(assignments) == count:
                    break
    return assignments
