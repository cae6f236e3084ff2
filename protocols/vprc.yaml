# VPR-C, the pinned corruption suite (version vprc-1; vprbench/suite/__init__.py holds the
# 18 types and their five severities). Queries only: the map is the clean database.
# The world is pinned (a reduced synth-office-a: 32x128, map every 0.5 m, queries every
# 5 m: 17 per condition) because the reference errors that normalise CE were computed on
# exactly this world (python -m vprbench.suite.reference); change it and the run reports
# no CE, only mRR. Small enough for a 2-core machine shared by 8 jobs; CIs are wide.
# Add your describer to `describers` (or --set describers=[...]) and cite `suite: vprc-1`.
name: vprc
seed: 0
dataset:
  adapter: synthetic
  environment: synth-office-a
  params: {height: 32, width: 128, map_spacing: 0.5, query_spacing: 5.0}
map: {conditions: [cloudy]}
queries: {conditions: [cloudy, night, sunny]}
describers:
  - efficientnet-lite0      # the untrained reference: its CE is 1 by construction
  - fourier
localization: {mode: hierarchical, d: 0.5}
sweep:
  suite: vprc-1
  workers: 2
