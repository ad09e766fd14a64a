"""Faults with known answers: each ends as one classified failure with its reason, within the
step limit, never as a crash."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from spfactory.embodied.env import StretchEnv, StretchKinematics
from spfactory.embodied.policy import NAVIGATION, PlacePolicy
from spfactory.embodied.recipe import EnvConfig, PolicyConfig
from spfactory.sim.rooms.generate import generate_scene
from spfactory.sim.scene import LABEL_FLOOR
from spfactory.sim.views.labels import back_project, valid_labels

SMALL = EnvConfig(width=160, height=120)
SHORT = PolicyConfig(explore_steps=20, max_steps=60)


@pytest.fixture(scope="module")
def kinematics() -> StretchKinematics:
    return StretchKinematics()


@pytest.fixture
def env(kinematics) -> StretchEnv:
    spec = generate_scene("room-0001", 0, num_objects=4)
    env = StretchEnv(spec, spec.objects[0].id, SMALL, kinematics)
    yield env
    env.world.close()


def _oracle(obs, env):
    return env.oracle_mask(obs)


def _far_from_receptacles(env: StretchEnv) -> np.ndarray:
    """The navigable cell farthest from every valid receptacle of the held object (row, col)."""
    cells = np.argwhere(env.grid.navigable)
    xy = env.grid.cell_to_world(cells)
    valid = set(valid_labels(env.spec, env.category))
    gaps = []
    for rec in (r for r in env.spec.receptacles if r.id in valid):
        lo, hi = np.asarray(rec.bounds)[:, :2]
        gaps.append(np.linalg.norm(np.maximum(np.maximum(lo - xy, xy - hi), 0.0), axis=1))
    best = int(np.argmax(np.min(gaps, axis=0)))
    assert np.min(gaps, axis=0)[best] > 1.0  # a point of the room well away from them
    return cells[best]


def test_a_base_boxed_in_by_furniture_ends_as_a_navigation_failure(env):
    """Only a 15 x 15 cm box of floor is navigable: every 0.25 m move would leave it."""
    cell = _far_from_receptacles(env)
    box = np.zeros_like(env.grid.navigable)
    box[cell[0] - 1 : cell[0] + 2, cell[1] - 1 : cell[1] + 2] = True
    env.grid = dataclasses.replace(env.grid, navigable=box)  # furniture all round (this test's env only)
    x, y = env.grid.cell_to_world(cell)
    env.reset(x, y, 0.0)
    assert not any(env.can_move(np.deg2rad(30 * k)) for k in range(12))
    result = PlacePolicy(env, _oracle, SHORT).run()
    assert not result.success and result.failure == NAVIGATION, result.reason
    assert result.reason == "the largest SP region is out of reach of the navigable floor"
    assert result.steps <= SHORT.max_steps
    np.testing.assert_allclose(env.base[:2], [x, y])  # it never moved


def _release_at(env: StretchEnv, cell: np.ndarray, towards: np.ndarray, lift: float, extension: float):
    """Stand on `cell` with the arm (which points sideways from the base) towards world xy `towards`, release."""
    x, y = env.grid.cell_to_world(cell)
    arm = env.kin._arm_dir
    to = np.asarray(towards) - [x, y]
    env.reset(x, y, float(np.arctan2(to[1], to[0]) - np.arctan2(arm[1], arm[0])))
    env.move_joints(lift=lift, extension=extension)
    return env.release()


def test_an_object_dropped_over_open_floor_fails_naming_the_floor(env):
    room = env.spec.room
    centre = [(room.x0 + room.x1) / 2, (room.y0 + room.y1) / 2]
    outcome = _release_at(env, _far_from_receptacles(env), centre, lift=0.8, extension=0.1)  # 0.8 m up
    assert not outcome.success and outcome.receptacle_label == LABEL_FLOOR, outcome.reason
    assert "the floor" in outcome.reason  # rests on it, or rolls or lies tipped over on it


def test_an_object_released_beyond_the_wall_fails_with_nothing_below_it(env):
    """Arm stretched 0.5 m through the nearest wall: no floor there, the object falls out of the scene."""
    cells = np.argwhere(env.grid.navigable)
    room = env.spec.room
    cell = cells[np.argmin(env.grid.cell_to_world(cells)[:, 1])]  # the navigable cell nearest the y0 wall
    x, _ = env.grid.cell_to_world(cell)
    outcome = _release_at(env, cell, [x, room.y0 - 5.0], lift=0.5, extension=0.5)
    assert not outcome.success and outcome.receptacle_label is None
    assert outcome.reason == "still moving after settling, with nothing below it"
    assert env.world.object_pose(env.obj.id)[2, 3] < -1.0  # it fell out of the scene
    with pytest.raises(ValueError, match="holds nothing"):
        env.release()


def _higher_than(metres: float):
    """A predictor that marks only what is more than `metres` above the floor (walls, high shelves)."""

    def predict(obs, env) -> np.ndarray:
        seen = obs.depth_m > 0
        height = np.zeros(seen.shape)
        height[seen] = back_project(obs.depth_m, obs.K, obs.camera_pose, seen)[:, 2] - env.grid.floor_z
        return seen & (height > metres)

    return predict


def test_an_sp_region_above_the_lifts_reach_is_a_navigation_failure_saying_so(env):
    x, y = env.grid.random_navigable_point(np.random.default_rng(2))
    env.reset(x, y, 0.0)
    result = PlacePolicy(env, _higher_than(1.0), SHORT).run()
    assert not result.success and result.failure == NAVIGATION
    assert result.reason.startswith("no SP prediction the arm reaches")
    assert "higher than 0.95 m above the floor are beyond the lift" in result.reason
    assert result.steps <= SHORT.max_steps
