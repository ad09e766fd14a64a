import json

import pytest
import ray

from spfactory.core.engine import run_recipe
from tests.conftest import synthetic_recipe


@pytest.fixture(scope="module")
def local_ray():
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False, configure_logging=False)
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
    assert stats["tasks"] == {"planned": 4, "finished": 4, "ran": 4}
