"""Episodes in scenes from a render-sim scene source (the plain mesh format of spfactory.sim.loader)."""

from __future__ import annotations

import json

import pytest

from spfactory.core.recipe import RecipeError
from spfactory.embodied.policy import NAVIGATION
from spfactory.embodied.recipe import EmbodiedRecipe, load_embodied_recipe
from spfactory.embodied.run import evaluate_embodied
from tests.sim.scene_files import truncate_file, write_plain_scene


def _recipe(tmp_path, source: dict) -> EmbodiedRecipe:
    return EmbodiedRecipe(
        name="embodied-scenes",
        output=str(tmp_path / "out"),
        categories=["vase", "book"],
        episodes=2,
        workers=1,
        videos=0,
        scenes={"source": source},
        env={"width": 160, "height": 120},
        policy={"explore_steps": 20, "max_steps": 300},
    )


def test_an_oracle_episode_in_a_loaded_scene_succeeds_and_a_broken_scene_is_classified(tmp_path):
    """Two plain-format scenes: the sim tests' room (a table, a shelf, a couch; a vase and a book on
    them) and the same room with its shell GLB cut in half."""
    write_plain_scene(tmp_path / "scenes" / "a", scene_id="room_a")
    write_plain_scene(tmp_path / "scenes" / "b", scene_id="room_b")
    truncate_file(tmp_path / "scenes" / "b" / "meshes" / "shell.glb")
    source = {"kind": "mesh_scenes", "folder": str(tmp_path / "scenes"), "pattern": "*/*.json"}
    summary = evaluate_embodied(_recipe(tmp_path, source))
    good, broken = json.loads((tmp_path / "out" / "report.json").read_text())["episodes"]
    assert good["scene"] == "room_a" and good["category"] in ("vase", "book")
    assert good["success"], good["reason"]
    assert not broken["success"] and broken["failure"] == NAVIGATION
    assert broken["reason"].startswith("scene not loaded: ") and "truncated" in broken["reason"]
    assert summary["success_rate"] == 0.5


def test_a_bad_scene_source_is_a_recipe_error(tmp_path):
    recipe = tmp_path / "r.yaml"
    recipe.write_text(
        "name: r\noutput: out\ncategories: [vase]\n"
        f"scenes: {{source: {{kind: mesh_scenes, folder: {tmp_path / 'nowhere'}}}}}\n"
    )
    with pytest.raises(RecipeError, match="source.folder: no folder"):
        load_embodied_recipe(recipe)
    with pytest.raises(RecipeError, match="unknown source 'crystal_scenes'"):
        load_embodied_recipe(recipe, ["scenes.source={kind: crystal_scenes}"])
    with pytest.raises(RecipeError, match="pattren"):
        load_embodied_recipe(recipe, [f"scenes.source={{kind: mesh_scenes, folder: {tmp_path}, pattren: x}}"])
