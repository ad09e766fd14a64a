"""Embodied recipes (`spfactory eval-embodied RECIPE`): the scenes, the SP predictor, the robot's
camera and the episodes' limits, validated before any simulation starts."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from pydantic import Field

from spfactory.core import registry
from spfactory.core.recipe import Params, RecipeError, read_recipe_yaml, validate_model
from spfactory.core.registry import UnknownComponent
from spfactory.embodied.predictors import predictor_names, predictor_union
from spfactory.sim.catalog import OBJECT_CATEGORIES
from spfactory.sim.scenes.sources import SceneSource


class ScenesConfig(Params):
    count: int = Field(
        4, ge=1, description="procedural scenes (sim_rooms) the episodes cycle through (not with source)"
    )
    rooms: int = Field(1, ge=1, le=4, description="rooms per scene: 1 = a single room, 2-4 = a small home")
    objects_per_scene: int = Field(4, ge=1, le=30, description="objects placed in each scene")
    prefix: str = Field("embodied", pattern=r"^[A-Za-z0-9_]+$", description="scene ids are <prefix>-0000, ...")
    source: dict[str, Any] | None = Field(
        None,
        description="instead of procedural scenes: a render-sim scene source, e.g. {kind: mesh_scenes, folder: "
        "scenes/} or {kind: habitat_scenes, root: data/hssd-hab}; the episodes cycle through all its scenes",
    )


class EnvConfig(Params):
    """The robot's head camera and continuous steps (an embodied recipe's `env:`)."""

    width: int = Field(640, ge=32, le=2048, description="head camera width, pixels")
    height: int = Field(480, ge=32, le=2048, description="head camera height, pixels")
    # vertical; the D435i colour camera's short side
    fov_deg: float = Field(42.0, gt=5, lt=170, description="head camera vertical field of view, degrees")
    arm_step: float = Field(0.1, ge=0.02, le=0.1, description="lift / extension per continuous step, m")
    joint_step: float = Field(0.1, ge=0.02, le=0.1, description="wrist / head joint per continuous step, rad")


class PolicyConfig(Params):
    """The episode's limits (an embodied recipe's `policy:`)."""

    explore_steps: int = Field(250, ge=0, description="frontier-exploration steps before navigating")
    max_steps: int = Field(600, ge=1, description="step limit per episode (all phases)")
    max_seconds: float = Field(300.0, gt=0, description="wall-clock limit per episode, s")
    sp_min_share: float = Field(
        0.0,
        ge=0,
        le=1,
        description="a cell of the SP map counts when at least this share of the points seen in it were "
        "predicted SP (0: any predicted point, the paper's map); 0.8 (the demo recipe's) keeps a receptacle "
        "that a learned model paints in some views and not in others from winning the navigation",
    )


class EmbodiedRecipe(Params):
    """An embodied evaluation recipe (`spfactory eval-embodied`)."""

    name: str = Field(description="recipe name, in the report")
    description: str = ""
    output: str = Field(description="report folder: report.md, report.json, episode GIFs")
    seed: int = Field(0, description="draws the scenes, held objects and start poses")
    categories: list[str] = Field(min_length=1, description="object categories the robot may hold")
    predictor: predictor_union() = Field(
        {"method": "oracle"},
        validate_default=True,
        description="SP predictor: {method: oracle} (the simulator's true mask) or an eval method with its "
        "params, e.g. {method: clip_unet, checkpoint: out/train-sim-demo/model} or {method: surfaces}",
    )
    episodes: int = Field(10, ge=1, description="how many episodes")
    workers: int = Field(2, ge=1, le=64, description="parallel processes")
    videos: int = Field(
        2, ge=0, description="videos (MP4 and GIF) of the head camera beside the SP map for the first episodes"
    )
    scenes: ScenesConfig = ScenesConfig()
    env: EnvConfig = EnvConfig()
    policy: PolicyConfig = PolicyConfig()


def load_embodied_recipe(path: str | Path, overrides: list[str] | tuple[str, ...] = ()) -> EmbodiedRecipe:
    recipe = validate_model(EmbodiedRecipe, read_recipe_yaml(path, overrides), str(path), tags=predictor_names())
    unknown = sorted(set(recipe.categories) - set(OBJECT_CATEGORIES))
    if unknown:
        raise RecipeError(f"{path}: categories: no such object category {', '.join(unknown)}")
    if recipe.scenes.source is not None:
        scene_ids(recipe)  # a bad source (no folder, no scene file) fails here, before any episode
    return recipe


def scene_source(recipe: EmbodiedRecipe) -> SceneSource:
    """The recipe's `scenes.source`, built as render-sim builds its source (one per process)."""
    config = dict(recipe.scenes.source)
    key = json.dumps(config, sort_keys=True)
    if key not in _sources:
        kind = config.pop("kind", None)
        try:
            source_class = registry.lookup("source", kind)
        except UnknownComponent as err:
            raise RecipeError(f"scenes.source.kind: {err}") from None
        if not issubclass(source_class, SceneSource):
            raise RecipeError(f"scenes.source.kind: {kind!r} is not a simulator scene source")
        params = validate_model(source_class.Params, config, "scenes.source")
        _sources[key] = source_class(params, recipe)
    return _sources[key]


_sources: dict[str, SceneSource] = {}  # per process: a source reads its folder once


def scene_ids(recipe: EmbodiedRecipe) -> list[str]:
    source = scene_source(recipe)
    ids = [scene_id for scene_id, _ in source.scene_ids()]
    if not ids:
        raise RecipeError("scenes.source: the source lists no scene")
    return ids
