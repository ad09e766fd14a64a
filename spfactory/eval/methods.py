"""SP methods to evaluate: CLIP-UNet checkpoints and the paper's baselines.

Each method is a class registered with `@register("method")`: it turns a list of decoded samples
(`spfactory.data` dicts) into one binary mask per sample, at the sample's resolution. Its recipe
entry (`methods:` in an eval recipe) is its Params, picked by `method:` (its name).

- clip_unet:       a checkpoint folder written by `spfactory train`; sigmoid > threshold (one for
                   all categories, or each category's from `spfactory calibrate`), optionally
                   restricted to upward-facing surfaces as Prior+Detector's mask is (`surfaces_only`).
- prior_detector:  receptacle priors (appendix Table 6, or Table 5) + a detector of receptacles:
                   `oracle` (sim: the sample's own receptacle masks) or a build detector (owlv2,
                   owlvit, grounding-dino: boxes, for real images). Mask = union of the detected
                   receptacles the prior lists for the object's category, restricted to
                   upward-facing surfaces when the sample has them (`surfaces_only`).
- vlm:             the LLaVA or GPT-4V prompt through an OpenAI-compatible chat API; boxes -> mask.
- empty, full, surfaces: nothing; the whole image; every upward-facing pixel.
- centre:          a centred ellipse (the viewpoint bias of object-centred views).
- target:          the SP target itself (`target_of(sample, "object")`): the metrics' self-check,
                   which every eval report shows first (it must score TrP 100)."""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from typing import TYPE_CHECKING, Annotated, ClassVar, Literal

import numpy as np
from pydantic import Field, field_validator
from pydantic_core import PydanticCustomError

from spfactory.core import registry
from spfactory.core.errors import UserError
from spfactory.core.recipe import Params
from spfactory.core.registry import register
from spfactory.data.targets import target_of
from spfactory.eval.metrics import upward_surface
from spfactory.eval.priors import TABLES, PriorTable, canonical, valid_receptacles
from spfactory.eval.vlm import ChatClient, VLMError, boxes_to_mask, parse_boxes, prompt_for
from spfactory.vision.devices import Device, resolve_device

if TYPE_CHECKING:
    import torch


class EvalError(UserError, RuntimeError):
    """An evaluation that cannot run; the message says what to change."""


class MethodParams(Params):
    label: str | None = Field(None, description="the report's name for this method")


def on_upward_surfaces(mask: np.ndarray, sample: dict) -> np.ndarray:
    """The mask where the sample's surfaces face up (`upward_surface`); the mask itself when the sample
    has no way to tell (a real image without depth)."""
    surface = upward_surface(sample)
    return mask if surface is None else mask & surface


class Method:
    """An SP method: decoded samples in, one bool mask per sample (at the sample's resolution) out."""

    name: ClassVar[str]  # its `method:` in a recipe
    Params: ClassVar[type[MethodParams]] = MethodParams
    default_label: str  # the report's name for it unless the recipe gives a `label`

    def __init__(self, params: MethodParams):
        self.params = params

    @property
    def label(self) -> str:
        return self.params.label or self.default_label

    def predict(self, samples: list[dict]) -> list[np.ndarray]:
        raise NotImplementedError


# --- CLIP-UNet --------------------------------------------------------------------------------


Threshold = Annotated[float, Field(gt=0, lt=1)]


class ClipUNetParams(MethodParams):
    checkpoint: str = Field(description="a model folder written by spfactory train (e.g. out/train-sim/model)")
    threshold: Threshold = Field(0.5, description="a pixel is predicted where sigmoid(logit) > threshold")
    surfaces_only: bool = Field(
        False,
        description="keep the mask only on upward-facing surfaces where the sample has them (surface.png, or "
        "depth and camera), as Prior+Detector does: the same geometry for both; off, the model's own mask",
    )
    thresholds: str | dict[str, Threshold] | None = Field(
        None,
        description="per-category thresholds: the thresholds.json `spfactory calibrate` writes for this "
        "checkpoint, or {category: threshold}; a category not listed uses `threshold`",
    )
    batch_size: int = Field(16, ge=1, description="images per forward pass")
    device: Device = Field("auto", description="auto (CUDA when available), cpu or cuda")


