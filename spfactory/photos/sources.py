"""The image sources of `spfactory build`, and the `load` stage that gives local items their pixels.

A source only says which images there are; it never reads pixels, because a source cannot
reject an item and a bad file must become a `Reject`, not a crash. Each item becomes a Sample
with no files yet: key = hashed_key(uri), meta["source"] = {"kind", "uri"}. One of two stages
then fetches and decodes it (spfactory.vision.images) and rejects what cannot be used:

  load       for local sources (`image_folder`, `hf_dataset`, `coco`): it asks the recipe's
             source for the item's bytes (`LocalSource.read_bytes`)
  download   for URL sources (`laion_parquet`), in spfactory.photos.download

Each stage refuses, before any work, a source meant for the other one, and says which to use.
"""

from __future__ import annotations

import json
import os
import re
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any, Literal

import numpy as np
from pydantic import Field, model_validator

from spfactory.core import registry
from spfactory.core.components import Source, Stage, StageCheckError, Task, chunk_tasks
from spfactory.core.paths import inside
from spfactory.core.recipe import Params, RecipeError
from spfactory.core.registry import register
from spfactory.core.sample import Reject, Sample, hashed_key
from spfactory.photos.vocabulary import PROMPTS
from spfactory.vision.images import ImageError, ImageParams, decode_image, set_image

if TYPE_CHECKING:  # pyarrow takes a quarter of a second to import: only LAION sources read parquet
    import pyarrow as pa

IMAGE_EXTENSIONS = [".jpg", ".jpeg", ".png", ".webp", ".bmp", ".gif", ".tif", ".tiff"]
PAPER_QUERIES = ["living room", "bedroom", "kitchen"]  # what the paper retrieved from LAION
_ROWS_PER_READ = 65536  # parquet rows (and embedding rows) held in memory at a time


class SplitParams(Params):
    items_per_task: int = Field(256, ge=1, description="images per task (one task = one group of shards)")
    val_fraction: float = Field(0.1, ge=0, le=1, description="share of tasks (the last ones) in the val split")
    limit: int | None = Field(None, ge=1, description="use at most this many images (the first ones found)")


def plan_tasks(items: list, params: SplitParams) -> list[Task]:
    return chunk_tasks(items[: params.limit], params.items_per_task, params.val_fraction)


def new_sample(kind: str, uri: str, **extra: Any) -> Sample:
    """A sample with no pixels yet, keyed by where its image is."""
    key = hashed_key(uri)
    meta = {"key": key, "source": {"kind": kind, "uri": uri}, "objects": [], "receptacles": [], "extra": extra}
    return Sample(key, meta)


class LocalSource(Source):
    """A source whose images are reachable from every worker: `load` reads them through it."""

    def read_bytes(self, sample: Sample) -> bytes:
        raise NotImplementedError


class UrlSource(Source):
    """A source whose items are image URLs (meta["source"]["uri"]): `download` fetches them."""


# --------------------------------------------------------------------------- image_folder


class FolderParams(SplitParams):
    root: str = Field(description="folder searched recursively for images")
    extensions: list[str] = Field(IMAGE_EXTENSIONS, min_length=1, description="file name endings to take (any case)")


@register("source")
class ImageFolder(LocalSource):
    """Every image file under a folder, recursively, in sorted path order."""

    name = "image_folder"
    Params = FolderParams

    def plan(self) -> list[Task]:
        root = Path(self.params.root)
        if not root.is_dir():
            raise RecipeError(f"source.root: {root} is not a folder")
        endings = tuple(e.lower() for e in self.params.extensions)
        files = sorted(p.relative_to(root).as_posix() for p in root.rglob("*") if p.name.lower().endswith(endings))
        return plan_tasks(files, self.params)

    def read(self, task: Task) -> Iterator[Sample]:
        for relative in task.items:
            inside(self.params.root, relative)  # found under root by plan(); a task from elsewhere may not leave it
            yield new_sample("file", os.path.join(self.params.root, relative))

    def read_bytes(self, sample: Sample) -> bytes:
        return Path(sample.meta["source"]["uri"]).read_bytes()


# --------------------------------------------------------------------------- hf_dataset


