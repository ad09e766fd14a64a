"""The command line as a whole: what starting it costs, and its one way of reporting user errors."""

import copy
import json
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from typer.testing import CliRunner

from spfactory.cli import app
from tests.conftest import SYNTHETIC_RECIPE

ROOT = Path(__file__).resolve().parent.parent
HEAVY = (
    "torch",
    "transformers",
    "diffusers",
    "sapien",
    "trimesh",
    "cv2",
    "datasets",
    "webdataset",
    "pycocotools",
    "scipy",
)
# Runs the CLI as `spfactory ARGS` does, then prints the heavy modules it imported as its last line.
PROBE = f"""
import json, sys
from spfactory.cli import app
try:
    app(sys.argv[1:], prog_name="spfactory")
except SystemExit as end:
    code = end.code or 0
heavy = sorted({{m.split(".")[0] for m in sys.modules}} & set({HEAVY!r}))
print(json.dumps({{"code": code, "heavy": heavy, "modules": sorted(sys.modules)}}))
"""


def probe(args: list[str]) -> dict:
    done = subprocess.run([sys.executable, "-c", PROBE, *args], cwd=ROOT, capture_output=True, text=True, timeout=120)
    result = json.loads(done.stdout.splitlines()[-1])
    assert result["code"] == 0, done.stderr
    return result


@pytest.mark.parametrize(
    "args",
    [
        ["--help"],
        *(
            ["validate", f"recipes/{name}.yaml"]
            for name in ("sim-demo", "train-sim-demo", "eval-sim-demo", "embodied-demo")
        ),
    ],
)
def test_help_and_validate_import_no_heavy_module(args):
    heavy = probe(args)["heavy"]
    assert heavy == [], f"spfactory {' '.join(args)} imported {heavy}"


def test_validating_a_dataset_recipe_imports_only_the_components_it_names():
    modules = probe(["validate", "recipes/sim-demo.yaml"])["modules"]
    assert "spfactory.sim.scenes.sources" in modules and "spfactory.sim.views.stage" in modules  # its source, stage
    unused = ("spfactory.photos", "spfactory.vision", "spfactory.eval", "spfactory.embodied", "PIL", "logging")
    assert not [m for m in modules if m.startswith(unused)]


def write_recipe(path: Path, **changes) -> str:
    path.write_text(yaml.safe_dump({**copy.deepcopy(SYNTHETIC_RECIPE), **changes}))
    return str(path)


def assert_user_error(done, message: str) -> None:
    assert done.exit_code == 2, done.output
    assert done.output.startswith("spfactory: ") and message in done.output and "Traceback" not in done.output


def test_a_user_error_is_one_line_with_exit_code_2(tmp_path):
    done = CliRunner().invoke(app, ["validate", str(tmp_path / "missing.yaml")])
    assert_user_error(done, "no such recipe file")


def test_render_sim_and_build_each_refuse_the_others_recipes(tmp_path):
    synthetic = write_recipe(tmp_path / "synthetic.yaml", output=str(tmp_path / "out"))
    done = CliRunner().invoke(app, ["render-sim", synthetic])
    assert_user_error(done, f"is a non-simulator recipe: run `spfactory build {synthetic}`")
    sim = str(ROOT / "recipes" / "sim-demo.yaml")
    done = CliRunner().invoke(app, ["build", sim])
    assert_user_error(done, f"is a simulator recipe: run `spfactory render-sim {sim}`")
    assert not (tmp_path / "out").exists()


def test_an_output_it_cannot_write_is_named(tmp_path):
    (tmp_path / "a-file").write_text("")
    recipe = write_recipe(tmp_path / "synthetic.yaml", output=str(tmp_path / "a-file" / "out"))
    done = CliRunner().invoke(app, ["build", recipe])
    assert_user_error(done, "cannot write the output: Not a directory: ")
    assert "(choose another `output`, or fix its permissions)" in done.output
