# The shortcut audit's build (see recipes/shortcut-opencv.yaml) with a tight hole, blended in: masks dilated
# 5 px instead of 15, and the fill feathered over 6 px around the hole (no hard seam).
name: shortcut-feather
description: shortcut-opencv with 5 px dilation and a 6 px feathered fill
seed: 0
output: out/shortcut-feather-build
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
    dilation: 5
    max_fraction: 1.0   # sim views are close-ups: the paper's 10% limit is for photos of whole rooms
  - stage: inpaint
    backend: opencv
    method: telea
    radius: 5
    feather: 6