@register("method")
class ClipUNet(Method):
    """A model folder written by `spfactory train`; a pixel is predicted where sigmoid(logit) > the
    threshold of the category asked for (`thresholds`, else `threshold`)."""

    name = "clip_unet"
    Params = ClipUNetParams
    default_label = "CLIP-UNet"

    def __init__(self, params: ClipUNetParams):
        from spfactory.model import from_pretrained

        super().__init__(params)
        self.device = resolve_device(params.device)
        self.model = from_pretrained(params.checkpoint, device=self.device).eval()
        self.size = self.model.config.input_size
        self.thresholds = params.thresholds
        if isinstance(params.thresholds, str):
            from spfactory.eval.calibrate import read_thresholds

            self.thresholds = read_thresholds(params.thresholds, params)

    def logits(self, images: list[np.ndarray], categories: list[str]) -> list[np.ndarray]:
        """Per image: logits at the image's own resolution (the model runs at its input size, or
        at each image's size when it has none: then only images of one size share a batch)."""
        import torch
        import torch.nn.functional as F

        out = []
        with torch.no_grad():
            for chunk in self._chunks(images):
                size = self.size or list(images[chunk[0]].shape[:2])
                batch = torch.stack([_tensor(images[i], size) for i in chunk]).to(self.device)
                logits = self.model(batch, [categories[i] for i in chunk]).float()
                for i, logit in zip(chunk, logits):
                    full = F.interpolate(logit[None], size=images[i].shape[:2], mode="bilinear")[0, 0]
                    out.append(full.cpu().numpy())
        return out

    def _chunks(self, images: list[np.ndarray]) -> list[list[int]]:
        """Consecutive indices, at most batch_size each, of images that can be stacked."""
        chunks: list[list[int]] = []
        for i, image in enumerate(images):
            last = chunks[-1] if chunks else None
            same = last is not None and (self.size or images[last[0]].shape == image.shape)
            if same and len(last) < self.params.batch_size:
                last.append(i)
            else:
                chunks.append([i])
        return chunks

    def threshold(self, category: str) -> float:
        return (self.thresholds or {}).get(category, self.params.threshold)

    def mask(self, logit: np.ndarray, sample: dict, threshold: float) -> np.ndarray:
        """The predicted mask of one sample's logits at a threshold (on its upward surfaces with `surfaces_only`)."""
        mask = logit > np.log(threshold / (1 - threshold))  # sigmoid(x) > t <=> x > logit(t)
        return on_upward_surfaces(mask, sample) if self.params.surfaces_only else mask

    def predict(self, samples: list[dict]) -> list[np.ndarray]:
        logits = self.logits([s["image"] for s in samples], [s["category"] for s in samples])
        return [self.mask(logit, s, self.threshold(s["category"])) for logit, s in zip(logits, samples)]


def _tensor(image: np.ndarray, size: list[int]) -> torch.Tensor:
    import torch
    import torch.nn.functional as F

    tensor = torch.from_numpy(np.require(image, requirements=["C", "W"])).permute(2, 0, 1).float().div_(255)
    if list(tensor.shape[-2:]) != list(size):
        tensor = F.interpolate(tensor[None], size=tuple(size), mode="bilinear", antialias=True)[0]
    return tensor


# --- Prior + Detector -------------------------------------------------------------------------


class PriorDetectorParams(MethodParams):
    priors: PriorTable = Field("table6", description="table6: the LLM priors of the paper's baseline; table5")
    detector: str = Field(
        "oracle",
        description="oracle: the sample's ground-truth receptacle masks (sim); or a build detector (boxes)",
        json_schema_extra=lambda schema: schema.update(enum=detector_choices()),
    )
    model: str | None = Field(None, description="detector model folder or hub id (default: the backend's standard)")
    score_threshold: float = Field(0.3, ge=0, le=1, description="detector: keep boxes scoring above this")
    surfaces_only: bool = Field(True, description="restrict the mask to upward-facing surfaces where known")
    device: Device = Field("auto", description="detector: auto, cpu or cuda")

    @field_validator("detector")
    @classmethod
    def _registered(cls, detector: str) -> str:
        choices = detector_choices()
        if detector not in choices:
            expected = " or ".join([", ".join(map(repr, choices[:-1])), repr(choices[-1])])
            raise PydanticCustomError("literal_error", "Input should be {expected}", {"expected": expected})
        return detector


def detector_choices() -> list[str]:
    """`oracle` and every registered detector; read when a recipe is validated (a Literal made at import
    would ask the registry while it is still importing this module)."""
    return ["oracle", *registry.components("detector")]


