# 32 more training homes for the fine-tuned result (docs/train-eval.md): recipes/sim-train.yaml's
# homes and views with another seed, all train (no val: the held-out homes stay sim-train's 8),
# their scene ids prefixed so they cannot collide with sim-train's. About 8 minutes on 2 cores;
# then `spfactory train recipes/train-sim-ft.yaml`, which trains on both runs.
base: sim-train.yaml
name: sim-more
description: 32 more simulated homes (train only) in sim-train's views, another seed, 160x120.
seed: 2
output: out/sim-more
source: {scenes: 32, val_scenes: 0, scene_prefix: more}
