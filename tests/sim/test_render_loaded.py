"""render-sim on user scenes (the plain GLB/OBJ + JSON format): bad scenes become rejects with
their reasons, the good one renders with its labels, and the run goes on."""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from spfactory.core.recipe import validate_recipe
from spfactory.core.run import run_recipe
from spfactory.data import SPDataset
from tests.sim.scene_files import truncate_file, write_plain_scene


def write_corridor(folder) -> None:
    """A 4 m x 0.3 m corridor: a floor, but too narrow for the robot (radius 0.18 m)."""
    folder.mkdir(parents=True)
    floor = trimesh.creation.box((4.0, 0.3, 0.05), trimesh.transformations.translation_matrix((2.0, 0.15, -0.025)))
    walls = [
        trimesh.creation.box((4.2, 0.1, 2.5), trimesh.transformations.translation_matrix((2.0, y, 1.25)))
        for y in (-0.05, 0.35)
    ]
    floor.export(folder / "floor.glb")
    trimesh.util.concatenate(walls).export(folder / "walls.glb")
    scene = {
        "scene_id": "corridor",
        "up": "z",
        "structure": [{"mesh": "floor.glb", "label": "floor"}, {"mesh": "walls.glb", "label": "wall"}],
        "instances": [],
    }
    (folder / "corridor.json").write_text(json.dumps(scene))


@pytest.fixture(scope="module")
def loaded_run(tmp_path_factory):
    scenes = tmp_path_factory.mktemp("scenes")
    write_corridor(scenes / "corridor")
    write_plain_scene(scenes / "good", scene_id="good")
    write_plain_scene(scenes / "no_texture", scene_id="no_texture", texture=False)
    truncate_file(write_plain_scene(scenes / "broken", scene_id="broken").parent / "meshes" / "shell.glb")
    output = tmp_path_factory.mktemp("loaded") / "run"
    recipe = {
        "name": "loaded-test",
        "output": str(output),
        "categories": ["vase", "book", "trash can"],
        "source": {"kind": "mesh_scenes", "folder": str(scenes), "pattern": "*/*.json"},
        "stages": [
            {
                "stage": "render_views",
                "width": 160,
                "height": 120,
                "fov_deg": 70,
                "polar": {"radii": [0.75, 1.25], "theta_step_deg": 45, "min_coverage": 0.01},
                "frontier": {"runs": 1, "frames": 4},
            }
        ],
    }
    stats = run_recipe(validate_recipe(recipe), progress=False)
    rejects = [json.loads(line) for line in (output / "rejects.jsonl").read_text().splitlines()]
    return output, stats, rejects


def test_broken_scenes_are_rejected_with_their_reason_and_the_run_goes_on(loaded_run):
    output, stats, rejects = loaded_run
    assert stats["tasks"]["finished"] == 4 and stats["samples"] > 0
    by_key = {r["key"]: r["reason"] for r in rejects}
    assert "scene not loaded" in by_key["broken"] and "shell.glb" in by_key["broken"]
    assert "scene not loaded" in by_key["no_texture"] and "texture" in by_key["no_texture"]
    assert "no frontier views" in by_key["corridor-frontier"] and "fits nowhere" in by_key["corridor-frontier"]
    # the vase standing on the floor: no valid receptacle, reported and not rendered as a target
    floor_vase = [k for k, reason in by_key.items() if k.startswith("good-o") and "receptacle" in reason]
    assert len(floor_vase) == 1


def test_the_good_scene_renders_its_objects_on_their_receptacles(loaded_run):
    output, _, _ = loaded_run
    samples = list(SPDataset(output, split=None))
    assert {s["meta"]["source"]["uri"] for s in samples} == {"good"}
    polar = [s for s in samples if s["meta"]["source"]["viewpoint"]["sampler"] == "polar"]
    assert {s["category"] for s in polar} >= {"vase", "book", "trash can"}
    for sample in polar:
        target = sample["target"]
        receptacle = next(r for r in sample["receptacles"] if r["id"] == sample["objects"][0]["receptacle_id"])
        expected = {"vase": "table", "book": "shelf", "trash can": "floor"}[sample["category"]]
        assert receptacle["category"] == expected and target.any()
        assert not (sample["geometry"] & ~sample["placement"]).any()
    frontier = [s for s in samples if s["meta"]["source"]["viewpoint"]["sampler"] == "frontier"]
    assert frontier and all(s["meta"]["source"]["viewpoint"]["run_coverage"] >= 0.9 for s in frontier)
    assert any(np.any(s["placement"]) for s in frontier)
