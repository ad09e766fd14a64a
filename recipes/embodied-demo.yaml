# What `make demo` ends with: a Stretch robot in SAPIEN places a held object where the oracle SP
# predictor (the simulator's true placement mask) says it belongs (appendix E's modular policy).
name: embodied-demo
description: Oracle-SP embodied placement in 4 procedural rooms; about a minute on 2 cores.
output: out/embodied-demo
seed: 0
categories: [cushion, potted plant, book, vase, alarm clock, laptop, table lamp, toaster, trash can]
predictor: {method: oracle}
episodes: 10
workers: 2
videos: 2
scenes: {count: 4, rooms: 1, objects_per_scene: 4}  # or {source: {kind: mesh_scenes, folder: my-scenes}}
env: {width: 320, height: 240, fov_deg: 42}
# sp_min_share 0.8: a map cell counts as SP where at least 80% of the points seen in it were predicted
# SP. A learned model paints a wrong receptacle in some views and not in others, a right one in most:
# 0.8 was chosen on 40 episodes in 18 homes and measured on 30 others (docs/embodied.md#results).
# The paper's map, 0, counts any predicted point.
policy: {explore_steps: 250, max_steps: 600, max_seconds: 300, sp_min_share: 0.8}
