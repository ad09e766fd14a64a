"""A Stretch SE3 robot in a simulated scene (appendix E): head RGB-D camera, discrete base and
head actions, continuous arm and head commands, an object held in the gripper until released.

The scene is a SimWorld (SAPIEN, physics + rendering). The robot is the Stretch SE3 URDF of the
PyPI package `hello-robot-stretch-urdf`, twice: drawn in the world (the head camera sees its
arm, gripper and the object it holds; label LABEL_ROBOT), and in a scene of its own for
kinematics (where the camera and the grasp centre are for a base pose and joint values).
How it meets the scene:
- the base moves kinematically: a move whose path leaves the occupancy grid's navigable cells
  (the robot's footprint would touch furniture or walls) is refused and the robot stays put;
- the arm and the held object: before a reach, `arm_obstacle` sweeps the held object's box
  along the lift and then the extension and names what it would hit (the policy picks another
  reach, or fails); the drawn robot itself has no collision shapes, so it never pushes objects;
- on release the object is put at the grasp centre, its bottom at least 2 cm above the target
  surface, and physics takes it from there.
The head camera (a RealSense mounted sideways on the real robot) gives upright images: its
optical frame turned 90 degrees about the optical axis.
"""

from __future__ import annotations

import enum
import os
import time
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import sapien
from scipy.spatial import ConvexHull

from spfactory.embodied.recipe import EnvConfig
from spfactory.sim.geometry import navigation, raster
from spfactory.sim.render.world import SimWorld
from spfactory.sim.scene import (
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_WALL,
    OBJECT_LABEL_OFFSET,
    SceneSpec,
    object_label,
)
from spfactory.sim.views.labels import upward, valid_labels

