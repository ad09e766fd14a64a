# The inpainting shortcut audit's evaluation (docs/train-eval.md): a probe model of recipes/train-shortcut.yaml
# on the 8 held-out homes of out/sim-train (val split, by scene), with the input-blind baselines of every sim
# eval report (the ground truth as prediction first). Run once per (model, input): true empty inputs are
# out/sim-train, inpainted ones its twin, e.g. --set data.path=out/shortcut-opencv
# --set methods.0.checkpoint=out/shortcut-train-opencv/model --set output=out/shortcut-eval/opencv-on-inpainted.
name: shortcut-eval
description: A shortcut-audit probe model and the input-blind baselines on held-out simulated homes.
output: out/shortcut-eval/empty-on-empty
cpu_threads: 1
data: {path: out/sim-train, split: val, limit: 1100}  # half of the held-out views: 1-2 min per model on a busy machine
metrics: {receptacles: table5, min_component: 0.005, iot_threshold: 0.5}
examples: {count: 6, stride: 37}
category_swap: {samples: 32}
methods:
  - {method: clip_unet, checkpoint: out/shortcut-train-empty/model, label: CLIP-UNet probe}
  - {method: centre, fraction: 0.05, label: Centre ellipse (5%)}
  - {method: surfaces}
  - {method: full}
  - {method: empty}
