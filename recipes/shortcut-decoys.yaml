# The shortcut audit's build (see recipes/shortcut-opencv.yaml) with decoy holes: each sample also has 2
# regions the shape of the removed object filled where no object is (recorded in extra.decoys, not targets),
# so a filled patch no longer says where the target was.
name: shortcut-decoys
description: shortcut-opencv plus 2 decoy holes per sample
seed: 0
output: out/shortcut-decoys-build
categories: [cushion, potted plant, book, vase, alarm clock, laptop, table lamp, toaster, trash can]
shards: {max_samples: 500}
executor: {kind: local, workers: 2}
source:
  kind: coco
  annotations: out/sim-train-coco/annotations.json
  items_per_task: 512
stages:
  - stage: load
  - stage: detect
    backend: coco
  - stage: segment
    backend: coco
    dilation: 15
    max_fraction: 1.0   # sim views are close-ups: the paper's 10% limit is for photos of whole rooms
  - stage: inpaint
    backend: opencv
    method: telea
    radius: 5
    decoys: 2
