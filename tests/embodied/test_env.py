"""The embodied environment: base moves and turns, the head camera, IK, the placement check."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
import trimesh
from scipy import ndimage

from spfactory.embodied.env import (
    Action,
    IKError,
    StretchEnv,
    StretchKinematics,
    base_matrix,
    check_placement,
)
from spfactory.embodied.recipe import EnvConfig
from spfactory.sim.catalog import VALID_RECEPTACLES
from spfactory.sim.rooms.generate import generate_scene
from spfactory.sim.scene import LABEL_CLUTTER, LABEL_ROBOT, Body, Part, ReadyParts, object_label, pose_matrix

SMALL = EnvConfig(width=96, height=72)


@pytest.fixture(scope="module")
def kinematics() -> StretchKinematics:
    return StretchKinematics()


@pytest.fixture(scope="module")
def spec():
    return generate_scene("room-0001", 0, num_objects=4)


def _env(spec, kinematics) -> StretchEnv:
    movable = next(o for o in spec.objects if o.mass_kg is not None)
    return StretchEnv(spec, movable.id, SMALL, kinematics)


def _navigable_facing_wall(env: StretchEnv) -> tuple[float, float]:
    """A navigable point whose 0.25 m move along +x leaves the navigable floor (a wall ahead)
    while the same move along -x stays on it."""
    for cell in np.argwhere(env.grid.navigable):
        x, y = env.grid.cell_to_world(cell)
        env.base[:] = x, y, 0.0
        if not env.can_move(0.0) and env.can_move(np.pi):
            return x, y
    raise AssertionError("no navigable cell next to a wall")


def test_a_move_into_a_wall_is_refused_and_a_free_move_goes_0_25_m(spec, kinematics):
    env = _env(spec, kinematics)
    x, y = _navigable_facing_wall(env)
    env.reset(x, y, 0.0)
    assert env.step(Action.MOVE_FORWARD) is False
    np.testing.assert_allclose(env.base, [x, y, 0.0])
    assert env.collisions == 1
    env.reset(x, y, np.pi)
    assert env.step(Action.MOVE_FORWARD) is True
    np.testing.assert_allclose(env.base[:2], [x - 0.25, y], atol=1e-9)
    obs = env.observe()
    np.testing.assert_allclose(obs.base_pose, [0.25, 0.0, 0.0], atol=1e-9)  # relative to the start, facing -x


def test_turns_change_yaw_by_30_degrees_and_the_camera_follows(spec, kinematics):
    env = _env(spec, kinematics)
    x, y = env.grid.cell_to_world(np.argwhere(env.grid.navigable)[0])
    obs0 = env.reset(x, y, 0.0)
    env.step(Action.TURN_LEFT)
    assert env.base[2] == pytest.approx(np.deg2rad(30))
    obs1 = env.observe()
    assert obs1.base_pose[2] == pytest.approx(np.deg2rad(30))
    forward0, forward1 = obs0.camera_pose[:2, 2], obs1.camera_pose[:2, 2]  # optical axes, top down
    angle = np.rad2deg(np.arctan2(forward1[1], forward1[0]) - np.arctan2(forward0[1], forward0[0]))
    assert angle == pytest.approx(30.0, abs=1e-4)
    env.step(Action.TURN_RIGHT)
    env.step(Action.TURN_RIGHT)
    assert env.base[2] == pytest.approx(np.deg2rad(-30))
    # the camera looks down by the start tilt, upright: image x horizontal, y pointing down
    assert obs0.camera_pose[2, 2] == pytest.approx(-np.sin(np.deg2rad(30)), abs=1e-3)
    assert abs(obs0.camera_pose[2, 0]) < 1e-3 and obs0.camera_pose[2, 1] < 0
    assert obs0.rgb.shape == (72, 96, 3) and obs0.depth_m.shape == (72, 96)


def test_ik_reaches_a_point_and_refuses_one_1_8_m_high(spec, kinematics):
    env = _env(spec, kinematics)
    x, y = env.grid.cell_to_world(np.argwhere(env.grid.navigable)[0])
    env.reset(x, y, 0.3)
    target = np.array([x + 0.3, y + 0.5, 0.9])
    yaw, lift, extension = kinematics.solve(env.base[:2], target)
    env.base[2] = yaw
    env.move_joints(lift=lift, extension=extension)
    np.testing.assert_allclose(env.grasp_point(), target, atol=2e-3)  # forward kinematics of the URDF
    with pytest.raises(IKError, match="no IK solution: needs lift"):
        kinematics.solve(env.base[:2], np.array([x + 0.3, y + 0.5, 1.8]))
    with pytest.raises(IKError, match="extension"):
        kinematics.solve(env.base[:2], np.array([x + 2.0, y, 0.5]))


def test_an_object_on_a_valid_receptacle_succeeds_and_one_on_the_floor_fails(spec, kinematics):
    env = _env(spec, kinematics)
    obj = env.obj
    assert "floor" not in VALID_RECEPTACLES[obj.category]
    # the scene generator put it on a valid receptacle: set it down there again, from 1 cm up
    lifted = obj.pose.copy()
    lifted[2, 3] += 0.01
    env.world.set_object_pose(obj.id, lifted)
    placed = check_placement(env.world, spec, obj.id, obj.category)
    assert placed.success, placed.reason
    assert placed.receptacle_label == obj.receptacle_id
    x, y = env.grid.cell_to_world(np.argwhere(env.grid.navigable)[0])
    env.world.set_object_pose(obj.id, pose_matrix((x, y, 0.05), 0.0))  # dropped from 5 cm onto the floor
    dropped = check_placement(env.world, spec, obj.id, obj.category)
    assert not dropped.success and "the floor" in dropped.reason


def _arm_pose(env: StretchEnv, kinematics, extension: float = 0.3, lift: float = 0.8) -> np.ndarray:
    """Reset at the navigable cell farthest from everything, arm out; the grasp point (world)."""
    clearance = ndimage.distance_transform_edt(env.grid.navigable)
    x, y = env.grid.cell_to_world(np.unravel_index(np.argmax(clearance), clearance.shape))
    env.reset(x, y, 0.0)
    env.move_joints(lift=lift, extension=extension)
    return env.grasp_point()


def test_the_head_camera_sees_the_arm_and_the_held_object_it_looks_at(spec, kinematics):
    env = _env(spec, kinematics)
    grasp = _arm_pose(env, kinematics)
    forward = env.observe()
    assert not np.isin(forward.label, object_label(env.held_id)).any()  # the arm is to the side
    base_frame = np.linalg.inv(base_matrix(*env.base)) @ np.append(grasp, 1.0)
    pan, tilt = kinematics.look_at(env.joints, base_frame[:3])
    env.move_joints(head_pan=pan, head_tilt=tilt)
    obs = env.observe()
    u, v, w = obs.K @ (np.linalg.inv(obs.camera_pose) @ np.append(grasp, 1.0))[:3]
    assert w > 0 and abs(u / w - (SMALL.width - 1) / 2) < 2 and abs(v / w - (SMALL.height - 1) / 2) < 2
    held = obs.label == object_label(env.held_id)
    assert held.sum() > 20 and (obs.label == LABEL_ROBOT).sum() > 100  # the object and the gripper
    assert held[SMALL.height // 2 - 3 : SMALL.height // 2 + 4, SMALL.width // 2 - 3 : SMALL.width // 2 + 4].any()
    assert obs.joints["head_pan"] == pytest.approx(pan) and env.steps > 10  # continuous steps counted


def test_the_arm_check_names_a_box_in_the_way_and_passes_a_clear_reach(spec, kinematics):
    env = _env(spec, kinematics)
    grasp = _arm_pose(env, kinematics, extension=0.0, lift=0.8)
    assert env.arm_obstacle(0.8, 0.4) is None  # the far-from-everything spot is clear
    out = kinematics.grasp_xy(env.base, 0.3)  # a 10 cm box 0.3 m out along the arm, at the grasp height
    box = trimesh.creation.box((0.1, 0.1, 0.1), trimesh.transformations.translation_matrix([*out, grasp[2]]))
    crate = Body("crate", LABEL_CLUTTER, ReadyParts((Part(box, (0.5, 0.4, 0.3)),)))
    blocked = _env(dataclasses.replace(spec, structure=(*spec.structure, crate)), kinematics)
    blocked.reset(*env.base)  # the same spot, the box now in the way
    blocked.move_joints(lift=0.8)
    assert blocked.arm_obstacle(0.8, 0.4) == "furniture or clutter that is no receptacle"
    assert blocked.arm_obstacle(0.8, 0.1) is None  # stopping short of it
    assert blocked.arm_obstacle(0.8, 0.4, yaw=np.pi) is None  # turned away from it
    assert blocked.arm_obstacle(0.8 + grasp[2], 0.4) is None  # above it (object bottom > box top)
