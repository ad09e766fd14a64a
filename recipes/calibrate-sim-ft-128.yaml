# Per-category thresholds for the 128-home model on upward surfaces (docs/train-eval.md: Per-category
# thresholds), chosen for TrP on 12 calibration homes rendered apart from train and val:
#   spfactory render-sim recipes/sim-train.yaml --set seed=5 --set source.scenes=12 --set source.val_scenes=0 \
#     --set source.scene_prefix=calib --set output=out/sim-calib
#   spfactory calibrate recipes/calibrate-sim-ft-128.yaml
# then score them on the val homes: recipes/eval-sim.yaml with the `thresholds:` line of its comment.
# About 2 minutes on 2 cores (3471 views; the render 1.1 minutes).
name: calibrate-sim-ft-128
description: per-category thresholds of the 128-home CLIP-UNet, chosen for TrP on 12 calibration homes.
output: out/calibrate-sim-ft-128
cpu_threads: 2
data: {path: out/sim-calib, split: train}
metrics: {receptacles: table5, min_component: 0.005, iot_threshold: 0.5}
model: {checkpoint: out/train-sim-ft-128/model, surfaces_only: true}
calibrate: {maximise: trp, grid: [0.3, 0.5, 0.7, 0.8, 0.9, 0.95, 0.98], min_samples: 30}