class HFParams(SplitParams):
    path: str = Field(
        description="what datasets.load_dataset gets: a builder (imagefolder, parquet), a local folder or a hub id"
    )
    name: str | None = Field(None, description="dataset configuration name")
    data_dir: str | None = Field(None, description="folder of the data files (e.g. for imagefolder)")
    data_files: str | list[str] | dict[str, str | list[str]] | None = Field(None, description="data files")
    split: str = Field("train", description="which split of the dataset to read")
    image_column: str = Field("image", description="the column holding the images")
    cache_dir: str | None = Field(None, description="datasets cache folder (default: the Hugging Face cache)")


@register("source")
class HFDataset(LocalSource):
    """The rows of a Hugging Face dataset with an image column; items are row indices."""

    name = "hf_dataset"
    Params = HFParams

    def __init__(self, params: HFParams, recipe):
        super().__init__(params, recipe)
        self._rows = None  # the image column, opened on first use in each process

    def plan(self) -> list[Task]:
        return plan_tasks(list(range(len(self._images()))), self.params)

    def read(self, task: Task) -> Iterator[Sample]:
        p = self.params
        where = "/".join(str(part) for part in (p.path, p.name, p.data_dir, p.data_files) if part)
        for row in task.items:
            yield new_sample("hf", f"hf:{where}:{p.split}:{row}", row=row)

    def read_bytes(self, sample: Sample) -> bytes:
        row = sample.meta["extra"]["row"]
        value = self._images()[row][self.params.image_column]
        if isinstance(value, dict):  # an Image feature read undecoded: {"bytes", "path"}
            value = value.get("bytes") or value.get("path")
        if isinstance(value, bytes):
            return value
        if isinstance(value, str):
            return Path(value).read_bytes()
        raise ImageError(
            f"row {row} has no image in column {self.params.image_column!r} (found {type(value).__name__})"
        )

    def _images(self):
        if self._rows is None:
            self._rows = self._open()
        return self._rows

    def _open(self):
        import datasets

        p = self.params
        try:
            dataset = datasets.load_dataset(
                p.path, p.name, data_dir=p.data_dir, data_files=p.data_files, split=p.split, cache_dir=p.cache_dir
            )
        except (FileNotFoundError, ValueError, ConnectionError) as error:
            raise RecipeError(f"source: datasets.load_dataset({p.path!r}) failed: {error}") from None
        if p.image_column not in dataset.column_names:
            raise RecipeError(
                f"source.image_column: {p.path} has no column {p.image_column!r}; its columns: {dataset.column_names}"
            )
        dataset = dataset.select_columns([p.image_column])
        if isinstance(dataset.features[p.image_column], datasets.Image):
            dataset = dataset.cast_column(p.image_column, datasets.Image(decode=False))  # `load` decodes
        return dataset


# --------------------------------------------------------------------------- coco


class CocoParams(SplitParams):
    annotations: str = Field(description="COCO-format annotation JSON (images, annotations, categories)")
    images: str | None = Field(None, description="folder the file_names are relative to; default: images/ beside it")
    category_map: dict[str, str | None] = Field(
        {},
        description="COCO category name -> recipe category (null: ignore it); names not listed map to the recipe "
        "category they equal, or whose detector prompt they equal (clock -> alarm clock)",
    )
    include_crowd: bool = Field(False, description="keep iscrowd annotations (regions of many objects) as ground truth")


