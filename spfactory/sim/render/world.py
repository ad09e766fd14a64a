"""A SAPIEN 3 scene built from a SceneSpec: physics to settle objects, renders with labels.

Conventions
-----------
- Camera poses are 4x4 world-from-camera matrices in the OpenCV convention (x right, y down,
  z forward). SAPIEN's camera entity uses x forward, y left, z up; the conversion lives in
  `sapien_from_opencv_pose` / `opencv_from_sapien_pose`.
- `intrinsics()` is the OpenCV K: pixel (u, v) = (column, row) with pixel centres at integer
  coordinates, so cx = (width - 1) / 2. (SAPIEN's own get_intrinsic_matrix puts pixel centres
  at +0.5, cx = width / 2.)
- Label image (int32): receptacle id (1, 2, ...) for receptacles, OBJECT_LABEL_OFFSET + object
  id for objects, LABEL_FLOOR (-1), LABEL_WALL (-2), LABEL_CEILING (-3), LABEL_NOTHING (0).
- Lights cast no shadows, so hiding an object changes only the pixels the object covered.

Constructing a SimWorld raises RenderDeviceError (from spfactory.sim.render.device, re-exported
here) with instructions when SAPIEN finds no Vulkan device.
"""

from __future__ import annotations

import logging
from collections.abc import Iterable, Sequence
from dataclasses import dataclass

import numpy as np
import sapien
import trimesh

from spfactory.sim.render.device import NO_DEVICE_HELP, RenderDeviceError
from spfactory.sim.scene import (
    FLOOR_ID,
    LABEL_CEILING,
    LABEL_CLUTTER,
    LABEL_FLOOR,
    LABEL_NOTHING,
    LABEL_ROBOT,
    LABEL_WALL,
    OBJECT_LABEL_OFFSET,
    ObjectSpec,
    Part,
    SceneSpec,
    object_label,
)

log = logging.getLogger(__name__)

__all__ = [
    "LABEL_CEILING",
    "LABEL_CLUTTER",
    "LABEL_FLOOR",
    "LABEL_NOTHING",
    "LABEL_ROBOT",
    "LABEL_WALL",
    "OBJECT_LABEL_OFFSET",
    "ObjectState",
    "RenderDeviceError",
    "SimWorld",
    "intrinsics_matrix",
    "object_label",
    "opencv_from_sapien_pose",
    "sapien_from_opencv_pose",
]

OUTPUTS = ("rgb", "depth_m", "label", "normals_world")
_PICTURES_FOR = {  # the SAPIEN pictures each output is made from
    "rgb": ("Color",),
    "depth_m": ("Position",),
    "label": ("Segmentation",),
    "normals_world": ("Normal", "Position"),  # Position tells where nothing was drawn
}

DROP_HEIGHT = 0.002  # objects start this far above their surface, so they never start interpenetrating
TILT_LIMIT_DEG = 10.0
HEIGHT_TOLERANCE = 0.01
SPEED_LIMIT = 0.02  # m/s; faster than this after settling counts as still moving

# Columns: SAPIEN camera axes (x forward, y left, z up) written in OpenCV camera axes.
_CV_FROM_SAPIEN_CAM = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
# OpenGL camera axes (x right, y up, z backward), in which SAPIEN's Position/Normal pictures are.
_CV_FROM_GL_CAM = np.diag([1.0, -1.0, -1.0])


def sapien_from_opencv_pose(world_from_cam_cv: np.ndarray) -> np.ndarray:
    """SAPIEN camera-entity pose (x forward, y left, z up) of an OpenCV world-from-camera pose."""
    pose = np.array(world_from_cam_cv, dtype=np.float64)
    pose[:3, :3] = pose[:3, :3] @ _CV_FROM_SAPIEN_CAM
    return pose


