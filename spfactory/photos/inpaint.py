"""The `inpaint` stage: removes detected objects from each image, one output sample per removal.

Fan-out: an image with N usable objects gives N samples, key = hashed_key(image key, "obj", i),
with only object i's (already dilated) mask inpainted; files["orig.jpg"] stays the original,
files["jpg"] is the inpainted image and meta["objects"] = [object i].

Multi-object samples (`multi_object: p`): with probability p (drawn from the image key and the
recipe seed), an image also gives one sample where a PAIR of objects of the same category is
removed together with 1-2 DISTRACTORS, objects of other categories. The pair are the targets
(meta["objects"]: the SP target is where they were, for their one category); the distractors
are recorded in meta["extra"]["distractors"]. Distractors are removed too so that inpainting
traces are not a give-away of where the target is, and they are of other categories so that no
removed object of the queried category is missing from the target. Images without such a pair
and at least one object of another category give no multi-object sample.

Backends: every registered inpainter (spfactory.vision.inpainters: opencv, cv2.inpaint with no
weights; lama, big-lama TorchScript; sd, diffusers), with its parameters before the stage's, and
mixture (per sample, one of several configured backends, by weight, drawn from the sample key
and the recipe seed). Whatever the backend, the output is composited: pixels outside the hole
(and its feather band) are the original's, bit for bit. Stable Diffusion's noise is seeded from
the task seed and the sample key.

Against the inpainting shortcut (a model that learns where the fill is instead of where objects
belong; `spfactory audit` measures it): `decoys: k` also fills k regions the shape of a removed
object where no object of the image is, so a filled patch is not the answer; they are recorded in
meta["extra"]["decoys"] ({"bbox", "mask"}) and are not targets. `feather: f` fills f pixels
more around the hole and blends the fill into the picture over that band (no hard seam).

Each output records in meta["extra"]: "image_key" (the input image), "removed" ({"targets",
"distractors"}: indices into the image's objects), "inpaint_backend" (and, for a mixture,
"inpaint_choice", the index of the choice used)."""

from __future__ import annotations

import copy
import functools
from dataclasses import dataclass
from typing import Annotated, Literal, Union

import numpy as np
from pydantic import Discriminator, Field, Tag, create_model

from spfactory.core import registry
from spfactory.core.components import Resources, Stage, Task, derive_seed
from spfactory.core.masks import decode_rle, encode_rle, mask_bbox
from spfactory.core.recipe import Params
from spfactory.core.registry import register, tag
from spfactory.core.sample import Reject, Sample, hashed_key
from spfactory.vision.inpainters import Failed, Inpainter


class FanOutParams(Params):
    multi_object: float | None = Field(
        None,
        ge=0,
        le=1,
        description="probability that an image also gives a sample with a same-category pair plus 1-2 "
        "distractors removed; null: single objects only",
    )
    decoys: int = Field(
        0,
        ge=0,
        le=8,
        description="decoy holes per output sample: regions the shape of a removed object, placed where no object "
        "is and filled too, recorded in meta['extra']['decoys'] (not targets)",
    )
    feather: int = Field(
        0, ge=0, le=64, description="pixels around the hole that are filled too and blended into the picture (0: none)"
    )


def _choice(inpainter: type[Inpainter]) -> type[Params]:
    """A mixture entry: a backend's parameters plus its name and weight."""
    return create_model(
        f"{inpainter.Params.__name__.removesuffix('Params')}Choice",
        __base__=inpainter.Params,
        backend=(Literal[inpainter.name], Field(description="the backend of this choice")),
        weight=(float, Field(gt=0, description="relative frequency (weights are normalised to sum to 1)")),
    )


def _choice_tag(value) -> str | None:
    backend = value.get("backend") if isinstance(value, dict) else getattr(value, "backend", None)
    return tag("inpaint", backend) if isinstance(backend, str) else None


