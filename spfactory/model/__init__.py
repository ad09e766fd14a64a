"""CLIP-UNet for Semantic Placement: image + category -> one placement logit per pixel.

from spfactory.model import CLIPUNet, ModelConfig, from_pretrained, save_pretrained
model = CLIPUNet(ModelConfig())                    # small CPU encoder, MiniLM text
logits = model(images, ["vase", "book"])          # (B, 1, H, W)
save_pretrained(model, "out/my-model")
model = from_pretrained("out/my-model")
"""

from spfactory.core.lazy import lazy_attributes

_HOMES = {
    "CLIPUNet": "clip_unet",
    "ImageEncoderConfig": "config",
    "ModelConfig": "config",
    "ModelError": "pretrained",
    "TextEncoderConfig": "config",
    "from_pretrained": "checkpoint",
    "save_pretrained": "checkpoint",
}
__all__ = list(_HOMES)
__getattr__ = lazy_attributes(__name__, _HOMES)
