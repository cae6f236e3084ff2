# Experiment 3 on 360Loc (paper Figure 9b), for users who have the dataset:
# <root>/<scene>/{mapping/,query_360/<sequence>/image/,pose/} with the pose text files
# (docs/datasets.md). Point at it with VPRBENCH_360LOC_ROOT=/path/to/360Loc or
# --set dataset.params.root=... No rooms: single-step localization; d is each scene's
# (10 m, 5 m for concourse) since localization.d is left to the environment.
# Paper set sizes (map / day, night): atrium 581 / 875, 1219; concourse 491 / 593, 514;
# hall 540 / 1123, 1061; piatrium 632 / 1008, 697. Equirectangular images are resized to
# 128x512. Fine triplets: r+ 0.4 m is denser than a 360Loc map; use metres that match it.
name: 360loc_exp3
seed: 0
dataset:
  adapter: 360loc
  environment: atrium
  params: {size: [128, 512]}
describers:
  - efficientnet-lite0
losses:
  - none
  - {coarse: none, fine: CV_TL->LT, label: curriculum}
training:
  validation: {split: holdout, holdout_every: 10}
  fine: {triplets: 50000, params: paper, lr: 0.001, freeze: 0, checkpoints: 10, r_pos: 2.0, r_neg: 2.0}
sweep:
  seeds: [0, 1, 2]                   # claims under statistics: 3 seeds per trained model
  environments: [atrium, concourse, hall, piatrium]
localization: {mode: global}
