"""CLIP-UNet (PAPER-NOTES: the model), with a choice of image and text encoders.

features = image_encoder(image)                      # strides 4, 8, 16, 32
x = conv(features[stride 32])                        # the bottleneck
for skip in features[16], features[8], features[4]:  # three up-blocks
    x = x * Linear(text_embedding)                   # the category conditions each scale
    x = conv-norm-ReLU x2 (concat(upsample(x), skip))
x = head: conv-norm-ReLU, upsample x2 (per stage)
x = conv-norm-ReLU (concat(resize(x), convs(image)))  # with `image_skip`: full-resolution edges
logits = resize(1x1 conv(x), input size)             # one logit per pixel

With `receptacle_head`, a small head on the encoder's stride-8 and -16 features also tells
receptacles apart per pixel (whatever the category): a dense training signal for what the
picture shows, which the category-conditioned decoder then reads through the skips.
"""

from __future__ import annotations

import torch
import torch.nn.functional as F
from torch import nn

from spfactory.data.targets import RECEPTACLE_CLASSES
from spfactory.model.config import ModelConfig, Norm
from spfactory.model.encoders import conv_norm_relu, image_encoder
from spfactory.model.text import FrozenTextEncoder, text_encoder


class UpBlock(nn.Module):
    """Condition on the text, upsample to the skip's size, concatenate it, two conv-norm-ReLU."""

    def __init__(self, cin: int, skip: int, cout: int, text_dim: int, norm: Norm):
        super().__init__()
        self.text = nn.Linear(text_dim, cin)
        self.convs = nn.Sequential(conv_norm_relu(cin + skip, cout, 1, norm), conv_norm_relu(cout, cout, 1, norm))

    def forward(self, x: torch.Tensor, skip: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        x = x * self.text(text)[:, :, None, None]
        x = F.interpolate(x, size=skip.shape[-2:], mode="bilinear")
        return self.convs(torch.cat([x, skip], 1))


class CLIPUNet(nn.Module):
    def __init__(self, config: ModelConfig):
        super().__init__()
        self.config = config
        self.image_encoder = image_encoder(config.image_encoder, config.norm)
        self.text_encoder = text_encoder(config.text_encoder)
        channels = self.image_encoder.channels  # strides 4, 8, 16, 32
        widths = config.decoder
        self.bottleneck = conv_norm_relu(channels[3], widths[0], 1, config.norm)
        self.ups = nn.ModuleList(
            UpBlock(cin, skip, cout, self.text_encoder.dim, config.norm)
            for cin, skip, cout in zip(widths[:3], channels[2::-1], widths[1:])
        )
        head, cin = [], widths[3]
        for cout in config.head:
            head += [conv_norm_relu(cin, cout, 1, config.norm), nn.Upsample(scale_factor=2, mode="bilinear")]
            cin = cout
        self.head = nn.Sequential(*head)
        self.image_skip = self.refine = None
        if config.image_skip:
            width = config.image_skip
            self.image_skip = nn.Sequential(
                conv_norm_relu(3, width, 1, config.norm), conv_norm_relu(width, width, 1, config.norm)
            )
            self.refine = conv_norm_relu(cin + width, cin, 1, config.norm)
        self.logit = nn.Conv2d(cin, 1, 1)
        self.receptacle_head = None
        if config.receptacle_head:
            self.receptacle_head = nn.Sequential(
                conv_norm_relu(channels[1] + channels[2], channels[1], 1, config.norm),
                nn.Conv2d(channels[1], len(RECEPTACLE_CLASSES), 1),
            )

    def forward(
        self, images: torch.Tensor, categories: list[str], receptacles: bool = False
    ) -> torch.Tensor | tuple[torch.Tensor, torch.Tensor]:
        """images (B, 3, H, W) in [0, 1] and B category names -> logits (B, 1, H, W); with
        `receptacles`, also the receptacle head's class logits (B, len(RECEPTACLE_CLASSES), H/8, W/8),
        at the encoder's stride 8: full-size class logits would double the cost of a training step."""
        if len(categories) != images.shape[0]:
            raise ValueError(f"{images.shape[0]} images but {len(categories)} categories")
        features = self.image_encoder(images)
        text = self.text_encoder(categories).to(features[0].dtype)
        x = self.bottleneck(features[3])
        for up, skip in zip(self.ups, features[2::-1]):
            x = up(x, skip, text)
        x = self.head(x)
        if self.image_skip is not None:  # the last conv sees the picture's own edges, pixel by pixel
            x = F.interpolate(x, size=images.shape[-2:], mode="bilinear")
            x = self.refine(torch.cat([x, self.image_skip(images)], 1))
        logits = F.interpolate(self.logit(x), size=images.shape[-2:], mode="bilinear")
        if not receptacles:
            return logits
        if self.receptacle_head is None:
            raise ValueError("this model has no receptacle head (model.receptacle_head: false)")
        coarse = F.interpolate(features[2], size=features[1].shape[-2:], mode="bilinear")
        return logits, self.receptacle_head(torch.cat([features[1], coarse], 1))

    def frozen_prefixes(self) -> tuple[str, ...]:
        """State-dict prefixes of frozen pretrained weights: rebuilt from their source, never saved."""
        encoder_prefixes = getattr(self.image_encoder, "frozen_prefixes", tuple)()  # the small encoder has none
        prefixes = [f"image_encoder.{prefix}" for prefix in encoder_prefixes]
        if isinstance(self.text_encoder, FrozenTextEncoder):
            prefixes.append("text_encoder.model.")
        return tuple(prefixes)

    def own_state_dict(self) -> dict[str, torch.Tensor]:
        """The weights a checkpoint holds: everything but the frozen pretrained parts."""
        skip = self.frozen_prefixes()
        return {k: v for k, v in self.state_dict().items() if not k.startswith(skip)}