@functools.cache
def mixture_params() -> type[Params]:
    """The mixture's parameters: a choice of every registered inpainter."""
    inpainters = registry.components("inpainter")
    # Tagged like the stage of that backend, so recipe errors read stages[0].choices[1].weight (the
    # recipe drops registered tags from error paths); a custom error type because the recipe reads
    # pydantic's own tag errors as a wrong stage name.
    choices = tuple(Annotated[_choice(cls), Tag(tag("inpaint", name))] for name, cls in inpainters.items())
    choice = Annotated[
        Union[choices],  # noqa: UP007 (built at run time)
        Discriminator(
            _choice_tag,
            custom_error_type="invalid_backend",
            custom_error_message=f"each choice needs a `backend`, one of: {', '.join(inpainters)}",
        ),
    ]
    choices_field = Field(
        min_length=1,
        description="backends to pick from per sample, each with its parameters and a weight "
        "(the paper: lama 0.6, sd 0.4)",
    )
    return create_model("MixtureParams", __base__=FanOutParams, choices=(list[choice], choices_field))


class RegisteredChoices:
    """`MixtureInpaint.Params`, made on first use: by then every component module is imported, so an
    inpainter registered by any of them is a choice (the registry is not complete while this module loads)."""

    def __get__(self, instance, owner) -> type[Params]:
        return mixture_params()


@dataclass(frozen=True)
class Removal:
    """One output sample to make: which objects of the image are targets and which are distractors."""

    key: str
    targets: tuple[int, ...]
    distractors: tuple[int, ...] = ()


