# Training data for the learned result (docs/train-eval.md): 40 procedural homes of 2-3 rooms (32 train,
# 8 held out for val: the split is by scene, no home is in both), 160x120.
# - polar views around every object, aimed so the object lands anywhere in the frame
#   (aim_spread 0.8), not in the middle: a model cannot score by painting the centre;
# - robot-eye views from 2 frontier-exploration runs per home, 60 frames each, asked about the
#   categories the frame shows first (prefer_in_view), so that these views are about a third of
#   the data; a frame that shows none of the category is kept: its target is every valid surface
#   in view.
# Every instance of the asked category is hidden in every view. About 9 minutes on 2 cores;
# then `spfactory train recipes/train-sim.yaml`. (The paper's cameras: polar.aim_spread 0.)
name: sim-train
description: Off-centre polar and robot-eye frontier views of 40 simulated homes (32 train, 8 val), 160x120.
seed: 1
output: out/sim-train
categories: [cushion, potted plant, book, vase, alarm clock, laptop, table lamp, toaster, trash can]
shards: {max_samples: 500, max_megabytes: 256}
executor: {kind: local, workers: 2}
source:
  kind: sim_rooms
  scenes: 40
  val_scenes: 8
  objects_per_scene: 10
  rooms: [2, 3]
stages:
  - stage: render_views
    width: 160
    height: 120
    fov_deg: 60
    polar: {radii: [0.75, 1.5], theta_step_deg: 45, min_coverage: 0.01, aim_spread: 0.8}
    frontier: {runs: 2, frames: 60, categories_per_frame: 2, prefer_in_view: true}
