# The learned result (docs/train-eval.md): CLIP-UNet with a frozen ImageNet-pretrained EfficientNet-Lite0 image
# encoder (its weights install with the project: no model hub), trained on the 32 train homes of out/sim-train
# (`spfactory render-sim recipes/sim-train.yaml`), validated on its 8 held-out homes. Only the projections of
# its features, the decoder and the heads are trained (0.40 M parameters).
# - target: placement, every valid surface in view for the category (a dense answer; the paper's
#   `object` target is one right answer out of many, and where the object is out of view it is
#   the placement label anyway);
# - group norm (batch norm's running statistics miss the category-conditioned features at
#   inference: the model predicted nothing), an auxiliary receptacle head (which receptacle each
#   pixel shows: a dense signal; at 2000 steps RSP 41 -> 51 on val), large random crops;
# - 2000 steps, checkpoints every 500 (the learning curve in docs/train-eval.md evaluates them).
# About 20 minutes on 2 quiet CPU cores. Then: spfactory eval recipes/eval-sim.yaml
# (recipes/train-sim-small.yaml: the same with the small encoder trained from scratch.)
name: train-sim
description: CLIP-UNet, frozen EfficientNet-Lite0 encoder (placement target, receptacle head) on 32 simulated homes, CPU.
seed: 0
output: out/train-sim
device: auto
cpu_threads: 2   # the pretrained encoder's convolutions use both cores: 12% faster than one thread here
steps: 2000
log_every: 25
eval_every: 500
checkpoint_every: 500
keep_checkpoints: 4
data:
  path: out/sim-train
  split: train
  val_split: val
  batch_size: 16
  workers: 2
  shuffle_buffer: 512
  val_batches: 10
  target: placement
model:
  input_size: [120, 160]
  image_encoder: {kind: efficientnet_lite, frozen: true, channels: [16, 32, 64, 96]}
  text_encoder: {kind: minilm}
  decoder: [96, 64, 32, 16]
  head: [16]
  norm: group
  receptacle_head: true
augment:
  crop: {p: 0.5, scale: [0.5, 1.0]}
loss: {dice: 1.0, bce: 1.0, receptacles: 1.0}
optim: {kind: adamw, lr: 0.002, weight_decay: 0.0001, schedule: cosine, warmup_steps: 50}
