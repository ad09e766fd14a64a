# The robot measured over many homes (issue 12, point 5; docs/embodied.md#results): embodied-demo.yaml's
# robot and policy in 30 procedural 3-room homes, one episode in each, drawn apart from every other home
# set (their ids start with "homes"). The 4 homes of `--set scenes.rooms=3` are too few to tell 30% from
# 70% (one episode moves the figure by 10 points). 9-12 minutes per predictor on 2 quiet cores; compare
# predictors on the same homes:
#   spfactory eval-embodied recipes/embodied-homes.yaml                      # the oracle
#   spfactory eval-embodied recipes/embodied-homes.yaml --set predictor.method=clip_unet \
#     --set predictor.checkpoint=out/train-sim-ft/model --set output=out/embodied-homes-clip-unet
# A second held-out set of 30 homes: --set seed=7 --set scenes.prefix=homesb (docs/embodied.md#results).
base: embodied-demo.yaml
name: embodied-homes
description: Oracle-SP embodied placement in 30 procedural 3-room homes, one episode each; 9-12 minutes on 2 cores.
output: out/embodied-homes
seed: 3
episodes: 30
scenes: {count: 30, rooms: 3, prefix: homes}
