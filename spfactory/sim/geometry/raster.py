"""Top-down rasters of scene geometry: which cells of a horizontal grid some triangles cover.

Shared by the occupancy grid (`navigation`: what blocks a robot) and the placement labels
(`labels`: what a surface holds, what is in the way above it). Cell (row i, col j) covers
x in [x0 + j*res, x0 + (j+1)*res) and y in [y0 + i*res, y0 + (i+1)*res): rows grow with +y.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import trimesh

_SHIFT = 4  # OpenCV fixed-point bits: polygon vertices at 1/16 of a cell


@dataclass(frozen=True)
class Grid:
    """A grid's placement: lower-left corner, cell size and shape."""

    x0: float
    y0: float
    resolution: float
    rows: int
    cols: int

    @classmethod
    def covering(cls, lo: np.ndarray, hi: np.ndarray, resolution: float, margin: float = 0.0) -> Grid:
        """The grid over the xy box [lo, hi] grown by `margin`."""
        x0, y0 = float(lo[0] - margin), float(lo[1] - margin)
        cols = max(1, int(np.ceil((hi[0] + margin - x0) / resolution)))
        rows = max(1, int(np.ceil((hi[1] + margin - y0) / resolution)))
        return cls(x0, y0, resolution, rows, cols)

    @property
    def origin(self) -> np.ndarray:
        return np.array([self.x0, self.y0])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.rows, self.cols)

    def cells(self, xy: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(rows, cols, inside) of world points (..., 2); rows/cols are clipped where outside."""
        col = np.floor((xy[..., 0] - self.x0) / self.resolution).astype(np.int64)
        row = np.floor((xy[..., 1] - self.y0) / self.resolution).astype(np.int64)
        inside = (row >= 0) & (row < self.rows) & (col >= 0) & (col < self.cols)
        return np.clip(row, 0, self.rows - 1), np.clip(col, 0, self.cols - 1), inside

    def fill(self, polygons_xy: np.ndarray) -> np.ndarray:
        """(rows, cols) bool: the cells convex world polygons (n, k, 2) cover or cross."""
        polygons = np.asarray(polygons_xy, dtype=np.float64)
        if len(polygons) == 0:
            return np.zeros(self.shape, bool)
        return rasterise(polygons, self.origin, self.resolution, self.shape)

    def fill_band(self, tris: np.ndarray, mesh_ids: np.ndarray, z_lo: float, z_hi: float) -> np.ndarray:
        """(rows, cols) bool: the cells where geometry lies between heights z_lo and z_hi,
        solids filled (their cross-sections at the band's ends), not only outlined."""
        out = self.fill(clip_to_band(tris, z_lo, z_hi))
        for z in (z_lo, z_hi):
            out |= fill_section(tris, mesh_ids, z, self.origin, self.resolution, self.shape)
        return out


def triangles(meshes: Sequence[trimesh.Trimesh], with_ids: bool = False):
    """(n, 3, 3) world triangles of all meshes, and with_ids: (n,) the index of each one's mesh."""
    tris = [np.asarray(m.triangles, dtype=np.float64) for m in meshes]
    ids = np.repeat(np.arange(len(tris)), [len(t) for t in tris])
    tris = np.concatenate(tris).reshape(-1, 3, 3) if tris else np.zeros((0, 3, 3))
    return (tris, ids) if with_ids else tris


def clip_to_band(tris: np.ndarray, z_lo: float, z_hi: float) -> np.ndarray:
    """(n, 9, 2) xy polygons of each triangle's part with z_lo < z < z_hi (triangles outside dropped).

    Walking the triangle's edges in order and keeping the vertices inside the band plus the
    edges' crossings of the two planes (in order along each edge) gives the clipped polygon's
    vertices in order. Unused slots repeat the previous vertex, which a convex fill ignores.
    """
    z = tris[:, :, 2]
    tris = tris[(z.min(axis=1) < z_hi) & (z.max(axis=1) > z_lo)]
    a, b = tris, np.roll(tris, -1, axis=1)  # edge k runs from vertex k to vertex k + 1
    za, zb = a[..., 2], b[..., 2]
    dz = np.where(np.abs(zb - za) < 1e-12, np.nan, zb - za)
    slots, valid = [], []
    t_lo, t_hi = (z_lo - za) / dz, (z_hi - za) / dz
    first, second = np.minimum(t_lo, t_hi), np.maximum(t_lo, t_hi)
    inside = (za >= z_lo) & (za <= z_hi)
    for k in range(3):
        slots.append(a[:, k, :2])
        valid.append(inside[:, k])
        for t in (first[:, k], second[:, k]):
            ok = (t > 0) & (t < 1)  # NaN (a horizontal edge) compares False
            slots.append(a[:, k, :2] + np.nan_to_num(t)[:, None] * (b[:, k, :2] - a[:, k, :2]))
            valid.append(ok)
    poly = np.stack(slots, axis=1)  # (n, 9, 2)
    valid = np.stack(valid, axis=1)
    keep = valid.any(axis=1)
    poly, valid = poly[keep], valid[keep]
    # forward-fill unused slots with the last used one (the first used one for leading slots)
    idx = np.where(valid, np.arange(9), -1)
    idx = np.maximum.accumulate(idx, axis=1)
    first_used = np.argmax(valid, axis=1)
    idx = np.where(idx < 0, first_used[:, None], idx)
    return np.take_along_axis(poly, idx[..., None], axis=1)


def fill_section(
    tris: np.ndarray, mesh_ids: np.ndarray, z: float, origin: np.ndarray, resolution: float, shape: tuple[int, int]
) -> np.ndarray:
    """(H, W) bool: cell centres inside each mesh's cross-section at height z (even-odd rule).

    Each triangle crossing the plane gives a segment; along every row of cell centres the
    segments of one mesh cross it in pairs (entering, leaving) when the mesh is closed, and the
    centres between a pair are inside. A row where a mesh crosses an odd number of times (an
    open mesh) fills nothing for that mesh.
    """
    above = tris[:, :, 2] >= z
    crossing = above.any(axis=1) & ~above.all(axis=1)
    tris, mesh_ids, above = tris[crossing], mesh_ids[crossing], above[crossing]
    # the two edges that cross the plane, and where
    a, b = tris, np.roll(tris, -1, axis=1)
    cut = above != np.roll(above, -1, axis=1)  # (n, 3), exactly two per triangle
    t = (z - a[..., 2]) / np.where(cut, b[..., 2] - a[..., 2], 1.0)
    points = a[..., :2] + t[..., None] * (b[..., :2] - a[..., :2])
    first, second = np.argmax(cut, axis=1), 2 - np.argmax(cut[:, ::-1], axis=1)
    rows_n = np.arange(len(tris))
    p, q = points[rows_n, first], points[rows_n, second]
    # rows whose centre y lies in [min y, max y) of the segment
    v_p, v_q = (p[:, 1] - origin[1]) / resolution - 0.5, (q[:, 1] - origin[1]) / resolution - 0.5
    r0 = np.ceil(np.minimum(v_p, v_q)).astype(np.int64)
    r1 = np.ceil(np.maximum(v_p, v_q)).astype(np.int64)  # exclusive
    count = np.clip(r1 - r0, 0, None)
    seg = np.repeat(np.arange(len(p)), count)
    row = r0[seg] + np.arange(len(seg)) - np.repeat(np.cumsum(count) - count, count)
    frac = (row - v_p[seg]) / (v_q[seg] - v_p[seg])
    u = (p[seg, 0] + frac * (q[seg, 0] - p[seg, 0]) - origin[0]) / resolution - 0.5  # column coordinate
    mesh = mesh_ids[seg]
    order = np.lexsort((u, row, mesh))
    mesh, row, u = mesh[order], row[order], u[order]
    # pair the crossings of each (mesh, row): 1st with 2nd, 3rd with 4th, ...
    new_group = np.ones(len(row), dtype=bool)
    new_group[1:] = (mesh[1:] != mesh[:-1]) | (row[1:] != row[:-1])
    group = np.cumsum(new_group) - 1
    starts = np.nonzero(new_group)[0]
    size = np.diff(np.append(starts, len(row)))
    rank = np.arange(len(row)) - starts[group]
    enter = (rank % 2 == 0) & (size[group] % 2 == 0) & (row >= 0) & (row < shape[0])
    i = np.nonzero(enter)[0]
    col0 = np.clip(np.ceil(u[i]).astype(np.int64), 0, shape[1])
    col1 = np.clip(np.floor(u[i + 1]).astype(np.int64) + 1, 0, shape[1])  # exclusive
    keep = col1 > col0
    spans = np.zeros((shape[0], shape[1] + 1), dtype=np.int32)
    np.add.at(spans, (row[i][keep], col0[keep]), 1)
    np.add.at(spans, (row[i][keep], col1[keep]), -1)
    return np.cumsum(spans, axis=1)[:, :-1] > 0


def rasterise(polys: np.ndarray, origin: np.ndarray, resolution: float, shape: tuple[int, int]) -> np.ndarray:
    """(H, W) bool: cells whose centre a convex xy polygon covers, or which its edges cross."""
    img = np.zeros(shape, dtype=np.uint8)
    u = (polys - origin) / resolution
    # polygons inside one cell (most of a detailed mesh) mark it directly: the fill would too
    cell = np.floor(u).astype(np.int64)
    single = np.all(cell == cell[:, :1], axis=(1, 2))
    col, row = cell[single, 0, 0], cell[single, 0, 1]
    inside = (row >= 0) & (row < shape[0]) & (col >= 0) & (col < shape[1])
    img[row[inside], col[inside]] = 1
    # pixel (col j, row i) has its centre at integer (j, i) in OpenCV's coordinates; 4-connected
    # edges leave no corner gap in a thin diagonal wall for a ray or a path to slip through
    pix = np.round((u[~single] - 0.5) * (1 << _SHIFT)).astype(np.int32)
    for poly in pix:
        cv2.fillConvexPoly(img, poly, 1, lineType=cv2.LINE_4, shift=_SHIFT)
    return img.astype(bool)


def upward_faces(tris: np.ndarray, min_cosine: float = 0.9) -> np.ndarray:
    """The triangles whose normal is within acos(min_cosine) of straight up."""
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(normals, axis=1)
    keep = length > 1e-12
    up = np.zeros(len(tris), bool)
    up[keep] = normals[keep, 2] / length[keep] > min_cosine
    return tris[up]


def height_levels(tris: np.ndarray, tolerance: float = 0.01) -> list[float]:
    """Distinct heights of horizontal triangles, merged when closer than `tolerance`."""
    heights = np.sort(tris[..., 2].mean(axis=1))
    levels: list[list[float]] = []
    for z in heights:
        if levels and z - levels[-1][-1] <= tolerance:
            levels[-1].append(float(z))
        else:
            levels.append([float(z)])
    return [float(np.mean(group)) for group in levels]
