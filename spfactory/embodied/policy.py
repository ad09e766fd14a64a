"""The appendix-E modular place policy: SP map, frontier exploration, navigation, place.

1. Every frame's SP mask is back-projected with depth into world points and binned into a 2D
   SP map over the occupancy grid's cells (a voxel map summed over height).
2. Frontier exploration for `explore_steps` steps (frontiers of the cells a range sensor on the
   grid has seen; like spfactory.sim.exploration, it plans on the true navigable mask of them).
3. Navigation to the largest SP region (8-connected cells, weighted by their points; with
   `sp_min_share`, only cells predicted SP in that share of the points seen there): a shortest
   path on the occupancy grid to the nearest navigable cell within `approach_reach` of it,
   followed with the discrete actions.
4. Place: a panoramic turn until valid non-floor SP points at a height the lift reaches have
   been seen near the base (any frame's: the voxel map, in the SP map's cells); the largest flat slab of them (neighbouring cells within 3 cm in height); approach
   until, after at most a half turn of 30-degree steps, the arm reaches well inside the slab
   with at most 38.5 cm of extension and the held object's way there is clear; face it (turn),
   look at it (head pan / tilt), IK to 15 cm above the point (more for an object taller than
   26 cm: its bottom stays 2 cm above the surface), lift, extend, release.

Failures are classified as the paper does: navigation (never within `reach_tolerance` of the
navigation goal), incorrect SP (the surface the simulator has under the chosen point is not a
valid receptacle), place (anything after: no IK solution, the object fell or rolled off).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy import ndimage
from skimage.graph import MCP_Geometric

from spfactory.embodied.env import (
    MOVE_STEP,
    TURN_STEP_DEG,
    Action,
    IKError,
    Observation,
    StretchEnv,
    base_matrix,
    label_name,
    surface_below,
)
from spfactory.embodied.recipe import PolicyConfig
from spfactory.sim.geometry import exploration
from spfactory.sim.scene import LABEL_FLOOR
from spfactory.sim.views.labels import back_project, valid_labels

Predictor = Callable[[Observation, StretchEnv], np.ndarray]  # (H, W) bool SP mask
_EIGHT = np.ones((3, 3), bool)
NAVIGATION, PLACE, INCORRECT_SP = "navigation", "place", "incorrect_sp"
APPROACH_TRIES = 4  # floor spots the place policy tries around a slab
SENSOR_RANGE = 3.5  # m the exploration's range sensor sees
APPROACH_REACH = 0.7  # m from a navigable cell to the SP region it serves
REACH_TOLERANCE = 0.2  # m: a navigation goal counts reached this close
APPROACH_EXTENSION = 0.385  # the arm may need at most this extension to place
PLACE_CLEARANCE = 0.15  # the grasp centre goes this far above the point
SLAB_TOLERANCE = 0.03  # neighbouring cells within this height form one slab
SLAB_RESOLUTION = 0.03
MIN_SLAB_POINTS = 20
MAX_SURFACE_HEIGHT = 0.95
SLAB_RANGE = 1.2  # m from the base: farther SP points are not place candidates


@dataclass
class EpisodeResult:
    success: bool
    failure: str | None  # NAVIGATION, PLACE, INCORRECT_SP
    reason: str
    steps: int
    seconds: float
    frames: list[tuple[np.ndarray, np.ndarray]] = field(default_factory=list, repr=False)  # (rgb, SP map)


@dataclass(frozen=True)
class Slab:
    """A flat patch of SP points on a fine xy grid: heights (nan outside) and, per cell, how deep
    inside the patch it is (m to the nearest cell outside)."""

    origin: np.ndarray  # world xy of cell [0, 0]'s corner; cells are indexed [x, y]
    resolution: float
    heights: np.ndarray

    @cached_property
    def interior(self) -> np.ndarray:
        inside = ~np.isnan(self.heights)
        return ndimage.distance_transform_edt(np.pad(inside, 1))[1:-1, 1:-1] * self.resolution

    @property
    def centre(self) -> np.ndarray:
        """World xy of the most interior cell: farthest from the edges and the holes clutter leaves."""
        cell = np.unravel_index(np.argmax(self.interior), self.heights.shape)
        return self.origin + (np.array(cell) + 0.5) * self.resolution

    def depth_at(self, xy: np.ndarray) -> np.ndarray:
        """(n,) how deep inside the slab world points (n, 2) are; 0 outside it."""
        cells = np.floor((xy - self.origin) / self.resolution).astype(int)
        ok = ((cells >= 0) & (cells < self.heights.shape)).all(axis=1)
        depth = np.zeros(len(xy))
        depth[ok] = self.interior[cells[ok, 0], cells[ok, 1]]
        return depth

    def point(self, xy: np.ndarray) -> np.ndarray:
        """The world point on the slab above xy (the nearest slab cell's height)."""
        filled = np.argwhere(~np.isnan(self.heights))
        cell = filled[np.argmin(np.linalg.norm((filled + 0.5) * self.resolution + self.origin - xy, axis=1))]
        return np.array([xy[0], xy[1], self.heights[tuple(cell)]])


@dataclass(frozen=True)
class Reach:
    turns: int  # 30-degree turns to make first (> 0: left)
    target: np.ndarray  # world point for the grasp centre
    depth: float  # m inside the slab


class _Stop(Exception):
    def __init__(self, failure: str, reason: str):
        super().__init__(reason)
        self.failure, self.reason = failure, reason


class PlacePolicy:
    def __init__(self, env: StretchEnv, predictor: Predictor, config: PolicyConfig, record: bool = False):
        self.env, self.predict, self.config, self.record = env, predictor, config, record
        grid = env.grid
        self.sp_count = np.zeros(grid.shape)
        self.seen_count = np.zeros(grid.shape)  # placeable points seen per cell, predicted or not
        self.sp_height = np.zeros(grid.shape)  # sum of heights, divided by the count when read
        self.known = np.zeros(grid.shape, np.int8)
        self.component = grid.component_of(env.base[:2])
        self.sensor = exploration.RangeSensor(self._hfov_deg(), SENSOR_RANGE)
        self.frames: list[tuple[np.ndarray, np.ndarray]] = []
        self.reached = False
        self.cloud: list[np.ndarray] = []  # per frame, its placeable SP points
        self.too_high = 0  # SP points seen above the lift's reach (they say why none could be used)
        self._started = time.perf_counter()

    # -- running ------------------------------------------------------------------------------

    def run(self) -> EpisodeResult:
        try:
            self._observe()
            self._explore()
            self._navigate(self._navigation_goal())
            result = self._place()
        except _Stop as stop:
            result = (False, stop.failure, stop.reason)
        except Exception as err:  # a fault in the simulator or the policy ends the episode, classified
            phase = PLACE if self.reached else NAVIGATION
            result = (False, phase, f"error: {type(err).__name__}: {err}")
        seconds = time.perf_counter() - self._started
        return EpisodeResult(*result, steps=self.env.steps, seconds=seconds, frames=self.frames)

    def _check_limits(self) -> None:
        phase = PLACE if self.reached else NAVIGATION
        if self.env.steps >= self.config.max_steps:
            raise _Stop(phase, f"step limit ({self.config.max_steps}) reached")
        if time.perf_counter() - self._started > self.config.max_seconds:
            raise _Stop(phase, f"time limit ({self.config.max_seconds:.0f} s) reached")

    def _act(self, action: Action) -> bool:
        self._check_limits()
        moved = self.env.step(action)
        self._observe()
        return moved

    def _observe(self) -> Observation:
        obs = self.env.observe()
        seen = obs.depth_m > 0
        predicted = np.asarray(self.predict(obs, self.env), bool)[seen]  # per seen pixel, np.nonzero order
        points = back_project(obs.depth_m, obs.K, obs.camera_pose, seen)
        height = points[:, 2] - self.env.grid.floor_z
        self.too_high += int((predicted & (height > MAX_SURFACE_HEIGHT)).sum())
        placeable = self._placeable(height)
        points, predicted = points[placeable], predicted[placeable]
        cells = self.env.grid.world_to_cell(points[:, :2])
        inside = self.env.grid.in_bounds(cells)
        np.add.at(self.seen_count, tuple(cells[inside].T), 1.0)
        sp_inside = inside & predicted
        np.add.at(self.sp_count, tuple(cells[sp_inside].T), 1.0)
        np.add.at(self.sp_height, tuple(cells[sp_inside].T), points[sp_inside, 2])
        points = points[predicted]
        free, hits = self.sensor.cast(self.env.grid, np.array([*self.env.base[:2], np.rad2deg(self.env.base[2])]))
        self.known[free[:, 0], free[:, 1]] = exploration.FREE
        self.known[hits[:, 0], hits[:, 1]] = exploration.OCCUPIED
        # the voxel map's points (2 cm voxels) that the place policy's slab search reads
        self.cloud.append(np.unique(np.round(points / 0.02), axis=0) * 0.02)
        if self.record:
            self.frames.append((obs.rgb, self.map_image()))
        return obs

    def _hfov_deg(self) -> float:
        cfg = self.env.config
        return float(np.rad2deg(2 * np.arctan(np.tan(np.deg2rad(cfg.fov_deg) / 2) * cfg.width / cfg.height)))

    # -- exploration and navigation -----------------------------------------------------------

    def _explore(self) -> None:
        grid = self.env.grid
        given_up = np.zeros(grid.shape, bool)  # frontiers a full turn on the spot did not clear
        turns = 0
        for _ in range(self.config.explore_steps):
            unknown = self.component & (self.known == exploration.UNKNOWN)
            frontier = self.component & (self.known == exploration.FREE) & ndimage.binary_dilation(unknown, _EIGHT)
            frontier &= ~given_up
            traversable = self.component & (self.known == exploration.FREE)
            here = tuple(grid.world_to_cell(self.env.base[:2]))
            goals = np.argwhere(frontier)
            if len(goals) == 0 or np.isinf(_distance_field(traversable, goals)[here]):
                return  # explored all it can reach
            if frontier[here]:  # at a frontier: look around
                self._act(Action.TURN_LEFT)
                turns += 1
                if turns * TURN_STEP_DEG >= 360:
                    given_up[here], turns = True, 0
            else:
                turns = 0
                self._follow(goals, traversable)

    def sp_cells(self) -> np.ndarray:
        """The SP map's cells: predicted SP in at least `sp_min_share` of the points seen there
        (0: any predicted point, the paper's map)."""
        return (self.sp_count > 0) & (self.sp_count >= self.config.sp_min_share * self.seen_count)

    def on_sp_map(self, points: np.ndarray) -> np.ndarray:
        """(n,) whether world points (n, 3) lie in cells of the SP map (`sp_cells`)."""
        grid = self.env.grid
        cells = grid.world_to_cell(points[:, :2])
        inside = grid.in_bounds(cells)
        on = np.zeros(len(points), bool)
        on[inside] = self.sp_cells()[tuple(cells[inside].T)]
        return on

    def _navigation_goal(self) -> np.ndarray:
        """(k, 2) goal cells: the navigable cells within approach_reach of the largest SP region."""
        labels, n = ndimage.label(self.sp_cells(), structure=_EIGHT)
        if n == 0 and self.too_high:
            raise _Stop(
                NAVIGATION,
                f"no SP prediction the arm reaches: the {self.too_high} SP points seen higher than "
                f"{MAX_SURFACE_HEIGHT} m above the floor are beyond the lift",
            )
        if n == 0:
            raise _Stop(NAVIGATION, "no SP prediction seen while exploring")
        weights = ndimage.sum(self.sp_count, labels, index=np.arange(1, n + 1))
        region = labels == 1 + int(np.argmax(weights))
        grid = self.env.grid
        distance = ndimage.distance_transform_edt(~region) * grid.resolution
        goals = np.argwhere(self.component & (distance <= APPROACH_REACH))
        if len(goals) == 0:
            raise _Stop(NAVIGATION, "the largest SP region is out of reach of the navigable floor")
        return goals

    def _navigate(self, goal_cells: np.ndarray) -> None:
        grid = self.env.grid
        while True:
            here = grid.world_to_cell(self.env.base[:2])
            distances = np.linalg.norm(grid.cell_to_world(goal_cells) - self.env.base[:2], axis=1)
            if distances.min() <= REACH_TOLERANCE:
                self.reached = True
                return
            if np.isinf(_distance_field(self.component, goal_cells)[tuple(here)]):
                raise _Stop(NAVIGATION, "no path to the SP target on the occupancy grid")
            self._follow(goal_cells, self.component)

    def _follow(self, goal_cells: np.ndarray, traversable: np.ndarray) -> None:
        """One discrete action towards the goal cells: of the 12 headings a turn can reach,
        the one whose allowed forward move most shortens the path over `traversable` cells;
        move if it is the current heading, else turn towards it."""
        grid = self.env.grid
        field = _distance_field(traversable, goal_cells)
        here = field[tuple(grid.world_to_cell(self.env.base[:2]))]
        best_k, best = None, here
        for k in range(-5, 7):  # k turns of 30 degrees; prefer fewer turns on ties
            yaw = self.env.base[2] + np.deg2rad(k * TURN_STEP_DEG)
            end = self.env.base[:2] + MOVE_STEP * np.array([np.cos(yaw), np.sin(yaw)])
            cell = grid.world_to_cell(end)
            if not grid.in_bounds(cell) or not self.env.can_move(yaw):
                continue
            value = field[tuple(cell)] + 0.01 * abs(k)
            if value < best:
                best_k, best = k, value
        if best_k is None:  # nothing gets closer from here: turn and look again
            self._act(Action.TURN_LEFT)
        elif best_k == 0:
            self._act(Action.MOVE_FORWARD)
        else:
            self._act(Action.TURN_LEFT if best_k > 0 else Action.TURN_RIGHT)

    # -- place --------------------------------------------------------------------------------

    def _place(self) -> tuple[bool, str | None, str]:
        slab = self._find_slab()
        centre = slab.point(slab.centre)
        self._check_on_valid_receptacle(centre)
        height = centre[2] + max(PLACE_CLEARANCE, self.env.obj.size[2] / 2 + 0.02)
        low, high = self.env.kin.limits["joint_lift"]
        if not low <= self.env.kin.lift_for(height) <= high:
            raise _Stop(PLACE, f"no IK solution: the lift cannot hold the object at {height:.2f} m")
        reach = self._approach(slab, height)
        self._turn(reach.turns)
        try:
            _, lift, extension = self.env.kin.solve(self.env.base[:2], reach.target)
        except IKError as err:
            raise _Stop(PLACE, str(err)) from err
        pan, tilt = self.env.kin.look_at(self.env.joints, _in_base_frame(self.env.base, reach.target))
        for name, value in (("head_pan", pan), ("head_tilt", tilt), ("lift", lift), ("extension", extension)):
            self._move_joint(name, value)
        outcome = self.env.release()
        if self.record:
            self._observe()
        if not outcome.success:
            return False, PLACE, outcome.reason
        return True, None, ""

    def _find_slab(self) -> Slab:
        """Panoramic turn until valid non-floor SP points of the SP map's cells have been seen within
        slab_range of the base (this frame or earlier ones: the voxel map); their largest flat slab.
        The map's rule holds here as in navigation: a receptacle next to the goal that the model
        painted in a few views only must not take the object."""
        for _ in range(round(360 / TURN_STEP_DEG) + 1):
            points = np.unique(np.vstack(self.cloud), axis=0)
            near = np.linalg.norm(points[:, :2] - self.env.base[:2], axis=1) <= SLAB_RANGE
            slab = self._largest_slab(points[near & self.on_sp_map(points)])
            if slab is not None:
                return slab
            self._act(Action.TURN_LEFT)
        raise _Stop(PLACE, "a full turn showed no SP prediction on a surface the arm reaches")

    def _placeable(self, height: np.ndarray) -> np.ndarray:
        """The height filter: SP points the lift reaches, off the floor unless the floor is valid."""
        floor_ok = LABEL_FLOOR in valid_labels(self.env.spec, self.env.category)
        return (height > (-0.02 if floor_ok else 0.1)) & (height <= MAX_SURFACE_HEIGHT)

    def _largest_slab(self, points: np.ndarray) -> Slab | None:
        if len(points) < MIN_SLAB_POINTS:
            return None
        res = SLAB_RESOLUTION
        cells = np.floor(points[:, :2] / res).astype(int)
        lo = cells.min(axis=0)
        cells -= lo
        shape = tuple(cells.max(axis=0) + 1)
        height = np.full(shape, np.nan)
        np.fmax.at(height, (cells[:, 0], cells[:, 1]), points[:, 2])
        # slabs: 8-connected cells whose heights step by at most slab_tolerance between neighbours,
        # approximated by cutting the heights into levels at gaps larger than it
        filled = ~np.isnan(height)
        z = np.sort(height[filled])
        cuts = z[1:][np.diff(z) > SLAB_TOLERANCE]
        level = np.digitize(np.nan_to_num(height), cuts)
        best, best_size = None, 0
        for lv in np.unique(level[filled]):
            labels, n = ndimage.label(filled & (level == lv), structure=_EIGHT)
            for i in range(1, n + 1):
                members = np.argwhere(labels == i)
                if len(members) > best_size:
                    best, best_size = members, len(members)
        if best_size < 3:
            return None
        slab = np.zeros(shape, bool)
        slab[best[:, 0], best[:, 1]] = True
        return Slab(lo * res, res, np.where(slab, height, np.nan))

    def _check_on_valid_receptacle(self, point: np.ndarray) -> None:
        """Incorrect SP: the surface the simulator has under the chosen point is no valid receptacle."""
        label = surface_below(self.env.world, point, hidden_object_ids=[self.env.obj.id])
        if label is None:
            raise _Stop(INCORRECT_SP, "the SP target is on no surface of the scene")
        if label not in valid_labels(self.env.spec, self.env.category):
            raise _Stop(
                INCORRECT_SP,
                f"the SP target is on {label_name(self.env.spec, label)}, not a valid receptacle for {self.env.category}",
            )

    def _approach(self, slab: Slab, height: float) -> Reach:
        """Drive towards the slab until a reach puts the grasp centre deep enough inside it for
        the held object's footprint (or, on a slab too small for it, half as deep as the slab's
        most interior cell); at the floor nearest the slab, take any reach; when none is clear
        there (furniture beside the slab in the way), try up to APPROACH_TRIES other floor spots
        around it, nearest first."""
        deepest = float(np.nanmax(slab.interior))
        wanted = min(deepest, max(0.5 * deepest, max(self.env.obj.size[:2]) / 2))
        blocked: list[str] = []
        lift = self.env.kin.lift_for(height)
        for goal in self._approach_spots(slab.centre):
            for _ in range(40):  # the step limit bounds it too
                self._carry_at(lift)
                reach = self._best_reach(slab, height, blocked)
                if reach is not None and reach.depth >= wanted:
                    return reach
                if np.linalg.norm(self.env.grid.cell_to_world(goal) - self.env.base[:2]) <= MOVE_STEP / 2:
                    break  # there
                self._follow(goal[None], self.component)
            if reach is not None:
                return reach
        why = f": the held object would hit {', '.join(sorted(set(blocked)))}" if blocked else ""
        raise _Stop(PLACE, f"no reach from the floor near the SP slab puts the object over it{why}")

    def _approach_spots(self, xy: np.ndarray) -> np.ndarray:
        """(k, 2) navigable cells to approach a point from: the nearest, then others within
        slab_range of it, each at least 0.3 m from those before, nearest first."""
        grid = self.env.grid
        cells = np.argwhere(self.component)
        distance = np.linalg.norm(grid.cell_to_world(cells) - xy, axis=1)
        order = np.argsort(distance)
        spots = [cells[order[0]]]
        for i in order[1:]:
            if distance[i] > SLAB_RANGE or len(spots) == APPROACH_TRIES:
                break
            world = grid.cell_to_world(np.array(spots))
            if np.linalg.norm(world - grid.cell_to_world(cells[i]), axis=1).min() >= 0.3:
                spots.append(cells[i])
        return np.array(spots)

    def _carry_at(self, lift: float) -> None:
        """Lift the held object to its place height as soon as its way there is clear: here, or
        after the fewest turns that clear it (lifting it later, beside the furniture, would sweep
        it through the slab's own edge)."""
        if self.env.joints["lift"] == lift:
            return
        for turns in sorted(range(-5, 7), key=abs):
            yaw = self.env.base[2] + np.deg2rad(turns * TURN_STEP_DEG)
            if self.env.arm_obstacle(lift, self.env.joints["extension"], yaw) is None:
                self._turn(turns)
                self._move_joint("lift", lift)
                return

    def _turn(self, turns: int) -> None:
        for _ in range(abs(turns)):
            self._act(Action.TURN_LEFT if turns > 0 else Action.TURN_RIGHT)

    def _best_reach(self, slab: Slab, height: float, blocked: list[str]) -> Reach | None:
        """Of the 12 headings turns reach from here, the one whose arm (extended 0 to
        approach_extension) puts the grasp centre, at `height`, deepest inside the slab on a
        clear way; what blocked the others is added to `blocked`."""
        kin, extensions = self.env.kin, np.arange(0.0, APPROACH_EXTENSION + 1e-9, 0.01)
        candidates = []
        for turns in range(-5, 7):
            base = self.env.base + [0.0, 0.0, np.deg2rad(turns * TURN_STEP_DEG)]
            depth = slab.depth_at(kin.grasp_xy(base, extensions))
            i = int(np.argmax(depth))
            if depth[i] > 0:
                target = np.array([*kin.grasp_xy(base, extensions[i]), height])
                candidates.append((depth[i] - 0.005 * abs(turns), turns, extensions[i], target, depth[i]))
        for _, turns, extension, target, depth in sorted(candidates, key=lambda c: -c[0]):  # fewer turns on ties
            yaw = self.env.base[2] + np.deg2rad(turns * TURN_STEP_DEG)
            hit = self.env.arm_obstacle(kin.lift_for(target[2]), extension, yaw)
            if hit is None:
                return Reach(turns, target, depth)
            blocked.append(hit)
        return None

    def _move_joint(self, name: str, value: float) -> None:
        """A continuous joint motion, one counted step at a time (drawn into the video when recording)."""
        while abs(self.env.joints[name] - value) > 1e-9:
            self._check_limits()
            if not self.env.step_joint(name, value):
                return  # at the joint's limit
            if self.record:
                self.frames.append((self.env.observe().rgb, self.map_image()))

    # -- pictures -----------------------------------------------------------------------------

    def map_image(self) -> np.ndarray:
        """(H, W, 3) uint8 top view, +y up: the occupancy grid, SP evidence in green, the robot red."""
        img = self.env.grid.to_image()[::-1].copy()  # back to grid rows
        img[self.sp_cells()] = (40, 170, 40)
        r, c = self.env.grid.world_to_cell(self.env.base[:2])
        img[max(r - 1, 0) : r + 2, max(c - 1, 0) : c + 2] = (220, 30, 30)
        return img[::-1].copy()


def _in_base_frame(base: np.ndarray, point: np.ndarray) -> np.ndarray:
    """A world point in the frame of the base pose (x, y, yaw)."""
    return (np.linalg.inv(base_matrix(*base)) @ np.append(point, 1.0))[:3]


def _distance_field(traversable: np.ndarray, goals: np.ndarray) -> np.ndarray:
    """(H, W) path length in cells from every cell to the nearest goal over traversable cells
    (8-connected); inf where no path."""
    costs = np.where(traversable, 1.0, np.inf)
    goals = goals[traversable[goals[:, 0], goals[:, 1]]]
    if len(goals) == 0:
        return np.full(traversable.shape, np.inf)
    field, _ = MCP_Geometric(costs, fully_connected=True).find_costs(goals.tolist())
    return field
