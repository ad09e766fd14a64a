"""The paper's Semantic Placement metrics (TrP, RSP, RSR) and pixel metrics (IoU, Dice, precision, recall).

Semantic precision and recall of a predicted binary mask A against a labelled map T (0 = no
label, labels 1..N):

1. split A into 8-connected components; ignore a component when it is smaller than
   `min_fraction` of the image (0.5%: specks, not placements) AND smaller than the largest
   connected piece of the target (`min_component_pixels`): at low resolution many real targets
   are under 0.5% of the image (96 px at 160x120), and a prediction the size of the target must
   count;
2. a component covers label r when IoT = |C & (T = r)| / |C| > `iot_threshold` (0.5); a component
   that covers no label (it lies off T, or straddles labels) is one false positive;
3. precision P = covered / (covered + false positives), where `covered` counts distinct labels;
   recall R = covered / N.

With no component left: P = 1 when T has no label (nothing to find, nothing claimed), else 0;
R is undefined (None) when N = 0.

Where this differs from the paper's public code (seeing_unseen/trainer/metrics.py), on purpose:
- it tests `num_components - 1 == 0`, so a prediction of exactly ONE component scores P = R = 0;
  here one component is scored like any other, and the empty prediction is the special case;
- it skips components whose overlap WITH T is under 0.5% of the image, so a component off T is
  never a false positive (and a target under 0.5% of the image can never be hit); here the size
  test is on the component itself, against the smaller of 0.5% of the image and the target's
  largest piece, and a component off T is a false positive;
- it adds one false positive per (component, label) pair with IoT <= 0.5, so a component that
  covers its receptacle and spills a few pixels onto the next counts as both right and wrong;
  here each component is one verdict: it covers its best label or it is one false positive;
- its upward-surface mask comes from depth normals with a wrong focal length; here it comes
  from the renderer's normals (`surface.png`) or from depth with the camera's true intrinsics;
- it averages per-batch means (unequal batches weigh samples unequally); here per-sample values
  are averaged over samples.

Each metric of the report is a class registered with `@register("metric")`: its column, its
header and how it scores one `Scoring` (a prediction against a sample). Adding one is one class
here; the report's columns, headers and footnote follow."""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from spfactory.core import registry
from spfactory.data.targets import target_of
from spfactory.eval.priors import canonical, has_receptacles, valid_receptacles

if TYPE_CHECKING:
    from spfactory.eval.recipe import MetricsConfig

MIN_COMPONENT_FRACTION = 0.005
IOT_THRESHOLD = 0.5
UP_COSINE = 0.9  # a pixel is on an upward-facing surface when cos(normal, up) > 0.9 (PAPER-NOTES)


@dataclass(frozen=True)
class SemanticScore:
    covered: int  # distinct labels of T covered by some component
    false_positives: int  # components covering no label
    labels: int  # N: distinct labels in T

    @property
    def precision(self) -> float:
        claimed = self.covered + self.false_positives
        if claimed == 0:
            return 1.0 if self.labels == 0 else 0.0
        return self.covered / claimed

    @property
    def recall(self) -> float | None:
        return self.covered / self.labels if self.labels else None


def _areas(mask: np.ndarray) -> tuple[int, np.ndarray, np.ndarray]:
    """8-connected components: (count with the background, label image, area of each label)."""
    import cv2

    count, labels, stats, _ = cv2.connectedComponentsWithStats(mask.astype(np.uint8), connectivity=8)
    return count, labels, stats[:, cv2.CC_STAT_AREA]


def min_component_pixels(target: np.ndarray, min_fraction: float = MIN_COMPONENT_FRACTION) -> float:
    """The size under which a predicted component is ignored, for one sample: `min_fraction` of the
    image, or the target's largest 8-connected piece where that is smaller (so a prediction the
    size of the target always counts); the image share alone when the target is empty."""
    share = min_fraction * target.size
    count, _, areas = _areas(target)
    return min(share, float(areas[1:].max())) if count > 1 else share


def components(
    mask: np.ndarray, min_fraction: float = MIN_COMPONENT_FRACTION, min_pixels: float | None = None
) -> tuple[np.ndarray, int]:
    """8-connected components of a binary mask without the ones under `min_pixels` (default:
    `min_fraction` of the image): (label image with 0 = background and 1..K = kept components, K)."""
    count, labels, areas = _areas(mask)
    smallest = min_fraction * mask.size if min_pixels is None else min_pixels
    keep = np.zeros(count, np.int32)
    big = [i for i in range(1, count) if areas[i] >= smallest]
    keep[big] = np.arange(1, len(big) + 1)
    return keep[labels], len(big)


