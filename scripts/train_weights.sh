#!/usr/bin/env bash
# Train every shipped model on the default data sets (bash scripts/make_data.sh first) and
# publish them into the package's weights folder, in two single-threaded lanes; GONet, on
# DATA_x3, with two threads (16 GAN epochs, 8 for the inverse generator: about 50 min alone);
# the FloorNets at width 16 (24 for floornet-future-wide), 32-frame batches, fp32, as shipped;
# last, the two FloorNet-futures fine-tuned on DATA_varied.
# Each run resumes from RUNS/NAME if interrupted (RUNS defaults to runs/). Shipped weights were
# trained with Adam lr 1e-3 (the paper: 1e-4, the CLI default) to converge within minutes.
# Exits non-zero, naming the lane and its log, if any training fails.
set -euo pipefail
data=${1:-data}
runs=${RUNS:-runs}
for needed in "$data/manifest.json" "${data}_x3/manifest.json" "${data}_varied/manifest.json"; do
  if [[ ! -f $needed ]]; then
    echo "train_weights.sh: $needed not found: run 'bash scripts/make_data.sh $data' first" >&2
    exit 1
  fi
done
mkdir -p "$runs"
shipped=(--runs "$runs" --lr 1e-3 --publish)  # every model's: the lr above, into the package
common=(--data "$data" "${shipped[@]}" --width 8)
floor=(--data "$data" "${shipped[@]}" --batch-size 32 --fp32)
export OMP_NUM_THREADS=1

lane_a() {
  set -e
  vunet-gym train snet "${common[@]}" --epochs 10
  vunet-gym train dnet "${common[@]}" --epochs 12
  vunet-gym train dnet-ed+s+m "${common[@]}" --epochs 3
  for m in dnet-unet+s dnet-ed+s; do vunet-gym train "$m" "${common[@]}" --epochs 2; done
  vunet-gym train floornet "${floor[@]}" --epochs 4 --max-steps 150  # on dnet's predictions
  vunet-gym train floornet-future-wide "${floor[@]}" --epochs 8 --max-steps 250
}

lane_b() {
  set -e
  OMP_NUM_THREADS=2 vunet-gym train gonet --data "${data}_x3" "${shipped[@]}" --width 16 \
    --epochs 8 --gan-epochs 16
  for m in ed ed+gan unet unet+gan unet+s; do vunet-gym train "$m" "${common[@]}" --epochs 5; done
  vunet-gym train floornet-future "${floor[@]}" --epochs 8 --max-steps 250
}

source "$(dirname "$0")/lanes.sh"
run_lanes train_weights.sh "$runs" lane_a lane_b
# then both FloorNet-futures fine-tuned on DATA_varied (203 more training buildings in varied
# looks), one at a time: each holds its 46 k training windows in memory (about 10 GB)
weights="$(dirname "$0")/../vunet_gym/weights"
for m in floornet-future-wide floornet-future; do
  vunet-gym train "$m" --data "${data}_varied" --runs "$runs/varied" --lr 3e-4 --publish \
    --batch-size 32 --fp32 --epochs 4 --max-steps 250 --init-from "$weights/$m.safetensors"
done
echo "train_weights.sh: every model trained and published; logs in $runs/"
