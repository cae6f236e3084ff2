#!/usr/bin/env bash
# Copy the shareable part of a results folder into report/<name>/, with its HTML report.
#   bash report/ship.sh results/exp1_losses
# (per-query records, cells/ and checkpoints/ stay behind: they are large and rebuilt
# by rerunning the protocol).
set -euo pipefail
src=${1:?usage: report/ship.sh RESULTS_DIR}
name=$(basename "$src")
dest="$(dirname "$0")/$name"
vprbench report "$src" >/dev/null
rm -rf "$dest" && mkdir -p "$dest"
for item in summary.md summary.csv results.json robustness.csv protocol.yaml manifest.json \
            report.html report.md exp3_environments.md exp3_environments.tex tables plots; do
  if [ -e "$src/$item" ]; then cp -r "$src/$item" "$dest/"; fi
done
echo "shipped $src -> $dest"
