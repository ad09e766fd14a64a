"""Shared fixtures: small recipes and one synthetic run per session."""

from __future__ import annotations

import os

# Tests never reach a model hub: fail at once instead of retrying a network that is not there.
os.environ.setdefault("HF_HUB_OFFLINE", "1")

import copy
import sys
from pathlib import Path

import pytest

from spfactory.core import registry
from spfactory.core.recipe import recipe_model, validate_recipe
from spfactory.core.run import run_recipe

ROOT = Path(__file__).resolve().parents[1]

SYNTHETIC_RECIPE = {
    "name": "synthetic-test",
    "seed": 7,
    "output": "unused",
    "categories": ["vase", "book", "laptop"],
    "shards": {"max_samples": 10},
    "source": {"kind": "synthetic", "samples": 60, "samples_per_task": 15, "val_fraction": 0.25},
    "stages": [
        {"stage": "draw_tabletop", "size": 64},
        {"stage": "object_area", "min_fraction": 0.01, "max_fraction": 0.08},
    ],
}


def synthetic_recipe(output: Path, **changes):
    raw = copy.deepcopy(SYNTHETIC_RECIPE)
    raw["output"] = str(output)
    raw.update(changes)
    return validate_recipe(raw)


@pytest.fixture(scope="session")
def synthetic_run(tmp_path_factory) -> Path:
    """The output folder of one finished synthetic run (60 pictures, 4 tasks, some rejects)."""
    output = tmp_path_factory.mktemp("synthetic") / "run"
    run_recipe(synthetic_recipe(output), progress=False)
    return output


def sim_recipe(output: Path) -> dict:
    """A small render-sim recipe: 2 rooms (1 val), 4 objects each, 160x120, a coarse polar grid,
    and one short frontier-exploration run per room (6 frames, one category per frame)."""
    return {
        "name": "sim-test",
        "seed": 11,
        "output": str(output),
        "categories": ["cushion", "vase", "laptop", "toaster", "trash can", "table lamp"],
        "shards": {"max_samples": 40},
        "source": {"kind": "sim_rooms", "scenes": 2, "val_scenes": 1, "objects_per_scene": 4},
        "stages": [
            {
                "stage": "render_views",
                "width": 160,
                "height": 120,
                "polar": {"radii": [0.5, 1.0], "theta_step_deg": 30},
                "frontier": {"runs": 1, "frames": 6, "categories_per_frame": 1},
            }
        ],
    }


@pytest.fixture(scope="session")
def sim_run(tmp_path_factory) -> Path:
    """The output folder of one finished small render-sim run."""
    output = tmp_path_factory.mktemp("sim") / "run"
    run_recipe(validate_recipe(sim_recipe(output)), progress=False)
    return output


def install_fault_stages(site: Path) -> Path:
    """A distribution in `site` whose `spfactory.components` entry point names tests/fault_stages.py,
    so its stages load as another package's do: in pool workers, Ray workers and subprocesses too."""
    info = site / "spfactory_fault_stages-0.dist-info"
    info.mkdir(parents=True, exist_ok=True)
    (info / "METADATA").write_text("Metadata-Version: 2.1\nName: spfactory-fault-stages\nVersion: 0\n")
    (info / "entry_points.txt").write_text("[spfactory.components]\nfaults = tests.fault_stages\n")
    return site


@pytest.fixture
def fault_stages(tmp_path, monkeypatch):
    """The stages of tests/fault_stages.py, registered here and found by workers and subprocesses."""
    site = install_fault_stages(tmp_path / "site")
    monkeypatch.syspath_prepend(str(site))
    monkeypatch.setenv("PYTHONPATH", os.pathsep.join([str(site), str(ROOT)]))
    monkeypatch.setattr(registry, "_loaded", False)
    recipe_model.cache_clear()
    yield
    for name in ("crash_for_test", "gate_for_test"):
        registry._registry["stage"].pop(name, None)
    sys.modules.pop("tests.fault_stages", None)  # so that the next use registers them again
    recipe_model.cache_clear()
