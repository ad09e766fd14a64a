# The paper's configuration on a GPU: a frozen CLIP ViT-B/16 image trunk (multi-scale features from
# 4 of its 12 layers) and CLIP's frozen text embedding of the category, soft Dice, SGD (momentum
# 0.9, weight decay 5e-4, lr 3e-4), batch 32, mixed precision; with what the CPU result measured
# (docs/train-eval.md: The result): the placement target, group norm, the receptacle head, random crops.
# Needs the weights: a local folder
# written by `CLIPModel.save_pretrained` (or the hub id where the hub is reachable).
#   spfactory train recipes/train-sim-clip.yaml                                   # one GPU
#   torchrun --nproc_per_node 4 -m spfactory train recipes/train-sim-clip.yaml    # 4 GPUs (batch 4 x 32)
#   spfactory eval recipes/eval-sim.yaml --set methods.0.checkpoint=out/train-sim-clip/model
name: train-sim-clip
description: CLIP ViT-B/16 CLIP-UNet on out/sim-train, GPU.
seed: 0
output: out/train-sim-clip
device: cuda
amp: auto
steps: 7450          # 25 epochs (the paper's) of out/sim-train's 9531 train samples at batch 32 on one GPU
log_every: 50
eval_every: 500
checkpoint_every: 500
data:
  path: out/sim-train
  split: train
  val_split: val
  batch_size: 32
  workers: 8
  shuffle_buffer: 1024
  val_batches: 20
  target: placement
model:
  input_size: [240, 320]   # 15 x 20 patches of 16 px
  image_encoder:
    kind: clip
    model: openai/clip-vit-base-patch16
    frozen: true
    layers: [3, 6, 9, 12]
    channels: [64, 128, 256, 512]
  text_encoder: {kind: clip, model: openai/clip-vit-base-patch16}
  decoder: [512, 256, 128, 64]
  head: [64, 32]
  norm: group
  receptacle_head: true
augment:
  crop: {p: 0.5, scale: [0.5, 1.0]}
loss: {dice: 1.0, bce: 1.0, receptacles: 1.0}
optim: {kind: sgd, lr: 0.0003, momentum: 0.9, weight_decay: 0.0005, schedule: constant}
