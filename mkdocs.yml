# The documentation site: `mkdocs build --strict` (CI: .ci/run; tests/test_docs.py).
# Pages are docs/*.md; every page is listed in nav, and strict mode turns each warning
# below (a page left out of nav, a broken link or anchor) into a failed build.
site_name: vprbench
site_description: Robustness benchmark and evaluation harness for omnidirectional visual place recognition
docs_dir: docs
strict: true

theme:
  name: material
  features:
    - navigation.sections
    - content.code.copy

markdown_extensions:
  - toc:
      permalink: true
  - tables
  - admonition
  - pymdownx.highlight
  - pymdownx.superfences

validation:
  omitted_files: warn
  absolute_links: warn
  unrecognized_links: warn
  anchors: warn

nav:
  - Home: index.md
  - Getting started: getting-started.md
  - The method, as implemented: method.md
  - Protocols and sweeps: protocols.md
  - Datasets and adapters: datasets.md
  - Models and the zoo: models.md
  - Plug-ins: plugins.md
  - Losses and training: training.md
  - Perturbations and VPR-C: perturbations.md
  - Command line and Python API: cli.md
  - Results folders and integrity: results.md
  - Reports, claims and board: reports.md
  - Experiments: experiments.md
  - Regression gate (CI): gate.md
  - Scaling with Dask: scaling.md
  - Departures from the paper: departures.md
  - Benchmarks: benchmarks.md
  - Architecture: architecture.md
  - Development: development.md
