"""CLIP-UNet: shapes, text conditioning, the encoders (a tiny random CLIP saved and loaded the way
users load real weights; the real all-MiniLM-L6-v2 weights) and checkpoint folders."""

from __future__ import annotations

import json

import pytest
import torch

from spfactory.model import CLIPUNet, ModelConfig, ModelError, from_pretrained, save_pretrained
from spfactory.model.checkpoint import load_weights
from tests.photos.tiny_models import clip_tokenizer

LEARNED = {"kind": "learned", "categories": ["vase", "book", "laptop"], "dim": 8}
SMALL = {"kind": "small", "channels": [8, 8, 16, 16]}
TINY = {"image_encoder": SMALL, "text_encoder": LEARNED, "decoder": [16, 16, 8, 8], "head": [8]}


@pytest.fixture(scope="module")
def tiny_clip(tmp_path_factory):
    """A full CLIP (vision + text towers, projection, tokenizer) with random weights, in one folder."""
    from transformers import CLIPConfig, CLIPModel

    tokenizer = clip_tokenizer(16)
    vocab = len(tokenizer)
    config = CLIPConfig(
        text_config={
            "vocab_size": vocab,
            "hidden_size": 32,
            "intermediate_size": 37,
            "num_hidden_layers": 2,
            "num_attention_heads": 2,
            "max_position_embeddings": 16,
            "pad_token_id": 0,
            "bos_token_id": vocab - 2,
            "eos_token_id": vocab - 1,
        },
        vision_config={
            "hidden_size": 32,
            "intermediate_size": 37,
            "num_hidden_layers": 4,
            "num_attention_heads": 2,
            "image_size": 32,
            "patch_size": 8,
        },
        projection_dim=24,
    )
    torch.manual_seed(0)
    folder = tmp_path_factory.mktemp("clip") / "tiny-clip"
    CLIPModel(config).save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    return folder


def test_one_logit_per_pixel_at_any_input_size():
    model = CLIPUNet(ModelConfig(**TINY)).eval()
    for height, width in ((64, 64), (50, 70), (120, 160)):
        logits = model(torch.rand(2, 3, height, width), ["vase", "book"])
        assert logits.shape == (2, 1, height, width)


def test_the_category_changes_the_prediction():
    torch.manual_seed(0)
    model = CLIPUNet(ModelConfig(**TINY)).eval()
    image = torch.rand(1, 3, 64, 64).repeat(2, 1, 1, 1)
    logits = model(image, ["vase", "laptop"])
    assert not torch.allclose(logits[0], logits[1])
    with pytest.raises(ModelError, match="'toaster' has no learned embedding"):
        model(image[:1], ["toaster"])


def test_tiny_clip_vit_gives_four_scales_and_stays_frozen(tiny_clip):
    config = ModelConfig(
        image_encoder={"kind": "clip", "model": str(tiny_clip), "channels": [8, 8, 16, 16]},
        text_encoder={"kind": "clip", "model": str(tiny_clip)},
        decoder=[16, 16, 8, 8],
        head=[8],
    )
    model = CLIPUNet(config)
    features = model.image_encoder(torch.rand(2, 3, 48, 64))
    assert [tuple(f.shape[-2:]) for f in features] == [(12, 16), (6, 8), (3, 4), (2, 2)]
    assert model.image_encoder.layers == [1, 2, 3, 4]
    assert not any(p.requires_grad for p in model.image_encoder.backbone.parameters())
    assert not any(p.requires_grad for p in model.text_encoder.parameters())
    assert model.text_encoder.dim == 24  # CLIP's projection width, from the folder's top-level config
    model.train()
    assert not model.image_encoder.backbone.training  # frozen: eval mode whatever the decoder does
    logits = model(torch.rand(2, 3, 48, 64), ["vase", "book"])
    assert logits.shape == (2, 1, 48, 64)
    logits.sum().backward()
    assert model.ups[0].text.weight.grad is not None


def test_clip_checkpoint_stores_only_what_was_trained(tiny_clip, tmp_path):
    config = ModelConfig(
        image_encoder={"kind": "clip", "model": str(tiny_clip), "channels": [8, 8, 16, 16]},
        text_encoder={"kind": "clip", "model": str(tiny_clip)},
        decoder=[16, 16, 8, 8],
        head=[8],
    )
    model = CLIPUNet(config).eval()
    folder = save_pretrained(model, tmp_path / "ckpt")
    from safetensors.torch import load_file

    stored = load_file(str(folder / "model.safetensors"))
    assert stored and not any(k.startswith(("image_encoder.backbone.", "text_encoder.model.")) for k in stored)
    reloaded = from_pretrained(folder).eval()
    images = torch.rand(1, 3, 32, 40)
    assert torch.allclose(model(images, ["vase"]), reloaded(images, ["vase"]))


