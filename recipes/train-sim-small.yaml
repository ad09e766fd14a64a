# The small-encoder row of the learned result (docs/train-eval.md): CLIP-UNet with the small CPU encoder, trained on the 32 train homes of
# out/sim-train (`spfactory render-sim recipes/sim-train.yaml`), validated on its 8 held-out homes.
# - target: placement, every valid surface in view for the category (a dense answer; the paper's
#   `object` target is one right answer out of many, and where the object is out of view it is
#   the placement label anyway);
# - group norm (batch norm's running statistics miss the category-conditioned features at
#   inference: the model predicted nothing), an auxiliary receptacle head (which receptacle each
#   pixel shows: a dense signal; at 2000 steps RSP 41 -> 51 on val), large random crops;
# - 6000 steps, checkpoints every 1000 (the learning curve in docs/train-eval.md evaluates them).
# About 16 minutes on 2 quiet CPU cores. Then: spfactory eval recipes/eval-sim.yaml (its row).
# The learned result itself uses the pretrained encoder: recipes/train-sim.yaml
name: train-sim-small
description: Small-encoder CLIP-UNet (placement target, receptacle head) on 32 simulated homes, CPU.
seed: 0
output: out/train-sim-small
device: auto
cpu_threads: 1   # the demo machine shares 2 cores: one torch thread is far faster there
steps: 6000
log_every: 25
eval_every: 500
checkpoint_every: 1000
keep_checkpoints: 6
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
  image_encoder: {kind: small, channels: [16, 32, 64, 96]}
  text_encoder: {kind: minilm}
  decoder: [96, 64, 32, 16]
  head: [16]
  norm: group
  receptacle_head: true
augment:
  crop: {p: 0.5, scale: [0.5, 1.0]}
loss: {dice: 1.0, bce: 1.0, receptacles: 1.0}
optim: {kind: adamw, lr: 0.002, weight_decay: 0.0001, schedule: cosine, warmup_steps: 50}