def semantic_score(
    prediction: np.ndarray,
    labels: np.ndarray,
    min_fraction: float = MIN_COMPONENT_FRACTION,
    iot_threshold: float = IOT_THRESHOLD,
    min_pixels: float | None = None,
) -> SemanticScore:
    """Score a binary prediction against a labelled map of the same shape (see the module docs).
    `min_pixels` (from `min_component_pixels`) replaces the image-share rule of `min_fraction`."""
    if prediction.shape != labels.shape:
        raise ValueError(f"prediction {prediction.shape} and labels {labels.shape} differ in shape")
    parts, count = components(prediction, min_fraction, min_pixels)
    ids, dense = np.unique(labels, return_inverse=True)  # dense: labels as 0..L-1 (0 = no label if present)
    dense = dense.reshape(labels.shape)
    n_ids = len(ids)
    present = int((ids != 0).sum())
    if count == 0:
        return SemanticScore(0, 0, present)
    # joint histogram: pixels of component k with label index j
    joint = np.bincount(parts.ravel() * n_ids + dense.ravel(), minlength=(count + 1) * n_ids)
    joint = joint.reshape(count + 1, n_ids)[1:]
    joint[:, ids == 0] = 0
    areas = np.bincount(parts.ravel(), minlength=count + 1)[1:]
    best = joint.argmax(1)
    iot = joint[np.arange(count), best] / areas
    hits = iot > iot_threshold
    covered = len({int(ids[j]) for j in best[hits]})
    return SemanticScore(covered, int((~hits).sum()), present)


@dataclass(frozen=True)
class PixelScore:
    iou: float
    dice: float
    precision: float
    recall: float


def pixel_score(prediction: np.ndarray, target: np.ndarray) -> PixelScore:
    """Pixel overlap of a binary prediction with the target mask. Conventions for empty masks:
    both empty scores 1 everywhere; an empty prediction has precision 0 (it claims nothing right)."""
    prediction, target = prediction.astype(bool), target.astype(bool)
    inter = int(np.logical_and(prediction, target).sum())
    predicted, true = int(prediction.sum()), int(target.sum())
    union = predicted + true - inter
    if union == 0:
        return PixelScore(1.0, 1.0, 1.0, 1.0)
    return PixelScore(
        iou=inter / union,
        dice=2 * inter / (predicted + true),
        precision=inter / predicted if predicted else 0.0,
        recall=inter / true if true else 1.0,
    )


def mask_change(a: np.ndarray, b: np.ndarray) -> tuple[float | None, float | None]:
    """How two masks of one image differ (the category swap): their IoU, None when both are empty,
    and how far the mask moves, the distance between their centroids as a share of the image
    diagonal, None unless both are non-empty."""
    a, b = a.astype(bool), b.astype(bool)
    union = int((a | b).sum())
    if union == 0:
        return None, None
    iou = int((a & b).sum()) / union
    if not a.any() or not b.any():
        return iou, None
    centres = [np.argwhere(mask).mean(0) for mask in (a, b)]
    return iou, float(np.linalg.norm(centres[0] - centres[1]) / np.hypot(*a.shape))


def receptacle_surface_map(receptacle_ids: np.ndarray, surface: np.ndarray, valid_ids: set[int]) -> np.ndarray:
    """T of RSP/RSR: the instance ids of the valid receptacles, only where the surface faces up."""
    keep = np.isin(receptacle_ids, sorted(valid_ids)) & surface.astype(bool)
    return np.where(keep, receptacle_ids, 0)


def upward_surface_from_depth(
    depth: np.ndarray, K: np.ndarray, world_from_camera: np.ndarray | None = None, up_cosine: float = UP_COSINE
) -> np.ndarray:
    """Upward-facing pixels from a depth map (metres along the optical axis, 0 = nothing) and the
    camera intrinsics K: normals from the cross product of neighbouring back-projected points.

    `up` is the world +z axis seen from the camera when the pose is known (OpenCV camera axes),
    else the camera's -y axis (an upright camera)."""
    height, width = depth.shape
    u, v = np.meshgrid(np.arange(width, dtype=np.float64), np.arange(height, dtype=np.float64))
    z = depth.astype(np.float64)
    points = np.stack([(u - K[0, 2]) * z / K[0, 0], (v - K[1, 2]) * z / K[1, 1], z], -1)
    dx = np.zeros_like(points)
    dy = np.zeros_like(points)
    dx[:, 1:-1] = points[:, 2:] - points[:, :-2]
    dy[1:-1] = points[2:] - points[:-2]
    normals = np.cross(dy, dx)  # towards the camera for OpenCV axes (x right, y down, z forward)
    length = np.linalg.norm(normals, axis=-1)
    up = np.array([0.0, -1.0, 0.0]) if world_from_camera is None else world_from_camera[:3, :3].T @ [0.0, 0.0, 1.0]
    cosine = (normals @ up) / np.maximum(length, 1e-12)
    valid = (z > 0) & (length > 0)
    valid[:, [0, -1]] = False
    valid[[0, -1], :] = False
    import cv2

    # a neighbour with no depth makes the normal meaningless
    holes = z <= 0
    near_hole = cv2.dilate(holes.astype(np.uint8), np.ones((3, 3), np.uint8)) > 0
    return valid & ~near_hole & (cosine > up_cosine)


