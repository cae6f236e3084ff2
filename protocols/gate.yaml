# The project's own regression gate (run by .ci/run after the tests).
# The quickstart's setting at a quarter of the pixels (64x256), so it runs in about a
# minute on 2 CPU cores; its blessed baseline lives in results/baselines/gate/.
# Re-bless after an intended change of results (see docs/gate.md).
name: gate
seed: 0
dataset:
  adapter: synthetic
  environment: synth-office-a
  params: {height: 64, width: 256}
map:
  conditions: [cloudy]
queries:
  conditions: [cloudy, night, sunny]
describers:
  - raw
  - fourier
  - hog
  - efficientnet-lite0
localization:
  mode: hierarchical
  d: 0.5
gate:
  # A comparison fails only on a drop of more than 2 points that is also significant
  # (one-sided McNemar, Holm-corrected over all cells): a few queries flipped by another
  # CPU's floating point cannot fail it.
  max_drop: 2.0
  alpha: 0.05
  require: all
  metrics: [room_accuracy, recall_at_1]