@register("method")
class PriorDetector(Method):
    """Receptacle priors (appendix Table 6 or 5) + a receptacle detector: the union of the detected
    receptacles the prior lists for the object's category, on upward-facing surfaces where known."""

    name = "prior_detector"
    Params = PriorDetectorParams

    def __init__(self, params: PriorDetectorParams):
        super().__init__(params)
        self.default_label = f"Prior+Detector ({params.detector}, {params.priors})"
        self.detector = None if params.detector == "oracle" else self._detector()

    def _detector(self):
        from spfactory.vision.hub import check_model

        backend = registry.lookup("detector", self.params.detector)
        model = self.params.model or backend.default_model
        check_model(model, backend.model_types, f"method prior_detector (detector {self.params.detector})")
        names = sorted({canonical(name) for rows in TABLES[self.params.priors].values() for name in rows})
        return backend(model, self.params.device, [(name, name) for name in names])

    def receptacle_masks(self, samples: list[dict]) -> list[list[tuple[str, np.ndarray]]]:
        """Per sample: (canonical receptacle category, mask) of every receptacle found."""
        if self.detector is None:
            return [_labelled_receptacles(sample) for sample in samples]
        found = self.detector.detect([s["image"] for s in samples], self.params.score_threshold)
        out = []
        for sample, detections in zip(samples, found):
            height, width = sample["image"].shape[:2]
            masks = []
            for detection in detections:
                x0, y0, x1, y1 = (int(round(v)) for v in detection.bbox)
                mask = np.zeros((height, width), bool)
                mask[max(0, y0) : max(0, y1), max(0, x0) : max(0, x1)] = True
                masks.append((detection.category, mask))
            out.append(masks)
        return out

    def predict(self, samples: list[dict]) -> list[np.ndarray]:
        predictions = []
        for sample, receptacles in zip(samples, self.receptacle_masks(samples)):
            valid = valid_receptacles(sample["category"], self.params.priors)
            mask = np.zeros(sample["image"].shape[:2], bool)
            for category, region in receptacles:
                if category in valid:
                    mask |= region
            predictions.append(on_upward_surfaces(mask, sample) if self.params.surfaces_only else mask)
        return predictions


def _labelled_receptacles(sample: dict) -> list[tuple[str, np.ndarray]]:
    """The oracle detector: every receptacle instance of the sample with its category."""
    ids = sample.get("receptacle_ids")
    if ids is None:
        raise EvalError(
            f"sample {sample['key']} has no receptacles.png: the oracle detector needs sim samples "
            "(use detector: owlv2, owlvit or grounding-dino on real images)"
        )
    return [(canonical(r["category"]), ids == r["id"]) for r in sample["receptacles"]]


# --- VLM boxes --------------------------------------------------------------------------------


class VLMParams(MethodParams):
    prompt: Literal["llava", "gpt4v"] = Field(description="which appendix prompt: llava (one box) or gpt4v (boxes)")
    base_url: str | None = Field(
        None, description="API base, e.g. http://localhost:8000/v1 (default: $OPENAI_BASE_URL)"
    )
    model: str | None = Field(None, description="model name sent to the API (default: $OPENAI_MODEL)")
    api_key: str | None = Field(None, description="API key (better: leave it out and set the api_key_env variable)")
    api_key_env: str = Field("OPENAI_API_KEY", description="environment variable holding the API key")
    timeout_s: float = Field(60.0, gt=0, description="seconds per request")
    retries: int = Field(2, ge=0, description="retries after connection errors, HTTP 429 and 5xx")
    max_tokens: int = Field(300, ge=1, description="longest answer")
    concurrency: int = Field(4, ge=1, description="requests in flight at once")


