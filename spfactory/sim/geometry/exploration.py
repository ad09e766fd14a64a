"""Frontier-based exploration (Yamauchi 1997) of an OccupancyGrid, for random viewpoints.

The agent carries a 2D range sensor: rays from its pose over a horizontal field of view, up to
a range, stopped by obstacle cells. It keeps a map of unknown / known-free / known-occupied
cells and walks to the nearest frontier (a known navigable cell next to an unknown navigable
one), measured along known navigable cells, until the coverage target is met. It moves like
the paper's Stretch agent: turns of at most 30 degrees and moves of at most 0.25 m, one per
step, and senses after every step. Coverage = observed navigable cells of the start's
connected component / all navigable cells of that component.

Simplification: the agent plans with the true navigable mask of the cells it has seen (their
clearance comes from the grid, not from the obstacles it has seen), so it never collides and
never needs to re-plan around a surprise.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from spfactory.sim.geometry.navigation import OccupancyGrid, grid_path

UNKNOWN, FREE, OCCUPIED = 0, 1, 2
_ANGLE_EPS = 1e-6  # degrees
_NEAR_M = 1.0  # first search radius for the nearest frontier


@dataclass(eq=False)
class ExplorationRun:
    """One exploration run. Step t is the pose after t actions (step 0: the start)."""

    poses: np.ndarray  # (T, 3) x, y, yaw_deg (yaw counter-clockwise from world +x, in [-180, 180))
    coverage_per_step: np.ndarray  # (T,) coverage after sensing at each pose
    known: np.ndarray  # (H, W) int8 UNKNOWN / FREE / OCCUPIED at the end
    component: np.ndarray  # (H, W) bool: navigable cells of the start's component
    stop_reason: str  # "coverage" (target reached), "no_frontier" or "max_steps"

    @property
    def observed(self) -> np.ndarray:
        """(H, W) bool: cells the sensor has seen (free or occupied)."""
        return self.known != UNKNOWN

    @property
    def coverage(self) -> float:
        """The coverage the run reached (after its last step)."""
        return float(self.coverage_per_step[-1])


@dataclass(frozen=True)
class RangeSensor:
    """Rays over `fov_deg` around the heading, `range_m` long, blocked by obstacle cells."""

    fov_deg: float = 90.0
    range_m: float = 3.5

    def cast(self, grid: OccupancyGrid, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(free cells (n, 2), hit obstacle cells (m, 2)) seen from pose (x, y, yaw_deg)."""
        res = grid.resolution
        # adjacent rays are at most one cell apart at full range; samples every half cell
        n_rays = int(np.ceil(np.deg2rad(self.fov_deg) * self.range_m / res)) + 1
        angles = np.deg2rad(pose[2] + np.linspace(-self.fov_deg / 2, self.fov_deg / 2, n_rays))
        t = np.arange(0.0, self.range_m + 1e-9, res / 2)
        px = pose[0] + np.cos(angles)[:, None] * t
        py = pose[1] + np.sin(angles)[:, None] * t
        cells = grid.world_to_cell(np.stack([px, py], axis=-1))  # (rays, samples, 2)
        inside = grid.in_bounds(cells)
        rc = np.where(inside[..., None], cells, 0)
        blocked = ~inside | grid.obstacle[rc[..., 0], rc[..., 1]]
        first = np.where(blocked.any(axis=1), blocked.argmax(axis=1), len(t))
        seen = np.arange(len(t))[None, :] < first[:, None]
        hit_rays = np.nonzero(first < len(t))[0]
        hits = rc[hit_rays, first[hit_rays]]
        hits = hits[inside[hit_rays, first[hit_rays]]]
        return rc[seen], hits


def random_start(grid: OccupancyGrid, rng: np.random.Generator) -> np.ndarray:
    """(2,) a random start xy, uniform over the navigable cells (any component)."""
    return grid.random_navigable_point(rng)


