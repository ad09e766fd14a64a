"""A new backend is one class: registered, it is a valid `backend:` of its stages with no other change."""

import numpy as np
import pytest

from spfactory.core import recipe as recipe_module
from spfactory.core import registry
from spfactory.core.recipe import RecipeError, validate_recipe
from spfactory.core.sample import Sample
from spfactory.photos import inpaint
from spfactory.photos.detect import Detect
from spfactory.photos.inpaint import Inpaint
from spfactory.photos.verify import Verify
from spfactory.vision.detectors import Detection, Detector
from spfactory.vision.inpainters import Inpainter
from tests.conftest import SYNTHETIC_RECIPE

CATEGORIES = ["vase", "book"]


class BoxEverything(Detector):
    """Boxes the whole image for every category (a test backend)."""

    name = "box-everything"
    model_types = ("none",)
    default_model = "no-weights"

    def load(self, model, device):
        pass

    def detect(self, images, threshold):
        whole = [(0.0, 0.0, float(image.shape[1]), float(image.shape[0])) for image in images]
        return [[Detection(category, box, 1.0) for category in dict.fromkeys(self.categories)] for box in whole]


class Grey(Inpainter):
    """Fills every hole with mid grey (a test backend)."""

    name = "grey"
    Params = recipe_module.Params
    loads_model = False
    needs_gpu = False

    def inpaint(self, image, masks, seeds):
        return [np.full_like(image, 128) for _ in masks]


@pytest.fixture
def register():
    """`registry.register` for this test only: the registry and the models built from it start afresh."""
    for kind in registry.KINDS:
        registry.load_components(kind)
    saved = {kind: dict(known) for kind, known in registry._registry.items()}
    caches = (recipe_module.recipe_model, recipe_module._tags, inpaint.mixture_params)
    for cache in caches:
        cache.cache_clear()
    yield registry.register
    for kind, known in saved.items():
        registry._registry[kind] = known
    for cache in caches:
        cache.cache_clear()


def recipe(*stages: dict):
    return validate_recipe({**SYNTHETIC_RECIPE, "categories": CATEGORIES, "stages": list(stages)})


def test_a_registered_detector_is_a_backend_of_detect_and_verify(register):
    register("detector")(BoxEverything)
    assert registry.lookup("stage", "detect", "box-everything") is Detect
    assert registry.lookup("stage", "verify", "box-everything") is Verify
    made = recipe(
        {"stage": "detect", "backend": "box-everything", "max_per_category": 1},
        {"stage": "verify", "backend": "box-everything", "iou_threshold": 0.9},
    )
    detect = Detect(made.stages[0], made)
    assert detect.params.model == "no-weights" and detect.params.score_threshold == 0.3  # the stage's own default
    assert detect.provenance()["backend"] == "box-everything"
    detect.setup()
    sample = Sample("a", {}, {"orig.jpg": np.zeros((8, 6, 3), np.uint8)})
    [found] = detect.process([sample], task=None)
    assert [(o["category"], o["bbox"]) for o in found.meta["objects"]] == [(c, [0, 0, 6, 8]) for c in CATEGORIES]


def test_a_registered_inpainter_is_a_backend_of_inpaint_and_a_mixture_choice(register):
    register("inpainter")(Grey)
    assert registry.lookup("stage", "inpaint", "grey") is Inpaint
    made = recipe(
        {"stage": "inpaint", "backend": "grey", "multi_object": 0.5},
        {"stage": "inpaint", "backend": "mixture", "choices": [{"backend": "grey", "weight": 1}]},
    )
    assert [stage.backend for stage in made.stages] == ["grey", "mixture"]
    assert Inpaint(made.stages[0], made).inpainters[0].params.multi_object == 0.5


def test_an_unknown_backend_lists_the_registered_ones_with_the_new_one(register):
    register("detector")(BoxEverything)
    valid = "valid backends: box-everything, coco, grounding-dino, owlv2, owlvit"
    with pytest.raises(RecipeError, match=rf"stages\[0\].stage: stage 'detect' has no backend 'nope'; {valid}"):
        recipe({"stage": "detect", "backend": "nope"})
    with pytest.raises(RecipeError, match=r"stages\[0\].model_path: unknown key"):
        recipe({"stage": "detect", "backend": "box-everything", "model_path": "x"})
