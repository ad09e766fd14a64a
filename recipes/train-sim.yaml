# The README's result: CLIP-UNet with the small CPU encoder, trained on the 32 train homes of
# out/sim-train (`spfactory render-sim recipes/sim-train.yaml`), validated on its 8 held-out homes.
# The target is the paper's (the hidden object's mask; on a frame that does not show it, every
# valid surface in view), and large random crops move the picture's content around the frame.
# About 7 minutes on 2 shared CPU cores. Then: spfactory eval recipes/eval-sim.yaml
name: train-sim
description: Small-encoder CLIP-UNet on 32 simulated homes, CPU.
seed: 0
output: out/train-sim
device: auto
cpu_threads: 1   # the demo machine shares 2 cores: one torch thread is far faster there
steps: 2000
log_every: 25
eval_every: 250
checkpoint_every: 250
data:
  path: out/sim-train
  split: train
  val_split: val
  batch_size: 16
  workers: 2
  shuffle_buffer: 512
  val_batches: 10
  target: object
model:
  input_size: [120, 160]
  image_encoder: {kind: small, channels: [16, 32, 64, 96]}
  text_encoder: {kind: minilm}
  decoder: [96, 64, 32, 16]
  head: [16]
  norm: group   # batch norm's running statistics miss the category-conditioned features at inference
augment:
  crop: {p: 0.5, scale: [0.5, 1.0]}
loss: {dice: 1.0, bce: 0.0}
optim: {kind: adamw, lr: 0.002, weight_decay: 0.0001, schedule: cosine, warmup_steps: 50}