def upward_surface(sample: dict) -> np.ndarray | None:
    """The upward-facing-surface mask: the renderer's `surface.png`, else from depth and the camera."""
    if sample.get("surface") is not None:
        return np.asarray(sample["surface"], bool)
    camera = sample.get("camera")
    if sample.get("depth") is not None and camera is not None:
        return upward_surface_from_depth(sample["depth"], camera["K"], camera.get("world_from_camera"))
    return None


# --- the report's metrics ------------------------------------------------------------------------


class Scoring:
    """One prediction against one sample's SP target `target_of(sample, "object")` (see
    spfactory/eval/report.py): what the metrics read, each part computed once."""

    def __init__(self, prediction: np.ndarray, sample: dict, config: MetricsConfig):
        self.prediction, self.sample, self.config = prediction, sample, config

    @cached_property
    def target(self) -> np.ndarray:
        return target_of(self.sample, "object")

    @cached_property
    def pixels(self) -> PixelScore:
        return pixel_score(self.prediction, self.target)

    @cached_property
    def target_precision(self) -> SemanticScore:
        smallest = min_component_pixels(self.target, self.config.min_component)
        labels = self.target.astype(np.int32)
        return semantic_score(self.prediction, labels, iot_threshold=self.config.iot_threshold, min_pixels=smallest)

    @cached_property
    def receptacles(self) -> SemanticScore | None:
        """A restricted to upward-facing surfaces against the valid receptacles' instance map, there;
        None for categories with no valid receptacle and samples with no receptacle labels."""
        sample, table = self.sample, self.config.receptacles
        surface = upward_surface(sample)
        if surface is None or sample.get("receptacle_ids") is None or not has_receptacles(sample["category"], table):
            return None
        valid = valid_receptacles(sample["category"], table)
        ids = {r["id"] for r in sample["receptacles"] if canonical(r["category"]) in valid}
        labels = receptacle_surface_map(sample["receptacle_ids"], surface, ids)
        # components of A on upward surfaces are compared with the target restricted the same way
        smallest = min_component_pixels(self.target & surface, self.config.min_component)
        return semantic_score(
            self.prediction & surface, labels, iot_threshold=self.config.iot_threshold, min_pixels=smallest
        )


class Metric:
    """A column of the eval report: `score` gives one sample's value in [0, 1], None where undefined."""

    name: str  # the key in report.json
    header: str  # the report's column header
    column: int  # where the report shows it, left to right
    defined_for: str | None = None  # the footnote: the samples it is defined for (None: every sample)
    by_group: bool = False  # also shown per kind of view and per category

    @staticmethod
    def score(scoring: Scoring) -> float | None:
        raise NotImplementedError


def report_metrics() -> list[type[Metric]]:
    """The registered metrics in the report's column order."""
    return sorted(registry.components("metric").values(), key=lambda metric: (metric.column, metric.name))


@registry.register("metric")
class TargetPrecision(Metric):
    name = "trp"
    header = "TrP"
    column = 0
    by_group = True

    @staticmethod
    def score(scoring: Scoring) -> float | None:
        return scoring.target_precision.precision


@registry.register("metric")
class ReceptacleSurfacePrecision(Metric):
    name = "rsp"
    header = "RSP"
    column = 1
    by_group = True
    defined_for = "categories with valid receptacles"

    @staticmethod
    def score(scoring: Scoring) -> float | None:
        return None if scoring.receptacles is None else scoring.receptacles.precision


@registry.register("metric")
class ReceptacleSurfaceRecall(Metric):
    name = "rsr"
    header = "RSR"
    column = 2
    by_group = True
    defined_for = "a valid receptacle surface in view"

    @staticmethod
    def score(scoring: Scoring) -> float | None:
        return None if scoring.receptacles is None else scoring.receptacles.recall


@registry.register("metric")
class IoU(Metric):
    name = "iou"
    header = "IoU"
    column = 3

    @staticmethod
    def score(scoring: Scoring) -> float | None:
        return scoring.pixels.iou


@registry.register("metric")
class Dice(Metric):
    name = "dice"
    header = "Dice"
    column = 4

    @staticmethod
    def score(scoring: Scoring) -> float | None:
        return scoring.pixels.dice


@registry.register("metric")
class PixelPrecision(Metric):
    name = "precision"
    header = "Precision"
    column = 5

    @staticmethod
    def score(scoring: Scoring) -> float | None:
        return scoring.pixels.precision


@registry.register("metric")
class PixelRecall(Metric):
    name = "recall"
    header = "Recall"
    column = 6

    @staticmethod
    def score(scoring: Scoring) -> float | None:
        return scoring.pixels.recall