@pytest.fixture(scope="module")
def random_lite0(tmp_path_factory):
    """EfficientNet-Lite0 with random weights, saved as a state-dict file (what image_encoder.model takes)."""
    from efficientnet_lite_pytorch import EfficientNet

    torch.manual_seed(4)
    path = tmp_path_factory.mktemp("lite") / "lite0-random.pth"
    torch.save(EfficientNet.from_name("efficientnet-lite0").state_dict(), path)
    return path


def lite_config(**encoder) -> ModelConfig:
    image_encoder = {"kind": "efficientnet_lite", "channels": [8, 8, 16, 16], **encoder}
    return ModelConfig(image_encoder=image_encoder, text_encoder=LEARNED, decoder=[16, 16, 8, 8], head=[8])


def test_efficientnet_lite_gives_four_scales_from_its_weights_file_and_stays_frozen(random_lite0, tmp_path):
    model = CLIPUNet(lite_config(model=str(random_lite0)))
    encoder = model.image_encoder
    stem = torch.load(random_lite0, weights_only=True)["_conv_stem.weight"]
    assert torch.equal(encoder.backbone._conv_stem.weight, stem)  # the file's weights, not a fresh init
    features = encoder(torch.rand(2, 3, 120, 160))
    assert [tuple(f.shape[1:]) for f in features] == [(8, 30, 40), (8, 15, 20), (16, 7, 10), (16, 3, 5)]
    assert not any(p.requires_grad for p in encoder.backbone.parameters())
    model.train()
    assert not encoder.backbone.training  # frozen: ImageNet's batch-norm statistics, whatever the decoder does
    logits = model(torch.rand(2, 3, 120, 160), ["vase", "book"])
    logits.sum().backward()
    assert encoder.projections[0].weight.grad is not None
    assert all(p.grad is None for p in encoder.backbone.parameters())
    # the checkpoint holds what was trained; the backbone is rebuilt from its weights file
    folder = save_pretrained(model.eval(), tmp_path / "lite")
    from safetensors.torch import load_file

    stored = load_file(str(folder / "model.safetensors"))
    assert "image_encoder.projections.0.weight" in stored
    assert not any(k.startswith("image_encoder.backbone.") for k in stored)
    images = torch.rand(1, 3, 60, 80)
    assert torch.allclose(model(images, ["vase"]), from_pretrained(folder).eval()(images, ["vase"]), atol=1e-6)


def test_efficientnet_lite_fine_tuned_trains_and_saves_its_backbone(random_lite0, tmp_path):
    model = CLIPUNet(lite_config(model=str(random_lite0), frozen=False)).train()
    assert model.image_encoder.backbone.training and model.frozen_prefixes() == ()
    model(torch.rand(2, 3, 64, 64), ["vase", "book"]).sum().backward()
    assert model.image_encoder.backbone._conv_stem.weight.grad is not None
    with torch.no_grad():
        model.image_encoder.backbone._conv_stem.weight.add_(1.0)  # as if trained: the checkpoint must keep it
    reloaded = from_pretrained(save_pretrained(model.eval(), tmp_path / "tuned"))
    assert torch.equal(
        reloaded.image_encoder.backbone._conv_stem.weight, model.image_encoder.backbone._conv_stem.weight
    )


def test_efficientnet_lite_fine_tunes_only_its_last_blocks_and_saves_just_those(random_lite0, tmp_path):
    model = CLIPUNet(lite_config(model=str(random_lite0), trainable_blocks=5)).train()
    backbone = model.image_encoder.backbone
    assert not backbone.training  # ImageNet's batch-norm statistics, in the tuned blocks too
    model(torch.rand(2, 3, 64, 64), ["vase", "book"]).sum().backward()
    assert all(p.grad is not None for block in backbone._blocks[11:16] for p in block.parameters())
    assert all(p.grad is None for block in backbone._blocks[:11] for p in block.parameters())
    assert backbone._conv_stem.weight.grad is None
    with torch.no_grad():
        backbone._blocks[15]._project_conv.weight.add_(1.0)  # as if trained: the checkpoint must keep it
    stored = model.own_state_dict()
    assert "image_encoder.backbone._blocks.15._project_conv.weight" in stored
    assert not any(
        k.startswith(("image_encoder.backbone._blocks.1.", "image_encoder.backbone._conv_stem.")) for k in stored
    )
    assert "image_encoder.backbone._blocks.10._project_conv.weight" not in stored
    reloaded = from_pretrained(save_pretrained(model.eval(), tmp_path / "tuned5")).eval()
    images = torch.rand(1, 3, 64, 64)
    assert torch.allclose(model(images, ["vase"]), reloaded(images, ["vase"]), atol=1e-6)
    with pytest.raises(ValueError, match="trainable_blocks is for kind efficientnet_lite with frozen: true"):
        lite_config(frozen=False, trainable_blocks=5)
    with pytest.raises(ModelError, match="efficientnet-lite0 runs 16 blocks"):
        CLIPUNet(lite_config(model=str(random_lite0), trainable_blocks=17))


