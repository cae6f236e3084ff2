# Experiment 2 (paper Figures 6-8): robustness of the fine-tuned coarse and fine models to
# Gaussian noise, black column occlusions and horizontal motion blur, against the untrained
# baseline. Synthetic office (mirrors FR-A), map cloudy, queries cloudy/night/sunny. As in
# the authors' code, every effect is applied to the map and the queries ("both"); level 0
# (kernel 1) is the clean image and shares its descriptors with every clean cell.
#
# The fine-tuned pair is Experiment 1's best by the paper (coarse CV_TL->BH, fine
# CV_TL->LT), trained as in exp1_losses.yaml; sized for a 2-core CPU (see docs/experiments.md).
name: exp2_robustness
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
  # 3 seeds (training and perturbation draws). To keep the cost near 2x the single-seed
  # run, the sweep has 10 non-identity levels (was 15): 1 + 3 x 10 = 31 distinct image
  # sets to describe per model instead of 16 (1.9x; estimated from the counts, not
  # measured in this session), and 6 networks instead of 2.
  seeds: [0, 1, 2]
  perturbations:
    - {name: gaussian_noise, levels: [0, 10, 20, 30, 50], apply_to: both}
    # occlusion and blur levels are pixels of the paper's 512-column COLD panoramas
    # (relative_to: 512, vprbench.perturb.builtins.PAPER_WIDTH), scaled to the run's width:
    # at 64x256, 128 columns @ 512 are 64 columns here (a quarter of the panorama, as in
    # the paper), and a 3-px kernel @ 512 is below one 3-px kernel here (the clean image)
    - {name: occlusion, levels: [0, 32, 64, 128], params: {relative_to: 512}, apply_to: both}
    - {name: motion_blur, levels: [1, 3, 7, 11], params: {relative_to: 512}, apply_to: both}
  reference: efficientnet-lite0      # CE = AUC(model) / AUC(untrained baseline)
  workers: 2
localization: {mode: hierarchical, d: 0.5}
profiles:
  paper:
    dataset.params: {height: 128, width: 512}
    training.coarse.triplets: 50000
    training.fine.triplets: 50000
    training.coarse.freeze: 0
    training.fine.freeze: 0
    training.fine.lr: 0.001   # the paper's, for every stage
