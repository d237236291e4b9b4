#!/usr/bin/env bash
# The selection step of scripts/train-models.sh: for each method, scores the
# kept actor of runs/seeds/NAME-s{0,1,2} on 30 validation episodes per task
# type (episode seed 1000, disjoint from the evaluation's seed 0) and copies
# the best to models/NAME, its card extended with a `selection` record.
#
#   scripts/select-seeds.sh g-sac sac ...
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/guidec
seeds=(0 1 2)
for a in "$@"; do
  best="" best_tcr=-1 scores="[]"
  for s in "${seeds[@]}"; do
    dir="runs/seeds/$a-s$s"
    # a score already made for this actor (newer than its weights) is kept
    if [ ! "$dir/validation/table.json" -nt "$dir/actor.safetensors" ]; then
      "$bin" eval --methods "$dir" --seed 1000 --trials 30 --out "$dir/validation" > /dev/null
    fi
    tcr=$(jq '[.rows[].tcr] | add / length' "$dir/validation/table.json")
    scores=$(jq --argjson s "$s" --argjson t "$tcr" '. + [{"seed": $s, "validation_tcr": $t}]' <<< "$scores")
    if jq -e --argjson t "$tcr" --argjson b "$best_tcr" -n '$t > $b' > /dev/null; then
      best=$s best_tcr=$tcr
    fi
  done
  rm -rf "models/$a"
  mkdir -p "models/$a"
  cp "runs/seeds/$a-s$best"/{actor.safetensors,curve.png} "models/$a/"
  # the commit the kept run was trained with (runs/seeds/*/source, written by
  # scripts/train-models.sh), null for a run made without the script
  src=null
  [ -f "runs/seeds/$a-s$best/source" ] && src=$(jq -R . < "runs/seeds/$a-s$best/source")
  jq --argjson scores "$scores" --argjson best "$best" --argjson src "$src" \
    '.training.source = $src | .selection = {"rule": "of seeds 0, 1 and 2 (\(.training.steps) steps each), the kept actor with the best mean TCR on 30 validation episodes per task type, run as it ships (under the fix_floor in its card): guidec eval --seed 1000 --trials 30", "seeds": $scores, "kept_seed": $best}' \
    "runs/seeds/$a-s$best/card.json" > "models/$a/card.json"
  echo "$a: kept seed $best (validation TCR $best_tcr)"
done
