# The real-image pipeline on a fresh machine with no weights: its input is render-sim's
# with-object pictures exported as COCO (`spfactory export-coco out/sim-demo out/sim-demo-coco`,
# which `make demo` runs), its detector and segmenter are the ground truth (`coco` backends)
# and its inpainter is OpenCV's. Verification needs a real detector (see recipes/laion.yaml):
# a ground-truth detector would find every removed object again, so this recipe has none.
name: demo-build
description: load -> detect (ground truth) -> segment (ground truth) -> inpaint (OpenCV) on sim renders
seed: 0
output: out/demo-build
categories: [cushion, potted plant, book, vase, alarm clock, laptop, table lamp, toaster, trash can]
shards: {max_samples: 500}
executor: {kind: local, workers: 2}
source:
  kind: coco
  annotations: out/sim-demo-coco/annotations.json
  items_per_task: 128
  val_fraction: 0.25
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
