# What `make demo` runs: paired Semantic Placement views of 4 procedural rooms, rendered in
# SAPIEN on the CPU (no GPU, no weights), 3 rooms for train and 1 for val: polar views around
# each object, and 30 frames of one frontier-exploration run per room.
name: sim-demo
description: Polar and frontier-exploration views of 4 simulated rooms; a minute or two on 2 cores.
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
  - stage: render_views
    width: 320
    height: 240
    fov_deg: 60
    # the paper keeps views where the object covers >= 5% of the frame; at real sizes a 15 cm vase
    # seen from 0.7 m at 60 deg covers about 2%, so the demo keeps more of the small things
    polar: {radii: [0.5, 1.0, 1.5, 2.0], theta_step_deg: 10, min_coverage: 0.02}
    frontier: {runs: 1, frames: 30, categories_per_frame: 1, prefer_in_view: true}
