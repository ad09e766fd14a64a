# The small-encoder row of the learned result (docs/train-eval.md): recipes/train-sim.yaml with the
# small CPU encoder trained from scratch instead of the pretrained one, for 6000 steps (checkpoints
# every 1000: the learning curve in docs/train-eval.md evaluates them). About 16 minutes on 2 quiet
# CPU cores. Then: spfactory eval recipes/eval-sim.yaml (its row).
base: train-sim.yaml
name: train-sim-small
description: Small-encoder CLIP-UNet (placement target, receptacle head) on 32 simulated homes, CPU.
output: out/train-sim-small
cpu_threads: 1   # the demo machine shares 2 cores: one torch thread is far faster there
steps: 6000
checkpoint_every: 1000
keep_checkpoints: 6
model:
  image_encoder: {kind: small, channels: [16, 32, 64, 96]}
