# The inpainting shortcut audit (`spfactory audit`, docs/train-eval.md): the probe model, trained once per
# input kind with everything else equal (keys, target, steps, seed). Default: the true empty renders of
# out/sim-train; the inpainted twin of the same views: --set data.path=out/shortcut-opencv
# --set output=out/shortcut-train-opencv. The `object` target: the only one real (inpainted) photos have.
# Group norm and the receptacle head as in recipes/train-sim.yaml; 1200 steps: about 6 minutes alone on 2 quiet
# cores (3.4 steps/s); two side by side on a machine busy with other work took 19-21 minutes each.
name: shortcut-train
description: Small-encoder CLIP-UNet probe (object target) for the inpainting shortcut audit, CPU.
seed: 0
output: out/shortcut-train-empty
device: auto
cpu_threads: 1
steps: 1200
log_every: 50
checkpoint_every: 1200
keep_checkpoints: 1
data:
  path: out/sim-train
  split: train
  val_split: val
  batch_size: 16
  workers: 1
  shuffle_buffer: 512
  val_batches: 5
  target: object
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
