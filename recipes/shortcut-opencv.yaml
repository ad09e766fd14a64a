# The inpainting shortcut audit's build (docs/train-eval.md): the real-image pipeline with its weight-free
# backends on render-sim's with-object views: ground-truth detect and segment (dilated 15 px, as the
# paper's code), OpenCV inpainting. Its input is `spfactory export-coco out/sim-train out/sim-train-coco`;
# `spfactory audit` on this recipe gives PSNR/SSIM against the true empty renders and, with its inpainted
# twin of out/sim-train, the shortcut gap. recipes/shortcut-*.yaml are the same with a mitigation.
name: shortcut-opencv
description: ground-truth detect + segment, OpenCV (Telea) inpainting of sim renders, no mitigation
seed: 0
output: out/shortcut-opencv-build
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
