"""SP predictors for the embodied policy: per head-camera frame, an (H, W) bool placement mask.

- oracle: the simulator's true placement mask of the held object's category;
- any method of the eval issue (`spfactory.eval.methods`: clip_unet with a checkpoint from
  `spfactory train`, prior_detector, surfaces, full, centre, empty, ...), given the frame as a
  render-sim sample: its image, category, depth, camera, the upward-surface mask (the renderer's
  normals, as surface.png) and the receptacle instances (receptacles.png: the simulator's labels,
  which prior_detector's oracle detector reads).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from spfactory.core.recipe import RecipeError
from spfactory.embodied.env import Observation, StretchEnv
from spfactory.embodied.policy import Predictor
from spfactory.sim.scene import LABEL_FLOOR, OBJECT_LABEL_OFFSET, SceneSpec
from spfactory.sim.views.labels import upward

ORACLE = "oracle"


def oracle(obs: Observation, env: StretchEnv) -> np.ndarray:
    return env.oracle_mask(obs)


class MethodPredictor:
    """An eval method run on one frame at a time."""

    def __init__(self, method) -> None:
        self.method = method

    def __call__(self, obs: Observation, env: StretchEnv) -> np.ndarray:
        sample = {
            "key": f"step-{env.steps}",
            "image": obs.rgb,
            "category": env.category,
            "depth": obs.depth_m,
            "camera": {"K": obs.K, "world_from_camera": obs.camera_pose},
            "surface": upward(obs.normals_world),
            **receptacle_instances(obs.label, env.spec),
        }
        return np.asarray(self.method.predict([sample])[0], bool)


def receptacle_instances(label: np.ndarray, spec: SceneSpec) -> dict:
    """A frame's receptacle instances as render-sim writes them: `receptacle_ids` (receptacles.png:
    receptacle id, the floor as one more id, 0 elsewhere) and `receptacles` (id, category) of those in view."""
    from spfactory.eval.priors import FLOOR  # lazily: spfactory.eval loads torch

    floor_id = max((r.id for r in spec.receptacles), default=0) + 1
    ids = np.where((label > 0) & (label < OBJECT_LABEL_OFFSET), label, 0)
    ids[label == LABEL_FLOOR] = floor_id
    seen = set(np.unique(ids).tolist())
    receptacles = [{"id": r.id, "category": r.category} for r in spec.receptacles if r.id in seen]
    if floor_id in seen:
        receptacles.append({"id": floor_id, "category": FLOOR})
    return {"receptacle_ids": ids, "receptacles": receptacles}


def check_predictor(config: dict[str, Any]) -> None:
    """Raise RecipeError unless `config` names the oracle or an eval method with valid params."""
    from spfactory.eval.methods import METHODS

    name = config.get("method")
    if name == ORACLE:
        if len(config) > 1:
            raise RecipeError(f"predictor: the oracle takes no parameters, got {sorted(set(config) - {'method'})}")
        return
    if name not in METHODS:
        raise RecipeError(f"predictor.method: {name!r} is no predictor; choose {ORACLE} or one of {', '.join(METHODS)}")
    params = {k: v for k, v in config.items() if k != "method"}
    try:
        METHODS[name][0](**params)
    except ValueError as err:
        raise RecipeError(f"predictor ({name}): {err}") from None


def make_predictor(config: dict[str, Any]) -> Predictor:
    if config["method"] == ORACLE:
        return oracle
    from spfactory.eval.methods import METHODS

    params_class, method_class = METHODS[config["method"]]
    return MethodPredictor(method_class(params_class(**{k: v for k, v in config.items() if k != "method"})))
