# Experiment 3 (paper Figure 9): generalization across environments. For each synthetic
# environment, the best loss of each stage (paper: coarse CV_TL->BH, fine CV_TL->LT) is
# trained on that environment's map and compared with the untrained baseline: the three
# offices/labs hierarchically (room, then position) and the open courtyard single-step
# (mode auto picks it: the courtyard has no rooms, so only a fine model is trained).
# Conditions per environment are the environment's own (map: its first condition).
name: exp3_environments
seed: 0
dataset:
  adapter: synthetic
  environment: synth-office-a
  params: {height: 64, width: 256}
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
  # 3 seeds for the baseline and the curriculum pair (the claim's rows): 21 networks
  # instead of 7, about 3x the single-seed run's training time (estimated from the
  # network count, not measured in this session); untrained cells only repeat the search.
  seeds: [0, 1, 2]
  environments: [synth-office-a, synth-office-b, synth-lab-a, synth-courtyard]
localization: {mode: auto, d: 0.5}
profiles:
  paper:
    dataset.params: {height: 128, width: 512}
    training.coarse.triplets: 50000
    training.fine.triplets: 50000
    training.coarse.freeze: 0
    training.fine.freeze: 0
    training.fine.lr: 0.001   # the paper's, for every stage
