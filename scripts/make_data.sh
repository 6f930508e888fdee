#!/usr/bin/env bash
# Generate the default synthetic data sets into data/ (resumable: rerun to finish).
# Sizes: gs2 120 x 100 frames, gs3 80 x 100, gs3-moving 40 x 100, ped 40 x 100, over a pool of
# 40 buildings split 70/15/15 by building (seed 0).
set -euo pipefail
out=${1:-data}
for kind in gs2 gs3 gs3-moving ped; do
  vunet-gym generate "$kind" --out "$out" --workers 2
done
vunet-gym data-stats "$out"