@register("method")
class VLMBoxes(Method):
    """The LLaVA or GPT-4V prompt through an OpenAI-compatible chat API; the answer's boxes -> mask."""

    name = "vlm"
    Params = VLMParams

    def __init__(self, params: VLMParams):
        super().__init__(params)
        base_url = params.base_url or os.environ.get("OPENAI_BASE_URL")
        model = params.model or os.environ.get("OPENAI_MODEL")
        if not base_url or not model:
            raise EvalError(
                "method vlm: set base_url and model in the recipe (or the OPENAI_BASE_URL and OPENAI_MODEL "
                "environment variables), e.g. base_url: http://localhost:8000/v1"
            )
        self.default_label = f"VLM {params.prompt} prompt ({model})"
        self.client = ChatClient(
            base_url,
            model,
            api_key=params.api_key or os.environ.get(params.api_key_env),
            timeout_s=params.timeout_s,
            retries=params.retries,
            max_tokens=params.max_tokens,
        )
        self.counts = {"requests": 0, "failed": 0, "none": 0, "problems": 0}
        self.problems: list[str] = []

    def _one(self, sample: dict) -> np.ndarray:
        height, width = sample["image"].shape[:2]
        try:
            answer = self.client.ask(prompt_for(self.params.prompt, sample["category"]), sample["image"])
        except VLMError as error:
            self.counts["failed"] += 1
            self.problems.append(f"{sample['key']}: {error}")
            return np.zeros((height, width), bool)  # a failed request scores as an empty prediction
        parsed = parse_boxes(answer)
        self.counts["none"] += parsed.none and not parsed.boxes
        self.counts["problems"] += len(parsed.problems)
        self.problems += [f"{sample['key']}: {problem}" for problem in parsed.problems]
        return boxes_to_mask(parsed.boxes, height, width)

    def predict(self, samples: list[dict]) -> list[np.ndarray]:
        with ThreadPoolExecutor(self.params.concurrency) as pool:
            masks = list(pool.map(self._one, samples))
        self.counts["requests"] += len(samples)
        if self.counts["requests"] >= 3 and self.counts["failed"] == self.counts["requests"]:
            raise EvalError(f"method vlm: every request failed; the first: {self.problems[0]}")
        return masks

    def notes(self) -> dict:
        return {**self.counts, "first_problems": self.problems[:10]}


# --- trivial ----------------------------------------------------------------------------------


@register("method")
class Empty(Method):
    """Nothing."""

    name = "empty"
    default_label = "Empty"

    def predict(self, samples: list[dict]) -> list[np.ndarray]:
        return [np.zeros(s["image"].shape[:2], bool) for s in samples]


@register("method")
class Full(Method):
    """The whole image."""

    name = "full"
    default_label = "Full image"

    def predict(self, samples: list[dict]) -> list[np.ndarray]:
        return [np.ones(s["image"].shape[:2], bool) for s in samples]


@register("method")
class Surfaces(Method):
    """Every upward-facing pixel."""

    name = "surfaces"
    default_label = "All upward surfaces"

    def predict(self, samples: list[dict]) -> list[np.ndarray]:
        out = []
        for sample in samples:
            surface = upward_surface(sample)
            if surface is None:
                raise EvalError(
                    f"method surfaces: sample {sample['key']} has no surface.png and no depth with a camera"
                )
            out.append(surface)
        return out


@register("method")
class Target(Method):
    """The scored target as the prediction (`target_of(sample, "object")`): the metrics' self-check,
    which every eval report shows first; whatever the metrics do, it must score TrP 100."""

    name = "target"
    default_label = "Ground truth (the target as prediction)"

    def predict(self, samples: list[dict]) -> list[np.ndarray]:
        return [target_of(s, "object") for s in samples]


class CentreParams(MethodParams):
    fraction: float = Field(0.1, gt=0, le=1, description="the ellipse's share of the image")


@register("method")
class Centre(Method):
    """A centred ellipse with the image's aspect: what a model that only learned where polar
    views put the object (in the middle) would predict. It measures the viewpoint bias. Its size
    is the recipe's `fraction` (5% in recipes/eval-sim*.yaml), fixed in advance: nothing here or in
    the report tunes it on the evaluated data."""

    name = "centre"
    Params = CentreParams
    default_label = "Centre ellipse"

    def predict(self, samples: list[dict]) -> list[np.ndarray]:
        out = []
        for sample in samples:
            height, width = sample["image"].shape[:2]
            y, x = np.mgrid[:height, :width]
            # an ellipse with semi-axes (a*w/2, a*h/2) covers pi/4 * a^2 of the image
            scale = np.sqrt(self.params.fraction * 4 / np.pi)
            dx, dy = (x - (width - 1) / 2) / (scale * width / 2), (y - (height - 1) / 2) / (scale * height / 2)
            out.append(dx**2 + dy**2 <= 1)
        return out


GROUND_TRUTH = "target"  # the method every report starts with (spfactory/eval/report.py)
