import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from spfactory.core.recipe import RecipeError, apply_override, load_recipe
from spfactory.schemas import schema_texts
from tests.conftest import SYNTHETIC_RECIPE

ROOT = Path(__file__).resolve().parents[1]


def write(tmp_path, raw) -> Path:
    path = tmp_path / "recipe.yaml"
    path.write_text(yaml.safe_dump(raw))
    return path


def broken(**changes) -> dict:
    raw = json.loads(json.dumps(SYNTHETIC_RECIPE))
    for dotted, value in changes.items():
        node = raw
        *parents, last = dotted.split("__")
        for key in parents:
            node = node[int(key)] if key.isdigit() else node[key]
        if value is None:
            del node[int(last) if last.isdigit() else last]
        else:
            node[int(last) if last.isdigit() else last] = value
    return raw


def error_of(tmp_path, raw) -> str:
    with pytest.raises(RecipeError) as caught:
        load_recipe(write(tmp_path, raw))
    return str(caught.value)


def test_a_valid_recipe_loads_with_defaults(tmp_path):
    recipe = load_recipe(write(tmp_path, SYNTHETIC_RECIPE))
    assert recipe.executor.workers == 1
    assert recipe.stages[0].size == 64
    assert recipe.shards.max_megabytes == 1024


def test_wrong_type_names_file_key_path_and_expectation(tmp_path):
    message = error_of(tmp_path, broken(stages__0__size="big"))
    assert str(tmp_path / "recipe.yaml") in message
    assert "stages[0].size: input should be a valid integer" in message
    assert "'big'" in message


def test_missing_key_and_unknown_key(tmp_path):
    assert "(top level)" not in error_of(tmp_path, broken(name=None))
    assert "name: missing required key" in error_of(tmp_path, broken(name=None))
    assert "stages[1].max_fractoin: unknown key" in error_of(tmp_path, broken(stages__1__max_fractoin=0.1))


def test_unknown_stage_lists_the_valid_ones(tmp_path):
    message = error_of(tmp_path, broken(stages__0__stage="draw"))
    assert "stages[0].stage: unknown stage 'draw'; valid stages:" in message
    assert "draw_tabletop" in message and "object_area" in message


def test_unknown_source_lists_the_valid_ones(tmp_path):
    message = error_of(tmp_path, broken(source__kind="laion"))
    assert "source.kind: unknown source 'laion'; valid sources:" in message and "synthetic" in message


def test_range_checks(tmp_path):
    message = error_of(tmp_path, broken(stages__1__max_fraction=3))
    assert "stages[1].max_fraction: input should be less than or equal to 1, got 3" in message


def test_not_yaml_and_not_a_mapping(tmp_path):
    path = tmp_path / "bad.yaml"
    path.write_text("name: [unclosed\n")
    with pytest.raises(RecipeError, match="not valid YAML"):
        load_recipe(path)
    path.write_text("- a\n- b\n")
    with pytest.raises(RecipeError, match="a recipe is a YAML mapping"):
        load_recipe(path)
    with pytest.raises(RecipeError, match="no such recipe file"):
        load_recipe(tmp_path / "missing.yaml")


def test_set_overrides_by_path_stage_name_and_index(tmp_path):
    recipe = load_recipe(
        write(tmp_path, SYNTHETIC_RECIPE),
        ["seed=3", "stages.draw_tabletop.size=32", "stages.1.max_fraction=0.5", "executor.workers=2"],
    )
    assert (recipe.seed, recipe.stages[0].size, recipe.stages[1].max_fraction) == (3, 32, 0.5)
    assert recipe.executor.workers == 2
    raw = json.loads(json.dumps(SYNTHETIC_RECIPE))
    with pytest.raises(RecipeError, match="stages has no item named 'nope'; its items: draw_tabletop, object_area"):
        apply_override(raw, "stages.nope.size=3")
    with pytest.raises(RecipeError, match="expected KEY.PATH=VALUE"):
        apply_override(raw, "seed")
    with pytest.raises(RecipeError, match="index 5 is out of range: the list has 2 items"):
        apply_override(raw, "stages.5.size=3")


