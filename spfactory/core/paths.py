"""Names read from data (sample keys, file names in a COCO file, paths in a manifest) turned into paths.

Shards and annotation files come from other people, so a key such as `../../x` or `/etc/x` must
never become a path outside the folder it is written to or read from."""

from __future__ import annotations

import hashlib
from pathlib import Path, PurePosixPath
from urllib.parse import quote

MAX_NAME = 200  # characters; file systems allow 255 bytes, and callers add a suffix


def is_one_name(name: str) -> bool:
    """Whether `name` is one file name in the folder it is joined to: not `.` or `..`, no separator."""
    return name not in ("", ".", "..") and not any(c in name for c in "/\\\0")


def safe_name(name: str) -> str:
    """`name` as one file name: itself where it is plain (one printable name, not overlong, no leading
    '.' or '~'), else '~' + its percent-encoding (reversible, so two names never share a file); an
    overlong one becomes '~' + a hash of it."""
    if is_one_name(name) and name.isprintable() and len(name) <= MAX_NAME and not name.startswith((".", "~")):
        return name
    encoded = "~" + quote(name, safe="")
    return encoded if len(encoded) <= MAX_NAME else "~" + hashlib.sha256(name.encode()).hexdigest()


def inside(root: str | Path, relative: str) -> Path:
    """`root / relative` for a relative path (subfolders allowed) that stays under `root`; a
    ValueError for an absolute path or one that climbs out with `..`."""
    parts = PurePosixPath(relative).parts
    if not relative or PurePosixPath(relative).is_absolute() or ".." in parts:
        raise ValueError(f"{relative!r} is not a relative path inside {root}")
    return Path(root, *parts)
