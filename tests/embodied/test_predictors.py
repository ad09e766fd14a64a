"""SP predictors of the embodied policy: the oracle and the eval issue's methods on head-camera frames."""

from __future__ import annotations

import base64

import cv2
import numpy as np
import pytest
from pydantic import TypeAdapter, ValidationError

from spfactory.core import registry
from spfactory.core.recipe import Params, RecipeError, validate_model
from spfactory.embodied.env import StretchEnv
from spfactory.embodied.policy import NAVIGATION, PlacePolicy
from spfactory.embodied.predictors import make_predictor as make_from_params
from spfactory.embodied.predictors import predictor_names, predictor_union
from spfactory.embodied.recipe import EmbodiedRecipe, EnvConfig, PolicyConfig
from spfactory.embodied.run import evaluate_embodied
from spfactory.sim.rooms.generate import generate_scene
from spfactory.sim.views.labels import upward
from tests.eval.test_vlm import Chat, server  # noqa: F401 (the loopback OpenAI-compatible server fixture)


def make_predictor(entry: dict):
    """The predictor of a recipe's `predictor:` entry, validated as a recipe validates it."""
    recipe = EmbodiedRecipe(name="p", output="o", categories=["vase"], predictor=entry)
    return make_from_params(recipe.predictor)


@pytest.fixture(scope="module")
def env() -> StretchEnv:
    spec = generate_scene("room-0001", 0, num_objects=4)
    env = StretchEnv(spec, spec.objects[0].id, EnvConfig(width=96, height=72))
    x, y = env.grid.random_navigable_point(np.random.default_rng(1))
    env.reset(x, y, 0.0)
    return env


def test_eval_methods_predict_on_frames(env):
    obs = env.observe()
    assert make_predictor({"method": "full"})(obs, env).all()
    assert not make_predictor({"method": "empty"})(obs, env).any()
    surfaces = make_predictor({"method": "surfaces"})(obs, env)  # upward pixels from depth and the camera
    truth = upward(obs.normals_world)
    assert surfaces.any() and (surfaces == truth).mean() > 0.9
    oracle = make_predictor({"method": "oracle"})(obs, env)
    assert np.array_equal(oracle, env.oracle_mask(obs)) and not (oracle & ~truth).any()


def test_a_clip_unet_checkpoint_drives_an_episode(env, tmp_path):
    from spfactory.model import CLIPUNet, ModelConfig, save_pretrained
    from tests.model.test_model import TINY

    folder = save_pretrained(CLIPUNet(ModelConfig(**TINY, input_size=[24, 32])), tmp_path / "model")
    predictor = make_predictor({"method": "clip_unet", "checkpoint": str(folder), "device": "cpu"})
    assert predictor(env.observe(), env).shape == (72, 96)
    result = PlacePolicy(env, predictor, PolicyConfig(explore_steps=3, max_steps=4)).run()
    assert not result.success and result.failure == NAVIGATION and result.steps <= 4


def check(predictor: dict) -> EmbodiedRecipe:
    raw = {"name": "p", "output": "o", "categories": ["vase"], "predictor": predictor}
    return validate_model(EmbodiedRecipe, raw, "r.yaml", tags=predictor_names())


def test_bad_predictors_are_recipe_errors_naming_the_valid_ones():
    assert check({"method": "oracle"}).predictor.method == "oracle"
    with pytest.raises(RecipeError, match="predictor: .*'crystal_ball'.* expected tags: 'oracle', 'centre'"):
        check({"method": "crystal_ball"})
    with pytest.raises(RecipeError, match="predictor.checkpoint: missing required key"):
        check({"method": "clip_unet"})
    with pytest.raises(RecipeError, match="predictor.fraction: unknown key"):
        check({"method": "oracle", "fraction": 0.1})  # the oracle takes no parameters


def test_a_registered_predictor_is_a_recipe_choice(monkeypatch):
    """Adding a predictor is one registered class: recipes may name it, with its Params checked."""

    class LookUpParams(Params):
        metres: float = 1.0

    class LookUp:
        name, Params = "look_up", LookUpParams

        def __init__(self, params):
            self.params = params

        def __call__(self, obs, env):
            return obs.camera_pose[2, 3] > self.params.metres

    monkeypatch.setattr(registry, "_registry", {kind: dict(known) for kind, known in registry._registry.items()})
    registry.register("predictor")(LookUp)
    entries = TypeAdapter(predictor_union())  # what EmbodiedRecipe.predictor is, with LookUp registered
    entry = entries.validate_python({"method": "look_up", "metres": 0.5})
    assert isinstance(make_from_params(entry), LookUp) and entry.metres == 0.5
    with pytest.raises(ValidationError, match="metres"):
        entries.validate_python({"method": "look_up", "metres": "high"})


