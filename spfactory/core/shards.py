"""Writing samples into WebDataset tars: encoded per file extension, size-limited, atomic.

A shard is written under `<name>.tar.tmp` and renamed to `<name>.tar` only once complete,
so a partial tar never appears under a final name (a killed run leaves only .tmp files)."""

from __future__ import annotations

import hashlib
import io
import json
import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import webdataset as wds

from spfactory.core.paths import MAX_NAME, safe_name
from spfactory.core.sample import SCHEMA_VERSION, Sample, SampleMeta

JPEG_QUALITY = 95


def encode_file(ext: str, value: np.ndarray | bytes | dict) -> bytes:
    """Encode one file of a sample by its extension (`jpg`, `orig.jpg`, `depth.png`, `json`, ...)."""
    if isinstance(value, bytes):
        return value
    suffix = ext.rsplit(".", 1)[-1]
    if suffix == "json":
        return json.dumps(value, separators=(",", ":")).encode()
    if suffix in ("jpg", "jpeg", "png"):
        array = np.asarray(value)
        if array.ndim == 3 and array.shape[2] in (3, 4):  # our arrays are RGB(A), OpenCV writes BGR(A)
            array = cv2.cvtColor(array, cv2.COLOR_RGB2BGR if array.shape[2] == 3 else cv2.COLOR_RGBA2BGRA)
        params = [cv2.IMWRITE_JPEG_QUALITY, JPEG_QUALITY] if suffix != "png" else [cv2.IMWRITE_PNG_COMPRESSION, 3]
        ok, buffer = cv2.imencode("." + suffix, np.ascontiguousarray(array), params)
        if not ok:
            raise ValueError(f"could not encode {ext!r} from an array of shape {array.shape}, dtype {array.dtype}")
        return buffer.tobytes()
    if suffix == "npy":
        out = io.BytesIO()
        np.save(out, np.asarray(value), allow_pickle=False)
        return out.getvalue()
    raise ValueError(f"no encoder for a file named *.{ext}: use bytes, or jpg/png/json/npy")


@dataclass
class ShardInfo:
    path: str  # relative to the run's output folder
    split: str
    samples: int
    bytes: int
    sha256: str


class _HashingFile(io.RawIOBase):
    """A write-only file that keeps a running sha256 and byte count (no second read pass)."""

    def __init__(self, path: Path):
        self._file = open(path, "wb")
        self.sha256 = hashlib.sha256()
        self.size = 0

    def writable(self) -> bool:
        return True

    def write(self, data) -> int:
        self.sha256.update(data)
        self.size += len(data)
        return self._file.write(data)

    def close(self) -> None:
        if not self._file.closed:
            self._file.flush()
            os.fsync(self._file.fileno())
            self._file.close()
        super().close()


class ShardWriter:
    """Writes the samples of one task into `<prefix>-<part>.tar` files under `folder`.

    A new part starts when the current one holds `max_samples` samples or `max_bytes` bytes.
    Each sample's JSON is validated against the sample schema before it is written."""

    def __init__(self, root: Path, folder: str, prefix: str, split: str, max_samples: int, max_bytes: int):
        self.root, self.folder, self.prefix, self.split = Path(root), folder, prefix, split
        self.max_samples, self.max_bytes = max_samples, max_bytes
        (self.root / folder).mkdir(parents=True, exist_ok=True)
        self.shards: list[ShardInfo] = []
        self._tar: wds.TarWriter | None = None
        self._file: _HashingFile | None = None
        self._count = self._bytes = 0

    def write(self, sample: Sample) -> int:
        """Write one sample; returns the bytes it takes in the tar."""
        if safe_name(sample.key) != sample.key or "." in sample.key:
            # tar members are named <key>.<ext>: a key with a '/' is a path that readers would
            # write outside their folder, and WebDataset cuts keys at the first dot
            raise ValueError(
                f"key {sample.key!r} is not a plain file name: a key has no '/', '\\', '.', leading '~' or "
                f"control characters, and at most {MAX_NAME} characters"
            )
        # the validated model, not the raw dict: it carries schema_version; fields left unset
        # stay out, so the JSON is otherwise what the producer made
        meta = SampleMeta.model_validate({**sample.meta, "schema_version": SCHEMA_VERSION})
        record = {"__key__": sample.key, "json": encode_file("json", meta.model_dump(mode="json", exclude_unset=True))}
        for ext, value in sample.files.items():
            record[ext] = encode_file(ext, value)
        if self._tar is not None and (self._count >= self.max_samples or self._bytes >= self.max_bytes):
            self._finish_part()
        if self._tar is None:
            self._start_part()
        self._tar.write(record)
        # tar members: a 512-byte header plus the data padded to 512 (the stream buffers,
        # so the file size lags behind; this is exact)
        size = sum(512 + -(-len(data) // 512) * 512 for name, data in record.items() if name != "__key__")
        self._count += 1
        self._bytes += size
        return size

    def close(self) -> list[ShardInfo]:
        if self._tar is not None:
            self._finish_part()
        return self.shards

    def _part_name(self) -> str:
        return f"{self.folder}/{self.prefix}-{len(self.shards):03d}.tar"

    def _start_part(self) -> None:
        self._file = _HashingFile(self.root / (self._part_name() + ".tmp"))
        # A fixed mtime makes the same samples give byte-identical tars (stable checksums).
        self._tar = wds.TarWriter(self._file, encoder=False, mtime=0)
        self._count = self._bytes = 0

    def _finish_part(self) -> None:
        self._tar.close()
        self._file.close()  # fsyncs before the rename
        name = self._part_name()
        os.replace(self.root / (name + ".tmp"), self.root / name)
        self.shards.append(ShardInfo(name, self.split, self._count, self._file.size, self._file.sha256.hexdigest()))
        self._tar = self._file = None


def sha256_of(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()
