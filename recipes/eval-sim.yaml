# The learned result (docs/train-eval.md): CLIP-UNet (trained by recipes/train-sim.yaml) against the paper's
# baselines on the 8 held-out homes of out/sim-train (val split, by scene). CPU, about a minute.
# Every report starts with the ground truth scored as a prediction (the metrics' self-check).
# The centre ellipse's 5% is fixed, not tuned on these results. Prior+Detector with Table 5 priors
# and the oracle detector predicts the metric's own labels: it is what a perfect segmenter of the
# valid surfaces would score, an upper bound, not a baseline.
# `--set methods.0.surfaces_only=true` keeps the model's mask to upward-facing surfaces, as Prior+Detector's
# mask is (the same geometry for both; TrP +2-3 in docs/train-eval.md, RSP and RSR unchanged).
# `--set methods.0.thresholds=out/calibrate-sim-ft-128/thresholds.json` (with that checkpoint and surfaces_only)
# cuts each category at its own threshold, chosen on other homes by `spfactory calibrate recipes/calibrate-sim-ft-128.yaml`.
# The VLM baselines need an OpenAI-compatible server: add e.g.
#   - {method: vlm, prompt: gpt4v, base_url: http://localhost:8000/v1, model: llava-hf/llava-1.5-7b-hf}
name: eval-sim
description: TrP / RSP / RSR on held-out simulated rooms.
output: out/eval-sim
cpu_threads: 1
data: {path: out/sim-train, split: val}
metrics: {receptacles: table5, min_component: 0.005, iot_threshold: 0.5}
examples: {count: 10, stride: 37}
compare: {against: Prior+Detector (oracle)}   # each method minus the baseline, with a 95% interval over the homes
methods:
  - {method: clip_unet, checkpoint: out/train-sim/model, label: CLIP-UNet (EfficientNet-Lite0)}
  - {method: prior_detector, priors: table6, detector: oracle, label: Prior+Detector (oracle)}
  - {method: prior_detector, priors: table5, detector: oracle, label: "Upper bound: oracle receptacles, Table 5"}
  - {method: centre, fraction: 0.05, label: Centre ellipse (5%)}
  - {method: surfaces}
  - {method: full}
  - {method: empty}
