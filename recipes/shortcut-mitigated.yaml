# The shortcut audit's build (see recipes/shortcut-opencv.yaml) with every mitigation: 2 decoy holes per
# sample, 5 px dilation with a 6 px feathered fill, and two weight-free inpainters mixed (OpenCV Telea and
# Navier-Stokes, half each).
name: shortcut-mitigated
description: decoys + feathering + a mixture of OpenCV Telea and Navier-Stokes
seed: 0
output: out/shortcut-mitigated-build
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
    backend: mixture
    decoys: 2
    feather: 6
    choices:
      - {backend: opencv, method: telea, radius: 5, weight: 1}
      - {backend: opencv, method: ns, radius: 5, weight: 1}