def test_set_addresses_eval_methods_by_name_and_says_when_a_name_is_ambiguous_or_missing():
    raw = {
        "methods": [
            {"method": "clip_unet", "checkpoint": "a"},
            {"method": "prior_detector", "priors": "table6"},
            {"method": "prior_detector", "priors": "table5"},
        ],
        "data": {"path": ["x", "y"]},
    }
    apply_override(raw, "methods.clip_unet.checkpoint=out/model")
    apply_override(raw, "methods.2.priors=table6")
    assert raw["methods"][0]["checkpoint"] == "out/model" and raw["methods"][2]["priors"] == "table6"
    with pytest.raises(RecipeError, match=r"2 items of methods are named 'prior_detector' \(indexes 1, 2\)"):
        apply_override(raw, "methods.prior_detector.priors=table5")
    with pytest.raises(
        RecipeError, match=r"methods has no item named 'centre'; its items: clip_unet, prior_detector, "
    ):
        apply_override(raw, "methods.centre.fraction=0.1")
    with pytest.raises(
        RecipeError, match=r"data.path is a list whose items have no names; address them by index \(0-1\)"
    ):
        apply_override(raw, "data.path.first=z")
    apply_override(raw, "data.path.1=z")
    assert raw["data"]["path"] == ["x", "z"]


def test_a_folder_instead_of_a_recipe(tmp_path):
    with pytest.raises(RecipeError, match="is a folder; give a recipe file"):
        load_recipe(tmp_path)


def test_own_validator_messages_are_plain(tmp_path):
    raw = {**SYNTHETIC_RECIPE}
    raw = json.loads(json.dumps(raw))
    raw["source"] = {"kind": "sim_rooms", "scenes": 2, "val_scenes": 2}
    message = error_of(tmp_path, raw)
    assert "source: val_scenes (2) must be smaller than scenes (2)" in message
    assert "value error" not in message.lower() and "got {" not in message


def test_cli_invalid_recipe_exits_2_with_one_message_and_no_traceback(tmp_path):
    path = write(tmp_path, broken(stages__0__size="big"))
    done = subprocess.run(
        [sys.executable, "-m", "spfactory", "validate", str(path)], capture_output=True, text=True, cwd=ROOT
    )
    assert done.returncode == 2
    assert "Traceback" not in done.stderr
    assert done.stderr.startswith("spfactory: ") and "stages[0].size" in done.stderr


def test_cli_validate_prints_the_resolved_recipe(tmp_path):
    done = subprocess.run(
        [sys.executable, "-m", "spfactory", "validate", str(write(tmp_path, SYNTHETIC_RECIPE)), "--set", "seed=5"],
        capture_output=True,
        text=True,
        cwd=ROOT,
    )
    assert done.returncode == 0, done.stderr
    assert json.loads(done.stdout)["seed"] == 5


def test_committed_schemas_are_up_to_date():
    for name, text in schema_texts().items():
        committed = (ROOT / "schemas" / name).read_text()
        assert committed == text, f"schemas/{name} is stale: run `spfactory schema` and commit the result"


# train-, eval-, embodied- and calibrate-*.yaml are recipes of other kinds, validated by their own tests
DATASET_RECIPES = [
    p
    for p in sorted((ROOT / "recipes").glob("*.yaml"))
    if not p.name.startswith(("train-", "eval-", "embodied-", "calibrate-"))
]


@pytest.mark.parametrize("recipe", DATASET_RECIPES, ids=lambda p: p.name)
def test_every_shipped_recipe_is_valid(recipe):
    load_recipe(recipe)


def test_a_stage_with_backends_names_them_when_the_backend_is_wrong():
    from spfactory.core import registry
    from spfactory.core.components import Stage

    class Detect(Stage):
        name, backend = "detect_for_test", "owlv2"

    registry.register("stage")(Detect)
    try:
        assert registry.lookup("stage", "detect_for_test", "owlv2") is Detect
        with pytest.raises(registry.UnknownComponent, match="has no backend 'yolo'; valid backends: owlv2"):
            registry.lookup("stage", "detect_for_test", "yolo")
        with pytest.raises(registry.UnknownComponent, match="needs a `backend`; valid backends: owlv2"):
            registry.lookup("stage", "detect_for_test")
    finally:
        del registry._registry["stage"]["detect_for_test:owlv2"]


