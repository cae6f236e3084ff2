# Experiment 1 (paper Tables 4 and 5): which triplet loss fine-tunes the coarse (room) and
# fine (position) networks best. The synthetic office that mirrors COLD FR-A; train on the
# cloudy map, test on cloudy, night and sunny. One coarse and one fine model per loss
# (the seven of Table 1 and the three proposed curricula) plus the untrained baseline;
# each cell pairs loss L for both stages, so Table 5's R@1 of L runs on coarse model L.
#
# Defaults sized for a 2-core CPU (see docs/experiments.md for the measured time): 64x256 panoramas,
# 10,000 coarse and 5,000 fine triplets per network (not 50,000; the fine stage at lr
# 0.0003, not 0.001: docs/training.md, learning curves), and the first 16 of
# EfficientNet-Lite0's 18 units frozen (stem and MBConv blocks 0-14) with their outputs
# computed once (cache_frozen), so each step trains only the last MBConv block (15), the
# 1x1 head conv and GeM's p: 191 triplets/s here against 16 with every layer training
# (python benchmarks/bench_train.py --quick).
# `vprbench run protocols/exp1_losses.yaml --profile paper` trains as the paper does
# (50,000 triplets, all layers, 128x512) on a GPU machine.
name: exp1_losses
seed: 0
dataset:
  adapter: synthetic
  environment: synth-office-a
  params: {height: 64, width: 256}
map: {conditions: [cloudy]}
queries: {conditions: [cloudy, night, sunny]}
describers:
  - efficientnet-lite0
# Every loss runs with 3 seeds (training triplets and order): the claims of Tables 4
# and 5 compare each curriculum with every single loss, and one training run has no
# run-to-run variance to test against (its spread is larger than the paper's effects:
# docs/training.md). The baseline (untrained; single-step and hierarchical) is identical
# across seeds on clean images. That is 2 x 10 x 3 = 60 networks: about 2 h 20 min here
# (36 of them took 79 min of a 88-min run on 2026-12-21).
losses:
  - {name: none, seeds: [0, 1, 2]}   # the untrained (ImageNet) baseline
  - {name: TL, seeds: [0, 1, 2]}
  - {name: LE, seeds: [0, 1, 2]}
  - {name: LT, seeds: [0, 1, 2]}
  - {name: SH, seeds: [0, 1, 2]}
  - {name: BH, seeds: [0, 1, 2]}
  - {name: CL, seeds: [0, 1, 2]}
  - {name: AL, seeds: [0, 1, 2]}
  - {name: CV_TL->LT, seeds: [0, 1, 2]}
  - {name: CV_TL->BH, seeds: [0, 1, 2]}
  - {name: CV_LT->BH, seeds: [0, 1, 2]}
training:
  validation: {split: auto, holdout_every: 10}   # every 10th map image picks the checkpoint
  # Length and learning rate from the measured learning curves (docs/training.md): the
  # coarse stage levels off by 7,000-10,000 triplets at lr 0.001; the fine stage gains
  # under a point at lr 0.0003 (best at 4,000 in both seeds) and loses up to 8 at 0.001.
  coarse: &stage
    triplets: 10000
    params: paper     # each loss's margins and N from Table 4 (coarse) / Table 5 (fine)
    optimizer: sgd
    lr: 0.001
    momentum: 0.9
    freeze: 16
    cache_frozen: true
    checkpoints: 10
  fine:
    <<: *stage
    triplets: 5000
    lr: 0.0003
    checkpoints: 5
    r_pos: 0.4
    r_neg: 0.4
localization: {mode: hierarchical, d: 0.5}
profiles:
  paper:
    dataset.params: {height: 128, width: 512}
    training.coarse.triplets: 50000
    training.fine.triplets: 50000
    training.coarse.freeze: 0
    training.fine.freeze: 0
    training.fine.lr: 0.001   # the paper's, for every stage
    training.coarse.checkpoints: 10
    training.fine.checkpoints: 10
