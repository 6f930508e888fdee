#!/usr/bin/env bash
# Train every shipped model on the default data sets (bash scripts/make_data.sh first), in two
# single-threaded lanes; GONet, on DATA_x3, with two threads (16 GAN epochs, 8 for the inverse
# generator: about 50 min alone). Each run resumes from runs/NAME if interrupted. Shipped
# weights were trained with Adam lr 1e-3 (the paper: 1e-4, the CLI default) to converge within
# minutes.
set -euo pipefail
data=${1:-data}
common="--data $data --lr 1e-3 --width 8"
export OMP_NUM_THREADS=1
(
  vunet-gym train snet $common --epochs 10
  vunet-gym train dnet $common --epochs 12
  vunet-gym train dnet-ed+s+m $common --epochs 3
  for m in dnet-unet+s dnet-ed+s; do vunet-gym train "$m" $common --epochs 2; done
) > runs/lane_a.log 2>&1 &
(
  OMP_NUM_THREADS=2 vunet-gym train gonet --data "${data}_x3" --lr 1e-3 --width 16 --epochs 8 --gan-epochs 16
  for m in ed ed+gan unet unet+gan unet+s; do vunet-gym train "$m" $common --epochs 5; done
) > runs/lane_b.log 2>&1 &
wait