URDF_NAME = "SE3/stretch_description_SE3_eoa_wrist_dw3_tool_sg3.urdf"
CAMERA_LINK = "camera_color_optical_frame"
GRASP_LINK = "link_grasp_center"
# links the head camera never sees (it sits inside the head; the caster is under the base), not
# drawn: 330k of the URDF's 460k triangles, most of the render time on a CPU renderer
UNSEEN_LINKS = ("camera_link", "link_head", "link_head_pan", "link_head_tilt", "link_head_nav_cam", "caster_link")
ARM_JOINTS = ("joint_arm_l0", "joint_arm_l1", "joint_arm_l2", "joint_arm_l3")
# the optical frame's axes turned so that image x is horizontal: columns are new x, y, z in old axes
_UPRIGHT = np.array([[0.0, 1.0, 0.0], [-1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])

MOVE_STEP = 0.25  # m per MOVE_FORWARD
TURN_STEP_DEG = 30.0
LOOK_STEP_DEG = 30.0
STILL_SECONDS = 2.0  # a released object must settle and then stay still this long
STILL_TOLERANCE = 0.01  # m it may move while counted still
GRID_RESOLUTION = 0.05  # m per occupancy-grid cell
ROBOT_RADIUS = 0.18  # m: the base footprint the grid keeps clear of obstacles
START_HEAD_TILT_DEG = -30.0
SETTLE_SECONDS = 1.5  # physics before the episode starts, so objects rest


class Action(enum.Enum):
    MOVE_FORWARD = "move_forward"
    TURN_LEFT = "turn_left"
    TURN_RIGHT = "turn_right"
    LOOK_UP = "look_up"
    LOOK_DOWN = "look_down"


@dataclass(eq=False)
class Observation:
    rgb: np.ndarray  # (H, W, 3) uint8
    depth_m: np.ndarray  # (H, W) float32, 0 where nothing
    K: np.ndarray  # (3, 3) OpenCV intrinsics
    camera_pose: np.ndarray  # (4, 4) OpenCV world-from-camera
    joints: dict[str, float]  # lift, extension (m), wrist_yaw, head_pan, head_tilt (rad)
    gripper_closed: bool
    base_pose: np.ndarray  # (3,) x, y (m), yaw (rad) relative to the episode start
    # privileged: what the oracle predictor reads (the simulator's labels)
    label: np.ndarray = field(repr=False)
    normals_world: np.ndarray = field(repr=False)


@dataclass(frozen=True)
class PlaceOutcome:
    success: bool
    reason: str  # "" on success
    receptacle_label: int | None  # what the object rests on (None: nothing found below it)


class IKError(ValueError):
    """The arm cannot put the grasp centre at the asked point from the current base position."""


class StretchKinematics:
    """Forward and analytic inverse kinematics of the Stretch URDF (lift and arm are prismatic)."""

    def __init__(self) -> None:
        import stretch_urdf

        self._scene = sapien.Scene()
        loader = self._scene.create_urdf_loader()
        loader.fix_root_link = True
        self.urdf_path = os.path.join(os.path.dirname(stretch_urdf.__file__), URDF_NAME)
        self.robot = loader.load(self.urdf_path)
        self._joints = self.robot.get_active_joints()
        self._index = {j.name: i for i, j in enumerate(self._joints)}
        self._links = {link.name: link for link in self.robot.get_links()}
        self.limits = {j.name: tuple(float(v) for v in j.get_limits()[0]) for j in self._joints}
        zero = self.link_poses({})
        self._grasp0 = zero[GRASP_LINK][:3, 3]
        ext = self.link_poses({"extension": 0.1})[GRASP_LINK][:3, 3]
        self._arm_dir = (ext - self._grasp0)[:2] / 0.1  # unit, in the base frame
        self.max_extension = sum(self.limits[j][1] for j in ARM_JOINTS)

    def qpos(self, joints: dict[str, float]) -> np.ndarray:
        """The URDF's joint vector for lift, extension, wrist_yaw, head_pan, head_tilt (missing: 0)."""
        q = np.zeros(len(self._joints), dtype=np.float32)
        q[self._index["joint_lift"]] = joints.get("lift", 0.0)
        for name in ARM_JOINTS:  # the telescope's four links share the extension
            q[self._index[name]] = joints.get("extension", 0.0) / len(ARM_JOINTS)
        for key in ("head_pan", "head_tilt", "wrist_yaw"):
            q[self._index[f"joint_{key}"]] = joints.get(key, 0.0)
        return q

    def link_poses(self, joints: dict[str, float]) -> dict[str, np.ndarray]:
        """Base-frame 4x4 poses of the camera and grasp links for joint values (the missing ones 0)."""
        self.robot.set_qpos(self.qpos(joints))
        return {
            n: self._links[n].entity_pose.to_transformation_matrix().astype(np.float64)
            for n in (CAMERA_LINK, GRASP_LINK)
        }

    def grasp_xy(self, base: np.ndarray, extension: float | np.ndarray) -> np.ndarray:
        """World xy of the grasp centre for a base pose (x, y, yaw) and arm extension(s) (..., 2)."""
        c, s = np.cos(base[2]), np.sin(base[2])
        local = self._grasp0[:2] + np.multiply.outer(np.asarray(extension, dtype=np.float64), self._arm_dir)
        return base[:2] + local @ np.array([[c, s], [-s, c]])

    def grasp_height(self, lift: float) -> float:
        return float(lift + self._grasp0[2])

    def lift_for(self, z: float) -> float:
        """The lift that puts the grasp centre at height z (may lie outside the lift's travel)."""
        return float(z - self._grasp0[2])

    def solve(self, base_xy: np.ndarray, target: np.ndarray) -> tuple[float, float, float]:
        """(base yaw (rad), lift (m), extension (m)) putting the grasp centre at the world point
        `target` with the base centre at base_xy; raises IKError outside the joint limits."""
        p = np.asarray(target[:2], dtype=np.float64) - base_xy
        o, a = self._grasp0[:2], self._arm_dir
        perp = o - (o @ a) * a
        if p @ p < perp @ perp:
            raise IKError("no IK solution: the point is closer to the base than the arm's side offset")
        extension = -(o @ a) + np.sqrt(p @ p - perp @ perp)
        if -1e-3 < extension < 0.0:  # a point on the arm's line at zero extension, up to rounding
            extension = 0.0
        lift = self.lift_for(target[2])
        low, high = self.limits["joint_lift"]
        if not low <= lift <= high:
            raise IKError(f"no IK solution: needs lift {lift:.2f} m, the lift travels {low:.2f}-{high:.2f} m")
        if not 0.0 <= extension <= self.max_extension:
            raise IKError(
                f"no IK solution: needs arm extension {extension:.2f} m, the arm extends 0-{self.max_extension:.2f} m"
            )
        reach = o + extension * a
        yaw = np.arctan2(p[1], p[0]) - np.arctan2(reach[1], reach[0])
        return float(np.arctan2(np.sin(yaw), np.cos(yaw))), lift, float(extension)

    def look_at(self, joints: dict[str, float], point: np.ndarray) -> tuple[float, float]:
        """(head_pan, head_tilt) within their limits pointing the camera's optical axis closest
        to the base-frame point: a 13 x 13 search over both joints' travel, twice refined around
        the best (to about 0.01 rad)."""
        limits = np.array([self.limits["joint_head_pan"], self.limits["joint_head_tilt"]])
        centre, half = limits.mean(axis=1), (limits[:, 1] - limits[:, 0]) / 2
        for _ in range(3):
            pans, tilts = (np.clip(np.linspace(c - h, c + h, 13), *lim) for c, h, lim in zip(centre, half, limits))
            centre = max((self._alignment(joints, point, p, t), p, t) for p in pans for t in tilts)[1:]
            half = half / 6
        return float(centre[0]), float(centre[1])

    def _alignment(self, joints: dict[str, float], point: np.ndarray, pan: float, tilt: float) -> float:
        """Cosine between the camera's optical axis and the ray from it to the point."""
        camera = self.link_poses({**joints, "head_pan": pan, "head_tilt": tilt})[CAMERA_LINK]
        ray = point - camera[:3, 3]
        return float(camera[:3, 2] @ ray / np.linalg.norm(ray))


def draw_stretch(world: SimWorld, kin: StretchKinematics) -> sapien.physx.PhysxArticulation:
    """The Stretch added to a world to be drawn (SimWorld.add_robot), less the links the head camera never sees."""
    robot = world.add_robot(kin.urdf_path)
    for link in robot.get_links():
        if link.name in UNSEEN_LINKS:
            link.entity.find_component_by_type(sapien.render.RenderBodyComponent).disable()
    return robot


def base_matrix(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    m = np.eye(4)
    m[:2, :2] = [[c, -s], [s, c]]
    m[:2, 3] = x, y
    return m


class StretchEnv:
    """One episode's world: the scene, the robot and the object it holds."""

    def __init__(
        self,
        spec: SceneSpec,
        held_object_id: int,
        config: EnvConfig | None = None,
        kinematics: StretchKinematics | None = None,
    ) -> None:
        config = config or EnvConfig()
        self.spec, self.config = spec, config
        self.held_id: int | None = held_object_id
        self.obj = spec.object(held_object_id)
        self.category = self.obj.category
        self.kin = kinematics or StretchKinematics()
        self.world = SimWorld(spec, config.width, config.height, config.fov_deg)
        self.world.settle(SETTLE_SECONDS)
        meshes = self.world.world_meshes(hidden_object_ids=[held_object_id])
        self.grid = navigation.OccupancyGrid.from_meshes(
            [m for label, m in meshes if label == LABEL_FLOOR],
            [m for label, m in meshes if label != LABEL_FLOOR],
            resolution=GRID_RESOLUTION,
            robot_radius=ROBOT_RADIUS,
        )
        # what the arm may hit: (label, bounds, triangles, their mesh ids) per mesh
        self._obstacles = [
            (label, m.bounds, *raster.triangles([m], with_ids=True)) for label, m in meshes if label != LABEL_FLOOR
        ]
        self.robot = draw_stretch(self.world, self.kin)
        self.base = np.zeros(3)  # x, y, yaw (rad), world frame
        self.start = np.zeros(3)
        self.joints = {"lift": 0.6, "extension": 0.0, "wrist_yaw": 0.0, "head_pan": 0.0, "head_tilt": 0.0}
        self.joints["head_tilt"] = np.deg2rad(START_HEAD_TILT_DEG)
        self.gripper_closed = True
        self.steps = 0
        self.collisions = 0
        self.timings = {"render": 0.0, "physics": 0.0}  # seconds spent in SAPIEN, for the benchmark
        self.renders = 0  # head-camera pictures taken

    # -- state --------------------------------------------------------------------------------

    def reset(self, x: float, y: float, yaw: float) -> Observation:
        if not self.grid.is_navigable(np.array([x, y])):
            raise ValueError(f"reset: the start ({x:.2f}, {y:.2f}) is not on navigable floor")
        self.base = np.array([x, y, yaw], dtype=np.float64)
        self.start = self.base.copy()
        self.steps = 0
        return self.observe()

    def held_pose(self) -> np.ndarray:
        """Where the held object is: hanging from the grasp centre at mid-height, turned with the base."""
        grasp = self.grasp_point()
        pose = base_matrix(grasp[0], grasp[1], self.base[2])
        pose[2, 3] = grasp[2] - self.obj.size[2] / 2
        return pose

    def camera_pose(self) -> np.ndarray:
        pose = base_matrix(*self.base) @ self.kin.link_poses(self.joints)[CAMERA_LINK]
        pose[:3, :3] = pose[:3, :3] @ _UPRIGHT
        return pose

    def grasp_point(self) -> np.ndarray:
        return (base_matrix(*self.base) @ self.kin.link_poses(self.joints)[GRASP_LINK])[:3, 3]

    def observe(self) -> Observation:
        pose = self.camera_pose()
        self.robot.set_root_pose(sapien.Pose(base_matrix(*self.base).astype(np.float32)))
        self.robot.set_qpos(self.kin.qpos(self.joints))
        if self.held_id is not None:
            self.world.set_object_pose(self.held_id, self.held_pose())
        start = time.perf_counter()
        frame = self.world.render(pose)
        self.timings["render"] += time.perf_counter() - start
        self.renders += 1
        dx, dy = self.base[:2] - self.start[:2]
        c, s = np.cos(-self.start[2]), np.sin(-self.start[2])
        relative = np.array([c * dx - s * dy, s * dx + c * dy, _wrap(self.base[2] - self.start[2])])
        return Observation(
            frame["rgb"],
            frame["depth_m"],
            self.world.intrinsics(),
            pose,
            dict(self.joints),
            self.gripper_closed,
            relative,
            frame["label"],
            frame["normals_world"],
        )

    def oracle_mask(self, obs: Observation) -> np.ndarray:
        """The true placement mask of the held object's category (render-sim's placement.png)."""
        return upward(obs.normals_world) & np.isin(obs.label, valid_labels(self.spec, self.category))

    # -- actions ------------------------------------------------------------------------------

    def step(self, action: Action) -> bool:
        """Take a discrete action; False when a base move was refused (it would collide)."""
        self.steps += 1
        if action is Action.MOVE_FORWARD:
            return self._move(MOVE_STEP)
        if action in (Action.TURN_LEFT, Action.TURN_RIGHT):
            sign = 1.0 if action is Action.TURN_LEFT else -1.0
            self.base[2] = _wrap(self.base[2] + sign * np.deg2rad(TURN_STEP_DEG))
        else:
            sign = 1.0 if action is Action.LOOK_UP else -1.0
            self._set_joint("head_tilt", self.joints["head_tilt"] + sign * np.deg2rad(LOOK_STEP_DEG))
        return True

    def _move(self, distance: float) -> bool:
        if not self.can_move(self.base[2], distance):
            self.collisions += 1
            return False
        self.base[:2] += distance * np.array([np.cos(self.base[2]), np.sin(self.base[2])])
        return True

    def can_move(self, yaw: float, distance: float = MOVE_STEP) -> bool:
        """Whether a straight move from the base along `yaw` stays on navigable floor throughout."""
        samples = np.linspace(0.0, distance, max(2, int(np.ceil(distance / (self.grid.resolution / 2))) + 1))
        path = self.base[:2] + samples[:, None] * np.array([np.cos(yaw), np.sin(yaw)])
        return all(self.grid.is_navigable(p) for p in path)

    def step_joint(self, name: str, target: float) -> bool:
        """One continuous step of lift / extension (m) or wrist_yaw / head_pan / head_tilt (rad)
        towards target, of at most arm_step / joint_step; False (and no step) when already there."""
        step = self.config.arm_step if name in ("lift", "extension") else self.config.joint_step
        now = self.joints[name]
        self._set_joint(name, now + float(np.clip(target - now, -step, step)))
        if abs(self.joints[name] - now) < 1e-9:
            return False
        self.steps += 1
        return True

    def move_joints(self, **targets: float) -> None:
        """Move joints to targets (in the order given), one continuous step at a time."""
        for name, target in targets.items():
            while self.step_joint(name, target):
                pass

    def arm_obstacle(self, lift: float, extension: float, yaw: float | None = None) -> str | None:
        """What the held object (or the gripper above it) would hit on the way from the current
        joints to `lift` and then `extension`, with the base turned to `yaw` (default: as it is);
        None when the way is clear.
        The swept volume: the object's box carried up or down at the current extension, then
        along the arm at the new lift, up to 5 cm above the object's top for the gripper."""
        size = np.asarray(self.obj.size, dtype=np.float64)
        z_now, z_new = self.kin.grasp_height(self.joints["lift"]), self.kin.grasp_height(lift)
        corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * size[:2] / 2
        base = self.base if yaw is None else np.array([*self.base[:2], yaw])
        c, s = np.cos(base[2]), np.sin(base[2])
        corners = corners @ np.array([[c, s], [-s, c]])
        start, end = self.kin.grasp_xy(base, [self.joints["extension"], extension])
        sweeps = [  # (footprint polygon, z_lo, z_hi) of the grasp centre's two motions
            (start + corners, min(z_now, z_new), max(z_now, z_new)),
            (_hull(np.vstack([start + corners, end + corners])), z_new, z_new),
        ]
        for polygon, z_lo, z_hi in sweeps:
            z_lo, z_hi = z_lo - size[2] / 2, z_hi + size[2] / 2 + 0.05
            for label, (lo, hi), tris, ids in self._obstacles:
                if (hi[:2] < polygon.min(axis=0)).any() or (lo[:2] > polygon.max(axis=0)).any():
                    continue
                if hi[2] < z_lo or lo[2] > z_hi:
                    continue
                grid = raster.Grid.covering(polygon.min(axis=0), polygon.max(axis=0), 0.02, margin=0.02)
                if (grid.fill(polygon[None]) & grid.fill_band(tris, ids, z_lo, z_hi)).any():
                    return label_name(self.spec, label)
        return None

    def _set_joint(self, name: str, value: float) -> None:
        key = {"lift": "joint_lift", "extension": None}.get(name, f"joint_{name}")
        low, high = (0.0, self.kin.max_extension) if key is None else self.kin.limits[key]
        self.joints[name] = float(np.clip(value, low, high))

    def release(self) -> PlaceOutcome:
        """Open the gripper: the object drops from the grasp centre, settles, and is checked."""
        if self.held_id is None:
            raise ValueError("release: the gripper holds nothing (the object was released already)")
        self.steps += 1
        self.gripper_closed = False
        self.world.set_object_pose(self.held_id, self.held_pose())
        held, self.held_id = self.held_id, None
        start = time.perf_counter()
        outcome = check_placement(self.world, self.spec, held, self.category)
        self.timings["physics"] += time.perf_counter() - start
        return outcome


def check_placement(world: SimWorld, spec: SceneSpec, object_id: int, category: str) -> PlaceOutcome:
    """Let physics run; success when the object is upright, still for STILL_SECONDS after
    settling, and rests on an upward surface of a valid receptacle for its category."""
    world.settle(STILL_SECONDS)
    before = world.object_pose(object_id)
    world.settle(STILL_SECONDS)
    pose = world.object_pose(object_id)
    label = surface_below(world, _bottom_centre(world, object_id), hidden_object_ids=[object_id])
    on = f" on {label_name(spec, label)}" if label is not None else ""  # a dropped object: on the floor
    if np.linalg.norm(pose[:3, 3] - before[:3, 3]) > STILL_TOLERANCE:  # rolling, or falling out of the scene
        return PlaceOutcome(False, f"still moving after settling{on or ', with nothing below it'}", label)
    if pose[2, 2] < np.cos(np.deg2rad(10.0)):
        return PlaceOutcome(False, f"tipped over{on}", label)
    if label is None:
        return PlaceOutcome(False, "nothing below the object", None)
    if label not in valid_labels(spec, category):
        return PlaceOutcome(False, f"rests on {label_name(spec, label)}, not a valid receptacle for {category}", label)
    return PlaceOutcome(True, "", label)


def _bottom_centre(world: SimWorld, object_id: int) -> np.ndarray:
    """The centre of the bottom of the object's world bounding box: upright or tipped over, what
    it rests on is below that point (its pose's origin is the bottom centre only while upright)."""
    vertices = np.vstack([m.vertices for label, m in world.world_meshes() if label == object_label(object_id)])
    lo, hi = vertices.min(axis=0), vertices.max(axis=0)
    return np.array([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2]])


def surface_below(
    world: SimWorld, point: np.ndarray, hidden_object_ids: Sequence[int] = (), gap: float = 0.03
) -> int | None:
    """Label of the highest upward surface under a point (an object's bottom centre), at most
    `gap` below it (and at most `gap` above: an object sinks a little into what it rests on), or None."""
    best, found = -np.inf, None
    for label, mesh in world.world_meshes(hidden_object_ids=hidden_object_ids):
        lo, hi = mesh.bounds
        if not (lo[0] <= point[0] <= hi[0] and lo[1] <= point[1] <= hi[1]):
            continue
        tris = mesh.triangles[mesh.face_normals[:, 2] > 0.9]
        z = _heights_under(tris, point[:2])
        z = z[(z >= point[2] - gap) & (z <= point[2] + gap)]
        if len(z) and z.max() > best:
            best, found = float(z.max()), int(label)
    return found


def _heights_under(tris: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Heights where the vertical line through xy crosses the triangles (n, 3, 3) it passes through."""
    a, b, c = tris[:, 0], tris[:, 1], tris[:, 2]
    v0, v1, v2 = (b - a)[:, :2], (c - a)[:, :2], xy - a[:, :2]
    det = v0[:, 0] * v1[:, 1] - v0[:, 1] * v1[:, 0]
    ok = np.abs(det) > 1e-12
    det = np.where(ok, det, 1.0)
    s = (v2[:, 0] * v1[:, 1] - v2[:, 1] * v1[:, 0]) / det
    t = (v0[:, 0] * v2[:, 1] - v0[:, 1] * v2[:, 0]) / det
    inside = ok & (s >= 0) & (t >= 0) & (s + t <= 1)
    return (a[:, 2] + s * (b - a)[:, 2] + t * (c - a)[:, 2])[inside]


def label_name(spec: SceneSpec, label: int) -> str:
    if label == LABEL_FLOOR:
        return "the floor"
    if label > 0 and any(r.id == label for r in spec.receptacles):
        return _a(spec.receptacle(label).category)
    if any(object_label(o.id) == label for o in spec.objects):
        return _a(spec.object(label - OBJECT_LABEL_OFFSET).category)
    names = {LABEL_WALL: "a wall", LABEL_CLUTTER: "furniture or clutter that is no receptacle"}
    return names.get(label, f"something else (label {label})")


def _a(noun: str) -> str:
    return f"{'an' if noun[0] in 'aeiou' else 'a'} {noun}"


def _hull(points: np.ndarray) -> np.ndarray:
    """The convex hull (k, 2) of 2D points, counter-clockwise."""
    return points[ConvexHull(points).vertices]


def _wrap(angle: float) -> float:
    return float((angle + np.pi) % (2 * np.pi) - np.pi)
