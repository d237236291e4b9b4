#!/usr/bin/env bash
# Retrains every shipped policy exactly as the models in models/ were made
# (their card.json lists the same commands under training.commands).
#
#   scripts/train-models.sh            # all six
#   scripts/train-models.sh g-sac sac  # some
#
# Each model was trained for 30 000 environment steps, then resumed from
# that checkpoint to 50 000 (resuming is exact: the checkpoint holds the
# weights, targets, Adam moments, temperatures, replay buffer and the
# random generator's position). Runs are independent; RAYON_NUM_THREADS=1
# lets several share a small machine. About 25 min per model on one core
# of a 2-core Xeon (B-SAC about twice that), then a 50-trial Table I
# evaluation is written into each card.
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release
algos=("$@")
[ ${#algos[@]} -eq 0 ] && algos=(g-sac sac sac-p b-sac cvar g-ppo)
for a in "${algos[@]}"; do
  out="models/$a"
  rm -rf "$out"
  RAYON_NUM_THREADS=1 target/release/guidec train --algo "$a" --steps 30000 --seed 0 --final-trials 0 --out "$out"
  RAYON_NUM_THREADS=1 target/release/guidec train --algo "$a" --steps 50000 --seed 0 --resume --final-trials 50 --out "$out"
done