@register("source")
class CocoSource(LocalSource):
    """A COCO dataset: each image, with its annotations of the recipe's categories as ground
    truth in meta["extra"]["ground_truth"] (images with none still flow; detect rejects them)."""

    name = "coco"
    Params = CocoParams

    def plan(self) -> list[Task]:
        path = Path(self.params.annotations)
        try:
            coco = json.loads(path.read_text())
        except (OSError, ValueError) as error:
            raise RecipeError(f"source.annotations: cannot read {path} as COCO JSON: {error}") from None
        images = coco.get("images", [])
        for image in images:
            if "width" not in image or "height" not in image:
                raise RecipeError(
                    f"{path}: image {image.get('id')} has no width/height (the COCO format requires them)"
                )
        truths = self._ground_truths(coco, {image["id"]: (image["width"], image["height"]) for image in images}, path)
        items = [{"image": image, "ground_truth": truths.get(image["id"], [])} for image in images]
        return plan_tasks(items, self.params)

    def _ground_truths(self, coco: dict, sizes: dict[int, tuple[int, int]], path: Path) -> dict[int, list[dict]]:
        """Image id -> the ground truth of the recipe's categories on it (masks as compressed RLE)."""
        ours = self.category_ids(coco.get("categories", []))
        truths: dict[int, list[dict]] = {}
        for ann in coco.get("annotations", []):
            crowd = ann.get("iscrowd") and not self.params.include_crowd
            if ann["category_id"] not in ours or ann["image_id"] not in sizes or crowd:
                continue
            try:
                truth = _ground_truth(ann, ours[ann["category_id"]], *sizes[ann["image_id"]])
            except Exception as error:  # pycocotools raises bare Exceptions for malformed input
                raise RecipeError(f"{path}: annotation {ann.get('id')}: cannot read it: {error}") from None
            truths.setdefault(ann["image_id"], []).append(truth)
        return truths

    def category_ids(self, categories: list[dict]) -> dict[int, str]:
        """COCO category id -> recipe category, for the COCO categories that map to one."""
        wanted = self.recipe.categories
        unknown = sorted(v for v in self.params.category_map.values() if v is not None and v not in wanted)
        if unknown:
            raise RecipeError(f"source.category_map: {unknown} are not among the recipe's categories {wanted}")
        by_word = {}
        for category in reversed(wanted):  # the first recipe category wins a shared word
            for word in (category, *PROMPTS.get(category, ())):
                by_word[word.lower()] = category
        mapped = {}
        for cat in categories:
            name = cat["name"]
            ours = self.params.category_map[name] if name in self.params.category_map else by_word.get(name.lower())
            if ours is not None:
                mapped[cat["id"]] = ours
        return mapped

    def _images(self) -> Path:
        return Path(self.params.images) if self.params.images else Path(self.params.annotations).parent / "images"

    def read(self, task: Task) -> Iterator[Sample]:
        for item in task.items:
            image = item["image"]
            uri = os.path.join(self._images(), image["file_name"])
            sample = new_sample("coco", uri, coco_image=image, ground_truth=item["ground_truth"])
            sample.meta["width"], sample.meta["height"] = image["width"], image["height"]  # `load` checks the file
            yield sample

    def read_bytes(self, sample: Sample) -> bytes:
        name = sample.meta["extra"]["coco_image"]["file_name"]
        try:  # the annotation file may come from anyone: its file names stay inside the images folder
            return inside(self._images(), name).read_bytes()
        except ValueError as error:
            raise ImageError(f"file_name {error}") from None


def _ground_truth(ann: dict, category: str, width: int, height: int) -> dict:
    x, y, w, h = ann["bbox"]  # COCO boxes are xywh
    truth = {"category": category, "bbox": [x, y, x + w, y + h]}
    mask = _coco_rle(ann.get("segmentation"), width, height)
    if mask is not None:
        truth["mask"] = mask
    return truth


def _coco_rle(segmentation, width: int, height: int) -> dict | None:
    """Polygons, uncompressed RLE or compressed RLE -> compressed RLE with str counts (None: no mask)."""
    if isinstance(segmentation, list):
        segmentation = [polygon for polygon in segmentation if len(polygon) >= 6]  # fewer than 3 points: no area
    if not segmentation:
        return None
    if isinstance(segmentation, dict) and isinstance(segmentation["counts"], str):
        return {"size": list(segmentation["size"]), "counts": segmentation["counts"]}
    from pycocotools import mask as coco_mask

    if isinstance(segmentation, list):
        rle = coco_mask.merge(coco_mask.frPyObjects(segmentation, height, width))
    else:
        rle = coco_mask.frPyObjects(segmentation, height, width)
    return {"size": [int(v) for v in rle["size"]], "counts": rle["counts"].decode("ascii")}


# --------------------------------------------------------------------------- laion_parquet


