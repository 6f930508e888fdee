#!/usr/bin/env bash
# Generate the default synthetic data sets into data/, data_x3/ and data_varied/ (resumable:
# rerun to finish).
# Sizes: gs2 120 x 100 frames, gs3 80 x 100, gs3-moving 40 x 100, ped 40 x 100, doorway 400
# crossings (about 19 frames each), over a pool of 40 buildings split 70/15/15 by building (seed 0).
# The shipped weights were trained on data of the 240 Hz dynamic physics, so that is what this
# makes; PHYSICS=kinematic makes the same data sets with the default world's physics instead.
set -euo pipefail
out=${1:-data}
physics=${PHYSICS:-dynamic}
for kind in gs2 gs3 gs3-moving ped doorway; do
  vunet-gym generate "$kind" --out "$out" --workers 2 --physics "$physics"
done
vunet-gym data-stats "$out"
# GONet's training set: 3x the gs2 / gs3 episodes on the same train and val buildings (episode i
# is the same whatever --episodes says, so its first episodes are those of $out; the test
# buildings and every other model's data are those above)
vunet-gym generate gs2 --out "${out}_x3" --episodes 360 --splits train,val --workers 2 \
  --physics "$physics"
vunet-gym generate gs3 --out "${out}_x3" --episodes 240 --splits train,val --workers 2 \
  --physics "$physics"
# The FloorNet-futures' fine-tuning set: their four kinds on the default buildings, with the
# default (kinematic) physics, and 203 more training buildings (run seed 3's 290, train split
# only) in varied looks: every floor, wall and furniture piece, rugs and the lighting drawn anew
varied="${out}_varied"
for kind in gs2 gs3 gs3-moving ped; do
  vunet-gym generate "$kind" --out "$varied" --workers 2 --physics kinematic
done
vunet-gym generate gs2 --out "$varied" --seed 3 --buildings 290 --episodes 580 --steps 40 \
  --splits train --looks varied --workers 2 --physics kinematic
for kind in gs3 gs3-moving ped; do
  vunet-gym generate "$kind" --out "$varied" --seed 3 --buildings 290 --episodes 290 --steps 40 \
    --splits train --looks varied --workers 2 --physics kinematic
done
