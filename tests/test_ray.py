import json
import os

import pytest
import ray

from spfactory.core.run import run_recipe
from tests.conftest import ROOT, SYNTHETIC_RECIPE, install_fault_stages, synthetic_recipe


@pytest.fixture(scope="module")
def local_ray(tmp_path_factory):
    # Ray's workers take the path the cluster started with: one where tests/fault_stages.py is found
    site = install_fault_stages(tmp_path_factory.mktemp("site"))
    with pytest.MonkeyPatch.context() as patch:
        patch.setenv("PYTHONPATH", os.pathsep.join([str(site), str(ROOT)]))
        ray.init(num_cpus=3, include_dashboard=False, log_to_driver=False, configure_logging=False)
    yield ray
    ray.shutdown()


@pytest.mark.slow
def test_ray_executor_writes_the_same_shards_as_the_local_one(local_ray, synthetic_run, tmp_path):
    output = tmp_path / "ray"
    stats = run_recipe(synthetic_recipe(output, executor={"kind": "ray", "workers": 2}), progress=False)
    ours = json.loads((output / "manifest.json").read_text())
    local = json.loads((synthetic_run / "manifest.json").read_text())
    assert ours["shards"] == local["shards"]  # same keys, same bytes: checksums included
    assert (output / "rejects.jsonl").read_text() == (synthetic_run / "rejects.jsonl").read_text()
    assert stats["tasks"] == {"planned": 4, "finished": 4, "ran": 4, "failed": 0}


@pytest.mark.slow
def test_model_stages_run_in_actor_pools_and_write_what_the_local_executor_writes(local_ray, synthetic_run, tmp_path):
    from spfactory.core.recipe import validate_recipe
    from spfactory.export import export_coco
    from tests.photos.tiny_models import build_owlv2, build_sam, random_model_stages

    coco = export_coco(synthetic_run, tmp_path / "coco")
    owl, sam = build_owlv2(tmp_path / "owlv2"), build_sam(tmp_path / "sam")

    def recipe(output, executor):
        return validate_recipe(
            {
                "name": "ray-models",
                "output": str(output),
                "categories": ["vase", "book", "laptop"],
                "executor": executor,
                "source": {
                    "kind": "coco",
                    "annotations": str(coco),
                    "items_per_task": 4,
                    "limit": 12,
                    "val_fraction": 0,
                },
                "stages": [
                    {"stage": "load"},
                    *random_model_stages(owl, sam),
                    {"stage": "inpaint", "backend": "opencv"},
                ],
            }
        )

    local = run_recipe(recipe(tmp_path / "local", {"kind": "local", "workers": 1}), progress=False)
    pooled = run_recipe(recipe(tmp_path / "ray", {"kind": "ray", "workers": 1, "model_actors": 1}), progress=False)
    assert pooled["samples"] == local["samples"] > 0
    shards = [json.loads((tmp_path / run / "manifest.json").read_text())["shards"] for run in ("local", "ray")]
    assert shards[0] == shards[1]


@pytest.mark.slow
def test_a_runner_that_dies_is_restarted_and_its_task_tried_again_then_failed(
    local_ray, fault_stages, synthetic_run, tmp_path
):
    from tests.test_engine import crashing_recipe, sample_digest

    output = tmp_path / "crashing"
    stats = run_recipe(crashing_recipe(output, tmp_path, "ray"), progress=False)
    assert stats["tasks"] == {"planned": 4, "finished": 3, "ran": 4, "failed": 1} and (tmp_path / "once").exists()
    rejects = [json.loads(line) for line in (output / "rejects.jsonl").read_text().splitlines()]
    assert [(r["task"], r["stage"], r["reason"]) for r in rejects if r["stage"] == "worker"] == [
        ("train-000001", "worker", "its Ray worker process died in every try Ray made (at most 2)")
    ]
    lost = {f"synthetic{i:08d}" for i in range(15, 30)}
    assert sample_digest(output) == {k: v for k, v in sample_digest(synthetic_run).items() if k not in lost}


def test_a_layout_the_cluster_cannot_hold_is_refused(local_ray, synthetic_run, tmp_path):
    from spfactory.core.executors import RayLayoutError
    from spfactory.core.recipe import validate_recipe

    raw = {**json.loads(json.dumps(SYNTHETIC_RECIPE)), "output": str(tmp_path / "big")}
    raw["executor"] = {"kind": "ray", "workers": 8}
    with pytest.raises(RayLayoutError, match=r"needs 4 CPU \(the cluster has 3\)"):
        run_recipe(validate_recipe(raw), progress=False)


@pytest.mark.slow
def test_render_sim_on_ray_writes_what_the_local_executor_writes(local_ray, sim_run, tmp_path):
    import numpy as np

    from spfactory.core.recipe import validate_recipe
    from spfactory.data import SPDataset
    from tests.conftest import sim_recipe

    output = tmp_path / "ray-sim"
    recipe = {**sim_recipe(output), "executor": {"kind": "ray", "workers": 2}}
    run_recipe(validate_recipe(recipe), progress=False)

    def targets(run):
        return {s["key"]: np.packbits(s["target"]).tobytes() for s in SPDataset(run, split=None)}

    assert targets(output) == targets(sim_run)
    assert (output / "rejects.jsonl").read_text() == (sim_run / "rejects.jsonl").read_text()