def opencv_from_sapien_pose(world_from_cam_sapien: np.ndarray) -> np.ndarray:
    """Inverse of `sapien_from_opencv_pose`."""
    pose = np.array(world_from_cam_sapien, dtype=np.float64)
    pose[:3, :3] = pose[:3, :3] @ _CV_FROM_SAPIEN_CAM.T
    return pose


def intrinsics_matrix(width: int, height: int, fovy_deg: float) -> np.ndarray:
    """OpenCV K of a pinhole camera with square pixels and the given vertical field of view."""
    f = (height / 2) / np.tan(np.deg2rad(fovy_deg) / 2)
    return np.array([[f, 0.0, (width - 1) / 2], [0.0, f, (height - 1) / 2], [0.0, 0.0, 1.0]])


@dataclass(frozen=True, eq=False)
class ObjectState:
    object_id: int
    pose: np.ndarray  # 4x4 world-from-object; the object's local origin is its bottom centre
    resting: bool  # stands upright, still, on the surface it was placed on
    reason: str  # why it is not resting; "" when it is


# SAPIEN frees its compiled shaders when its last renderer goes away, and compiling them takes
# seconds on lavapipe; holding one renderer for the process makes later scenes start fast.
_renderer: sapien.render.SapienRenderer | None = None


def _new_scene() -> sapien.Scene:
    global _renderer
    try:
        if _renderer is None:
            _renderer = sapien.render.SapienRenderer()
        return sapien.Scene()
    except RuntimeError as err:
        if "device" in str(err).lower():
            raise RenderDeviceError(f"{NO_DEVICE_HELP} (SAPIEN said: {err})") from err
        raise


def _shading_normals(mesh: trimesh.Trimesh, crease_deg: float = 40.0) -> tuple[np.ndarray, np.ndarray]:
    """Per-corner vertices and normals: smooth across soft edges, split at creases.

    Each corner's normal averages (area-weighted) the normals of the faces sharing its vertex
    whose normals are within `crease_deg` of its own face's, so boxes stay flat-shaded and
    cylinders and spheres look round.
    """
    faces = mesh.faces.ravel()
    corner_face = np.repeat(np.arange(len(mesh.faces)), 3)
    face_normals = mesh.face_normals
    weighted = face_normals * mesh.area_faces[:, None]
    # All pairs of corners (i, j) that share a vertex.
    order = np.argsort(faces, kind="stable")
    sorted_faces = faces[order]
    starts = np.flatnonzero(np.r_[True, sorted_faces[1:] != sorted_faces[:-1]])
    counts = np.diff(np.r_[starts, len(faces)])
    group_size = np.repeat(counts, counts)
    i = np.repeat(np.arange(len(faces)), group_size)
    offsets = np.arange(len(i)) - np.repeat(np.cumsum(group_size) - group_size, group_size)
    j = np.repeat(np.repeat(starts, counts), group_size) + offsets
    i, j = order[i], order[j]
    fi, fj = corner_face[i], corner_face[j]
    keep = np.einsum("ij,ij->i", face_normals[fi], face_normals[fj]) > np.cos(np.deg2rad(crease_deg))
    normals = np.zeros((len(faces), 3))
    np.add.at(normals, i[keep], weighted[fj[keep]])
    normals /= np.maximum(np.linalg.norm(normals, axis=1, keepdims=True), 1e-12)  # 0 for degenerate faces
    return mesh.vertices[faces], normals


def _render_shape(part: Part) -> sapien.render.RenderShapeTriangleMesh:
    vertices, normals = _shading_normals(part.mesh)
    triangles = np.arange(len(vertices), dtype=np.uint32).reshape(-1, 3)
    material = sapien.render.RenderMaterial(
        base_color=[*part.color, 1.0], roughness=part.roughness, metallic=part.metallic, specular=0.2
    )
    return sapien.render.RenderShapeTriangleMesh(
        vertices.astype(np.float32),
        triangles,
        normals.astype(np.float32),
        np.zeros((len(vertices), 2), np.float32),
        material,
    )