class KnnParams(Params):
    embeddings: str = Field(description=".npy file of N x D image embeddings (e.g. CLIP), row i = metadata row i")
    metadata: str = Field(description="parquet file or folder of parts with the N rows the embeddings belong to")
    query_embeddings: str = Field(description=".npy file of Q x D query embeddings (e.g. CLIP text of the queries)")
    k: int = Field(100, ge=1, description="neighbours taken per query")
    min_similarity: float | None = Field(None, ge=-1, le=1, description="drop neighbours with a lower cosine")


class LaionParams(SplitParams):
    path: str | None = Field(None, description="LAION-style metadata: a parquet file or a folder of parts")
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
    together with (optionally) the nearest neighbours of query embeddings in an embedding index.
    A URL listed twice is taken once."""

    name = "laion_parquet"
    Params = LaionParams

    def plan(self) -> list[Task]:
        p = self.params
        found: dict[str, dict] = {}  # url -> item, in the order found
        if p.path is not None:
            captions = [p.caption_column] if p.queries else []
            self._collect(found, self._rows(p.path, self._caption_filter(), captions))
        if p.knn is not None and not self._full(found):
            similarity = knn_rows(p.knn)
            rows = self._rows(p.knn.metadata, _rows_among(similarity), [])
            self._collect(found, ((i, {**row, "similarity": similarity[i]}) for i, row in rows))
        return plan_tasks(list(found.values()), p)

    def read(self, task: Task) -> Iterator[Sample]:
        for item in task.items:
            extra = {name: item[name] for name in ("caption", "similarity") if item.get(name) is not None}
            if item.get("width") and item.get("height"):
                extra["listed_size"] = [item["width"], item["height"]]
            yield new_sample("url", item["url"], **extra)

    def _full(self, found: dict) -> bool:
        return self.params.limit is not None and len(found) >= self.params.limit

    def _collect(self, found: dict[str, dict], rows: Iterator[tuple[int, dict]]) -> None:
        for _, row in rows:
            if self._full(found):
                return
            found.setdefault(row["url"], row)

    def _caption_filter(self):
        p = self.params
        if not p.queries:
            return None
        if p.match == "words":
            words = [r"\s+".join(re.escape(word) for word in query.split()) for query in p.queries]
            pattern = r"\b(?:" + "|".join(words) + r")\b"
        else:
            pattern = "|".join(f"(?:{query})" for query in p.queries)
        import pyarrow as pa
        import pyarrow.compute as pc

        def keep(batch: pa.RecordBatch, offset: int) -> pa.Array:
            try:
                return pc.match_substring_regex(batch.column(p.caption_column), pattern, ignore_case=True)
            except pa.ArrowInvalid as error:
                raise RecipeError(f"source.queries: not a valid regular expression: {error}") from None

        return keep

    def _rows(self, path: str, keep, keep_columns: list[str]) -> Iterator[tuple[int, dict]]:
        """(row number, row) of the parquet file(s) at `path` that pass `keep` and the size limits,
        read one batch of rows at a time so memory stays flat however big the files are."""
        import pyarrow.compute as pc
        import pyarrow.parquet as pq

        p = self.params
        limits = [(c, m) for c, m in ((p.width_column, p.min_width), (p.height_column, p.min_height)) if m is not None]
        needed = [p.url_column, *keep_columns, *(c for c, _ in limits)]
        offset = 0
        for file in parquet_files(path):
            parquet = pq.ParquetFile(file)
            present = parquet.schema_arrow.names
            missing = [c for c in needed if c not in present]
            if missing:
                raise RecipeError(f"source: {file} has no column {missing} (it has {present}); set the *_column keys")
            wanted = [p.caption_column, p.width_column, p.height_column]
            columns = list(dict.fromkeys(needed + [c for c in wanted if c in present]))
            names = [self._item_name(c) for c in columns]
            for batch in parquet.iter_batches(batch_size=_ROWS_PER_READ, columns=columns):
                mask = pc.is_valid(batch.column(p.url_column))
                if keep is not None:
                    mask = pc.and_(mask, keep(batch, offset))
                for column, minimum in limits:
                    mask = pc.and_(mask, pc.greater_equal(batch.column(column), minimum))
                mask = pc.fill_null(mask, False)
                indices = np.flatnonzero(mask.to_numpy(zero_copy_only=False)) + offset
                yield from zip(indices.tolist(), batch.filter(mask).rename_columns(names).to_pylist())
                offset += len(batch)

    def _item_name(self, column: str) -> str:
        p = self.params
        return {p.url_column: "url", p.caption_column: "caption", p.width_column: "width", p.height_column: "height"}[
            column
        ]


def _rows_among(rows: dict[int, float]):
    """A `keep` filter taking the given row numbers."""
    chosen = np.array(sorted(rows), np.int64)

    def keep(batch: pa.RecordBatch, offset: int) -> pa.Array:
        import pyarrow as pa

        lo, hi = np.searchsorted(chosen, [offset, offset + len(batch)])
        mask = np.zeros(len(batch), bool)
        mask[chosen[lo:hi] - offset] = True
        return pa.array(mask)

    return keep


def parquet_files(path: str | Path) -> list[Path]:
    path = Path(path)
    files = sorted(path.rglob("*.parquet")) if path.is_dir() else [path] if path.is_file() else []
    if not files:
        raise RecipeError(f"source: no parquet file at {path}")
    return files


def knn_rows(knn: KnnParams) -> dict[int, float]:
    """Metadata row -> best cosine similarity, for the union of every query's `k` nearest rows."""
    embeddings = np.load(knn.embeddings, mmap_mode="r")  # memory-mapped: read in chunks below
    queries = np.atleast_2d(np.load(knn.query_embeddings)).astype(np.float32)
    if embeddings.ndim != 2 or queries.shape[1] != embeddings.shape[1]:
        raise RecipeError(
            f"source.knn: embeddings {embeddings.shape} and query_embeddings {queries.shape} "
            "must be N x D and Q x D with the same D"
        )
    import pyarrow.parquet as pq

    listed = sum(pq.ParquetFile(f).metadata.num_rows for f in parquet_files(knn.metadata))
    if listed != len(embeddings):
        raise RecipeError(f"source.knn: {len(embeddings)} embeddings but {listed} metadata rows; they must be aligned")
    queries /= np.maximum(np.linalg.norm(queries, axis=1, keepdims=True), 1e-12)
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
    chosen: dict[int, float] = {}
    for row, sim in zip(best_rows.ravel().tolist(), best.ravel().tolist()):
        if knn.min_similarity is None or sim >= knn.min_similarity:
            chosen[row] = max(sim, chosen.get(row, -1.0))
    return chosen