def explore(
    grid: OccupancyGrid,
    start_xy: np.ndarray,
    start_yaw_deg: float,
    rng: np.random.Generator,
    target_coverage: float = 0.9,
    max_steps: int = 2000,
    fov_deg: float = 90.0,
    sensor_range: float = 3.5,
    forward_step: float = 0.25,
    turn_deg: float = 30.0,
) -> ExplorationRun:
    """Explore from a navigable start until coverage >= target_coverage, no frontier is left,
    or max_steps actions were taken. Raises ValueError if start_xy is not navigable.

    fov_deg and sensor_range (m) shape the sensor (pass the camera's horizontal field of view);
    forward_step (m) and turn_deg bound each move and turn. rng breaks ties between equally
    near frontiers and equally short paths (a small random extra cost per cell, fixed for the
    run), so runs from one start differ.
    """
    if not 0 < target_coverage <= 1:
        raise ValueError(f"explore: target_coverage must be in (0, 1], got {target_coverage}")
    if forward_step < 1.5 * grid.resolution:
        raise ValueError(f"explore: forward_step {forward_step} m must be at least 1.5 grid cells")
    component = grid.component_of(start_xy)
    total = int(component.sum())
    known = np.zeros(grid.shape, dtype=np.int8)
    given_up = np.zeros(grid.shape, dtype=bool)  # frontiers a full turn on the spot did not clear
    costs = 1.0 + 0.05 * rng.random(grid.shape)
    sensor = RangeSensor(fov_deg, sensor_range)
    pose = np.array([start_xy[0], start_xy[1], _wrap(start_yaw_deg)], dtype=np.float64)
    poses, coverage = [], []

    def sense() -> None:
        free, hits = sensor.cast(grid, pose)
        known[free[:, 0], free[:, 1]] = FREE
        known[hits[:, 0], hits[:, 1]] = OCCUPIED
        poses.append(pose.copy())
        coverage.append(np.count_nonzero(component & (known == FREE)) / total)

    sense()
    waypoints: list[np.ndarray] = []
    goal: tuple[int, int] | None = None
    turns_at_goal = 0
    stop_reason = "max_steps"
    for _ in range(max_steps):
        if coverage[-1] >= target_coverage:
            break
        if goal is None or not _is_frontier(known, component, goal):
            plan = _plan_to_frontier(grid, known, component & ~given_up, pose, costs, forward_step)
            if plan is None:
                stop_reason = "no_frontier"
                break
            goal, waypoints, turns_at_goal = plan[0], plan[1], 0
        if waypoints:
            heading = np.rad2deg(np.arctan2(waypoints[0][1] - pose[1], waypoints[0][0] - pose[0]))
            turn = _wrap(heading - pose[2])
        else:  # at the goal and it is still a frontier: look around
            turn = turn_deg
            turns_at_goal += 1
            if turns_at_goal * turn_deg >= 360:
                given_up[goal] = True
                goal = None
        if abs(turn) > _ANGLE_EPS:
            pose[2] = _wrap(pose[2] + np.clip(turn, -turn_deg, turn_deg))
        else:
            pose[:2] = waypoints.pop(0)
        sense()
    if coverage[-1] >= target_coverage:  # also when the last allowed step got there
        stop_reason = "coverage"
    return ExplorationRun(np.array(poses), np.array(coverage), known, component, stop_reason)


def sample_frames(run: ExplorationRun, n: int, rng: np.random.Generator) -> list[tuple[int, np.ndarray]]:
    """[(step, pose (x, y, yaw_deg))]: n distinct steps of the run drawn uniformly without
    replacement, in time order. A run with fewer than n poses gives all of them."""
    steps = np.sort(rng.choice(len(run.poses), size=min(n, len(run.poses)), replace=False))
    return [(int(t), run.poses[t]) for t in steps]


def _wrap(angle_deg: float) -> float:
    """The same angle in [-180, 180)."""
    return float((angle_deg + 180.0) % 360.0 - 180.0)


def _frontiers(known: np.ndarray, component: np.ndarray) -> np.ndarray:
    """(H, W) bool: known navigable cells with an unknown navigable 8-neighbour."""
    unknown = component & (known == UNKNOWN)
    return component & (known == FREE) & ndimage.binary_dilation(unknown, structure=np.ones((3, 3), dtype=bool))


def _is_frontier(known: np.ndarray, component: np.ndarray, cell: tuple[int, int]) -> bool:
    r, c = cell
    window = np.s_[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2]
    return bool(known[r, c] == FREE and np.any(component[window] & (known[window] == UNKNOWN)))


def _plan_to_frontier(
    grid: OccupancyGrid,
    known: np.ndarray,
    allowed: np.ndarray,
    pose: np.ndarray,
    costs: np.ndarray,
    step: float,
) -> tuple[tuple[int, int], list[np.ndarray]] | None:
    """(goal cell, world waypoints at most `step` apart) towards the nearest frontier, or None."""
    goals = np.argwhere(_frontiers(known, allowed))
    if len(goals) == 0:
        return None
    traversable = allowed & (known == FREE)
    start = grid.world_to_cell(pose[:2])
    # Search the frontiers within _NEAR_M first (the search's cost grows with the number of goals):
    # a path there costing at most _NEAR_M beats every farther one, whose cost is at least its
    # straight-line distance.
    near = np.linalg.norm(goals - start, axis=1) * grid.resolution <= _NEAR_M
    found = grid_path(traversable, start, goals[near], grid.resolution, costs) if near.any() else None
    if found is None or found[1] > _NEAR_M:
        found = grid_path(traversable, start, goals, grid.resolution, costs)
    if found is None:
        return None
    cells = found[0]
    return tuple(int(v) for v in cells[-1]), _waypoints(pose[:2], grid.cell_to_world(cells[1:]), step)


def _waypoints(start: np.ndarray, centres: np.ndarray, step: float) -> list[np.ndarray]:
    """Cell centres along a path, each the farthest one within `step` of the previous, ending
    at the last: every pose stays on a path cell and no move is longer than `step`."""
    points: list[tuple[float, float]] = [tuple(p) for p in centres.tolist()]
    out, anchor, last = [], tuple(start), None
    for p in points:
        if last is not None and math.hypot(p[0] - anchor[0], p[1] - anchor[1]) > step:
            out.append(np.array(last))
            anchor = last
        last = p
    if last is not None:
        out.append(np.array(last))
    return out
