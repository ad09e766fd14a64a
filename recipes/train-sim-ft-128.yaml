# The 128-home model (docs/train-eval.md, docs/embodied.md: the best on upward surfaces, TrP 43.4 / RSP 81.6, and
# 80-100% of the oracle's success on the robot): recipes/train-sim-ft.yaml's model fine-tuned 4000 more steps at
# half the learning rate (a fresh cosine schedule) on 128 train homes. First render and train what it builds on:
#   spfactory render-sim recipes/sim-train.yaml && spfactory render-sim recipes/sim-more.yaml
#   spfactory render-sim recipes/sim-more2.yaml && spfactory train recipes/train-sim-ft.yaml
# then this: about 55 minutes on 2 cores of a machine 2.5x faster than the one of the README's 33-minute figure.
base: train-sim-ft.yaml
name: train-sim-ft-128
description: recipes/train-sim-ft.yaml's model fine-tuned 4000 more steps on 128 simulated homes, CPU.
output: out/train-sim-ft-128
init: out/train-sim-ft/model
steps: 4000
data:
  path: [out/sim-train, out/sim-more, out/sim-more2]
optim: {lr: 0.001, warmup_steps: 100}
