"""Embodied environment speed: steps/s of whole episodes (render + physics + policy) and the share
of each, at a few head-camera sizes, one process (the render uses both cores), against bare SAPIEN
in the same process: renders/s of the same kind of scene and picture (SimWorld.render, all
outputs), without and with the Stretch drawn in it."""

from __future__ import annotations

import time

import numpy as np
import sapien

from spfactory.embodied.env import StretchKinematics, base_matrix, draw_stretch
from spfactory.embodied.recipe import EmbodiedRecipe
from spfactory.embodied.run import run_episode, scene_spec
from spfactory.sim.render.world import SimWorld

CATEGORIES = ["cushion", "potted plant", "book", "vase", "alarm clock", "laptop", "toaster", "trash can"]


def run(episodes: int = 4, sizes: tuple[tuple[int, int], ...] = ((320, 240), (640, 480))) -> dict:
    results = {}
    for width, height in sizes:
        recipe = EmbodiedRecipe(
            name="bench",
            output="unused",
            categories=CATEGORIES,
            episodes=episodes,
            scenes={"count": episodes, "objects_per_scene": 4},
            env={"width": width, "height": height},
        )
        _bare_renders(recipe, width, height, rounds=1, frames=1)  # compile the shaders before timing (once per process)
        start = time.perf_counter()
        rows = [run_episode(recipe, i) for i in range(episodes)]
        total = time.perf_counter() - start
        steps = sum(r["steps"] for r in rows)
        render = sum(r.get("render_seconds", 0.0) for r in rows)
        physics = sum(r.get("physics_seconds", 0.0) for r in rows)
        renders = sum(r.get("renders", 0) for r in rows)
        bare, with_robot = _bare_renders(recipe, width, height)
        results[f"{width}x{height}"] = {
            "episodes": episodes,
            "steps": steps,
            "steps_per_s": round(steps / total, 1),
            # head-camera renders inside the episodes against bare SAPIEN renders of the same size
            "episode_renders_per_s": round(renders / render, 1),
            "bare_sapien_renders_per_s": round(bare, 1),
            "bare_sapien_renders_per_s_with_the_robot_drawn": round(with_robot, 1),
            "episode_renders_vs_bare": round(renders / render / bare, 2),
            "share": {
                "render": round(render / total, 3),
                "physics": round(physics / total, 3),
                "policy_and_scene_building": round((total - render - physics) / total, 3),
            },
            "successes": sum(bool(r["success"]) for r in rows),
        }
    return results


def _bare_renders(
    recipe: EmbodiedRecipe, width: int, height: int, rounds: int = 5, frames: int = 10
) -> tuple[float, float]:
    """Renders/s of episode 0's scene from a fixed pose with the robot hidden and drawn in front
    of the camera, alternating (median over rounds) so that warm-up and load spikes hit both alike."""
    spec = scene_spec(recipe, 0)
    world = SimWorld(spec, width, height, recipe.env.fov_deg)
    centre = np.mean([r.pose[:3, 3] for r in spec.receptacles], axis=0)
    pose = base_matrix(centre[0] - 1.5, centre[1], 0.0)  # 1.5 m back, looking along +x, 1.2 m up
    pose[:3, :3] = [[0, 0, 1], [-1, 0, 0], [0, -1, 0]]  # OpenCV camera: z forward (+x), y down
    pose[2, 3] = 1.2
    robot = draw_stretch(world, StretchKinematics())
    robot.set_root_pose(sapien.Pose(base_matrix(centre[0] - 0.5, centre[1], np.pi).astype(np.float32)))  # in view
    drawn = []  # the robot's drawn links (draw_stretch left the unseen ones disabled)
    for link in robot.get_links():
        body = link.entity.find_component_by_type(sapien.render.RenderBodyComponent)
        if body is not None and body.is_enabled:
            drawn.append(body)

    def rate(show: bool) -> float:
        for body in drawn:
            if show:
                body.enable()
            else:
                body.disable()
        world.render(pose)  # the first picture after a change pays for it
        start = time.perf_counter()
        for _ in range(frames):
            world.render(pose)
        return frames / (time.perf_counter() - start)

    samples = [(rate(False), rate(True)) for _ in range(rounds)]
    world.close()
    return float(np.median([b for b, _ in samples])), float(np.median([r for _, r in samples]))
