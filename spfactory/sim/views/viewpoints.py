"""Camera viewpoints: look-at poses, polar viewpoints around a point, free-space checks.

Poses are 4x4 world-from-camera matrices in the OpenCV convention (x right, y down,
z forward), world z up.
"""

from __future__ import annotations

from collections.abc import Iterator, Sequence

import numpy as np

from spfactory.sim.scene import SceneSpec

DEFAULT_HEIGHT_OFFSET = 0.5  # camera above the target when no camera height is given


def look_at(eye: Sequence[float], target: Sequence[float], up: Sequence[float] = (0.0, 0.0, 1.0)) -> np.ndarray:
    """OpenCV world-from-camera pose at `eye` with the optical axis through `target`.

    The image's "up" (-y) is as close to `up` as possible, i.e. the camera does not roll.
    """
    eye, target, up = (np.asarray(v, dtype=np.float64) for v in (eye, target, up))
    forward = target - eye
    forward /= np.linalg.norm(forward)
    right = np.cross(forward, up)
    norm = np.linalg.norm(right)
    if norm < 1e-9:
        raise ValueError("look_at: the view direction is parallel to the up vector")
    right /= norm
    down = np.cross(forward, right)
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([right, down, forward])
    pose[:3, 3] = eye
    return pose


def polar_viewpoints(
    target_xyz: Sequence[float],
    radii: Sequence[float] = (0.5, 1.0, 1.5, 2.0),
    theta_step_deg: float = 10.0,
    camera_height: float | None = None,
    height_offset: float = DEFAULT_HEIGHT_OFFSET,
) -> Iterator[tuple[float, float, np.ndarray]]:
    """Yield (r, theta_deg, pose) for cameras on circles around a target, looking at it.

    r is the horizontal distance from the target; theta_deg runs over [0, 360) in steps of
    `theta_step_deg`, measured counter-clockwise from world +x. The camera is at height
    `camera_height` above the floor if given, else `height_offset` above the target.
    """
    target = np.asarray(target_xyz, dtype=np.float64)
    z = target[2] + height_offset if camera_height is None else camera_height
    thetas = np.arange(0.0, 360.0, theta_step_deg)
    for r in radii:
        for theta in thetas:
            t = np.deg2rad(theta)
            eye = np.array([target[0] + r * np.cos(t), target[1] + r * np.sin(t), z])
            yield float(r), float(theta), look_at(eye, target)


def camera_inside_free_space(position: Sequence[float], spec: SceneSpec, margin: float = 0.1) -> bool:
    """Whether a camera at `position` is inside the room, `margin` away from walls, floor and
    ceiling, and outside the bounding box (grown by `margin`) of every receptacle, object and
    static body whose box the scene knows (furniture, clutter)."""
    p = np.asarray(position, dtype=np.float64)
    room = spec.room
    lo = np.array([room.x0, room.y0, 0.0]) + margin
    hi = np.array([room.x1, room.y1, room.wall_height]) - margin
    if np.any(p < lo) or np.any(p > hi):
        return False
    bodies = [b.bounds for b in spec.structure if b.bounds is not None]  # furniture, clutter, inner walls
    boxes = np.array([*(item.bounds for item in (*spec.receptacles, *spec.objects)), *bodies])  # (n, 2, 3)
    if len(boxes) == 0:
        return True
    inside = np.all((p > boxes[:, 0] - margin) & (p < boxes[:, 1] + margin), axis=1)
    return not bool(inside.any())


def aim_off_centre(
    pose: np.ndarray, target: Sequence[float], offset: Sequence[float], fov_deg: float, aspect: float
) -> np.ndarray:
    """The camera at `pose`'s position turned so that `target` appears off the image centre:
    `offset` (x right, y down) in [-1, 1] is where, as a share of the half-frame (1 = the edge).

    Turning right moves a point left in the picture, so the camera turns away from the offset;
    it keeps no roll (as look_at). Yaw and pitch are set separately, so the point lands near,
    not exactly at, the asked position when the camera looks steeply up or down."""
    eye = pose[:3, 3]
    direction = np.asarray(target, np.float64) - eye
    yaw = np.arctan2(direction[1], direction[0])
    pitch = np.arctan2(direction[2], np.linalg.norm(direction[:2]))
    half_v = np.deg2rad(fov_deg) / 2
    half_h = np.arctan(np.tan(half_v) * aspect)
    yaw += np.arctan(offset[0] * np.tan(half_h))  # yaw counter-clockwise from above: the point goes right
    pitch += np.arctan(offset[1] * np.tan(half_v))  # look up: the point goes down
    pitch = float(np.clip(pitch, np.deg2rad(-85), np.deg2rad(85)))
    forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    return look_at(eye, eye + forward)
