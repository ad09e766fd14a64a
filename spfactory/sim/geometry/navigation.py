"""A 2D occupancy grid of the navigable floor for a round robot, built from world-frame meshes,
and which surface points a Stretch robot's arm reaches from that floor.

Pure geometry (trimesh, numpy, OpenCV, SciPy, scikit-image): no simulator and no scene classes,
so render-sim and the embodied robot share it. Conventions: world z up, metres, the floor at
z = floor_z. Cell (row i, col j) covers x in [x0 + j*res, x0 + (j+1)*res) and
y in [y0 + i*res, y0 + (i+1)*res): rows grow with +y, columns with +x, and cell centres are the
points the robot's centre can occupy.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from functools import cached_property

import numpy as np
import trimesh
from scipy import ndimage
from skimage.graph import MCP_Geometric

from spfactory.sim.geometry import raster

HEIGHT_TOLERANCE = 0.02  # m; reachable() takes points this far below the floor as on it
FLOOR_NORMAL_MIN_Z = 0.9  # a floor triangle faces up within about 25 degrees
_EIGHT_CONNECTED = np.ones((3, 3), dtype=bool)


class NoNavigableFloor(ValueError):
    """The meshes give no cell where the robot can stand (the caller rejects the scene)."""


class NoPath(ValueError):
    """No path between two points over navigable cells."""


@dataclass(eq=False)
class OccupancyGrid:
    """Floor, obstacle and navigable cells of a scene, top down.

    floor: an upward floor triangle near floor_z covers the cell. obstacle: geometry between
    floor_z + step_height and floor_z + robot_height covers it (it blocks the robot and the
    sensor's rays). navigable: the robot's centre can be there, i.e. floor, and farther than
    robot_radius (centre to centre) from any obstacle or non-floor cell.
    """

    origin: np.ndarray  # (2,) world xy of the grid's lower-left corner
    resolution: float  # metres per cell
    floor: np.ndarray  # (H, W) bool
    obstacle: np.ndarray  # (H, W) bool
    navigable: np.ndarray  # (H, W) bool
    robot_radius: float
    floor_z: float

    @classmethod
    def from_meshes(
        cls,
        floor_meshes: Sequence[trimesh.Trimesh],
        obstacle_meshes: Sequence[trimesh.Trimesh],
        resolution: float = 0.05,
        robot_radius: float = 0.18,
        robot_height: float = 1.4,
        floor_z: float = 0.0,
        step_height: float = 0.03,
    ) -> OccupancyGrid:
        """Rasterise world-frame meshes top down; raise NoNavigableFloor if the robot fits nowhere.

        The grid spans the floor meshes' xy bounds plus two cells. Floor triangles count when
        they face up and all their vertices lie within step_height of floor_z; obstacle
        triangles count with their part inside the height band (floor_z + step_height,
        floor_z + robot_height), so a rug or the floor slab is no obstacle and a ceiling lamp
        above the robot is none either. One mesh may be in both lists (a building shell with
        its floor and walls): its floor faces lie below the band.
        """
        if resolution <= 0 or robot_radius < 0 or robot_height <= step_height:
            raise ValueError(
                f"OccupancyGrid: need resolution > 0, robot_radius >= 0 and robot_height > step_height; got "
                f"resolution={resolution}, robot_radius={robot_radius}, robot_height={robot_height}, "
                f"step_height={step_height}"
            )
        floor_tris = raster.triangles(floor_meshes)
        floor_tris = floor_tris[_floor_faces(floor_tris, floor_z, step_height)]
        if len(floor_tris) == 0:
            raise NoNavigableFloor(
                f"no upward-facing floor triangle within {step_height} m of floor_z={floor_z} "
                f"among {len(floor_meshes)} floor mesh(es): the scene has no floor to navigate"
            )
        lo = floor_tris[..., :2].reshape(-1, 2).min(axis=0) - 2 * resolution
        hi = floor_tris[..., :2].reshape(-1, 2).max(axis=0) + 2 * resolution
        shape = tuple(np.ceil((hi - lo) / resolution).astype(int)[::-1])  # (rows = y, cols = x)

        floor = raster.rasterise(floor_tris[..., :2], lo, resolution, shape)
        z_lo, z_hi = floor_z + step_height, floor_z + robot_height
        tris, mesh_ids = raster.triangles(obstacle_meshes, with_ids=True)
        obstacle = raster.rasterise(raster.clip_to_band(tris, z_lo, z_hi), lo, resolution, shape)
        # a solid's faces inside the band only outline it where its top and bottom lie outside
        # (a wall, a wardrobe): its cross-sections at the band's ends fill it in
        for z in (z_lo, z_hi):
            obstacle |= raster.fill_section(tris, mesh_ids, z, lo, resolution, shape)
        free = floor & ~obstacle
        # centre-to-centre distance to the nearest blocked cell: a geometry edge marks the cells
        # within half a cell of it, so that centre is on average where the surface is
        clearance = ndimage.distance_transform_edt(free) * resolution
        navigable = free & (clearance > robot_radius)
        if not navigable.any():
            raise NoNavigableFloor(
                f"the floor ({int(floor.sum())} cells of {resolution} m) has no place {robot_radius} m "
                f"from every obstacle and floor edge: a robot of that radius fits nowhere"
            )
        return cls(lo, resolution, floor, obstacle, navigable, robot_radius, floor_z)

    # --- coordinates -------------------------------------------------------------------------

    @property
    def shape(self) -> tuple[int, int]:
        return self.navigable.shape

    def world_to_cell(self, xy: np.ndarray) -> np.ndarray:
        """(..., 2) world xy -> (..., 2) int (row, col); may lie outside the grid."""
        jx = np.floor((np.asarray(xy, dtype=np.float64) - self.origin) / self.resolution).astype(np.int64)
        return jx[..., ::-1]

    def cell_to_world(self, cells: np.ndarray) -> np.ndarray:
        """(..., 2) (row, col) -> (..., 2) world xy of the cell centres."""
        rc = np.asarray(cells, dtype=np.float64)
        return self.origin + (rc[..., ::-1] + 0.5) * self.resolution

    def in_bounds(self, cells: np.ndarray) -> np.ndarray:
        cells = np.asarray(cells)
        return (
            (cells[..., 0] >= 0)
            & (cells[..., 0] < self.shape[0])
            & (cells[..., 1] >= 0)
            & (cells[..., 1] < self.shape[1])
        )

    def is_navigable(self, xy: np.ndarray) -> np.ndarray | bool:
        """Whether the robot's centre can be at world xy ((2,) -> bool, (n, 2) -> (n,) bool)."""
        cells = self.world_to_cell(xy)
        inside = self.in_bounds(cells)
        rc = np.where(inside[..., None], cells, 0)
        result = inside & self.navigable[rc[..., 0], rc[..., 1]]
        return bool(result) if result.ndim == 0 else result

    # --- connectivity and paths --------------------------------------------------------------

    @cached_property
    def components(self) -> np.ndarray:
        """(H, W) int labels of the 8-connected navigable components; 0 = not navigable."""
        labels, _ = ndimage.label(self.navigable, structure=_EIGHT_CONNECTED)
        return labels

    def component_of(self, xy: np.ndarray) -> np.ndarray:
        """(H, W) bool: the navigable cells connected to world xy (which must be navigable)."""
        if not self.is_navigable(xy):
            raise ValueError(f"component_of: {np.round(xy, 3).tolist()} is not on navigable floor")
        r, c = self.world_to_cell(xy)
        return self.components == self.components[r, c]

    def shortest_path(self, start_xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
        """(k, 2) world waypoints from start to goal over 8-connected navigable cells.

        The first and last waypoints are start_xy and goal_xy themselves, the others are cell
        centres. Raises NoPath when either end is not navigable or they are not connected.
        """
        for name, xy in (("start", start_xy), ("goal", goal_xy)):
            if not self.is_navigable(xy):
                raise NoPath(f"shortest_path: the {name} {np.round(xy, 3).tolist()} is not on navigable floor")
        goal = self.world_to_cell(goal_xy)
        found = grid_path(self.navigable, self.world_to_cell(start_xy), goal[None], self.resolution)
        if found is None:
            raise NoPath(
                f"shortest_path: no navigable path from {np.round(start_xy, 3).tolist()} "
                f"to {np.round(goal_xy, 3).tolist()} (different connected components)"
            )
        return np.vstack([start_xy, self.cell_to_world(found[0][1:-1]), goal_xy]).astype(np.float64)

    def random_navigable_point(self, rng: np.random.Generator, mask: np.ndarray | None = None) -> np.ndarray:
        """(2,) world xy, uniform over the navigable cells (within `mask` if given), jittered in its cell."""
        allowed = self.navigable if mask is None else self.navigable & mask
        cells = np.argwhere(allowed)
        if len(cells) == 0:
            raise NoNavigableFloor("random_navigable_point: no navigable cell to choose from")
        cell = cells[rng.integers(len(cells))]
        return self.cell_to_world(cell) + rng.uniform(-0.49, 0.49, size=2) * self.resolution

    # --- distances -----------------------------------------------------------------------------

    @cached_property
    def _nearest_navigable(self) -> np.ndarray:
        """(2, H, W) (row, col) of the nearest navigable cell of every cell."""
        return ndimage.distance_transform_edt(~self.navigable, return_distances=False, return_indices=True)

    def distance_to_navigable(self, xy: np.ndarray) -> np.ndarray:
        """(n,) metres from each world xy point to the centre of its nearest navigable cell (the
        one nearest to the point's cell: exact to half a cell).

        A point outside the grid is measured to the navigable cell nearest to the border cell
        nearest to it: the true nearest one or a close upper bound.
        """
        xy = np.atleast_2d(np.asarray(xy, dtype=np.float64))
        cells = self.world_to_cell(xy)
        cells = np.clip(cells, 0, np.array(self.shape) - 1)
        nearest = self._nearest_navigable[:, cells[:, 0], cells[:, 1]].T
        return np.linalg.norm(xy - self.cell_to_world(nearest), axis=1)

    # --- pictures ------------------------------------------------------------------------------

    def to_image(self) -> np.ndarray:
        """(H, W, 3) uint8 top view, +y up: navigable white, other floor light grey, obstacles
        dark red, no floor black. Row r of the image is grid row H - 1 - r."""
        img = np.zeros((*self.shape, 3), dtype=np.uint8)
        img[self.floor] = (170, 170, 170)
        img[self.navigable] = (255, 255, 255)
        img[self.obstacle] = (120, 30, 30)
        return img[::-1].copy()


# --- Stretch reachability ------------------------------------------------------------------------


@dataclass(frozen=True)
class StretchReach:
    """Where Hello Robot's Stretch 3 can place an object from navigable floor, in metres.

    Constants (Stretch 3 specs and its URDF, `hello-robot-stretch-urdf` 0.1.2, SE3 model):
    - base footprint about 34 cm across (wheel centres 0.34 m apart): radius 0.17 m; the
      occupancy grid's robot_radius (0.18 m by default) adds a little margin;
    - the telescoping arm: 4 links of 0.13 m, so 0.52 m of extension; with it retracted the wrist
      axis is 0.145 m sideways from the base centre, so the wrist reaches 0.665 m from it;
    - the lift travels 1.1 m; the paper's place policy moves the gripper 15 cm above the placement
      point, so the highest surface it can place on is 1.1 - 0.15 = 0.95 m above the floor.

    Simplifications: the arm extends sideways from the base, and the base can turn on the spot, so
    what matters is the horizontal distance from the base centre to the point, taken to any
    navigable cell centre (the robot's centre can be there). A placement needs that distance at
    most `horizontal_reach`, and the point's height above the floor within [0, max_surface_height].
    The minimum extension (a point closer than 0.145 m to the base centre) is ignored: such a point
    lies under the robot's own footprint or the robot can back off. Collisions of the arm with the
    furniture are not checked.
    """

    arm_offset: float = 0.145  # base centre to the wrist axis, arm retracted
    arm_extension: float = 0.52
    lift_top: float = 1.1
    place_clearance: float = 0.15  # the gripper goes this far above the placement point

    @property
    def horizontal_reach(self) -> float:
        return self.arm_offset + self.arm_extension

    @property
    def max_surface_height(self) -> float:
        return self.lift_top - self.place_clearance


def reachable(grid: OccupancyGrid, points_xyz: np.ndarray, reach: StretchReach = StretchReach()) -> np.ndarray:
    """(n,) bool per world point (n, 3): can the robot place there from some navigable cell?"""
    points = np.atleast_2d(np.asarray(points_xyz, dtype=np.float64))
    height = points[:, 2] - grid.floor_z
    close = grid.distance_to_navigable(points[:, :2]) <= reach.horizontal_reach
    # points measured from depth scatter by millimetres around the floor: they count as on it
    return close & (height >= -HEIGHT_TOLERANCE) & (height <= reach.max_surface_height)


def grid_path(
    traversable: np.ndarray, start: np.ndarray, goals: np.ndarray, resolution: float, costs: np.ndarray | None = None
) -> tuple[np.ndarray, float] | None:
    """Cheapest 8-connected path from cell `start` to the nearest of the cells `goals` ((m, 2)).

    Steps cost their length in metres (diagonals sqrt 2 cells) times the mean of `costs`
    (default 1, at least 1 keeps a cost no shorter than the path) over the two cells. Returns
    (the (k, 2) cells from start to the goal reached, the path's cost), or None when no goal
    can be reached over traversable cells.
    """
    goals = goals[traversable[goals[:, 0], goals[:, 1]]]
    if not traversable[tuple(start)] or len(goals) == 0:
        return None
    # search only the traversable cells' bounding box: building the graph costs as much as searching
    rows, cols = np.nonzero(traversable)
    lo = np.array([rows.min(), cols.min()])
    box = np.s_[lo[0] : rows.max() + 1, lo[1] : cols.max() + 1]
    field = np.where(traversable[box], 1.0 if costs is None else costs[box], np.inf)
    mcp = MCP_Geometric(field, fully_connected=True)
    local = goals - lo
    cumulative, _ = mcp.find_costs([tuple(start - lo)], local.tolist(), find_all_ends=False)
    reached = cumulative[local[:, 0], local[:, 1]]
    best = int(np.argmin(reached))
    if not np.isfinite(reached[best]):
        return None
    return np.array(mcp.traceback(tuple(local[best])), dtype=np.int64) + lo, float(reached[best]) * resolution


def _floor_faces(tris: np.ndarray, floor_z: float, tolerance: float) -> np.ndarray:
    normals = np.cross(tris[:, 1] - tris[:, 0], tris[:, 2] - tris[:, 0])
    length = np.linalg.norm(normals, axis=1)
    up = normals[:, 2] > FLOOR_NORMAL_MIN_Z * np.maximum(length, 1e-12)
    near = np.all(np.abs(tris[:, :, 2] - floor_z) <= tolerance, axis=1)
    return up & near & (length > 0)
