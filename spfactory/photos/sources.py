"""The image sources of `spfactory build`, and the `load` stage that gives local items their pixels.

A source only says which images there are; it never reads pixels, because a source cannot
reject an item and a bad file must become a `Reject`, not a crash. Each item becomes a Sample
with no files yet: key = hashed_key(uri), meta["source"] = {"kind", "uri"}. One of two stages
then fetches and decodes it (spfactory.vision.images) and rejects what cannot be used:

  load       for local sources (`image_folder`, `hf_dataset`, `coco`): it asks the recipe's
             source for the item's bytes (`LocalSource.read_bytes`)
  download   for URL sources (`laion_parquet`, in spfactory.photos.laion), in spfactory.photos.download

Each stage refuses, before any work, a source meant for the other one, and says which to use.
"""

from __future__ import annotations

import json
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from pydantic import Field

from spfactory.core import registry
from spfactory.core.components import Source, Stage, StageCheckError, Task, chunk_tasks
from spfactory.core.paths import inside
from spfactory.core.recipe import Params, RecipeError
from spfactory.core.registry import register
from spfactory.core.sample import Reject, Sample, hashed_key
from spfactory.photos.vocabulary import PROMPTS
from spfactory.vision.images import ImageError, ImageParams, decode_image, set_image

IMAGE_EXTENSIONS = [".jpg", ".jpeg", ".png", ".webp", ".bmp", ".gif", ".tif", ".tiff"]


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
