# The fine-tuned result (docs/train-eval.md): recipes/train-sim.yaml with the pretrained encoder's own
# weights trained too (at a tenth of the lr), a full-resolution skip from the image (shelf boards and
# counter tops seen edge-on are 1-3 px thick at 160x120: the encoders' stride-4 features draw them as
# blobs), on 64 train homes (out/sim-train and out/sim-more: render both first,
# `spfactory render-sim recipes/sim-train.yaml` and `recipes/sim-more.yaml`), for 4000 steps.
# About 45 minutes on 2 quiet CPU cores (2.7x the frozen recipe's step). Validated on sim-train's
# 8 held-out homes; then: spfactory eval recipes/eval-sim.yaml --set methods.0.checkpoint=out/train-sim-ft/model
base: train-sim.yaml
name: train-sim-ft
description: CLIP-UNet, fine-tuned EfficientNet-Lite0 encoder with an image skip, on 64 simulated homes, CPU.
output: out/train-sim-ft
steps: 4000
data:
  path: [out/sim-train, out/sim-more]
model:
  image_encoder: {frozen: false}
  image_skip: 8
optim: {backbone_lr_scale: 0.1}