def test_prior_detector_with_the_oracle_detector_marks_table_6_receptacle_tops():
    """Table 6 puts a vase on a coffee table, mantle, shelf, table or window sill, not on a couch or
    an end table: in room-0004 (1 couch, 2 coffee table, 3 end table, 4 shelf, 5 window sill) a frame
    showing the couch, the coffee table and the shelf gets exactly the upward pixels of 2 and 4."""
    spec = generate_scene("room-0004", 0, num_objects=4)
    assert [(r.id, r.category) for r in spec.receptacles][:4] == [
        (1, "couch"),
        (2, "coffee table"),
        (3, "end table"),
        (4, "shelf"),
    ]
    vase = StretchEnv(spec, spec.objects[0].id, EnvConfig(width=160, height=120))
    vase.category = "vase"  # what the held object is called is all the prior reads
    x, y = vase.grid.random_navigable_point(np.random.default_rng(1))
    obs = vase.reset(x, y, np.pi / 2)
    up = upward(obs.normals_world)
    assert {1, 2, 4} <= set(np.unique(obs.label[up]).tolist())  # couch tops are in view, and the floor
    mask = make_predictor({"method": "prior_detector"})(obs, vase)
    expected = up & np.isin(obs.label, [2, 4])
    assert expected.sum() > 100 and np.array_equal(mask, expected)
    vase.world.close()


def test_a_vlm_predictor_asks_once_per_frame_and_its_boxes_drive_the_policy(env, server, monkeypatch):  # noqa: F811
    assert env.category == "vase"  # the loopback VLM answers [0.0, 0.5, 0.5, 1.0] for a vase: bottom left
    predictor = make_predictor({"method": "vlm", "prompt": "gpt4v", "base_url": server, "model": "stub-vlm"})
    obs = env.observe()
    mask = predictor(obs, env)
    assert mask[36:, :48].all() and not mask[:36].any() and not mask[:, 48:].any()
    sent = Chat.requests[-1]["body"]
    assert sent["model"] == "stub-vlm" and "type vase" in sent["messages"][0]["content"][0]["text"]
    url = sent["messages"][0]["content"][1]["image_url"]["url"]
    image = cv2.imdecode(np.frombuffer(base64.b64decode(url.split(",", 1)[1]), np.uint8), cv2.IMREAD_COLOR)
    assert image.shape == (72, 96, 3)  # the head camera's frame
    assert np.abs(image[..., ::-1].astype(int) - obs.rgb).mean() < 8  # (JPEG)
    requests, steps, frames = len(Chat.requests), env.steps, []  # (this module's env took steps before)
    observe = env.observe
    monkeypatch.setattr(env, "observe", lambda: frames.append(observe()) or frames[-1])
    result = PlacePolicy(env, predictor, PolicyConfig(explore_steps=3, max_steps=steps + 6)).run()
    assert result.failure is not None and result.steps <= steps + 6  # a short episode, classified
    assert len(Chat.requests) - requests == len(frames) > 3  # one request per head-camera frame


def test_a_predictor_that_cannot_be_built_stops_the_run_before_any_episode(tmp_path, monkeypatch):
    monkeypatch.delenv("OPENAI_BASE_URL", raising=False)
    recipe = EmbodiedRecipe(
        name="no-endpoint",
        output=str(tmp_path / "out"),
        categories=["vase"],
        predictor={"method": "vlm", "prompt": "llava"},
    )
    with pytest.raises(RecipeError, match="predictor \\(vlm\\): method vlm: set base_url and model"):
        evaluate_embodied(recipe)
    assert not (tmp_path / "out").exists()


def test_workers_from_a_script_read_from_stdin_are_refused_before_any_episode(tmp_path, monkeypatch):
    """A `multiprocessing.Pool` whose workers die at start (they rerun the main script from a file
    stdin does not have) starts new ones for ever: the run would hang."""
    import sys

    from spfactory.core.executors import SpawnError

    monkeypatch.setattr(sys.modules["__main__"], "__spec__", None)
    monkeypatch.setattr(sys.modules["__main__"], "__file__", "<stdin>", raising=False)
    recipe = EmbodiedRecipe(name="stdin", output=str(tmp_path / "out"), categories=["vase"], episodes=2, workers=2)
    with pytest.raises(SpawnError, match="<stdin>'.* is no file .* use one process: workers: 1"):
        evaluate_embodied(recipe)
    assert not (tmp_path / "out" / "report.json").exists()
