"""Tiny random-weight models for tests, built from config objects and saved with save_pretrained,
so tests load them through the same `from_pretrained(folder)` path users take with real weights.

Each builder writes a complete model folder (config, weights, image processor, tokenizer) and
returns its path. The models are seeded, so a folder always holds the same weights; they detect
and segment garbage, which is fine for testing shapes, types and the code around them.
Tokenizers are character-level and built offline from a vocabulary written here."""

from __future__ import annotations

import string
from pathlib import Path

IMAGE_SIZE = 32  # what the tiny detectors see; SAM sees 64


def _seeded():
    import torch

    torch.manual_seed(0)


def _boxes_on_the_patch_grid(model) -> None:
    """Zero the OWL box head's last layer: every query's box is then its patch's cell from the model's
    box bias (centre at the cell's lower-right corner, (i + 1) / n, size 1 / n of the frame), so tests
    know where the boxes are."""
    import torch

    with torch.no_grad():
        model.box_head.dense2.weight.zero_()
        model.box_head.dense2.bias.zero_()


def clip_tokenizer(max_length: int):
    """A CLIP BPE tokenizer whose tokens are single letters (no merges). Special tokens sit at the
    end of the vocabulary, as in CLIP, and id 0 is padding: OWL models drop queries starting with 0."""
    from transformers import CLIPTokenizer

    tokens = ["!"] + list(string.ascii_lowercase) + [c + "</w>" for c in string.ascii_lowercase]
    tokens += ["<|startoftext|>", "<|endoftext|>"]
    vocab = {token: i for i, token in enumerate(tokens)}
    return CLIPTokenizer(
        vocab=vocab,
        merges=[],
        bos_token="<|startoftext|>",
        eos_token="<|endoftext|>",
        unk_token="<|endoftext|>",
        pad_token="!",
        model_max_length=max_length,
    )


def bert_tokenizer():
    """A BERT WordPiece tokenizer over single letters and the '.' that separates Grounding DINO prompts."""
    from transformers import BertTokenizer

    tokens = ["[PAD]", "[UNK]", "[CLS]", "[SEP]", "[MASK]", ".", *string.ascii_lowercase]
    tokens += ["##" + c for c in string.ascii_lowercase]
    return BertTokenizer(vocab={token: i for i, token in enumerate(tokens)}, model_max_length=256)


def _owl_configs(max_length: int, vocab_size: int) -> dict:
    width = 32  # projection_dim must equal the hidden sizes
    return {
        "text_config": {
            "vocab_size": vocab_size,
            "hidden_size": width,
            "intermediate_size": 37,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
            "max_position_embeddings": max_length,
            "pad_token_id": 0,
            "bos_token_id": vocab_size - 2,
            "eos_token_id": vocab_size - 1,
        },
        "vision_config": {
            "hidden_size": width,
            "intermediate_size": 37,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
            "image_size": IMAGE_SIZE,
            "patch_size": 8,
        },
        "projection_dim": width,
    }


def build_owlv2(folder: Path) -> Path:
    """An OWLv2 folder: 16 queries (4x4 patches of a 32x32 input) with boxes on the patch grid,
    prompts of up to 24 tokens."""
    from transformers import Owlv2Config, Owlv2ForObjectDetection
    from transformers.models.owlv2.image_processing_pil_owlv2 import Owlv2ImageProcessorPil

    tokenizer = clip_tokenizer(24)
    _seeded()
    model = Owlv2ForObjectDetection(Owlv2Config(**_owl_configs(24, len(tokenizer))))
    _boxes_on_the_patch_grid(model)
    model.save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    Owlv2ImageProcessorPil(size={"height": IMAGE_SIZE, "width": IMAGE_SIZE}).save_pretrained(folder)
    return Path(folder)


def build_owlvit(folder: Path) -> Path:
    """An OWL-ViT folder: 16 queries with boxes on the patch grid, prompts of up to 24 tokens."""
    from transformers import OwlViTConfig, OwlViTForObjectDetection
    from transformers.models.owlvit.image_processing_pil_owlvit import OwlViTImageProcessorPil

    tokenizer = clip_tokenizer(24)
    _seeded()
    model = OwlViTForObjectDetection(OwlViTConfig(**_owl_configs(24, len(tokenizer))))
    _boxes_on_the_patch_grid(model)
    model.save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    square = {"height": IMAGE_SIZE, "width": IMAGE_SIZE}
    OwlViTImageProcessorPil(size=square, crop_size=square).save_pretrained(folder)
    return Path(folder)


def build_grounding_dino(folder: Path) -> Path:
    """A Grounding DINO folder: a tiny Swin backbone (3 feature levels at 64 pixels), 10 queries,
    a 1-layer BERT, texts of up to 256 tokens."""
    from transformers import BertConfig, GroundingDinoConfig, GroundingDinoForObjectDetection, SwinConfig
    from transformers.models.grounding_dino.image_processing_pil_grounding_dino import (
        GroundingDinoImageProcessorPil,
    )

    tokenizer = bert_tokenizer()
    config = GroundingDinoConfig(
        backbone_config=SwinConfig(
            image_size=64,
            patch_size=4,
            embed_dim=8,
            depths=[1, 1, 1, 1],
            num_heads=[1, 1, 1, 1],
            window_size=2,
            out_indices=[2, 3, 4],
        ),
        text_config=BertConfig(
            vocab_size=len(tokenizer),
            hidden_size=32,
            num_hidden_layers=1,
            num_attention_heads=2,
            intermediate_size=37,
            max_position_embeddings=256,
        ),
        d_model=32,  # divisible by 32
        num_queries=10,
        encoder_layers=1,
        decoder_layers=2,
        encoder_ffn_dim=37,
        decoder_ffn_dim=37,
        encoder_attention_heads=2,
        decoder_attention_heads=2,
        num_feature_levels=3,
        encoder_n_points=2,
        decoder_n_points=2,
        max_text_len=256,
    )
    _seeded()
    GroundingDinoForObjectDetection(config).save_pretrained(folder)
    tokenizer.save_pretrained(folder)
    GroundingDinoImageProcessorPil(size={"shortest_edge": 64, "longest_edge": 64}).save_pretrained(folder)
    return Path(folder)


