# Experiment 3 on COLD (paper Figure 9a), for users who have the dataset in the layout the
# authors' code prepares: <root>/<ENV>/{Train,RepImages,Validation,TestCloudy,TestNight,
# TestSunny}/<room>/<name>_x<X>_y<Y>_a<A>.jpeg (docs/datasets.md). Point at it with
# VPRBENCH_COLD_ROOT=/path/to/COLD or --set dataset.params.root=/path/to/COLD.
# Paper set sizes (map / tests): FR-A 556 / 2595, 2707, 2114; FR-B 560 / 2008, 1797;
# SA-A 586 / 2774, 2267; SA-B 321 / 836, 870, 872. d = 0.5 m; the paper's full training.
name: cold_exp3
seed: 0
dataset:
  adapter: cold
  environment: FR-A
  params: {size: [128, 512]}
describers:
  - efficientnet-lite0
losses:
  - none
  - {coarse: CV_TL->BH, fine: CV_TL->LT, label: curriculum}
training:
  validation: {split: auto}          # COLD's Validation set picks the checkpoint
  coarse: &stage {triplets: 50000, params: paper, lr: 0.001, freeze: 0, checkpoints: 10}
  fine: *stage
sweep:
  seeds: [0, 1, 2]                   # claims under statistics: 3 seeds per trained model
  environments: [FR-A, FR-B, SA-A, SA-B]
localization: {mode: hierarchical, d: 0.5}
