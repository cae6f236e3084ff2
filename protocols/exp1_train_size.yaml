# Experiment 1, training-set size (paper Figure 5): the best loss of each stage (paper:
# coarse CV_TL->BH, fine CV_TL->LT) trained on 25 ... all map images, subsampled evenly
# along the trajectory; the map used for localization is the same subset, as in the paper
# (the training images and their descriptors form the visual map). Baseline included.
name: exp1_train_size
seed: 0
dataset:
  adapter: synthetic
  environment: synth-office-a
  params: {height: 64, width: 256}
map: {conditions: [cloudy]}
queries: {conditions: [cloudy, night, sunny]}
describers:
  - efficientnet-lite0
losses:
  - none
  - {coarse: CV_TL->BH, fine: CV_TL->LT, label: curriculum}
training:
  # as Experiment 1 (protocols/exp1_losses.yaml): lengths and rates from the learning curves
  coarse: &stage {triplets: 10000, params: paper, lr: 0.001, freeze: 16, cache_frozen: true, checkpoints: 10}
  fine: {<<: *stage, triplets: 5000, lr: 0.0003, checkpoints: 5}
sweep:
  # 3 seeds for the baseline and the curriculum pair (the claim's rows): 24 networks
  # instead of 8, about 3x the single-seed run's training time (estimated from the
  # network count, not measured in this session); untrained cells only repeat the search.
  seeds: [0, 1, 2]
  train_size: [25, 50, 100, 200, all]
  train_sampling: even
localization: {mode: hierarchical, d: 0.5}
profiles:
  paper:
    dataset.params: {height: 128, width: 512}
    training.coarse.triplets: 50000
    training.fine.triplets: 50000
    training.coarse.freeze: 0
    training.fine.freeze: 0
    training.fine.lr: 0.001   # the paper's, for every stage
