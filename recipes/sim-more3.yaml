# 128 more train homes (seed 4, scene ids more3-*), for the 256-home model (recipes/train-sim-ft-256.yaml:
# out/sim-train's 32 train homes + out/sim-more's 32 + out/sim-more2's 64 + these 128). About 12 minutes on 2
# cores of a machine 2.5x faster than the one of the README's 33-minute figure.
base: sim-more.yaml
name: sim-more3
description: 128 more simulated homes (train only) in sim-train's views, seed 4, 160x120.
seed: 4
output: out/sim-more3
source: {scenes: 128, val_scenes: 0, scene_prefix: more3}
