# The example plug-in end to end: a tiny trainable CNN (tiny_model.py, with a helper
# module tiny_layers.py) and a custom loss (tiny_loss.py), both loaded from this folder
# without PYTHONPATH. Untrained (loss none) and fine-tuned cells, swept over Gaussian
# noise; `vprbench bless` / `vprbench gate` work on its results like on any run.
#
#   vprbench run examples/tiny_plugin/protocol.yaml
name: tiny-plugin
seed: 0
dataset:
  adapter: synthetic
  environment: synth-office-a
  params: {height: 32, width: 128, map_spacing: 1.0, query_spacing: 1.0}
queries:
  conditions: [cloudy, night]
describers:
  - tiny_model:TinyCNN
losses:
  - none
  - {name: tiny_loss:SoftMarginTriplet, scale: 4.0, label: SMT}
training:
  coarse: {triplets: 64, batch_size: 8, checkpoints: 2, lr: 0.05, freeze: 1}
  fine: {triplets: 64, batch_size: 8, checkpoints: 2, lr: 0.05, freeze: 1}
sweep:
  perturbations:
    - {name: gaussian_noise, levels: [0, 40]}
outputs:
  plots: false
