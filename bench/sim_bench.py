"""render-sim against a bare SAPIEN loop doing the same renders.

Both sides build and settle the same scenes. The baseline then drives SAPIEN's camera
directly: the same poses (polar candidates, aimed off-centre with the same draws, with their
coverage check; the frontier frames render-sim wrote), the same pictures (colour, position,
segmentation, normals), the render without every instance of the category for every kept
view. render-sim adds exploration, label mapping, placement / geometry / reachability labels,
RLE, encoding, schema checks and shard writing on top. Also reported: where render-sim's time
goes, and the projected wall time of recipes/hssd-like.yaml from the measured samples per scene
and per second."""

from __future__ import annotations

import json
import tempfile
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
import sapien
import webdataset as wds
import yaml

from spfactory.core.recipe import validate_recipe
from spfactory.core.run import run_recipe
from spfactory.data import shard_paths
from spfactory.sim.render.world import SimWorld, sapien_from_opencv_pose
from spfactory.sim.scene import object_label, scene_rng
from spfactory.sim.scenes.sources import scene_source
from spfactory.sim.views.viewpoints import aim_off_centre, camera_inside_free_space, polar_viewpoints

PICTURES = ("Color", "Position", "Segmentation", "Normal")
ROOT = Path(__file__).resolve().parents[1]
CATEGORIES = ["cushion", "potted plant", "book", "vase", "alarm clock", "laptop", "table lamp", "toaster", "trash can"]


def bench_recipe(output: Path, scenes: int) -> dict:
    return {
        "name": "bench-sim",
        "output": str(output),
        "categories": CATEGORIES,
        "executor": {"kind": "local", "workers": 1},
        "source": {"kind": "sim_rooms", "scenes": scenes, "val_scenes": 0, "objects_per_scene": 4},
        "stages": [
            {
                "stage": "render_views",
                "width": 320,
                "height": 240,
                "frontier": {"runs": 1, "frames": 20, "categories_per_frame": 1},
            }
        ],
    }


class _Camera:
    """Bare SAPIEN: set a pose, render, read pictures."""

    def __init__(self, world: SimWorld):
        self.world, self.scene, self.camera = world, world._scene, world._camera

    def take(self, pose: np.ndarray, hidden=(), pictures=("Segmentation",)) -> dict:
        bodies = [self.world._objects[i].render for i in hidden]
        for body in bodies:
            body.disable()
        self.camera.entity.set_pose(sapien.Pose(sapien_from_opencv_pose(pose).astype(np.float32)))
        self.scene.update_render()
        self.camera.take_picture()
        out = {name: self.camera.get_picture(name) for name in pictures}
        for body in bodies:
            body.enable()
        return out


def _frontier_views(output: Path) -> dict[str, list[tuple[np.ndarray, str]]]:
    """(camera pose, category) of every frontier sample written, by scene."""
    views = defaultdict(list)
    for raw in wds.WebDataset(shard_paths(output), shardshuffle=False):
        meta = json.loads(raw["json"])
        if meta["source"]["viewpoint"]["sampler"] == "frontier":
            pose = np.array(meta["camera"]["world_from_camera"])
            views[meta["source"]["uri"]].append((pose, meta["category"]))
    return views


