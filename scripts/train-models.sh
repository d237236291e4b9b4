#!/usr/bin/env bash
# Retrains every shipped policy exactly as the models in models/ were made
# (their card.json lists the same commands under training.commands).
#
#   scripts/train-models.sh            # all six
#   scripts/train-models.sh g-sac sac  # some
#
# Each model is trained for 50 000 environment steps, seed 0, 128-128
# networks, then a 50-trial Table I evaluation is written into its card.
# Runs are independent; RAYON_NUM_THREADS=1 lets two share a 2-core
# machine (about 15 min per model for the SAC family with two running,
# B-SAC and CVaR longer). An interrupted run continues exactly with
# --resume (the checkpoint holds the weights, targets, Adam moments,
# temperatures, replay buffer and the random generator's position).
set -euo pipefail
cd "$(dirname "$0")/.."
cargo build --release
algos=("$@")
[ ${#algos[@]} -eq 0 ] && algos=(g-sac sac sac-p b-sac cvar g-ppo)
for a in "${algos[@]}"; do
  out="models/$a"
  rm -rf "$out"
  RAYON_NUM_THREADS=1 target/release/guidec train --algo "$a" --steps 50000 --seed 0 --final-trials 50 --out "$out"
done
