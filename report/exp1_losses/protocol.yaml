name: exp1_losses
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
  seeds:
  - 0
  - 1
  - 2
- coarse: TL
  fine: TL
  label: null
  seeds:
  - 0
  - 1
  - 2
- coarse: LE
  fine: LE
  label: null
  seeds:
  - 0
  - 1
  - 2
- coarse: LT
  fine: LT
  label: null
  seeds:
  - 0
  - 1
  - 2
- coarse: SH
  fine: SH
  label: null
  seeds:
  - 0
  - 1
  - 2
- coarse: BH
  fine: BH
  label: null
  seeds:
  - 0
  - 1
  - 2
- coarse: CL
  fine: CL
  label: null
  seeds:
  - 0
  - 1
  - 2
- coarse: AL
  fine: AL
  label: null
  seeds:
  - 0
  - 1
  - 2
- coarse: CV_TL->LT
  fine: CV_TL->LT
  label: null
  seeds:
  - 0
  - 1
  - 2
- coarse: CV_TL->BH
  fine: CV_TL->BH
  label: null
  seeds:
  - 0
  - 1
  - 2
- coarse: CV_LT->BH
  fine: CV_LT->BH
  label: null
  seeds:
  - 0
  - 1
  - 2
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
  perturbations: []
  train_size:
  - all
  train_sampling: even
  environments: null
  seeds: null
  zip: []
  reference: null
  workers: 1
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
    training.coarse.checkpoints: 10
    training.fine.checkpoints: 10
