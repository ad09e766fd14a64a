"""Frontier exploration on the hand-made box scenes of test_navigation.py."""

from __future__ import annotations

import numpy as np
import pytest

from spfactory.sim.geometry.exploration import FREE, OCCUPIED, RangeSensor, explore, random_start, sample_frames
from tests.sim.test_navigation import TABLE, build, l_room, square_room, two_rooms

TURN_DEG, STEP = 30.0, 0.25


@pytest.fixture(scope="module")
def rooms():
    return build(two_rooms())


@pytest.fixture(scope="module")
def lroom():
    return build(l_room())


def recount(run) -> float:
    return np.count_nonzero(run.observed & run.component) / np.count_nonzero(run.component)


def x_of_cells(grid) -> np.ndarray:
    return grid.cell_to_world(np.indices(grid.shape).transpose(1, 2, 0))[..., 0]


@pytest.mark.parametrize("scene", ["rooms", "lroom"])
def test_runs_from_random_starts_reach_the_coverage_they_report(scene, request):
    grid = request.getfixturevalue(scene)
    for seed in range(4):
        rng = np.random.default_rng(seed)
        run = explore(grid, random_start(grid, rng), rng.uniform(0, 360), rng)
        assert run.stop_reason == "coverage"
        assert run.coverage >= 0.9
        assert run.coverage == pytest.approx(recount(run), abs=1e-12)
        per_step = run.coverage_per_step
        assert len(per_step) == len(run.poses) and per_step[-1] == run.coverage
        assert np.all(np.diff(per_step) >= 0)
        assert per_step[-2] < 0.9 <= per_step[-1]  # it stopped as soon as it got there


def test_trajectory_moves_like_the_robot(rooms):
    rng = np.random.default_rng(7)
    run = explore(rooms, random_start(rooms, rng), 75.0, rng, target_coverage=1.0)
    assert rooms.is_navigable(run.poses[:, :2]).all()
    assert run.poses[0, 2] == 75.0 and np.all(np.abs(run.poses[:, 2] + 0.5) <= 180.5)  # degrees in [-180, 180)
    moved = np.linalg.norm(np.diff(run.poses[:, :2], axis=0), axis=1)
    turned = np.abs((np.diff(run.poses[:, 2]) + 180) % 360 - 180)
    # each step is either a turn of at most 30 degrees or a move of at most 0.25 m, not both
    assert np.all((moved == 0) != (turned == 0))
    assert turned.max() <= TURN_DEG + 1e-9 and moved.max() <= STEP + 1e-9
    # the robot moves the way it faces
    d = np.diff(run.poses[:, :2], axis=0)[moved > 0]
    heading = np.arctan2(d[:, 1], d[:, 0])
    np.testing.assert_allclose(np.cos(heading - np.deg2rad(run.poses[1:][moved > 0, 2])), 1.0, atol=1e-9)


def test_two_rooms_get_explored_through_the_doorway(rooms):
    # start in room A, in its far corner, facing away from the doorway
    run = explore(rooms, np.array([0.6, 0.6]), 180.0, np.random.default_rng(0))
    assert run.coverage >= 0.9
    room_b = run.component & (x_of_cells(rooms) > 4.1)
    assert np.count_nonzero(run.observed & room_b) / np.count_nonzero(room_b) > 0.8


def test_walls_block_the_sensor():
    grid = build(two_rooms(door=False))
    run = explore(grid, np.array([1.0, 1.0]), 0.0, np.random.default_rng(0), target_coverage=1.0)
    assert run.coverage == 1.0 and run.stop_reason == "coverage"
    assert not (run.observed & (x_of_cells(grid) > 4.1)).any()  # nothing of room B
    assert grid.obstacle[run.known == OCCUPIED].all()
    assert not grid.obstacle[run.known == FREE].any()


def test_sensor_field_of_view_and_range():
    grid = build(square_room(6.0))
    free, hits = RangeSensor(fov_deg=90, range_m=2.0).cast(grid, np.array([3.0, 3.0, 0.0]))
    assert len(hits) == 0  # the nearest wall is 3 m away
    seen = np.zeros(grid.shape, dtype=bool)
    seen[free[:, 0], free[:, 1]] = True

    def was_seen(x, y):
        return seen[tuple(grid.world_to_cell(np.array([x, y])))]

    assert was_seen(4.5, 3.0) and was_seen(4.0, 3.9)  # ahead; 42 degrees to the left
    assert not was_seen(1.5, 3.0)  # behind
    assert not was_seen(3.6, 4.2)  # 63 degrees to the left
    assert not was_seen(5.2, 3.0)  # beyond the range
    d = grid.cell_to_world(free) - [3.0, 3.0]
    assert np.linalg.norm(d, axis=1).max() <= 2.0 + grid.resolution


def test_max_steps_and_bad_start(rooms):
    run = explore(rooms, np.array([1.0, 1.0]), 0.0, np.random.default_rng(0), max_steps=3)
    assert run.stop_reason == "max_steps" and len(run.poses) == 4
    centre = [(TABLE[0] + TABLE[2]) / 2, (TABLE[1] + TABLE[3]) / 2]
    with pytest.raises(ValueError, match="not on navigable floor"):
        explore(rooms, np.array(centre), 0.0, np.random.default_rng(0))


def test_a_frontier_it_cannot_clear_is_given_up(rooms):
    """A sensor that sees only the robot's own cell: it turns a full circle there, gives that
    frontier up, and then no frontier is left."""
    run = explore(rooms, np.array([1.0, 1.0]), 0.0, np.random.default_rng(0), sensor_range=0.01)
    assert run.stop_reason == "no_frontier"
    assert len(run.poses) == 1 + 360 // 30
    np.testing.assert_allclose(run.poses[:, :2], [[1.0, 1.0]] * len(run.poses))
    assert np.count_nonzero(run.observed) == 1 and run.coverage == 1 / np.count_nonzero(run.component)


def test_runs_are_seeded(lroom):
    start = np.array([1.0, 1.0])

    def run(seed):
        return explore(lroom, start, 0.0, np.random.default_rng(seed), target_coverage=1.0)

    np.testing.assert_array_equal(run(3).poses, run(3).poses)
    others = [run(s).poses for s in (4, 5, 6)]
    assert any(p.shape != others[0].shape or not np.array_equal(p, others[0]) for p in others[1:])


def test_sample_frames(rooms):
    rng = np.random.default_rng(1)
    run = explore(rooms, random_start(rooms, rng), 0.0, rng, target_coverage=1.0)
    assert len(run.poses) > 40
    frames = sample_frames(run, 30, np.random.default_rng(0))
    steps = np.array([step for step, _ in frames])
    assert len(steps) == 30 and np.all(np.diff(steps) > 0)  # distinct, in time order
    np.testing.assert_array_equal(np.array([pose for _, pose in frames]), run.poses[steps])
    assert [step for step, _ in sample_frames(run, 30, np.random.default_rng(0))] == steps.tolist()
    assert [step for step, _ in sample_frames(run, 30, np.random.default_rng(1))] != steps.tolist()
    everything = sample_frames(run, 10_000, np.random.default_rng(0))
    assert [step for step, _ in everything] == list(range(len(run.poses)))
