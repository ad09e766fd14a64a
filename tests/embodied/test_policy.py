"""The appendix-E place policy with the oracle predictor, its failure classes, and the run report."""

from __future__ import annotations

import json
from pathlib import Path

import imageio_ffmpeg
import numpy as np
import pytest
from PIL import Image

from spfactory.core.recipe import RecipeError
from spfactory.embodied.env import StretchEnv, StretchKinematics
from spfactory.embodied.policy import NAVIGATION, PlacePolicy
from spfactory.embodied.recipe import EmbodiedRecipe, EnvConfig, PolicyConfig, load_embodied_recipe
from spfactory.embodied.run import evaluate_embodied
from spfactory.sim.rooms.generate import generate_scene

SMALL = EnvConfig(width=128, height=96)
SHORT = PolicyConfig(explore_steps=30, max_steps=300)


@pytest.fixture(scope="module")
def kinematics() -> StretchKinematics:
    return StretchKinematics()


def _env(kinematics, scene: str = "room-0001", seed: int = 1) -> StretchEnv:
    spec = generate_scene(scene, 0, num_objects=4)
    env = StretchEnv(spec, spec.objects[0].id, SMALL, kinematics)
    rng = np.random.default_rng(seed)
    x, y = env.grid.random_navigable_point(rng)
    env.reset(x, y, float(rng.uniform(-np.pi, np.pi)))
    return env


def _oracle(obs, env):
    return env.oracle_mask(obs)


def test_an_oracle_episode_on_a_seeded_room_places_the_object(kinematics):
    env = _env(kinematics)
    result = PlacePolicy(env, _oracle, SHORT, record=True).run()
    assert result.success, result.reason
    assert result.failure is None and 0 < result.steps <= SHORT.max_steps
    assert env.held_id is None and not env.gripper_closed
    turned = np.rad2deg(env.base[2] - env.start[2]) % 30.0
    assert min(turned, 30.0 - turned) < 1e-6  # the base turned only by the discrete 30-degree action
    assert len(result.frames) >= result.steps // 2  # about one frame per action
    rgb, sp_map = result.frames[-1]
    assert rgb.shape == (96, 128, 3) and sp_map.shape == (*env.grid.shape, 3)
    assert (sp_map == (40, 170, 40)).all(axis=-1).any()  # SP evidence drawn on the map


def test_no_sp_prediction_is_a_navigation_failure_and_a_crashing_predictor_is_classified(kinematics):
    empty = PlacePolicy(_env(kinematics), lambda obs, env: np.zeros(obs.depth_m.shape, bool), SHORT).run()
    assert not empty.success and empty.failure == NAVIGATION
    assert "no SP prediction" in empty.reason

    def broken(obs, env):
        raise RuntimeError("model exploded")

    crashed = PlacePolicy(_env(kinematics), broken, SHORT).run()
    assert crashed.failure == NAVIGATION and "model exploded" in crashed.reason


def test_the_step_limit_ends_an_episode(kinematics):
    result = PlacePolicy(_env(kinematics), _oracle, PolicyConfig(explore_steps=30, max_steps=5)).run()
    assert not result.success and result.failure == NAVIGATION and "step limit (5)" in result.reason
    assert result.steps == 5


def test_a_map_cell_needs_its_share_of_sp_points_so_a_one_frame_false_positive_does_not_count(kinematics):
    env = _env(kinematics)
    flickers = iter([True, False, False, False, False])

    def flicker(obs, env):  # one frame says "everywhere", four the true mask, from the same pose
        return np.ones(obs.depth_m.shape, bool) if next(flickers) else env.oracle_mask(obs)

    shared = PlacePolicy(env, flicker, PolicyConfig(explore_steps=30, max_steps=300, sp_min_share=0.5))
    for _ in range(5):
        shared._observe()
    truth = PlacePolicy(env, _oracle, SHORT)
    truth._observe()
    seen, true = truth.seen_count, truth.sp_count  # per cell, one frame's points: all, and the true SP ones
    np.testing.assert_array_equal(shared.seen_count, 5 * seen)
    np.testing.assert_array_equal(shared.sp_count, seen + 4 * true)
    anywhere = shared.sp_count > 0  # the paper's map (sp_min_share 0): every cell the flicker painted
    assert (anywhere & (true == 0)).sum() > 20  # the false positive covers cells of its own
    # kept: (seen + 4 true) >= 0.5 * 5 seen, i.e. the true mask covers >= 3/8 of the cell's points
    np.testing.assert_array_equal(shared.sp_cells(), (true > 0) & (true >= 0.375 * seen))
    assert shared.sp_cells().sum() >= 0.75 * (true > 0).sum()  # most of the true surface stays, if not its rim


def test_the_largest_flat_slab_is_the_big_board_not_the_small_one(kinematics):
    policy = PlacePolicy(_env(kinematics), _oracle, SHORT)
    g = np.stack(np.meshgrid(np.arange(0.0, 0.40, 0.01), np.arange(0.0, 0.40, 0.01)), -1).reshape(-1, 2)
    big = np.column_stack([g + [1.0, 2.0], np.full(len(g), 0.50)])  # 40 x 40 cm at 0.50 m
    small = np.column_stack([g[:400] * 0.5 + [3.0, 3.0], np.full(400, 0.70)])  # a 20 x 10 cm one
    slab = policy._largest_slab(np.vstack([big, small]))
    point = slab.point(slab.centre)
    assert point[2] == pytest.approx(0.50)
    np.testing.assert_allclose(point[:2], [1.2, 2.2], atol=0.03)
    depth = slab.depth_at(np.array([[1.2, 2.2], [1.005, 2.2], [0.9, 2.2], [3.05, 3.05]]))
    assert depth[0] == pytest.approx(0.20, abs=0.03)  # the middle of a 40 cm board: 20 cm from its edges
    assert 0 < depth[1] <= 0.03 and depth[2] == 0 and depth[3] == 0  # its edge; off it; the small board