def bare_sapien_loop(recipe, frontier: dict[str, list]) -> int:
    """The renders render-sim does, straight through SAPIEN; returns the views kept."""
    params = recipe.stages[0]
    polar = params.polar
    source = scene_source(recipe)
    kept = 0
    for scene_id, _ in source.scene_ids():
        spec = source.scene(scene_id)
        world = SimWorld(spec, params.width, params.height, params.fov_deg)
        states = world.settle(params.settle_seconds)
        camera = _Camera(world)
        aims = scene_rng(scene_id, recipe.seed, stream=3)  # render-sim's off-centre aims, drawn alike
        for obj in spec.objects:
            if obj.category not in recipe.categories or not states[obj.id].resting:
                continue
            centroid = states[obj.id].pose[:3, 3] + [0.0, 0.0, obj.size[2] / 2]
            every_instance = [o.id for o in spec.objects if o.category == obj.category]
            for _, _, view in polar_viewpoints(centroid, polar.radii, polar.theta_step_deg, polar.camera_height):
                offset = aims.uniform(-polar.aim_spread, polar.aim_spread, 2)
                if not camera_inside_free_space(view[:3, 3], spec):
                    continue
                if polar.aim_spread > 0:
                    view = aim_off_centre(view, centroid, offset, params.fov_deg, params.width / params.height)
                segmentation = camera.take(view)["Segmentation"]
                coverage = (world._label_lut[segmentation[..., 1]] == object_label(obj.id)).mean()
                if coverage < polar.min_coverage or coverage == 0:
                    continue
                camera.camera.get_picture("Color")  # the image with the object, from the same picture
                camera.take(view, every_instance, PICTURES)
                kept += 1
        last = None
        for pose, category in frontier.get(scene_id, []):
            if last is None or not np.array_equal(pose, last):
                camera.take(pose, (), ("Segmentation", "Color"))
                last = pose
            hidden = [o.id for o in spec.objects if o.category == category and states[o.id].resting]
            camera.take(pose, hidden, PICTURES)
            kept += 1
        world.close()
    return kept


def projected_hssd_like(output: Path, scenes: int = 1) -> dict:
    """recipes/hssd-like.yaml run on its first `scenes` scenes with one worker, extrapolated to
    all of its scenes: the wall time of the full recipe on one core of this machine."""
    raw = yaml.safe_load((ROOT / "recipes" / "hssd-like.yaml").read_text())
    total = raw["source"]["scenes"]
    raw.update(output=str(output), executor={"kind": "local", "workers": 1})
    raw["source"].update(scenes=scenes, val_scenes=0)
    start = time.perf_counter()
    stats = run_recipe(validate_recipe(raw), progress=False)
    seconds = time.perf_counter() - start
    return {
        "measured_scenes": scenes,
        "samples_per_scene": round(stats["samples"] / scenes, 1),
        "samples_per_s": round(stats["samples"] / seconds, 2),
        "projected_samples": round(stats["samples"] / scenes * total),
        "projected_hours_per_core": round(seconds / scenes * total / 3600, 1),
    }


def run(scenes: int = 3) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        # compile the shaders first (seconds, once per process), so neither side pays for it
        run_recipe(validate_recipe(bench_recipe(Path(tmp) / "warm-up", 1)), progress=False)
        recipe = validate_recipe(bench_recipe(Path(tmp) / "out", scenes))
        start = time.perf_counter()
        stats = run_recipe(recipe, progress=False)
        ours = time.perf_counter() - start
        frontier = _frontier_views(Path(tmp) / "out")
        start = time.perf_counter()
        kept = bare_sapien_loop(recipe, frontier)
        bare = time.perf_counter() - start
        stages = json.loads((Path(tmp) / "out" / "stats.json").read_text())["stages"]
        hssd_like = projected_hssd_like(Path(tmp) / "hssd-like")
    assert kept == stats["samples"], f"the baseline rendered {kept} views, render-sim wrote {stats['samples']}"
    render = stages["render_views"]
    split = {
        **{k: round(v, 2) for k, v in render["parts"].items()},
        "encode_and_write": round(stages["write"]["seconds"], 2),
    }
    return {
        "scenes": scenes,
        "samples": stats["samples"],
        "frontier_samples": sum(len(v) for v in frontier.values()),
        "samples_per_s": {"render_sim": round(kept / ours, 2), "bare_sapien": round(kept / bare, 2)},
        "ratio": round(bare / ours, 3),
        "render_sim_seconds": {"total": round(ours, 2), **split},
        "hssd_like": hssd_like,
    }