def build_sam(folder: Path) -> Path:
    """A SAM folder: 64x64 input, 8x8 image embeddings, 32x32 low-resolution masks."""
    from transformers import SamConfig, SamModel
    from transformers.models.sam.image_processing_pil_sam import SamImageProcessorPil

    width = 16
    config = SamConfig(
        vision_config={
            "hidden_size": width,
            "output_channels": width,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
            "image_size": 64,
            "patch_size": 8,
            "window_size": 4,
            "global_attn_indexes": [0],
            "num_pos_feats": width // 2,  # half the prompt encoder's hidden size
            "mlp_dim": 32,
        },
        prompt_encoder_config={"hidden_size": width, "image_size": 64, "patch_size": 8, "mask_input_channels": 4},
        mask_decoder_config={
            "hidden_size": width,
            "mlp_dim": 32,
            "num_hidden_layers": 1,
            "num_attention_heads": 2,
            "iou_head_hidden_dim": width,
            "iou_head_depth": 2,
        },
    )
    _seeded()
    SamModel(config).save_pretrained(folder)
    SamImageProcessorPil(
        size={"longest_edge": 64},
        pad_size={"height": 64, "width": 64},
        mask_size={"longest_edge": 16},
        mask_pad_size={"height": 16, "width": 16},
    ).save_pretrained(folder)
    return Path(folder)


# --- feeding the stages ---------------------------------------------------------------------


def source_sample(key: str, image, ground_truth: list[dict] | None = None):
    """A Sample as a local-image source makes it: files["orig.jpg"], size, no objects yet."""
    from spfactory.core.sample import Sample

    meta = {
        "key": key,
        "width": int(image.shape[1]),
        "height": int(image.shape[0]),
        "source": {"kind": "file", "uri": f"test/{key}.jpg"},
        "objects": [],
        "receptacles": [],
        "extra": {} if ground_truth is None else {"ground_truth": ground_truth},
    }
    return Sample(key, meta, {"orig.jpg": image})


def recipe_stages(stages: list[dict], categories: list[str]) -> list:
    """The stages of a recipe holding these stage configs, built as the engine builds them (the
    recipe's `synthetic` source is not used: tests hand the stages their samples)."""
    from spfactory.core.engine import Pipeline
    from spfactory.core.recipe import validate_recipe

    raw = {"name": "stage-test", "output": "unused", "categories": categories, "source": {"kind": "synthetic"}}
    return Pipeline(validate_recipe({**raw, "stages": stages})).stages


def sd_inpaint_pipeline():
    """A tiny diffusers StableDiffusionInpaintPipeline (UNet in_channels=9), random weights, no safety checker."""
    import torch
    from diffusers import AutoencoderKL, DDIMScheduler, StableDiffusionInpaintPipeline, UNet2DConditionModel
    from transformers import CLIPTextConfig, CLIPTextModel

    torch.manual_seed(0)
    unet = UNet2DConditionModel(
        sample_size=16,
        in_channels=9,  # latents + masked-image latents + mask: the inpainting UNet
        out_channels=4,
        block_out_channels=(8, 16),
        layers_per_block=1,
        down_block_types=("DownBlock2D", "CrossAttnDownBlock2D"),
        up_block_types=("CrossAttnUpBlock2D", "UpBlock2D"),
        cross_attention_dim=16,
        attention_head_dim=4,
        norm_num_groups=4,
    )
    vae = AutoencoderKL(
        in_channels=3,
        out_channels=3,
        block_out_channels=(8, 8),
        down_block_types=("DownEncoderBlock2D",) * 2,
        up_block_types=("UpDecoderBlock2D",) * 2,
        latent_channels=4,
        norm_num_groups=4,
    )
    tokenizer = clip_tokenizer(16)
    text_config = CLIPTextConfig(
        vocab_size=len(tokenizer),
        hidden_size=16,
        intermediate_size=32,
        num_attention_heads=2,
        num_hidden_layers=1,
        max_position_embeddings=16,
        bos_token_id=tokenizer.bos_token_id,
        eos_token_id=tokenizer.eos_token_id,
        pad_token_id=tokenizer.pad_token_id,
    )
    return StableDiffusionInpaintPipeline(
        vae=vae,
        text_encoder=CLIPTextModel(text_config),
        tokenizer=tokenizer,
        unet=unet,
        scheduler=DDIMScheduler(num_train_timesteps=100, steps_offset=1),
        safety_checker=None,
        feature_extractor=None,
        requires_safety_checker=False,
    )


def random_model_stages(owlv2: Path, sam: Path) -> list[dict]:
    """detect (tiny OWLv2) + segment (tiny SAM) configured for random weights: every box scores,
    so keep one per category; random SAM masks are huge, so keep them all."""
    return [
        {"stage": "detect", "backend": "owlv2", "model": str(owlv2), "score_threshold": 0.0, "max_per_category": 1},
        {"stage": "segment", "backend": "sam", "model": str(sam), "max_fraction": 1.0},
    ]