def test_the_slab_search_keeps_to_the_sp_maps_cells(kinematics):
    env = _env(kinematics)
    x, y = env.base[:2]
    g = np.stack(np.meshgrid(np.arange(0.0, 0.40, 0.02), np.arange(0.0, 0.40, 0.02)), -1).reshape(-1, 2)
    wide = np.column_stack([g + [x + 0.3, y + 0.3], np.full(len(g), 0.50)])  # 40 x 40 cm, painted in 3 of 10 views
    narrow = np.column_stack([g[g.max(1) < 0.2] + [x - 0.6, y - 0.5], np.full(100, 0.70)])  # 20 x 20 cm, in all 10
    for share, height in ((0.0, 0.50), (0.8, 0.70)):
        policy = PlacePolicy(env, _oracle, PolicyConfig(explore_steps=0, max_steps=300, sp_min_share=share))
        policy.cloud = [wide, narrow]
        for board, painted in ((wide, 3), (narrow, 10)):
            cells = np.unique(env.grid.world_to_cell(board[:, :2]), axis=0)
            policy.seen_count[tuple(cells.T)] = 10
            policy.sp_count[tuple(cells.T)] = painted
        np.testing.assert_array_equal(policy.on_sp_map(wide), np.full(len(wide), share == 0.0))
        slab = policy._find_slab()
        assert env.steps == 0  # found without turning
        # share 0 (the paper's map): the larger board; 0.8: the board painted in every view
        assert slab.point(slab.centre)[2] == pytest.approx(height)


def test_eval_embodied_writes_a_report_and_a_gif(tmp_path):
    recipe = EmbodiedRecipe(
        name="embodied-test",
        output=str(tmp_path / "out"),
        categories=["vase", "book", "potted plant", "alarm clock"],
        episodes=2,
        workers=1,
        videos=1,
        scenes={"count": 2, "objects_per_scene": 4},
        env={"width": 96, "height": 72},
        policy={"explore_steps": 20, "max_steps": 300},
    )
    summary = evaluate_embodied(recipe)
    report = json.loads((tmp_path / "out" / "report.json").read_text())
    assert summary["episodes"] == 2 and len(report["episodes"]) == 2
    rates = summary["success_rate"] + sum(summary["failures"].values())
    assert rates == pytest.approx(1.0)  # every episode is a success or one classified failure
    gif = Image.open(tmp_path / "out" / "episode-000.gif")
    reader = imageio_ffmpeg.read_frames(str(tmp_path / "out" / "episode-000.mp4"))
    meta, mp4 = next(reader), [np.frombuffer(f, np.uint8) for f in reader]
    width, height = meta["size"]
    assert height == 72 and width > 96 and width % 2 == 0  # the camera, the map beside it, even for H.264
    assert len(mp4) >= gif.n_frames > 10 and mp4[0].size == width * height * 3  # the MP4 keeps every frame
    assert not (tmp_path / "out" / "episode-001.gif").exists() and not (tmp_path / "out" / "episode-001.mp4").exists()
    markdown = (tmp_path / "out" / "report.md").read_text()
    assert (
        "| success | navigation failure |" in markdown and "[mp4](episode-000.mp4) [gif](episode-000.gif)" in markdown
    )


def test_the_many_homes_recipe_is_the_demo_robot_in_30_three_room_homes():
    recipes = Path(__file__).parents[2] / "recipes"
    demo, homes = (load_embodied_recipe(recipes / f"embodied-{name}.yaml") for name in ("demo", "homes"))
    assert (homes.scenes.count, homes.scenes.rooms, homes.episodes) == (30, 3, 30)
    assert (homes.env, homes.policy, homes.categories) == (demo.env, demo.policy, demo.categories)
    assert homes.scenes.prefix != demo.scenes.prefix  # its homes are not the demo's


def test_the_demo_recipe_loads_and_the_cli_runs_it(tmp_path):
    from typer.testing import CliRunner

    from spfactory.cli import app

    demo = Path(__file__).parents[2] / "recipes" / "embodied-demo.yaml"
    recipe = load_embodied_recipe(demo)
    assert recipe.predictor.method == "oracle" and recipe.episodes == 10
    with pytest.raises(RecipeError, match="no such object category unicorn"):
        load_embodied_recipe(demo, ["categories=[unicorn]"])
    sets = ["episodes=1", "workers=1", "videos=0", "env.width=64", "env.height=48", "policy.explore_steps=10"]
    args = ["eval-embodied", str(demo), "--set", f"output={tmp_path / 'cli'}"]
    for s in sets:
        args += ["--set", s]
    result = CliRunner().invoke(app, args)
    assert result.exit_code == 0, result.output
    assert "| success | navigation failure |" in result.output and (tmp_path / "cli" / "report.json").exists()
    bad = CliRunner().invoke(app, ["eval-embodied", str(demo), "--set", "predictor={method: crystal_ball}"])
    assert bad.exit_code == 2 and "'crystal_ball'" in bad.output and "expected tags: 'oracle'" in bad.output
