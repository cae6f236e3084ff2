# The learning curve behind the experiments' training budget (issue 23, point 6): how
# the validation score of each stage rises with the triplets seen, at the trainable
# depth the experiment protocols use. One loss (TL, the paper's simplest) on the world
# and size of Experiment 1, 20,000 triplets per network (Experiment 1: 10,000 coarse,
# 5,000 fine), validated
# at 10 evenly spaced checkpoints; the report draws the curve (plots/learning_curve.png)
# and says per network whether validation had stopped rising.
# Deeper or shallower training: --profile freeze16 / freeze8 (each is its own run).
# `vprbench plan protocols/learning_curve.yaml` gives the time estimate on this machine.
name: learning_curve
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
  - TL
training:
  validation: {split: auto, holdout_every: 10}
  coarse: &stage
    triplets: 20000
    params: paper
    optimizer: sgd
    lr: 0.001
    momentum: 0.9
    freeze: 12
    cache_frozen: true
    checkpoints: 10
  fine:
    <<: *stage
    r_pos: 0.4
    r_neg: 0.4
localization: {mode: hierarchical, d: 0.5}
profiles:
  freeze16:
    training.coarse.freeze: 16
    training.fine.freeze: 16
  freeze8:
    training.coarse.freeze: 8
    training.fine.freeze: 8