def test_efficientnet_lite_defaults_to_the_packaged_imagenet_weights():
    encoder = CLIPUNet(lite_config()).image_encoder
    bn = encoder.backbone._bn0
    # trained batch-norm statistics (a fresh network has mean 0, variance 1): the real ImageNet weights
    assert bn.running_mean.abs().max() > 0.1 and (bn.running_var - 1).abs().max() > 0.1
    assert encoder.channels == [8, 8, 16, 16] and encoder.taps == [2, 4, 10, 15]


def test_efficientnet_lite_weights_that_do_not_fit_are_refused_with_the_key(random_lite0, tmp_path):
    with pytest.raises(ModelError, match="image_encoder.model: no weights file at"):
        CLIPUNet(lite_config(model=str(tmp_path / "missing.pth")))
    other = tmp_path / "other.pth"
    torch.save({"weight": torch.zeros(3)}, other)
    with pytest.raises(ModelError, match="is not a state dict of image_encoder.architecture"):
        CLIPUNet(lite_config(model=str(other)))
    (tmp_path / "junk.pth").write_bytes(b"not a torch file")
    with pytest.raises(ModelError, match="is not a state dict of image_encoder.architecture"):
        CLIPUNet(lite_config(model=str(tmp_path / "junk.pth")))
    with pytest.raises(ValueError, match="efficientnet-lite2 needs image_encoder.model"):
        lite_config(architecture="efficientnet-lite2")


def test_minilm_is_the_real_pretrained_sentence_encoder():
    model = CLIPUNet(ModelConfig(image_encoder=SMALL, decoder=[16, 16, 8, 8], head=[8]))
    encoder = model.text_encoder
    vectors = encoder(["cushion", "pillow", "toaster", "cushion"])
    assert vectors.shape == (4, 384)
    assert torch.allclose(vectors.norm(dim=1), torch.ones(4), atol=1e-5)
    assert torch.equal(vectors[0], vectors[3])
    cosine = vectors @ vectors.T
    assert cosine[0, 1] > cosine[0, 2] + 0.1  # real weights: a cushion is closer to a pillow than to a toaster
    assert not any(k.startswith("text_encoder.model.") for k in model.own_state_dict())


def test_checkpoint_round_trip(tmp_path):
    torch.manual_seed(1)
    model = CLIPUNet(ModelConfig(**TINY)).eval()
    folder = save_pretrained(model, tmp_path / "m", extra={"train": {"step": 3}})
    assert json.loads((folder / "config.json").read_text())["train"] == {"step": 3}
    reloaded = from_pretrained(folder).eval()
    images = torch.rand(2, 3, 40, 40)
    assert torch.equal(model(images, ["vase", "book"]), reloaded(images, ["vase", "book"]))


def test_a_checkpoint_of_another_architecture_is_refused_with_what_differs(tmp_path):
    folder = save_pretrained(CLIPUNet(ModelConfig(**TINY)), tmp_path / "m")
    wider = ModelConfig(**{**TINY, "decoder": [32, 16, 8, 8]})
    with pytest.raises(ModelError, match=r"decoder: \[16, 16, 8, 8\] in the checkpoint, \[32, 16, 8, 8\] asked for"):
        load_weights(CLIPUNet(wider), folder)
    # weights that do not fit their own config.json: each differing tensor named with both shapes
    config = json.loads((folder / "config.json").read_text())
    config["model"]["decoder"] = [32, 16, 8, 8]
    (folder / "config.json").write_text(json.dumps(config))
    with pytest.raises(ModelError, match=r"bottleneck\.0\.weight: shape \(16, 16, 3, 3\) in model.safetensors"):
        from_pretrained(folder)


