"""SP predictors for the embodied policy: per head-camera frame, an (H, W) bool placement mask.

A recipe's `predictor:` picks, by `method:`, either
- a registered predictor (`@register("predictor")`): `oracle`, the simulator's true placement
  mask of the held object's category; or
- any registered eval method (`spfactory.eval.methods`: clip_unet with a checkpoint from
  `spfactory train`, prior_detector, surfaces, full, centre, empty, ...), given the frame as a
  render-sim sample: its image, category, depth, camera, the upward-surface mask (the renderer's
  normals, as surface.png) and the receptacle instances (receptacles.png: the simulator's labels,
  which prior_detector's oracle detector reads).
"""

from __future__ import annotations

from typing import TYPE_CHECKING, ClassVar

import numpy as np

from spfactory.core import registry
from spfactory.core.recipe import Params, component_union
from spfactory.eval.priors import FLOOR

if TYPE_CHECKING:
    from spfactory.embodied.env import Observation, StretchEnv
    from spfactory.embodied.policy import Predictor
    from spfactory.eval.methods import Method
    from spfactory.sim.scene import SceneSpec

PREDICTOR_KINDS = ("predictor", "method")  # what a recipe's `predictor: {method: ...}` may name


def predictor_union():
    """A recipe's `predictor:`: the Params of a registered predictor or eval method, picked by `method:`."""
    return component_union(PREDICTOR_KINDS, "method")


def predictor_names() -> frozenset[str]:
    return frozenset(name for kind in PREDICTOR_KINDS for name in registry.components(kind))


@registry.register("predictor")
class Oracle:
    """The simulator's true placement mask of the held object's category."""

    name: ClassVar[str] = "oracle"
    Params: ClassVar[type[Params]] = Params

    def __init__(self, params: Params):
        self.params = params

    def __call__(self, obs: Observation, env: StretchEnv) -> np.ndarray:
        return env.oracle_mask(obs)


class MethodPredictor:
    """An eval method run on one frame at a time."""

    def __init__(self, method: Method) -> None:
        self.method = method

    def __call__(self, obs: Observation, env: StretchEnv) -> np.ndarray:
        from spfactory.sim.views.labels import upward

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
    from spfactory.sim.scene import LABEL_FLOOR, OBJECT_LABEL_OFFSET

    floor_id = max((r.id for r in spec.receptacles), default=0) + 1
    ids = np.where((label > 0) & (label < OBJECT_LABEL_OFFSET), label, 0)
    ids[label == LABEL_FLOOR] = floor_id
    seen = set(np.unique(ids).tolist())
    receptacles = [{"id": r.id, "category": r.category} for r in spec.receptacles if r.id in seen]
    if floor_id in seen:
        receptacles.append({"id": floor_id, "category": FLOOR})
    return {"receptacle_ids": ids, "receptacles": receptacles}


def make_predictor(params: Params) -> Predictor:
    """The predictor of a validated `predictor:` entry (its `method:` names a predictor or an eval method)."""
    if params.method in registry.components("predictor"):
        return registry.lookup("predictor", params.method)(params)
    return MethodPredictor(registry.lookup("method", params.method)(params))
