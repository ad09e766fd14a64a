# What `make demo` runs: paired Semantic Placement views of 4 procedural rooms, rendered in
# SAPIEN on the CPU (no GPU, no weights), 3 rooms for train and 1 for val.
name: sim-demo
description: Polar views around each object of 4 simulated rooms; under a minute on 2 cores.
seed: 0
output: out/sim-demo
categories: [cushion, potted plant, book, vase, alarm clock, laptop, table lamp, toaster, trash can]
shards: {max_samples: 200, max_megabytes: 256}
executor: {kind: local, workers: 2}
source:
  kind: sim_rooms
  scenes: 4
  val_scenes: 1
  objects_per_scene: 6
stages:
  - stage: render_polar
    width: 320
    height: 240
    fov_deg: 60
    radii: [0.5, 1.0, 1.5, 2.0]
    theta_step_deg: 10
    min_coverage: 0.05