@register("stage")
class Inpaint(Stage):
    """Removes each object (and optionally groups of objects) from the image, one sample each."""

    name = "inpaint"
    backend_kind = "inpainter"
    Params = FanOutParams

    @classmethod
    def params_for(cls, backend: type[Inpainter]) -> type[Params]:
        # the inpainter's parameters first: the order recipes' provenance has always listed them in
        return create_model(cls.Params.__name__, __base__=(cls.Params, backend.Params))

    def __init__(self, params, recipe):
        super().__init__(params, recipe)
        self.inpainters: list[Inpainter] = [
            registry.lookup("inpainter", backend)(params) for backend, params in self._backends()
        ]
        self.resources = Resources(
            gpus=1 if any(i.needs_gpu for i in self.inpainters) else 0,
            model=any(i.loads_model for i in self.inpainters),
        )

    def _backends(self) -> list[tuple[str, Params]]:
        """Each inpainter of the stage: its backend name and parameters."""
        return [(self.backend, self.params)]

    def choose(self, key: str) -> int:
        """Which of `self.inpainters` fills the sample with this key."""
        return 0

    def check(self) -> None:
        for inpainter in self.inpainters:
            inpainter.check()

    def setup(self) -> None:
        for inpainter in self.inpainters:
            inpainter.load()

    def process(self, batch: list[Sample], task: Task):
        for sample in batch:
            yield from self._fan_out(sample, task)

    def _fan_out(self, sample: Sample, task: Task):
        image = sample.files.get("orig.jpg")
        if not isinstance(image, np.ndarray) or image.ndim != 3 or image.shape[2] != 3 or image.dtype != np.uint8:
            yield Reject(sample.key, "no decoded RGB image in files['orig.jpg'] (run a source or download stage first)")
            return
        objects = sample.meta.get("objects") or []
        if not objects:
            yield Reject(sample.key, "the image has no objects to remove")
            return
        masks: dict[int, np.ndarray] = {}
        removals = []
        for index, obj in enumerate(objects):
            key = hashed_object_key(sample.key, index)
            mask, problem = _object_mask(obj, image.shape[:2])
            if problem:
                yield Reject(key, problem, {"image_key": sample.key, "object_index": index})
                continue
            masks[index] = mask
            removals.append(Removal(key, (index,)))
        group = self._group(sample.key, objects, masks)
        if group:
            removals.append(group)
        yield from self._inpaint(sample, image, masks, removals, task)

    def _group(self, image_key: str, objects: list[dict], masks: dict[int, np.ndarray]) -> Removal | None:
        """The multi-object removal of this image, if it gets one (see the module docstring)."""
        if not self.params.multi_object:
            return None
        rng = np.random.default_rng(derive_seed(self.recipe.seed, "inpaint-multi-object", image_key))
        if rng.random() >= self.params.multi_object:
            return None
        by_category: dict[str, list[int]] = {}
        for index in masks:
            by_category.setdefault(objects[index]["category"], []).append(index)
        paired = sorted(category for category, found in by_category.items() if len(found) >= 2)
        if not paired:
            return None
        category = paired[rng.integers(len(paired))]
        others = [index for index in masks if objects[index]["category"] != category]
        if not others:
            return None
        targets = sorted(rng.choice(by_category[category], 2, replace=False).tolist())
        count = min(len(others), int(rng.integers(1, 3)))
        distractors = sorted(rng.choice(others, count, replace=False).tolist())
        key = hashed_object_key(image_key, *targets, "distractors", *distractors)
        return Removal(key, tuple(targets), tuple(distractors))

    def _inpaint(self, sample: Sample, image: np.ndarray, masks: dict, removals: list[Removal], task: Task):
        by_inpainter: dict[int, list[Removal]] = {}
        for removal in removals:
            by_inpainter.setdefault(self.choose(removal.key), []).append(removal)
        outputs: dict[str, Sample | Reject] = {}
        occupied = _occupied(sample.meta["objects"], masks, image.shape[:2])
        for choice, chosen in by_inpainter.items():
            decoys = [self._decoys(r, masks, occupied) for r in chosen]
            holes = [
                np.logical_or.reduce([masks[i] for i in r.targets + r.distractors] + d) for r, d in zip(chosen, decoys)
            ]
            weights = [blend_weights(hole, self.params.feather) for hole in holes]
            seeds = [derive_seed(task.seed, "inpaint", r.key) for r in chosen]
            filled = self.inpainters[choice].inpaint(image, [w > 0 for w in weights], seeds)
            for removal, placed, weight, result in zip(chosen, decoys, weights, filled):
                if isinstance(result, Failed):
                    outputs[removal.key] = Reject(removal.key, result.reason, {"image_key": sample.key})
                else:
                    inpainted = composite(image, result, weight)
                    outputs[removal.key] = self._output(sample, removal, inpainted, choice, placed)
        yield from (outputs[removal.key] for removal in removals)  # in object order, whichever backend

    def _decoys(self, removal: Removal, masks: dict[int, np.ndarray], occupied: np.ndarray) -> list[np.ndarray]:
        """`decoys` regions the shape of the removal's targets (in turn), where no object is."""
        if not self.params.decoys:
            return []
        rng = np.random.default_rng(derive_seed(self.recipe.seed, "inpaint-decoys", removal.key))
        shapes = [masks[removal.targets[k % len(removal.targets)]] for k in range(self.params.decoys)]
        return place_decoys(shapes, occupied, rng)

    def _output(
        self, sample: Sample, removal: Removal, inpainted: np.ndarray, choice: int, decoys: list[np.ndarray]
    ) -> Sample:
        meta = copy.deepcopy(sample.meta)  # later stages annotate objects in place: no sharing
        objects = meta["objects"]
        meta["key"] = removal.key
        meta["objects"] = [objects[i] for i in removal.targets]
        extra = meta.setdefault("extra", {})
        extra.update(
            image_key=sample.key,
            removed={"targets": list(removal.targets), "distractors": list(removal.distractors)},
            **self._backend_record(choice),
        )
        if removal.distractors:
            extra["distractors"] = [objects[i] for i in removal.distractors]
        if decoys:
            extra["decoys"] = [{"bbox": mask_bbox(d), "mask": encode_rle(d)} for d in decoys]
        return Sample(removal.key, meta, {**sample.files, "jpg": inpainted})

    def _backend_record(self, choice: int) -> dict:
        return {"inpaint_backend": self.backend}


def hashed_object_key(image_key: str, *parts: object) -> str:
    return hashed_key(image_key, "obj", *parts)


def composite(original: np.ndarray, inpainted: np.ndarray, weight: np.ndarray) -> np.ndarray:
    """weight * inpainted + (1 - weight) * original; where the weight is 0, the original's pixels exactly
    (a boolean hole: a hard edge)."""
    if inpainted.shape != original.shape:
        raise ValueError(f"the inpainter returned shape {inpainted.shape} for an image of shape {original.shape}")
    if weight.dtype == bool:
        return np.where(weight[..., None], inpainted, original)
    blended = weight[..., None] * inpainted + (1 - weight[..., None]) * original
    return np.where(weight[..., None] > 0, np.rint(blended), original).astype(original.dtype)