# --------------------------------------------------------------------------- load


@register("stage")
class Load(Stage):
    """Reads and decodes the images of a local source (image_folder, hf_dataset, coco) into
    files["orig.jpg"]; unreadable, corrupt or oversized files are rejected with the reason."""

    name = "load"
    Params = ImageParams

    def check(self) -> None:
        kind = self.recipe.source.kind
        source = registry.lookup("source", kind)
        if issubclass(source, UrlSource):
            raise StageCheckError(f"source {kind!r} lists image URLs: fetch them with the `download` stage, not `load`")
        if not issubclass(source, LocalSource):
            raise StageCheckError(f"source {kind!r} makes its own pictures: it needs no `load` stage")

    def setup(self) -> None:
        self._source: LocalSource = registry.lookup("source", self.recipe.source.kind)(self.recipe.source, self.recipe)

    def process(self, batch: list[Sample], task: Task) -> Iterator[Sample | Reject]:
        for sample in batch:
            yield self.load(sample)

    def load(self, sample: Sample) -> Sample | Reject:
        uri = sample.meta["source"]["uri"]
        try:
            image = decode_image(self._source.read_bytes(sample), self.params)
        except ImageError as error:
            return Reject(sample.key, error.reason, {"uri": uri})
        except OSError as error:
            return Reject(sample.key, f"cannot read {uri}: {error.strerror or error}", {"uri": uri})
        declared = (sample.meta.get("width"), sample.meta.get("height"))
        if None not in declared and declared != image.original_size:
            return Reject(
                sample.key,
                f"image is {image.original_size[0]}x{image.original_size[1]} but the source lists it as "
                f"{declared[0]}x{declared[1]}, so its annotations would not fit (for photos annotated as stored, "
                "ignoring their EXIF orientation, set exif_transpose: false)",
                {"uri": uri},
            )
        return set_image(sample, image)
