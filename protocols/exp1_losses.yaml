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
# The rows the paper's claims rest on run with 3 seeds (training triplets and order):
# the baseline (untrained; single-step and hierarchical, identical across seeds on clean
# images), the best single loss (LT: the paper's best single loss on the coarse stage,
# within 0.01 of SH on the fine one) and the three curricula. That is 2 x (6 + 4 x 3) = 36
# networks instead of 20: about 1.8x the single-seed run's training time (estimated from
# the network count; not measured in this session; the paper's N = 4 for most losses,
# against 8 before, also means twice the steps of half the size for those networks).
losses:
  - {name: none, seeds: [0, 1, 2]}   # the untrained (ImageNet) baseline
  - TL
  - LE
  - {name: LT, seeds: [0, 1, 2]}
  - SH
  - BH
  - CL
  - AL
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