def _render_body(parts: Sequence[Part]) -> sapien.render.RenderBodyComponent:
    body = sapien.render.RenderBodyComponent()
    for part in parts:
        body.attach(_render_shape(part))
    return body


def _collision_shapes(
    parts: Sequence[Part], material: sapien.physx.PhysxMaterial
) -> list[sapien.physx.PhysxCollisionShape]:
    return [
        sapien.physx.PhysxCollisionShapeConvexMesh(p.mesh.vertices.astype(np.float32), np.ones(3, np.float32), material)
        for p in parts
        if p.collide
    ]


@dataclass
class _Body:
    entity: sapien.Entity
    render: sapien.render.RenderBodyComponent
    physics: sapien.physx.PhysxRigidDynamicComponent | None  # None for static bodies
    parts: list[Part]  # in the body's local frame
    label: int


class SimWorld:
    """The SAPIEN scene of one SceneSpec, with one camera.

    Objects start at their intended poses; call `settle()` to let physics bring the ones with a
    mass to rest (static objects stay where they were put).
    """

    def __init__(
        self,
        spec: SceneSpec,
        width: int = 256,
        height: int = 256,
        fovy_deg: float = 60.0,
        near: float = 0.02,
        far: float = 20.0,
        timestep: float = 1 / 240,
    ) -> None:
        self.spec = spec
        self.width, self.height, self.fovy_deg = width, height, fovy_deg
        self._scene = _new_scene()
        self._scene.set_timestep(timestep)
        self._material = sapien.physx.PhysxMaterial(static_friction=0.9, dynamic_friction=0.7, restitution=0.0)
        self._labels: dict[int, int] = {}  # SAPIEN per-scene entity id -> label value
        self._bodies: list[_Body] = []
        self._objects: dict[int, _Body] = {}
        for b in spec.structure:
            self._add_body(b.name, b.shape.parts(), b.pose, b.label)
        for r in spec.receptacles:
            self._add_body(f"receptacle-{r.id}", r.shape.parts(), r.pose, r.id)
        for o in spec.objects:
            self._objects[o.id] = self._add_object(o)
        self._update_label_lut()
        self._add_lights()
        self._camera = self._scene.add_camera("camera", width, height, np.deg2rad(fovy_deg), near, far)
        self._pose = np.eye(4)  # OpenCV world-from-camera of the last render

    # -- building -----------------------------------------------------------------------------

    def _add_body(
        self, name: str, parts: Sequence[Part], pose: np.ndarray, label: int, mass: float | None = None
    ) -> _Body:
        """Add a static body, or a dynamic one of the given mass."""
        entity = sapien.Entity()
        entity.set_name(name)
        physics = (
            sapien.physx.PhysxRigidStaticComponent() if mass is None else sapien.physx.PhysxRigidDynamicComponent()
        )
        for shape in _collision_shapes(parts, self._material):
            shape.set_density(1.0)
            physics.attach(shape)
        if mass is not None:
            # Density 1 made the computed mass equal the volume; scale to the wanted mass.
            scale = mass / physics.mass
            physics.set_mass(mass)
            physics.set_inertia(np.asarray(physics.inertia) * scale)
        render = _render_body(parts)
        entity.add_component(physics)
        entity.add_component(render)
        entity.set_pose(sapien.Pose(np.asarray(pose, dtype=np.float32)))
        self._scene.add_entity(entity)
        self._labels[entity.per_scene_id] = label
        body = _Body(entity, render, physics if mass is not None else None, list(parts), label)
        self._bodies.append(body)
        return body

    def _add_object(self, o: ObjectSpec) -> _Body:
        pose = np.array(o.pose, dtype=np.float64)
        if o.mass_kg is not None:
            pose[2, 3] += DROP_HEIGHT
        return self._add_body(f"object-{o.id}", o.shape.parts(), pose, object_label(o.id), o.mass_kg)

    def _update_label_lut(self) -> None:
        """The segmentation picture's entity ids -> label values."""
        self._label_lut = np.zeros(max(self._labels) + 1, dtype=np.int32)
        self._label_lut[list(self._labels)] = list(self._labels.values())

    def add_robot(self, urdf_path: str) -> sapien.physx.PhysxArticulation:
        """Load a robot URDF to be drawn (label LABEL_ROBOT): its root is fixed, it feels no
        gravity and collides with nothing, so it stays where its pose and joints are set and
        never disturbs the physics of the scene's objects."""
        loader = self._scene.create_urdf_loader()
        loader.fix_root_link = True
        robot = loader.load(urdf_path)
        if robot is None:
            raise ValueError(f"add_robot: SAPIEN could not load the URDF {urdf_path}")
        for link in robot.get_links():
            link.disable_gravity = True
            for shape in link.get_collision_shapes():
                shape.set_collision_groups([0, 0, 0, 0])  # PhysX pairs shapes whose group masks overlap
            self._labels[link.entity.per_scene_id] = LABEL_ROBOT
        self._update_label_lut()
        return robot

    def _add_lights(self) -> None:
        lighting = self.spec.lighting
        self._scene.set_ambient_light(list(lighting.ambient))
        for light in lighting.lights:
            if light.kind == "point":
                self._scene.add_point_light(list(light.vector), list(light.color), shadow=False)
            else:
                self._scene.add_directional_light(list(light.vector), list(light.color), shadow=False)

    def world_meshes(self, hidden_object_ids: Iterable[int] = ()) -> list[tuple[int, trimesh.Trimesh]]:
        """(label, world-frame mesh) of every collidable part at its current pose, hidden objects left out."""
        hidden = {self._objects[i].entity.per_scene_id for i in hidden_object_ids}
        meshes = []
        for body in self._bodies:
            if body.entity.per_scene_id in hidden:
                continue
            pose = body.entity.pose.to_transformation_matrix().astype(np.float64)
            for part in body.parts:
                if part.collide:
                    meshes.append((body.label, part.mesh.copy().apply_transform(pose)))
        return meshes

    # -- physics ------------------------------------------------------------------------------

    def settle(self, seconds: float = 1.5) -> dict[int, ObjectState]:
        """Run physics for `seconds` of simulated time; returns every object's state."""
        for _ in range(round(seconds / self._scene.timestep)):
            self._scene.step()
        states = self.object_states()
        unsettled = {i: s.reason for i, s in states.items() if not s.resting}
        if unsettled:
            log.info("scene %s: objects not resting after settling: %s", self.spec.scene_id, unsettled)
        return states

    def object_pose(self, object_id: int) -> np.ndarray:
        """Current 4x4 world-from-object pose."""
        return self._objects[object_id].entity.pose.to_transformation_matrix().astype(np.float64)

    def set_object_pose(self, object_id: int, pose: np.ndarray) -> None:
        """Put an object at a 4x4 world-from-object pose, at rest; physics goes on from there."""
        body = self._objects[object_id]
        body.entity.set_pose(sapien.Pose(np.asarray(pose, dtype=np.float32)))
        if body.physics is not None:
            body.physics.set_linear_velocity(np.zeros(3))
            body.physics.set_angular_velocity(np.zeros(3))
            body.physics.wake_up()

    def object_states(self) -> dict[int, ObjectState]:
        return {o.id: self._object_state(o) for o in self.spec.objects}

    def _object_state(self, o: ObjectSpec) -> ObjectState:
        pose = self.object_pose(o.id)
        surface = self.spec.surface_of(o)
        dz = pose[2, 3] - surface.z
        tilt = np.rad2deg(np.arccos(np.clip(pose[2, 2], -1.0, 1.0)))
        physics = self._objects[o.id].physics
        speed = 0.0 if physics is None else float(np.linalg.norm(physics.linear_velocity))
        where = "the floor" if o.receptacle_id == FLOOR_ID else f"receptacle {o.receptacle_id}"
        if dz < -HEIGHT_TOLERANCE:
            reason = f"fell {-dz:.2f} m below its surface on {where}"
        elif tilt > TILT_LIMIT_DEG:
            reason = f"tipped over ({tilt:.0f} deg)"
        elif dz > HEIGHT_TOLERANCE:
            reason = f"rests {dz:.2f} m above its surface on {where}"
        elif not surface.contains(pose[0, 3], pose[1, 3]):
            reason = f"slid off its surface on {where}"
        elif speed > SPEED_LIMIT:
            reason = f"still moving ({speed:.2f} m/s)"
        else:
            reason = ""
        return ObjectState(o.id, pose, reason == "", reason)

    # -- rendering ----------------------------------------------------------------------------

    def intrinsics(self) -> np.ndarray:
        return intrinsics_matrix(self.width, self.height, self.fovy_deg)

    def render(
        self,
        camera_pose_world_from_cam_opencv: np.ndarray,
        hidden_object_ids: Iterable[int] = (),
        outputs: Iterable[str] = OUTPUTS,
    ) -> dict[str, np.ndarray]:
        """Render one view; hidden objects are left out entirely and restored afterwards.

        Returns the requested `outputs` of: rgb (H, W, 3) uint8, depth_m (H, W) float32
        (distance along the optical axis, 0 where nothing), label (H, W) int32 (see the module
        docstring) and normals_world (H, W, 3) float32 (unit world-frame normals, 0 where
        nothing). Reading pictures back is what costs (it waits for the render), so ask only
        for what you need and `read` more of the same view later if it turns out useful."""
        self._pose = np.asarray(camera_pose_world_from_cam_opencv, dtype=np.float64)
        hidden = [self._objects[i].render for i in hidden_object_ids]
        for body in hidden:
            body.disable()
        try:
            self._camera.entity.set_pose(sapien.Pose(sapien_from_opencv_pose(self._pose).astype(np.float32)))
            self._scene.update_render()
            self._camera.take_picture()
        finally:
            for body in hidden:
                body.enable()
        return self.read(outputs)

    def read(self, outputs: Iterable[str] = OUTPUTS) -> dict[str, np.ndarray]:
        """More outputs of the view `render` took last (see `render`)."""
        outputs = set(outputs)
        if not outputs <= set(OUTPUTS):
            raise ValueError(f"unknown render outputs {sorted(outputs - set(OUTPUTS))}; choose from {OUTPUTS}")
        needed = {picture for name in outputs for picture in _PICTURES_FOR[name]}
        pictures = {name: self._camera.get_picture(name) for name in sorted(needed)}
        frame = {}
        if "rgb" in outputs:
            frame["rgb"] = np.round(np.clip(pictures["Color"][..., :3], 0.0, 1.0) * 255).astype(np.uint8)
        if "label" in outputs:
            frame["label"] = self._label_lut[pictures["Segmentation"][..., 1]]
        if "Position" in pictures:
            valid = pictures["Position"][..., 3] < 1.0  # the depth-buffer value is 1 where nothing was drawn
        if "depth_m" in outputs:
            frame["depth_m"] = np.where(valid, -pictures["Position"][..., 2], 0.0).astype(np.float32)
        if "normals_world" in outputs:
            world_from_gl = (self._pose[:3, :3] @ _CV_FROM_GL_CAM).astype(np.float32)
            normals = pictures["Normal"][..., :3] @ world_from_gl.T
            normals /= np.maximum(np.sqrt(np.einsum("...i,...i->...", normals, normals)), 1e-12)[..., None]
            normals[~valid] = 0.0
            frame["normals_world"] = normals
        return frame

    # -- lifetime -----------------------------------------------------------------------------

    def close(self) -> None:
        """Release the SAPIEN scene; the world is unusable afterwards."""
        # Components go before the scene that owns them.
        self._camera = None
        self._objects.clear()
        self._scene = None

    def __enter__(self) -> SimWorld:
        return self

    def __exit__(self, *exc_info: object) -> None:
        self.close()
