"""Which receptacles an object goes on, for the metrics and the Prior+Detector baseline.

Both tables come from the simulator's catalog (`spfactory.sim.catalog`), so the data, the
metrics and the baseline use one set of names and one reading of the paper's appendix:
- `table5`: the one table of where objects belong (`VALID_RECEPTACLES`: appendix Table 5,
  its shelves including bookshelves, trash cans on the floor). The simulator places objects by
  it and RSP/RSR count it (the floor is never counted, appendix B.1);
- `table6`: the LLM priors of the paper's Prior+Detector baseline (appendix Table 6; its
  trash-can row names rooms, and what a detector can find of a room is its floor).
Receptacle names are compared after `canonical`, which folds synonyms and plurals (Sofa/Couch,
Shelve/Shelves/Shelf, Bedside Table/Nightstand) into the catalog's names."""

from __future__ import annotations

from typing import Literal

from spfactory.sim.catalog import FLOOR, TABLE6_RECEPTACLES, TRASH_CAN_ROOMS, VALID_RECEPTACLES, canonical_receptacle

PriorTable = Literal["table5", "table6"]

TABLES: dict[str, dict[str, tuple[str, ...]]] = {
    "table5": VALID_RECEPTACLES,
    "table6": {category: row or (FLOOR,) for category, row in TABLE6_RECEPTACLES.items()},
}


def canonical(name: str) -> str:
    """One name per receptacle kind: the catalog's canonical name (rooms -> floor), else the
    name in lower case with single spaces."""
    name = " ".join(name.lower().replace("_", " ").split())
    if name in TRASH_CAN_ROOMS or name == FLOOR:
        return FLOOR
    return canonical_receptacle(name) or name


def valid_receptacles(category: str, table: PriorTable) -> frozenset[str]:
    """The canonical receptacle names `table` lists for an object category (empty if none)."""
    rows = TABLES[table]
    key = " ".join(category.lower().split())
    if key not in rows:
        raise KeyError(f"appendix {table} has no row for category {category!r}; it has: {', '.join(rows)}")
    return frozenset(rows[key])


def has_receptacles(category: str, table: PriorTable) -> bool:
    """Whether RSP/RSR are defined for the category: it has valid receptacles other than the floor."""
    return bool(valid_receptacles(category, table) - {FLOOR})
