# The paper's simulated data by its counts (appendix A.2): 135 train and 33 val scenes, 8 object
# categories, polar views around every object (r in {0.5, 1, 1.5, 2} m, theta every 10 deg,
# kept at >= 5% coverage) plus 3 frontier-exploration runs per scene from random starts, 250
# frames sampled from each, no coverage filter. The paper renders HSSD houses in Habitat; here
# the scenes are procedural homes of 4-6 rooms (to render real HSSD scenes, swap the source for
# `habitat_scenes`, see docs/simulator.md). Which 8 of the 9 categories the paper used is not said:
# trash cans are left out here because appendix Table 5 gives them no receptacle, so RSP/RSR
# cannot score them. 640x480 is the Stretch head camera of the embodied evaluation.
# One difference on purpose: the polar cameras are aimed so the object lands anywhere in the
# frame (render_views' default aim_spread 0.8); the paper's cameras look at the object's
# centroid, which puts every target in the middle: `--set stages.render_views.polar.aim_spread=0`.
# `make bench` measures samples per scene and samples/s and projects this recipe's wall time.
name: hssd-like
description: HSSD-scale render-sim data (168 scenes, 135 train / 33 val), polar + frontier views, 640x480.
seed: 0
output: out/hssd-like
categories: [cushion, potted plant, book, vase, alarm clock, laptop, table lamp, toaster]
shards: {max_samples: 1000, max_megabytes: 1024}
executor: {kind: local, workers: 2}
source:
  kind: sim_rooms
  scenes: 168
  val_scenes: 33
  rooms: [4, 6]  # homes: 5-6 rooms take ~240-360 exploration steps to 90%, enough for 250 frames
  objects_per_scene: 30
stages:
  - stage: render_views
    width: 640
    height: 480
    fov_deg: 60
    polar: {radii: [0.5, 1.0, 1.5, 2.0], theta_step_deg: 10, min_coverage: 0.05}
    frontier: {runs: 3, frames: 250, target_coverage: 0.9, categories_per_frame: 1}
