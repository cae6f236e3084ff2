# Cross-device queries on the synthetic world: Recall@1 against the field of view of the
# query camera, the map staying 360-degree panoramas. The `view` transform renders each
# query panorama as a narrower camera at the same pixel size (vprbench/perturb/view.py):
# here a cylindrical strip (what a robot whose camera sees only part of the circle gets);
# --profile fisheye: an equidistant fisheye; --profile pinhole: a perspective camera
# (FOV < 180 only). FOV 360 of the strip is the panorama itself (the clean queries).
# The world is the corruption suite's (protocols/vprc.yaml, vprbench.suite.SUITE_WORLD:
# 85 queries per condition), so their render and map-descriptor caches are shared.
name: views
seed: 0
dataset:
  adapter: synthetic
  environment: synth-office-a
  params: {height: 64, width: 256, map_spacing: 0.5, query_spacing: 1.0}
map: {conditions: [cloudy]}
queries: {conditions: [cloudy, night, sunny]}
describers: [efficientnet-lite0, fourier]
localization: {mode: hierarchical, d: 0.5}
sweep:
  perturbations:
    - {name: view, levels: [360, 180, 120, 90, 60], apply_to: queries, params: {model: cylindrical}}
profiles:
  fisheye:
    sweep.perturbations:
      - {name: view, levels: [360, 180, 120, 90, 60], apply_to: queries, params: {model: fisheye}}
  pinhole:
    sweep.perturbations:
      - {name: view, levels: [150, 120, 90, 60], apply_to: queries, params: {model: pinhole}}
