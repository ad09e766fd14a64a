"""The simulator: layouts, physics settling, renders (labels, depth, normals), camera poses."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np
import pytest

from spfactory.sim.render.world import (
    LABEL_FLOOR,
    LABEL_WALL,
    SimWorld,
    intrinsics_matrix,
    object_label,
    opencv_from_sapien_pose,
    sapien_from_opencv_pose,
)
from spfactory.sim.rooms.generate import generate_scene
from spfactory.sim.scene import SceneSpec
from spfactory.sim.views.viewpoints import camera_inside_free_space, look_at, polar_viewpoints

SCENE_ID, SEED = "test-room", 3
WIDTH, HEIGHT, FOVY = 192, 144, 70.0


@pytest.fixture(scope="module")
def spec() -> SceneSpec:
    return generate_scene(SCENE_ID, SEED)


@pytest.fixture(scope="module")
def world(spec):
    with SimWorld(spec, WIDTH, HEIGHT, FOVY) as w:
        w.settle()
        yield w


@pytest.fixture(scope="module")
def best_views(world, spec) -> dict[int, tuple[np.ndarray, dict]]:
    """Per object: the free polar viewpoint at r = 1 m where it covers the most pixels."""
    views = {}
    for o in spec.objects:
        centroid = world.object_pose(o.id)[:3, 3] + [0, 0, o.size[2] / 2]
        best = (-1, None, None)
        for _, _, pose in polar_viewpoints(centroid, radii=(1.0,)):
            if camera_inside_free_space(pose[:3, 3], spec):
                frame = world.render(pose)
                pixels = int((frame["label"] == object_label(o.id)).sum())
                best = max(best, (pixels, pose, frame), key=lambda b: b[0])
        views[o.id] = best[1:]
    return views


def backproject(frame: dict, K: np.ndarray, world_from_cam: np.ndarray) -> np.ndarray:
    """World xyz (H, W, 3) of every pixel from depth, K and the OpenCV camera pose."""
    h, w = frame["depth_m"].shape
    v, u = np.mgrid[0:h, 0:w]
    d = frame["depth_m"]
    cam = np.stack([(u - K[0, 2]) / K[0, 0] * d, (v - K[1, 2]) / K[1, 1] * d, d], axis=-1)
    return cam @ world_from_cam[:3, :3].T + world_from_cam[:3, 3]


def dilate(mask: np.ndarray, pixels: int) -> np.ndarray:
    padded = np.pad(mask, pixels)
    h, w = mask.shape
    out = np.zeros_like(mask)
    for dy in range(2 * pixels + 1):
        for dx in range(2 * pixels + 1):
            out |= padded[dy : dy + h, dx : dx + w]
    return out


def top_down_pose(x: float, y: float, z: float) -> np.ndarray:
    """Camera at (x, y, z) looking straight down; image right = world +x, image down = world -y."""
    pose = np.eye(4)
    pose[:3, :3] = np.column_stack([[1, 0, 0], [0, -1, 0], [0, 0, -1]])
    pose[:3, 3] = [x, y, z]
    return pose


# -- physics -----------------------------------------------------------------------------------


def assert_rests_on_surface(spec: SceneSpec, obj, state) -> None:
    surface = spec.surface_of(obj)
    vertices = np.concatenate([p.mesh.vertices for p in obj.shape.parts()])
    world_vertices = vertices @ state.pose[:3, :3].T + state.pose[:3, 3]
    assert abs(world_vertices[:, 2].min() - surface.z) < 0.01, f"{obj.category} bottom on its surface"
    assert surface.contains(state.pose[0, 3], state.pose[1, 3]), f"{obj.category} above its surface"


def test_settled_objects_rest_on_their_surfaces(world, spec):
    states = world.object_states()
    assert all(s.resting for s in states.values()), {i: s.reason for i, s in states.items()}
    for o in spec.objects:
        assert_rests_on_surface(spec, o, states[o.id])
        assert np.linalg.norm(states[o.id].pose[:3, 3] - o.position) < 0.02, "stayed where it was put"


def test_settling_is_deterministic(spec):
    poses = []
    for _ in range(2):
        with SimWorld(spec, 32, 32) as w:
            states = w.settle()
        poses.append(np.array([states[o.id].pose for o in spec.objects]))
    np.testing.assert_array_equal(poses[0], poses[1])


def test_objects_rest_in_other_rooms():
    for seed in range(4):
        spec = generate_scene("physics", seed)
        with SimWorld(spec, 32, 32) as w:
            states = w.settle()
        resting = [o for o in spec.objects if states[o.id].resting]
        assert len(resting) >= len(spec.objects) - 1, {i: s.reason for i, s in states.items()}
        for o in resting:
            assert_rests_on_surface(spec, o, states[o.id])


def test_displaced_object_is_not_resting(spec):
    obj = spec.objects[0]
    surface = spec.surface_of(obj)
    pose = obj.pose.copy()
    # Half a metre above a point beside its surface: it falls off.
    pose[0, 3] = surface.x1 + 0.3 if surface.x1 + 0.3 < spec.room.width - 0.3 else surface.x0 - 0.3
    pose[2, 3] += 0.5
    with SimWorld(spec, 32, 32) as w:
        w.set_object_pose(obj.id, pose)
        state = w.settle()[obj.id]
    assert not state.resting and state.reason


# -- rendering ---------------------------------------------------------------------------------


def test_every_object_is_seen_from_one_metre(best_views, spec):
    for o in spec.objects:
        _, frame = best_views[o.id]
        assert (frame["label"] == object_label(o.id)).sum() >= 100, o.category


def test_hidden_object_disappears_and_nothing_else_changes(world, best_views, spec):
    for o in spec.objects:
        pose, seen = best_views[o.id]
        unseen = world.render(pose, hidden_object_ids=[o.id])
        mask = seen["label"] == object_label(o.id)
        assert not (unseen["label"] == object_label(o.id)).any()
        outside = ~dilate(mask, 2)
        diff = np.abs(seen["rgb"].astype(int) - unseen["rgb"].astype(int)).max(axis=-1)
        assert diff[outside].max() <= 2, o.category
        assert (seen["label"][outside] == unseen["label"][outside]).all()
        assert (diff[mask] > 2).any(), "the object's pixels do change"
        again = world.render(pose)
        assert (again["rgb"] == seen["rgb"]).all() and (again["label"] == seen["label"]).all(), "restored"


def test_frame_types(world, best_views, spec):
    _, frame = best_views[spec.objects[0].id]
    assert frame["rgb"].shape == (HEIGHT, WIDTH, 3) and frame["rgb"].dtype == np.uint8
    assert frame["depth_m"].shape == (HEIGHT, WIDTH) and frame["depth_m"].dtype == np.float32
    assert frame["label"].dtype == np.int32 and frame["normals_world"].dtype == np.float32
    assert frame["rgb"].mean() > 60, "lit, not too dark"


def _segment_hits_box(start: np.ndarray, end: np.ndarray, bounds) -> bool:
    """Whether the segment start -> end passes through an axis-aligned box (slab method)."""
    lo, hi = np.asarray(bounds[0]), np.asarray(bounds[1])
    direction = end - start
    t0, t1 = 0.0, 1.0
    for axis in range(3):
        if abs(direction[axis]) < 1e-12:
            if not lo[axis] <= start[axis] <= hi[axis]:
                return False
            continue
        a, b = sorted(((lo[axis] - start[axis]) / direction[axis], (hi[axis] - start[axis]) / direction[axis]))
        t0, t1 = max(t0, a), min(t1, b)
        if t0 > t1:
            return False
    return True


def _clear_view_of_surface(spec: SceneSpec, r, height: float):
    """A point on the receptacle's highest open surface and a camera up to 0.3 m off it
    diagonally (towards the room's inside, less over high surfaces so that the point stays in
    view) at `height`, with nothing else on the line between them."""
    top = max((s for s in r.surfaces if s.clearance is None), key=lambda s: s.z)
    offset = min(0.3, 0.5 * (height - top.z))
    room = spec.room
    signs = (1 if (top.x0 + top.x1) / 2 < room.width / 2 else -1, 1 if (top.y0 + top.y1) / 2 < room.depth / 2 else -1)
    others = [o.bounds for o in spec.objects] + [b.bounds for b in spec.structure if b.bounds is not None]
    others += [q.bounds for q in spec.receptacles if q.id != r.id]
    for fx in (0.5, 0.3, 0.7):
        for fy in (0.5, 0.3, 0.7):
            point = np.array([top.x0 + fx * (top.x1 - top.x0), top.y0 + fy * (top.y1 - top.y0), top.z])
            eye = point + [offset * signs[0], offset * signs[1], 0.0]
            eye[2] = height
            if not any(_segment_hits_box(eye, point + [0, 0, 0.002], b) for b in others):
                return top, point, eye, signs
    return None


def test_top_down_views_known_answers(world, spec):
    """From straight above: floor depth = camera height, and a receptacle's top shows at the
    pixel where K and the pose project the point: left of the image centre for a camera to its
    +x, right for one to its -x, below the centre for a camera to its +y (image right = world
    +x, image down = world -y)."""
    height = spec.room.wall_height - 0.15
    K = world.intrinsics()
    checked = 0
    for r in spec.receptacles:
        view = _clear_view_of_surface(spec, r, height)
        if view is None:
            continue
        top, point, eye, (sx, sy) = view
        pose = top_down_pose(*eye)
        frame = world.render(pose)
        floor = frame["label"] == LABEL_FLOOR
        np.testing.assert_allclose(frame["depth_m"][floor], height, atol=1e-3)
        u, v, _ = K @ np.linalg.inv(pose)[:3] @ [*point, 1.0] / (height - top.z)
        assert np.sign(u - K[0, 2]) == -sx and np.sign(v - K[1, 2]) == sy
        assert frame["label"][round(v), round(u)] == r.id, r.category
        np.testing.assert_allclose(frame["depth_m"][round(v), round(u)], height - top.z, atol=0.02)
        checked += 1
    assert checked >= len(spec.receptacles) - 1


def test_depth_backprojects_onto_the_floor(world, spec):
    room = spec.room
    corners = [[x, y, 1.6] for x in (0.3, room.width - 0.3) for y in (0.3, room.depth - 0.3)]
    eye = next(c for c in corners if camera_inside_free_space(c, spec))
    pose = look_at(eye, [room.width / 2, room.depth / 2, 0.3])
    frame = world.render(pose)
    points = backproject(frame, world.intrinsics(), pose)
    floor = frame["label"] == LABEL_FLOOR
    assert floor.sum() > 1000
    assert np.abs(points[floor][:, 2]).max() < 0.01
    assert (frame["normals_world"][floor][:, 2] > 0.9).all()
    # Walls are vertical, but for the sills, lintels and frames of their doors and windows.
    walls = (frame["label"] == LABEL_WALL) & ~near_openings(points, spec)
    assert walls.any() and (np.abs(frame["normals_world"][walls][:, 2]) < 0.1).all()
    norms = np.linalg.norm(frame["normals_world"][frame["depth_m"] > 0], axis=-1)
    np.testing.assert_allclose(norms, 1.0, atol=1e-4)


def near_openings(points: np.ndarray, spec: SceneSpec, margin: float = 0.1) -> np.ndarray:
    """(n,) bool: world points within `margin` of a door or window opening (its reveals, sill, frame)."""
    near = np.zeros(points.shape[:-1], dtype=bool)
    room = spec.room
    for o in (*spec.doors, *spec.windows):
        along = points[..., 0] if o.wall in ("south", "north") else points[..., 1]
        face = {"south": room.y0, "north": room.y1, "west": room.x0, "east": room.x1}[o.wall]
        across = points[..., 1] if o.wall in ("south", "north") else points[..., 0]
        near |= (
            (along > o.start - margin)
            & (along < o.end + margin)
            & (points[..., 2] > o.bottom - margin)
            & (points[..., 2] < o.top + margin)
            & (np.abs(across - face) < 0.2)
        )
    return near


def surface_height_errors(points: np.ndarray, surfaces, margin: float = 0.05) -> np.ndarray:
    """For the points over one of the surface rectangles shrunk by `margin` (a handle may stick
    out under an edge): the distance to the nearest height of the surfaces they are over."""
    errors = np.full(len(points), np.inf)
    counted = np.zeros(len(points), dtype=bool)
    x, y, z = points.T
    for s in surfaces:
        counted |= (x > s.x0 + margin) & (x < s.x1 - margin) & (y > s.y0 + margin) & (y < s.y1 - margin)
        over = (x >= s.x0) & (x <= s.x1) & (y >= s.y0) & (y <= s.y1)
        errors[over] = np.minimum(errors[over], np.abs(z[over] - s.z))
    return errors[counted]


def test_depth_backprojects_onto_receptacle_surfaces(world, spec):
    """Upward pixels of a receptacle lie on one of its surfaces (a shelf shows lower boards)."""
    checked = 0
    for r in spec.receptacles:
        top = max(r.surfaces, key=lambda s: s.z)
        centre = [(top.x0 + top.x1) / 2, (top.y0 + top.y1) / 2, top.z]
        height = min(top.z + 0.8, spec.room.wall_height - 0.2)
        for _, _, pose in polar_viewpoints(centre, radii=(1.5,), theta_step_deg=45, camera_height=height):
            if not camera_inside_free_space(pose[:3, 3], spec):
                continue
            frame = world.render(pose)
            points = backproject(frame, world.intrinsics(), pose)
            upward = (frame["label"] == r.id) & (frame["normals_world"][..., 2] > 0.9)
            errors = surface_height_errors(points[upward], r.surfaces)
            if len(errors) >= 50:
                assert errors.max() < 0.02, r.category
                checked += 1
                break
    assert checked >= len(spec.receptacles) - 1


def test_intrinsics_match_sapien(world):
    K = world.intrinsics()
    np.testing.assert_allclose(K, intrinsics_matrix(WIDTH, HEIGHT, FOVY))
    sapien_K = world._camera.get_intrinsic_matrix()
    np.testing.assert_allclose(K[:2, :2], sapien_K[:2, :2], rtol=1e-5)
    # SAPIEN counts pixel centres at +0.5; OpenCV at integers.
    np.testing.assert_allclose(K[:2, 2], sapien_K[:2, 2] - 0.5, atol=1e-5)


def test_unknown_hidden_object_is_an_error(world):
    with pytest.raises(KeyError):
        world.render(np.eye(4), hidden_object_ids=[999])


def test_missing_render_device_raises_a_helpful_error():
    code = (
        "from spfactory.sim.rooms.generate import generate_scene\n"
        "from spfactory.sim.render.world import SimWorld, RenderDeviceError\n"
        "try:\n    SimWorld(generate_scene('x', 0))\n"
        "except RenderDeviceError as e:\n    print('ERROR', e)\n"
    )
    env = {**os.environ, "VK_ICD_FILENAMES": "/nonexistent.json", "VK_DRIVER_FILES": "/nonexistent.json"}
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=60)
    assert out.stdout.startswith("ERROR") and "make setup" in out.stdout, out.stdout + out.stderr


# -- poses and viewpoints ----------------------------------------------------------------------


def test_pose_conversion_round_trip():
    rng = np.random.default_rng(0)
    for _ in range(5):
        q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        pose = np.eye(4)
        pose[:3, :3] = q * np.sign(np.linalg.det(q))
        pose[:3, 3] = rng.normal(size=3)
        np.testing.assert_allclose(opencv_from_sapien_pose(sapien_from_opencv_pose(pose)), pose, atol=1e-12)


def test_pose_conversion_known_answer():
    # An OpenCV camera looking along world +x, image right = world -y, image down = world -z
    # is a SAPIEN camera entity with the identity rotation (x forward, y left, z up).
    cv = look_at([1.0, 2.0, 3.0], [2.0, 2.0, 3.0])
    np.testing.assert_allclose(cv[:3, :3], np.column_stack([[0, -1, 0], [0, 0, -1], [1, 0, 0]]), atol=1e-12)
    expected = np.eye(4)
    expected[:3, 3] = [1, 2, 3]
    np.testing.assert_allclose(sapien_from_opencv_pose(cv), expected, atol=1e-12)


def test_sapien_agrees_with_the_camera_pose(world, spec):
    pose = look_at([1.0, 1.0, 1.4], [spec.room.width / 2, spec.room.depth / 2, 0.5])
    world.render(pose)
    extrinsic = world._camera.get_extrinsic_matrix()  # SAPIEN's OpenCV world-to-camera
    np.testing.assert_allclose(extrinsic, np.linalg.inv(pose)[:3], atol=1e-5)


def test_polar_viewpoints():
    target = np.array([2.0, 1.5, 0.8])
    views = list(polar_viewpoints(target))
    assert len(views) == 4 * 36
    assert sorted({r for r, _, _ in views}) == [0.5, 1.0, 1.5, 2.0]
    assert sorted({t for _, t, _ in views}) == [float(t) for t in range(0, 360, 10)]
    for r, theta, pose in views:
        eye = pose[:3, 3]
        np.testing.assert_allclose(np.linalg.norm(eye[:2] - target[:2]), r, atol=1e-9)
        np.testing.assert_allclose(eye[2], target[2] + 0.5)
        np.testing.assert_allclose(np.degrees(np.arctan2(*(eye - target)[1::-1])) % 360, theta, atol=1e-6)
        to_target = (target - eye) / np.linalg.norm(target - eye)
        assert pose[:3, 2] @ to_target > 1 - 1e-9, "optical axis through the target"
        np.testing.assert_allclose(pose[:3, :3].T @ pose[:3, :3], np.eye(3), atol=1e-9)
        assert np.linalg.det(pose[:3, :3]) > 0
        assert abs(pose[2, 0]) < 1e-9 and pose[2, 1] < 0, "no roll; image down points down"
    fixed = list(polar_viewpoints(target, radii=(1.0,), theta_step_deg=90, camera_height=1.2))
    assert len(fixed) == 4 and all(p[2, 3] == 1.2 for _, _, p in fixed)


def test_camera_inside_free_space(spec):
    room = spec.room
    assert not camera_inside_free_space([-0.5, 1.0, 1.0], spec)
    assert not camera_inside_free_space([0.05, room.depth / 2, 1.0], spec), "within the margin of a wall"
    assert not camera_inside_free_space([room.width / 2, room.depth / 2, room.wall_height], spec)
    for item in (*spec.receptacles, *spec.objects):
        centre = np.mean(item.bounds, axis=0)
        assert not camera_inside_free_space(centre, spec), "inside furniture"
    o = spec.objects[0]
    views = [
        p for _, _, p in polar_viewpoints(o.position, radii=(1.0, 1.5)) if camera_inside_free_space(p[:3, 3], spec)
    ]
    assert views, "some viewpoints are free"


def test_partial_render_and_read_back_match_a_full_render(world, best_views, spec):
    obj = spec.objects[0]
    pose, _ = best_views[obj.id]
    full = world.render(pose)
    label_only = world.render(pose, outputs=["label"])
    assert set(label_only) == {"label"}
    assert np.array_equal(label_only["label"], full["label"])
    rest = world.read(["rgb", "depth_m", "normals_world"])
    for name in ("rgb", "depth_m", "normals_world"):
        assert np.array_equal(rest[name], full[name])
    with pytest.raises(ValueError, match="unknown render outputs"):
        world.read(["colour"])
