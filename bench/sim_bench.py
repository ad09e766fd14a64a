"""render-sim against a bare SAPIEN loop doing the same renders.

Both sides build and settle the same scenes. The baseline then drives SAPIEN's camera
directly: the same poses, the same pictures (colour, position, segmentation, normals), the
second render without the object where render-sim keeps a view. render-sim adds label
mapping, masks, RLE, encoding, schema checks and shard writing on top."""

from __future__ import annotations

import json
import tempfile
import time
from pathlib import Path

import numpy as np
import sapien

from spfactory.core.engine import run_recipe
from spfactory.core.recipe import validate_recipe
from spfactory.sim.stages import scene_for
from spfactory.sim.viewpoints import camera_inside_free_space, polar_viewpoints
from spfactory.sim.world import SimWorld, object_label, sapien_from_opencv_pose

PICTURES = ("Color", "Position", "Segmentation", "Normal")


def bench_recipe(output: Path, scenes: int) -> dict:
    return {
        "name": "bench-sim",
        "output": str(output),
        "categories": [
            "cushion",
            "potted plant",
            "book",
            "vase",
            "alarm clock",
            "laptop",
            "table lamp",
            "toaster",
            "trash can",
        ],
        "executor": {"kind": "local", "workers": 1},
        "source": {"kind": "sim_rooms", "scenes": scenes, "val_scenes": 0, "objects_per_scene": 4},
        "stages": [{"stage": "render_polar", "width": 320, "height": 240}],
    }


def bare_sapien_loop(recipe) -> int:
    """The same renders as render_polar, straight through SAPIEN, reading back only what is
    needed (the segmentation for the coverage check); returns the views kept."""
    params = recipe.stages[0]
    kept = 0
    for index in range(recipe.source.scenes):
        spec = scene_for(recipe, f"room-{index:04d}")
        world = SimWorld(spec, params.width, params.height, params.fov_deg)
        states = world.settle(params.settle_seconds)
        scene, camera = world._scene, world._camera  # bare SAPIEN from here on
        for obj in spec.objects:
            if not states[obj.id].resting:
                continue
            pose = states[obj.id].pose
            centroid = pose[:3, 3] + [0.0, 0.0, obj.size[2] / 2]
            for _, _, view in polar_viewpoints(centroid, params.radii, params.theta_step_deg, params.camera_height):
                if not camera_inside_free_space(view[:3, 3], spec):
                    continue
                camera.entity.set_pose(sapien.Pose(sapien_from_opencv_pose(view).astype(np.float32)))
                scene.update_render()
                camera.take_picture()
                segmentation = camera.get_picture("Segmentation")
                if (world._label_lut[segmentation[..., 1]] == object_label(obj.id)).mean() < params.min_coverage:
                    continue
                camera.get_picture("Color")  # the image with the object, from the same picture
                body = world._objects[obj.id].render
                body.disable()
                scene.update_render()
                camera.take_picture()
                for name in PICTURES:
                    camera.get_picture(name)
                body.enable()
                kept += 1
        world.close()
    return kept


def run(scenes: int = 3) -> dict:
    with tempfile.TemporaryDirectory() as tmp:
        # compile the shaders first (seconds, once per process), so neither side pays for it
        run_recipe(validate_recipe(bench_recipe(Path(tmp) / "warm-up", 1)), progress=False)
        recipe = validate_recipe(bench_recipe(Path(tmp) / "out", scenes))
        start = time.perf_counter()
        stats = run_recipe(recipe, progress=False)
        ours = time.perf_counter() - start
        start = time.perf_counter()
        kept = bare_sapien_loop(recipe)
        bare = time.perf_counter() - start
        stages = json.loads((Path(tmp) / "out" / "stats.json").read_text())["stages"]
    assert kept == stats["samples"], f"the baseline kept {kept} views, render-sim {stats['samples']}"
    return {
        "scenes": scenes,
        "samples": stats["samples"],
        "samples_per_s": {"render_sim": round(kept / ours, 2), "bare_sapien": round(kept / bare, 2)},
        "ratio": round(bare / ours, 3),
        "render_sim_seconds_by_stage": {k: round(v["seconds"], 2) for k, v in stages.items()},
    }