def blend_weights(hole: np.ndarray, feather: int) -> np.ndarray:
    """The fill's weight per pixel: the hole itself (feather 0), or 1 in the hole falling linearly to 0
    at `feather` pixels from it."""
    if not feather:
        return hole
    import cv2

    distance = cv2.distanceTransform((~hole).astype(np.uint8), cv2.DIST_L2, 5)
    return np.clip(1 - distance / (feather + 1), 0, 1).astype(np.float32)


DECOY_MARGIN = 3  # pixels between a decoy and any object or other decoy


def place_decoys(shapes: list[np.ndarray], occupied: np.ndarray, rng: np.random.Generator, tries: int = 64) -> list:
    """Each shape (a mask) moved to a random place at least DECOY_MARGIN pixels from anything `occupied`
    and from the other decoys (a fill beside an object would smear it); a shape that finds no such place
    in `tries` draws is left out."""
    import cv2

    size = 2 * DECOY_MARGIN + 1
    taken = cv2.dilate(occupied.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)
    placed = []
    for shape in shapes:
        rows, cols = np.nonzero(shape)
        crop = shape[rows.min() : rows.max() + 1, cols.min() : cols.max() + 1]
        free_rows, free_cols = taken.shape[0] - crop.shape[0] + 1, taken.shape[1] - crop.shape[1] + 1
        for _ in range(tries if free_rows > 0 and free_cols > 0 else 0):
            top, left = int(rng.integers(free_rows)), int(rng.integers(free_cols))
            window = taken[top : top + crop.shape[0], left : left + crop.shape[1]]
            if not (window & crop).any():
                decoy = np.zeros_like(taken)
                decoy[top : top + crop.shape[0], left : left + crop.shape[1]] = crop
                placed.append(decoy)
                taken |= cv2.dilate(decoy.astype(np.uint8), np.ones((size, size), np.uint8)).astype(bool)
                break
    return placed


def _occupied(objects: list[dict], masks: dict[int, np.ndarray], shape: tuple[int, int]) -> np.ndarray:
    """Where the image's objects are: their masks, or the box of one whose mask is unusable."""
    occupied = np.zeros(shape, bool)
    for index, obj in enumerate(objects):
        if index in masks:
            occupied |= masks[index]
        elif len(obj.get("bbox") or []) == 4:
            x0, y0, x1, y1 = (max(int(round(v)), 0) for v in obj["bbox"])
            occupied[y0:y1, x0:x1] = True
    return occupied


def _object_mask(obj: dict, shape: tuple[int, int]) -> tuple[np.ndarray | None, str | None]:
    """The object's decoded mask, or why it cannot be inpainted."""
    if not obj.get("mask"):
        return None, "the object has no mask (run the segment stage before inpaint)"
    try:
        mask = decode_rle(obj["mask"])
    except Exception as error:  # pycocotools raises several types on malformed RLE; any of them means unusable
        return None, f"the object's mask cannot be decoded ({type(error).__name__}: {error})"
    if mask.shape != shape:
        return None, f"the object's mask is {mask.shape[1]}x{mask.shape[0]}, the image {shape[1]}x{shape[0]}"
    if not mask.any():
        return None, "the object's mask is empty after decoding"
    return mask, None


@register("stage")
class MixtureInpaint(Inpaint):
    """Per sample, one of several backends, picked by weight from the sample key and the recipe seed
    (the paper: lama 0.6, sd 0.4); the one used is in meta["extra"]["inpaint_backend"]."""

    backend = "mixture"
    backend_kind = None  # a backend of its own, not one inpainter
    Params = RegisteredChoices()

    def __init__(self, params, recipe):
        super().__init__(params, recipe)
        weights = np.array([choice.weight for choice in params.choices])
        self._cumulative = np.cumsum(weights / weights.sum())

    def _backends(self) -> list[tuple[str, Params]]:
        return [(choice.backend, choice) for choice in self.params.choices]

    def choose(self, key: str) -> int:
        uniform = derive_seed(self.recipe.seed, "inpaint-mixture", key) / 2**63
        return min(int(np.searchsorted(self._cumulative, uniform, side="right")), len(self._cumulative) - 1)

    def _backend_record(self, choice: int) -> dict:
        return {"inpaint_backend": self.params.choices[choice].backend, "inpaint_choice": choice}