@pytest.mark.parametrize(
    ("change", "expected"),
    [
        ({"stages": ["draw_tabletop"]}, "stages[0]: expected a mapping with a 'stage' key"),
        ({"source": "synthetic"}, "source: expected a mapping with a 'kind' key"),
        ({"stages": [{"stage": ["a", "b"]}]}, "stages[0]: expected a mapping with a 'stage' key"),
    ],
)
def test_shapes_that_are_not_mappings_get_a_message_not_a_traceback(tmp_path, change, expected):
    raw = {**json.loads(json.dumps(SYNTHETIC_RECIPE)), **change}
    assert expected in error_of(tmp_path, raw)


def test_a_set_value_that_is_not_yaml(tmp_path):
    with pytest.raises(RecipeError, match=r"--set name: the value '\[' is not valid YAML"):
        load_recipe(write(tmp_path, SYNTHETIC_RECIPE), ["name=["])


def test_the_entry_points_say_where_each_component_is():
    """Each entry is a component's name and the module that registers it (a lookup imports that
    module only), and each module is listed for every kind it registers (importing a kind's group
    finds all of them; a name no entry has imports the group)."""
    from importlib.metadata import entry_points

    from spfactory.core import registry

    listed = {(kind, e.name, e.value) for kind in registry.KINDS for e in entry_points(group=f"spfactory.{kind}")}
    for kind in registry.KINDS:
        registry.load_components(kind)
    registered = {
        (kind, cls.name, cls.__module__)
        for kind, known in registry._registry.items()
        for cls in known.values()
        if cls.__module__.startswith("spfactory.")
    }
    assert listed <= registered
    assert {(kind, module) for kind, _, module in listed} == {(kind, module) for kind, _, module in registered}


def test_validating_builds_the_models_of_the_components_the_recipe_names_only():
    from spfactory.core.recipe import named_components, recipe_model

    named = named_components(SYNTHETIC_RECIPE)
    assert named == ({"synthetic"}, {"draw_tabletop", "object_area"})
    models = sorted(recipe_model(*named).model_json_schema()["$defs"])
    assert models == [
        "DrawTabletopConfig",
        "ExecutorConfig",
        "ObjectAreaConfig",
        "ShardsConfig",
        "SyntheticSourceConfig",
    ]
    odd = {"source": "synthetic", "stages": [{"stage": ["a"]}, {"stage": "inpaint", "backend": "sd"}]}
    assert named_components(odd) == (set(), {"inpaint:sd"})


def test_a_variant_recipe_merges_over_its_base(tmp_path):
    (tmp_path / "variants").mkdir()
    base = {**SYNTHETIC_RECIPE, "executor": {"workers": 1, "task_attempts": 5}}
    (tmp_path / "base.yaml").write_text(yaml.safe_dump(base))
    variant = {"base": "../base.yaml", "name": "variant", "executor": {"workers": 2}, "categories": ["cup"]}
    (tmp_path / "variants" / "v.yaml").write_text(yaml.safe_dump(variant))  # base: relative to its own folder
    recipe = load_recipe(tmp_path / "variants" / "v.yaml", ["seed=7"])
    assert (recipe.name, recipe.seed, recipe.categories) == ("variant", 7, ["cup"])  # a list is replaced whole
    assert (recipe.executor.workers, recipe.executor.task_attempts) == (2, 5)  # a mapping is merged key by key
    assert recipe.stages[0].size == SYNTHETIC_RECIPE["stages"][0]["size"]  # what the variant leaves is the base's
    assert recipe.output == SYNTHETIC_RECIPE["output"]


def test_a_base_that_is_missing_or_loops_is_named(tmp_path):
    (tmp_path / "a.yaml").write_text(yaml.safe_dump({"base": "b.yaml", "name": "a"}))
    (tmp_path / "b.yaml").write_text(yaml.safe_dump({"base": "a.yaml", "name": "b"}))
    with pytest.raises(
        RecipeError, match=r"b\.yaml: base: the recipes name each other in a loop \(a\.yaml -> b\.yaml -> a\.yaml\)"
    ):
        load_recipe(tmp_path / "a.yaml")
    (tmp_path / "c.yaml").write_text(yaml.safe_dump({"base": "gone.yaml", "name": "c"}))
    with pytest.raises(RecipeError, match=r"c\.yaml: base: .*gone\.yaml is not a recipe file"):
        load_recipe(tmp_path / "c.yaml")
    (tmp_path / "d.yaml").write_text(yaml.safe_dump({"base": ["a.yaml"], "name": "d"}))
    with pytest.raises(RecipeError, match=r"d\.yaml: base: expected the path"):
        load_recipe(tmp_path / "d.yaml")
