# A few hundred synthetic tabletop pictures in seconds: try the shard format or a training loop.
name: synthetic-demo
seed: 0
output: out/synthetic-demo
categories: [vase, book, laptop]
shards: {max_samples: 50}
executor: {kind: local, workers: 2}
source:
  kind: synthetic
  samples: 300
  samples_per_task: 50
  val_fraction: 0.2
stages:
  - stage: draw_tabletop
    size: 128
  - stage: object_area
    min_fraction: 0.002
    max_fraction: 0.08
