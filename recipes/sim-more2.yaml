# 64 more train homes (seed 3, scene ids more2-*), for the 128-home model (recipes/train-sim-ft-128.yaml:
# out/sim-train's 32 train homes + out/sim-more's 32 + these 64). About 8 minutes on 2 cores of a machine
# 2.5x faster than the one of the README's 33-minute figure; 18865 samples.
base: sim-more.yaml
name: sim-more2
description: 64 more simulated homes (train only) in sim-train's views, seed 3, 160x120.
seed: 3
output: out/sim-more2
source: {scenes: 64, val_scenes: 0, scene_prefix: more2}
