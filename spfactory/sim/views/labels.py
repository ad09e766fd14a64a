"""Per-view placement labels, from a render (labels, normals, depth) and the scene's geometry.

For a category and a view:
- placement: visible upward-facing pixels of the category's valid receptacles (the floor
  for trash cans): every spot the paper would count as a valid placement;
- geometry: the placement pixels where the object's footprint fits: the surface under the
  whole footprint is the same flat level, and nothing (a shelf board above, a wall, clutter,
  another object) is in the way up to the object's height, for some yaw of the object;
- reachable: the placement pixels a Stretch robot standing on navigable floor can reach with
  its arm (`spfactory.sim.geometry.navigation.reachable`).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import trimesh

from spfactory.sim.catalog import FLOOR, VALID_RECEPTACLES
from spfactory.sim.geometry import raster
from spfactory.sim.scene import LABEL_FLOOR, SceneSpec, Size

UP_COSINE = 0.9  # a pixel is on an upward-facing surface when cos(normal, up) > 0.9 (the paper's RSP)
FIT_RESOLUTION = 0.01  # metres per cell of the footprint-fit maps
LEVEL_TOLERANCE = 0.02  # a surface point belongs to a level this close in height
OBSTACLE_GAP = 0.005  # things lower than this above a surface rest on it, they are not in the way
_FIT_YAWS_DEG = (0.0, 45.0, 90.0, 135.0)


def valid_labels(spec: SceneSpec, category: str) -> list[int]:
    """Label values (receptacle ids, LABEL_FLOOR) of the category's valid receptacles in a scene."""
    valid = VALID_RECEPTACLES[category]
    labels = [r.id for r in spec.receptacles if r.category in valid]
    return labels + [LABEL_FLOOR] if FLOOR in valid else labels


def upward(normals_world: np.ndarray) -> np.ndarray:
    return normals_world[..., 2] > UP_COSINE


def back_project(depth_m: np.ndarray, K: np.ndarray, world_from_camera: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """(n, 3) world points of the mask's pixels, in np.nonzero order."""
    v, u = np.nonzero(mask)
    z = depth_m[v, u].astype(np.float64)
    camera_points = np.stack([(u - K[0, 2]) / K[0, 0] * z, (v - K[1, 2]) / K[1, 1] * z, z], axis=-1)
    return camera_points @ world_from_camera[:3, :3].T + world_from_camera[:3, 3]


@dataclass(frozen=True)
class _Level:
    z: float
    grid: raster.Grid
    fits: np.ndarray  # (rows, cols) bool: the footprint fits centred on this cell


def _footprint_kernel(width: float, depth: float, yaw_deg: float) -> np.ndarray:
    """The cells a (width x depth) rectangle centred on a cell covers, rotated by yaw."""
    half = np.array([[-width, -depth], [width, -depth], [width, depth], [-width, depth]]) / 2
    c, s = np.cos(np.deg2rad(yaw_deg)), np.sin(np.deg2rad(yaw_deg))
    corners = half @ np.array([[c, s], [-s, c]])
    radius = int(np.ceil(np.abs(corners).max() / FIT_RESOLUTION))
    size = 2 * radius + 1
    grid = raster.Grid(-(radius + 0.5) * FIT_RESOLUTION, -(radius + 0.5) * FIT_RESOLUTION, FIT_RESOLUTION, size, size)
    return grid.fill(corners[None]).astype(np.uint8)


def _fits(free: np.ndarray, footprint: Size) -> np.ndarray:
    """Cells where the footprint, at one of a few yaws, covers only free cells."""
    fits = np.zeros(free.shape, bool)
    for yaw in _FIT_YAWS_DEG:
        kernel = _footprint_kernel(footprint[0], footprint[1], yaw)
        eroded = cv2.erode(free.astype(np.uint8), kernel, borderType=cv2.BORDER_CONSTANT, borderValue=0)
        fits |= eroded.astype(bool)
    return fits


class SceneTriangles:
    """Every collidable triangle of a scene, with the label and mesh it belongs to: built once
    per settled scene, shared by the fit maps of all its views."""

    def __init__(self, meshes: Sequence[tuple[int, trimesh.Trimesh]]):
        self.tris, self.mesh_ids = raster.triangles([m for _, m in meshes], with_ids=True)
        self.labels = np.array([label for label, _ in meshes], dtype=np.int64)[self.mesh_ids]


class FitMaps:
    """Where a footprint fits on the surface levels of some receptacles, with some objects
    hidden. A receptacle's levels are computed the first time a view shows it, then reused."""

    def __init__(self, scene: SceneTriangles, labels: Sequence[int], footprint: Size, hidden: Sequence[int] = ()):
        keep = ~np.isin(scene.labels, list(hidden))
        self._tris, self._mesh_ids, self._labels = scene.tris[keep], scene.mesh_ids[keep], scene.labels[keep]
        self._wanted, self._footprint = set(labels), footprint
        self._levels: dict[int, list[_Level]] = {}

    def _levels_of(self, label: int) -> list[_Level]:
        if label not in self._levels:
            own = raster.upward_faces(self._tris[self._labels == label])
            self._levels[label] = self._compute_levels(own) if len(own) else []
        return self._levels[label]

    def _compute_levels(self, own: np.ndarray) -> list[_Level]:
        margin = float(np.hypot(self._footprint[0], self._footprint[1]))
        lo, hi = own.reshape(-1, 3).min(axis=0), own.reshape(-1, 3).max(axis=0)
        grid = raster.Grid.covering(lo, hi, FIT_RESOLUTION, margin)
        near = _within_xy(self._tris, lo - margin, hi + margin)
        tris, mesh_ids = self._tris[near], self._mesh_ids[near]
        levels = []
        for z in raster.height_levels(own):
            at_level = own[np.abs(own[..., 2].mean(axis=1) - z) < LEVEL_TOLERANCE / 2]
            support = grid.fill(at_level[..., :2])
            obstacles = grid.fill_band(tris, mesh_ids, z + OBSTACLE_GAP, z + self._footprint[2])
            levels.append(_Level(z, grid, _fits(support & ~obstacles, self._footprint)))
        return levels

    def fits(self, points: np.ndarray, labels: np.ndarray) -> np.ndarray:
        """(n,) bool: whether the footprint fits at each surface point (n, 3) of the receptacle
        labelled (n,); False for labels these maps do not cover."""
        out = np.zeros(len(points), bool)
        for label in self._wanted.intersection(np.unique(labels).tolist()):
            on = labels == label
            pts = points[on]
            fits = np.zeros(len(pts), bool)
            for level in self._levels_of(label):
                rows, cols, inside = level.grid.cells(pts[:, :2])
                near = inside & (np.abs(pts[:, 2] - level.z) < LEVEL_TOLERANCE)
                fits |= near & level.fits[rows, cols]
            out[on] = fits
        return out


def _within_xy(tris: np.ndarray, lo: np.ndarray, hi: np.ndarray) -> np.ndarray:
    """Which triangles reach into the xy box [lo, hi]."""
    xy = tris[..., :2]
    return np.all(xy.max(axis=1) >= lo[:2], axis=1) & np.all(xy.min(axis=1) <= hi[:2], axis=1)
