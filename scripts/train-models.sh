#!/usr/bin/env bash
# Retrains every shipped policy exactly as the models in models/ were made.
#
#   scripts/train-models.sh            # all six
#   scripts/train-models.sh g-sac sac  # some
#
# Every method gets the same budget and the same selection:
#   1. three training runs, seeds 0, 1 and 2, each 50 000 environment steps
#      (G-PPO 200 000: on-policy, it needs more samples, and 200 000 take
#      about the wall time of a CVaR run), 128-128 networks, keeping the
#      best actor of the evaluations every 2500 steps on 10 validation
#      episodes per task type (episode seed 1000; G-PPO, whose η is sampled,
#      keeps its final actor, see ARCHITECTURE.md), then a 50-trial Table I
#      evaluation written into its card (the command is in each card under
#      training.commands);
#   2. each run's three best-scored actors (its kept actor and the next two
#      of its periodic evaluations, from evals/; G-PPO its final actor)
#      scored on 30 validation episodes per task type (`guidec eval --seed
#      1000`, disjoint from the evaluation's seed 0);
#   3. the candidate with the best mean validation TCR is copied to
#      models/NAME, its card extended with a `selection` record (every
#      candidate's score) and its `evaluation` made again for it as it
#      ships (scripts/select-seeds.sh; TOPK=1 keeps the rule before
#      session 22, the kept actors alone).
# Runs are independent; RAYON_NUM_THREADS=1 lets two share a 2-core machine
# (about 10 min per run for the SAC family and 20 for G-PPO with two running,
# 15 for B-SAC and 18 for CVaR on the Xeon the models before session 21
# were trained on; 10-15, 19-21, 17-20 and 26-29 min on the AMD EPYC
# without AVX-512 the shipped ones were trained on, session 20). Two lanes take runs from one queue, seed by seed and
# the longest first, so neither idles while the other works: about 130 min
# for all 18 on the first machine (two fixed lanes, about 144), about 160 min on
# the EPYC (162 measured in session 20). SEEDS="2" trains only the seeds named (to complete a set); the
# selection is always over all three; SELECT=0 skips it, to train a set
# over several sittings (the candidates wait in runs/seeds). An interrupted run continues exactly
# with --resume (the checkpoint holds the weights, targets, Adam moments,
# temperatures, replay buffer and the random generator's position).
# Candidates stay in runs/seeds/NAME-sSEED.
set -euo pipefail
cd "$(dirname "$0")/.."
algos=("$@")
[ ${#algos[@]} -eq 0 ] && algos=(g-sac sac sac-p g-ppo b-sac cvar)
# the queue's order: the longest runs first
order=(g-ppo cvar b-sac g-sac sac sac-p)
for want in "${algos[@]}"; do
  case " ${order[*]} " in
    *" $want "*) ;;
    *) echo "train-models.sh: unknown method '$want' (one of: ${order[*]})" >&2; exit 2 ;;
  esac
done
cargo build --release
# GUIDEC_BIN: a copy of the binary to train with, so a rebuild meanwhile
# cannot change the runs still to come
bin=${GUIDEC_BIN:-target/release/guidec}
# the code the runs are trained with, written beside each run and into the
# shipped card (training.source): HEAD, with "-dirty" when the sources differ
# from it; GUIDEC_SOURCE names it for a GUIDEC_BIN built elsewhere
src_commit=${GUIDEC_SOURCE:-}
if [ -z "$src_commit" ]; then
  src_commit=$(git rev-parse HEAD)
  if [ -n "$(git status --porcelain -- src grammar maps Cargo.toml Cargo.lock)" ]; then
    src_commit="$src_commit-dirty"
  fi
fi
# shellcheck disable=SC2206
seeds=(${SEEDS:-0 1 2})
mkdir -p runs/seeds

train() { # algo seed
  local out="runs/seeds/$1-s$2"
  rm -rf "$out"
  local steps=50000
  [ "$1" = g-ppo ] && steps=200000
  RAYON_NUM_THREADS=1 "$bin" train --algo "$1" --steps "$steps" --seed "$2" --final-trials 50 --out "$out"
  echo "$src_commit" > "$out/source"
}

# two lanes sharing one queue (xargs -P 2 starts the next run as soon as
# either lane is free), seed by seed, the longest runs of each seed first so
# the lanes finish together
export bin src_commit
export -f train
for s in "${seeds[@]}"; do
  for a in "${order[@]}"; do
    for want in "${algos[@]}"; do if [ "$a" = "$want" ]; then echo "$a $s"; fi; done
  done
done | xargs -P 2 -L 1 bash -c 'train "$@"' _

if [ "${SELECT:-1}" != 0 ]; then scripts/select-seeds.sh "${algos[@]}"; fi
