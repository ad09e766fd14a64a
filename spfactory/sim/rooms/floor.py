"""Geometry of placed furniture: (2, 3) bounds [min, max], 2D boxes (x0, y0, x1, y1), and the free
floor a round robot can reach."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from scipy import ndimage

from spfactory.sim.scene import Bounds, Rect, Room, rotate_xy

ROBOT_RADIUS = 0.18  # the free floor stays connected for a round robot this big
ROBOT_BAND = (0.03, 1.4)  # furniture blocks the robot where it has parts between these heights
RASTER = 0.05  # cell size of the free-floor check, metres
PLACEMENT_TRIES = 60


def yawed_bounds(local: np.ndarray, yaw_deg: float) -> np.ndarray:
    """(2, 3) world-axis bounds, relative to the origin, of local (2, 3) bounds after a yaw."""
    corners = np.array([[x, y] for x in local[:, 0] for y in local[:, 1]])
    xy = rotate_xy(corners, yaw_deg)
    return np.array([[*xy.min(axis=0), local[0, 2]], [*xy.max(axis=0), local[1, 2]]])


def box_gap(a: np.ndarray, b: np.ndarray) -> float:
    """How far apart 2D boxes a and b (each (x0, y0, x1, y1)) are; negative when they overlap."""
    return float(max(b[0] - a[2], a[0] - b[2], b[1] - a[3], a[1] - b[3]))


def rects_overlap(a: Rect, b: Rect, gap: float = 0.0) -> bool:
    return box_gap(np.array([a.x0, a.y0, a.x1, a.y1]), np.array([b.x0, b.y0, b.x1, b.y1])) < gap


def as_bounds(world: np.ndarray) -> Bounds:
    lo, hi = world
    return (tuple(float(v) for v in lo), tuple(float(v) for v in hi))


def footprint_box(bounds: Bounds | np.ndarray) -> np.ndarray:
    (x0, y0, _), (x1, y1, _) = bounds
    return np.array([x0, y0, x1, y1], dtype=np.float64)


def blocks_robot(bounds: Bounds | np.ndarray) -> bool:
    """Whether something with these bounds stands in the robot's way (a rug does not, wall
    cabinets above its head do not)."""
    return bool(bounds[0][2] < ROBOT_BAND[1] and bounds[1][2] > ROBOT_BAND[0])


def free_floor(
    room: Room, footprints: Sequence[np.ndarray], radius: float = ROBOT_RADIUS, cell: float = RASTER
) -> np.ndarray:
    """(rows, cols) bool raster of the room: cell centres where a round robot of `radius` fits
    between the walls and the given 2D footprints (x0, y0, x1, y1). Row i is y, column j is x."""
    cols, rows = int(np.ceil(room.width / cell)), int(np.ceil(room.depth / cell))
    xs = room.x0 + (np.arange(cols) + 0.5) * cell
    ys = room.y0 + (np.arange(rows) + 0.5) * cell
    free = np.zeros((rows, cols), dtype=bool)
    inside_x = (xs >= room.x0 + radius) & (xs <= room.x1 - radius)
    inside_y = (ys >= room.y0 + radius) & (ys <= room.y1 - radius)
    free[np.ix_(inside_y, inside_x)] = True
    for x0, y0, x1, y1 in footprints:
        c0, c1 = np.searchsorted(xs, [x0 - radius, x1 + radius])
        r0, r1 = np.searchsorted(ys, [y0 - radius, y1 + radius])
        dx = np.maximum(np.maximum(x0 - xs[c0:c1], xs[c0:c1] - x1), 0.0)
        dy = np.maximum(np.maximum(y0 - ys[r0:r1], ys[r0:r1] - y1), 0.0)
        free[r0:r1, c0:c1] &= dy[:, None] ** 2 + dx[None, :] ** 2 >= radius**2
    return free


def floor_regions(free: np.ndarray) -> int:
    """How many separate (4-connected) regions a free-floor raster has."""
    return int(ndimage.label(free)[1])
