# A second, larger test: 24 homes rendered for this test only, never used to train a model or choose a threshold
# (docs/train-eval.md: the per-category thresholds). Render them, calibrate both models on the 12 calibration
# homes (recipes/calibrate-sim-ft-128.yaml's comment renders those), then score:
#   spfactory render-sim recipes/sim-train.yaml --set seed=6 --set source.scenes=24 --set source.val_scenes=0 \
#     --set source.scene_prefix=test --set output=out/sim-test                       # 7098 views, 2 minutes
#   spfactory calibrate recipes/calibrate-sim-ft-128.yaml
#   spfactory eval recipes/eval-sim-test.yaml                                         # 7.6 minutes on 2 cores
# Another model is one more entry under methods: (e.g. out/train-sim-ft-256/model after
# recipes/train-sim-ft-256.yaml, with thresholds from the calibration recipe with --set model.checkpoint=...).
# 72 more homes (seed 7, 20811 views) narrow the intervals of the comparison about 1.7x:
#   spfactory render-sim recipes/sim-train.yaml --set seed=7 --set source.scenes=72 --set source.val_scenes=0 \
#     --set source.scene_prefix=test2 --set output=out/sim-test2
#   spfactory eval recipes/eval-sim-test.yaml --set data.path=out/sim-test2 --set output=out/eval-sim-test2
name: eval-sim-test
description: TrP / RSP / RSR on 24 simulated homes held out from training and from the choice of thresholds; every CLIP-UNet on upward surfaces.
output: out/eval-sim-test
cpu_threads: 2
data: {path: out/sim-test, split: train}
metrics: {receptacles: table5, min_component: 0.005, iot_threshold: 0.5}
examples: {count: 10, stride: 37}
compare: {against: Prior+Detector (oracle)}   # each method minus the baseline, with a 95% interval over the homes
methods:
  - {method: clip_unet, checkpoint: out/train-sim-ft-128/model, surfaces_only: true, thresholds: out/calibrate-sim-ft-128/thresholds.json, label: "CLIP-UNet 128 homes, per-category thresholds"}
  - {method: clip_unet, checkpoint: out/train-sim-ft-128/model, surfaces_only: true, label: "CLIP-UNet 128 homes, threshold 0.5"}
  - {method: prior_detector, priors: table6, detector: oracle, label: Prior+Detector (oracle)}
  - {method: prior_detector, priors: table5, detector: oracle, label: "Upper bound: oracle receptacles, Table 5"}
  - {method: centre, fraction: 0.05, label: Centre ellipse (5%)}
  - {method: surfaces}
  - {method: full}
  - {method: empty}
