name: exp2_robustness
description: ''
seed: 0
device: auto
dataset:
  adapter: synthetic
  environment: synth-office-a
  params:
    height: 64
    width: 256
map:
  conditions:
  - cloudy
  sequences: null
queries:
  conditions:
  - cloudy
  - night
  - sunny
  sequences: null
describers:
- coarse:
    name: efficientnet-lite0
    conf: {}
  fine:
    name: efficientnet-lite0
    conf: {}
  label: null
losses:
- coarse: none
  fine: none
  label: null
  seeds: null
- coarse: CV_TL->BH
  fine: CV_TL->LT
  label: curriculum
  seeds: null
training:
  coarse:
    triplets: 10000
    params: paper
    batch_size: null
    optimizer: sgd
    lr: 0.001
    momentum: 0.9
    weight_decay: 0.0
    freeze: 16
    bn: frozen
    cache_frozen: true
    checkpoints: 10
    sampler: room
    r_pos: 0.4
    r_neg: 0.4
    adapt_radius: true
  fine:
    triplets: 5000
    params: paper
    batch_size: null
    optimizer: sgd
    lr: 0.0003
    momentum: 0.9
    weight_decay: 0.0
    freeze: 16
    bn: frozen
    cache_frozen: true
    checkpoints: 5
    sampler: room
    r_pos: 0.4
    r_neg: 0.4
    adapt_radius: true
  validation:
    split: auto
    holdout_every: 10
sweep:
  perturbations:
  - name: gaussian_noise
    levels:
    - 0
    - 10
    - 20
    - 30
    - 50
    apply_to: both
    params: {}
  - name: occlusion
    levels:
    - 0
    - 32
    - 64
    - 128
    apply_to: both
    params:
      relative_to: 512
  - name: motion_blur
    levels:
    - 1
    - 3
    - 7
    - 11
    apply_to: both
    params:
      relative_to: 512
  train_size:
  - all
  train_sampling: even
  environments: null
  seeds:
  - 0
  - 1
  - 2
  zip: []
  reference: efficientnet-lite0
  workers: 2
  suite: null
localization:
  mode: hierarchical
  d: 0.5
  h1: 0.5
  h2: 0.1
  confidence:
    kind: softmax-median
    temperature: 0.075
  k: 5
  index:
    kind: exact
    m: 32
    ef_construction: 40
    ef_search: 64
    nlist: null
    nprobe: 16
describe:
  backend: auto
  threads: null
outputs:
  dir: results
  per_query: csv
  plots: true
gate: null
profiles:
  paper:
    dataset.params:
      height: 128
      width: 512
    training.coarse.triplets: 50000
    training.fine.triplets: 50000
    training.coarse.freeze: 0
    training.fine.freeze: 0
    training.fine.lr: 0.001
