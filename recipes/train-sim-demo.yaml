# CLIP-UNet with the small CPU encoder on the demo shards (out/sim-demo, from
# `spfactory render-sim recipes/sim-demo.yaml`): about a minute on 2 CPU cores, the loss falls.
name: train-sim-demo
description: Small-encoder CLIP-UNet on the 4-room demo renders, CPU.
seed: 0
output: out/train-sim-demo
device: auto
cpu_threads: 1   # the demo machine shares 2 cores: one torch thread is far faster there
steps: 300
log_every: 10
eval_every: 100
checkpoint_every: 100
data:
  path: out/sim-demo
  split: train
  val_split: val
  batch_size: 16
  workers: 2
  val_batches: 4
  target: placement  # as recipes/train-sim.yaml, the learned result in docs/train-eval.md
model:
  input_size: [120, 160]
  image_encoder: {kind: small, channels: [16, 32, 64, 96]}
  text_encoder: {kind: minilm}
  decoder: [96, 64, 32, 16]
  head: [16]
  norm: group
  receptacle_head: true
augment:
  crop: {p: 0.5, scale: [0.5, 1.0]}
loss: {dice: 1.0, bce: 1.0, receptacles: 1.0}
optim: {kind: adamw, lr: 0.002, weight_decay: 0.0001, schedule: cosine, warmup_steps: 10}
