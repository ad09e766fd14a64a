# The 256-home model (docs/train-eval.md): the 128-home model (recipes/train-sim-ft-128.yaml) fine-tuned 4000 more
# steps at half the learning rate (a fresh cosine schedule) on 256 train homes. First render and train what it
# builds on (recipes/train-sim-ft-128.yaml's header), then `spfactory render-sim recipes/sim-more3.yaml` and this:
# about an hour on 2 cores of a machine 2.5x faster than the one of the README's 33-minute figure.
base: train-sim-ft.yaml
name: train-sim-ft-256
description: the 128-home model fine-tuned 4000 more steps on 256 simulated homes, CPU.
output: out/train-sim-ft-256
init: out/train-sim-ft-128/model
steps: 4000
data:
  path: [out/sim-train, out/sim-more, out/sim-more2, out/sim-more3]
optim: {lr: 0.001, warmup_steps: 100}