def test_folders_that_are_not_our_checkpoints(tmp_path, tiny_clip):
    with pytest.raises(ModelError, match="holds a clip model, not an spfactory CLIP-UNet"):
        from_pretrained(tiny_clip)
    with pytest.raises(ModelError, match="no such folder"):
        from_pretrained(tmp_path / "nowhere")
    folder = save_pretrained(CLIPUNet(ModelConfig(**TINY)), tmp_path / "m")
    (folder / "model.safetensors").rename(folder / "pytorch_model.bin")
    with pytest.raises(ModelError, match="pytorch_model.bin is there: pickled weights are not loaded"):
        from_pretrained(folder)
    (folder / "model.safetensors").write_bytes(b"not safetensors")
    with pytest.raises(ModelError, match="model.safetensors is damaged"):
        from_pretrained(folder)


def test_a_missing_clip_folder_names_the_key(tmp_path):
    config = ModelConfig(image_encoder={"kind": "clip", "model": str(tmp_path / "no-clip")}, text_encoder=LEARNED)
    with pytest.raises(ModelError, match="image_encoder.model: the folder .* does not exist"):
        CLIPUNet(config)


def test_group_norm_predicts_the_same_in_training_and_inference_whatever_the_batch(tmp_path):
    torch.manual_seed(2)
    images = torch.rand(4, 3, 48, 48)
    categories = ["vase", "book", "laptop", "vase"]
    grouped = CLIPUNet(ModelConfig(**TINY, norm="group"))
    assert not any(isinstance(m, torch.nn.BatchNorm2d) for m in grouped.modules())
    with torch.no_grad():
        training = grouped.train()(images, categories)
        alone = grouped.eval()(images[:1], categories[:1])
    assert torch.allclose(training[:1], alone, atol=1e-5)  # one sample's answer does not depend on its batch
    batch = CLIPUNet(ModelConfig(**TINY)).train()
    with torch.no_grad():
        assert not torch.allclose(batch(images, categories)[:1], batch(images[:1], categories[:1]), atol=1e-5)
    reloaded = from_pretrained(save_pretrained(grouped.eval(), tmp_path / "g"))
    assert reloaded.config.norm == "group" and torch.equal(reloaded(images, categories), grouped(images, categories))


def test_the_receptacle_head_gives_class_logits_per_pixel_and_is_saved():
    from spfactory.data.targets import RECEPTACLE_CLASSES

    torch.manual_seed(3)
    model = CLIPUNet(ModelConfig(**TINY, receptacle_head=True)).eval()
    images = torch.rand(2, 3, 40, 56)
    logits, classes = model(images, ["vase", "book"], receptacles=True)
    assert logits.shape == (2, 1, 40, 56) and classes.shape == (2, len(RECEPTACLE_CLASSES), 5, 7)  # stride 8
    assert torch.equal(model(images, ["vase", "book"]), logits)  # predicting does not need the head
    with pytest.raises(ValueError, match="no receptacle head"):
        CLIPUNet(ModelConfig(**TINY))(images, ["vase", "book"], receptacles=True)


def test_an_image_skip_draws_surfaces_thinner_than_the_encoders_stride(tmp_path):
    # shelf boards one pixel thick: the stride-4 features alone cannot draw them, the image skip can
    image = torch.full((1, 3, 32, 32), 0.3)
    boards = [5, 12, 19, 26]
    image[:, :, boards, 4:28] = 0.8
    target = torch.zeros(1, 1, 32, 32)
    target[:, :, boards, 4:28] = 1

    def fitted(image_skip: int) -> tuple[CLIPUNet, float]:
        torch.manual_seed(0)
        config = ModelConfig(
            image_encoder=SMALL,
            text_encoder=LEARNED,
            decoder=[16, 16, 8, 8],
            head=[8],
            norm="group",
            image_skip=image_skip,
        )
        model = CLIPUNet(config)
        optimizer = torch.optim.Adam(model.parameters(), lr=0.01)
        for _ in range(150):
            loss = torch.nn.functional.binary_cross_entropy_with_logits(model(image, ["vase"]), target)
            optimizer.zero_grad()
            loss.backward()
            optimizer.step()
        predicted, wanted = model(image, ["vase"]) > 0, target > 0
        return model, ((predicted & wanted).sum() / (predicted | wanted).sum()).item()

    assert fitted(0)[1] < 0.1
    model, iou = fitted(4)
    assert iou > 0.95
    reloaded = from_pretrained(save_pretrained(model.eval(), tmp_path / "skip")).eval()
    assert torch.allclose(model(image, ["vase"]), reloaded(image, ["vase"]), atol=1e-6)
