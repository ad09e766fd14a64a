"""The JSON Schemas in schemas/, generated from the classes that validate recipes and samples."""

from __future__ import annotations

import json
from pathlib import Path

from spfactory.core.recipe import recipe_schema
from spfactory.core.sample import SampleMeta

BASE_KEY = {
    "type": "string",
    "description": "a recipe this one varies (path relative to this file): its keys are merged over the base's, "
    "mappings key by key, values and lists replaced",
}


def sample_schema() -> dict:
    schema = SampleMeta.model_json_schema()
    schema["$schema"] = "https://json-schema.org/draft/2020-12/schema"
    return schema


def schema_texts() -> dict[str, str]:
    from spfactory.embodied.recipe import EmbodiedRecipe
    from spfactory.eval.calibrate import CalibrateRecipe
    from spfactory.eval.recipe import EvalRecipe
    from spfactory.train.recipe import TrainRecipe

    recipes = {
        "recipe.schema.json": recipe_schema(),
        "train-recipe.schema.json": TrainRecipe.model_json_schema(),
        "eval-recipe.schema.json": EvalRecipe.model_json_schema(),
        "embodied-recipe.schema.json": EmbodiedRecipe.model_json_schema(),
        "calibrate-recipe.schema.json": CalibrateRecipe.model_json_schema(),
    }
    for schema in recipes.values():  # read before validation (core/recipe.py), so no model has it
        schema["properties"]["base"] = BASE_KEY
    schemas = {**recipes, "sample.schema.json": sample_schema()}
    return {name: json.dumps(schema, indent=2, sort_keys=True) + "\n" for name, schema in schemas.items()}


def write_schemas(folder: Path) -> list[Path]:
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, text in schema_texts().items():
        (folder / name).write_text(text)
        written.append(folder / name)
    return written
