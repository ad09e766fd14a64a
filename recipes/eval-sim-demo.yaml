# What `make demo` prints: the CLIP-UNet of recipes/train-sim-demo.yaml against the baselines on
# the held-out room of the demo renders (out/sim-demo, val split). Under a minute on 2 cores.
name: eval-sim-demo
description: TrP / RSP / RSR of the demo model and the baselines on the demo's val room.
output: out/eval-sim-demo
cpu_threads: 1
data: {path: out/sim-demo, split: val}
examples: {count: 8, stride: 29}
# every sample's input and each method's mask in out/eval-sim-demo/predictions/ (6 MB; the input of
# `spfactory study create`, docs/study.md)
save_predictions: true
methods:
  - {method: clip_unet, checkpoint: out/train-sim-demo/model, label: CLIP-UNet (small encoder)}
  - {method: prior_detector, priors: table6, detector: oracle, label: Prior+Detector (oracle)}
  - {method: centre, fraction: 0.05, label: Centre ellipse (5%)}
  - {method: surfaces}
  - {method: full}
  - {method: empty}
