"""The model backends are found by their recipe names, and a wrong name says which exist."""

import ast
from pathlib import Path

import pytest

import spfactory.vision
from spfactory.core import registry
from spfactory.core.registry import UnknownComponent
from spfactory.vision.detectors import GroundingDinoDetector, Owlv2Detector, OwlViTDetector
from spfactory.vision.inpainters import LamaInpainter, OpenCVInpainter, SDInpainter
from spfactory.vision.segmenters import SamSegmenter


@pytest.mark.parametrize(
    "kind, name, cls",
    [
        ("detector", "owlv2", Owlv2Detector),
        ("detector", "owlvit", OwlViTDetector),
        ("detector", "grounding-dino", GroundingDinoDetector),
        ("segmenter", "sam", SamSegmenter),
        ("inpainter", "opencv", OpenCVInpainter),
        ("inpainter", "lama", LamaInpainter),
        ("inpainter", "sd", SDInpainter),
    ],
)
def test_every_backend_is_registered_by_its_recipe_name(kind, name, cls):
    assert registry.lookup(kind, name) is cls


def test_an_unknown_backend_lists_the_registered_ones():
    with pytest.raises(
        UnknownComponent, match="unknown detector 'owlv3'; valid detectors: grounding-dino, owlv2, owlvit"
    ):
        registry.lookup("detector", "owlv3")
    with pytest.raises(UnknownComponent, match="valid inpainters: lama, opencv, sd"):
        registry.lookup("inpainter", "lamma")


def test_the_inpaint_stages_and_the_mixture_offer_every_registered_inpainter():
    stages = registry.components("stage")
    mixture = stages["inpaint:mixture"].Params
    choices = mixture.model_json_schema()["$defs"]
    for name, inpainter in registry.components("inpainter").items():
        assert f"inpaint:{name}" in stages
        assert f"{inpainter.Params.__name__.removesuffix('Params')}Choice" in choices


def test_vision_imports_nothing_from_the_layers_above_it():
    above = ("spfactory.photos", "spfactory.eval", "spfactory.model", "spfactory.train", "spfactory.sim")
    for path in Path(spfactory.vision.__file__).parent.glob("*.py"):
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom | ast.Import):
                names = [node.module or ""] if isinstance(node, ast.ImportFrom) else [a.name for a in node.names]
                assert not [n for n in names if n.startswith(above)], f"{path.name} imports {names}"


def test_the_pixel_limit_is_pillows():
    from PIL import Image

    from spfactory.vision.images import PILLOW_MAX_PIXELS

    assert PILLOW_MAX_PIXELS == Image.MAX_IMAGE_PIXELS
