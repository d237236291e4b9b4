#!/usr/bin/env bash
# The selection step of scripts/train-models.sh: for each method, scores the
# candidates of runs/seeds/NAME-s{0,1,2} on the pooled validation episodes
# (episode seed 1000, 30 per task type, and seed 2000, 50 per task type;
# disjoint from the evaluation's seed 0) and copies the best to models/NAME,
# its card extended with a `selection` record.
#
#   VALIDATION="1000:30" scripts/select-seeds.sh ...  # seed 1000 alone, the rule before session 47
#
#   scripts/select-seeds.sh g-sac sac ...          # each run's 3 best-scored actors
#   TOPK=1 scripts/select-seeds.sh g-sac sac ...   # its kept actor alone (the rule before session 22)
#   BY=reward OUT=runs/by-reward scripts/select-seeds.sh g-sac sac ...
#                                                  # session 45's rule B, measured and not adopted
#
# A run's candidates are its kept actor and, with TOPK=K > 1 (default 3), the next K-1
# actors its periodic evaluations scored best (from evals/, written by
# `guidec train`); G-PPO's is its final actor alone, as training keeps it
# (its early actors, which still fix about half the time, score its highest
# quick evaluations). The quick evaluation's 70 episodes keep lucky actors;
# the 560 validation episodes tell them apart (docs/experiments.md, "Kept
# actor re-scored on the validation episodes"; seed 1000's 210 alone picked
# a lucky one in session 47, docs/rules/s47-pooled-selection.md). The chosen actor's card's
# `evaluation` is made again for it as it ships (`guidec eval --trials 50
# --seed 0`, the figures the card reports; they take no part in the
# choice): the run's own was made for its kept actor when training ended,
# and a run-time mask added to a card since (`fix_min_u`) changes it. G-SAC's
# and SAC's cards also get `evaluation_generated_lakes` (`guidec eval
# --methods g-sac,sac --trials 40 --map generated --lakes 20 --seed 0`, on
# the models in OUT), #5's figure on unseen lakes.
#
# VALIDATION is a list of SEED:TRIALS; a candidate's score is the
# trial-weighted mean over them.
# BY=tcr (the default, the rule of every shipped set) ranks a run's actors by
# their quick-evaluation TCR and picks the best mean validation TCR.
# BY=reward ranks them by quick-evaluation return (`eval_return`) and picks
# the best mean validation reward (docs/rules/s45-retrain-current-code.md,
# rule B). OUT=DIR (default models) is where the picks are written.
set -euo pipefail
cd "$(dirname "$0")/.."
bin=target/release/guidec
topk=${TOPK:-3}
seeds=(0 1 2)
by=${BY:-tcr}
out=${OUT:-models}
read -r -a validation <<< "${VALIDATION:-1000:30 2000:50}"
for v in "${validation[@]}"; do
  [[ "$v" =~ ^[0-9]+:[1-9][0-9]*$ ]] || { echo "select-seeds.sh: VALIDATION holds SEED:TRIALS items, not '$v'" >&2; exit 2; }
done
case "$by" in
  tcr) rank=eval_tcr score=tcr measure=TCR ;;
  reward) rank=eval_return score=reward measure=reward ;;
  *) echo "select-seeds.sh: BY is tcr or reward, not '$by'" >&2; exit 2 ;;
esac

# validate DIR: for each SEED:TRIALS of VALIDATION, DIR/validation/table.json
# (seed 1000) or DIR/validation-SEED/table.json for the model folder DIR (a
# score already made for as many trials, newer than the weights, is kept);
# prints the trial-weighted mean of the rule's score (TCR or reward)
validate() {
  local sum=0 n=0 v seed trials dir
  for v in "${validation[@]}"; do
    seed=${v%:*} trials=${v#*:}
    dir="$1/validation"
    [ "$seed" = 1000 ] || dir="$1/validation-$seed"
    if [ ! "$dir/table.json" -nt "$1/actor.safetensors" ] ||
      [ "$(jq '.rows[0].trials' "$dir/table.json")" != "$trials" ]; then
      "$bin" eval --methods "$1" --seed "$seed" --trials "$trials" --out "$dir" > /dev/null
    fi
    sum=$(jq --arg k "$score" --argjson s "$sum" '$s + ([.rows[] | .[$k] * .trials] | add)' "$dir/table.json")
    n=$(jq --argjson n "$n" '$n + ([.rows[].trials] | add)' "$dir/table.json")
  done
  jq -n --argjson s "$sum" --argjson n "$n" '$s / $n'
}

for a in "$@"; do
  best_dir="" best_val=-1e9 best_seed="" best_step="" scores="[]"
  for s in "${seeds[@]}"; do
    run="runs/seeds/$a-s$s"
    kept=$(jq '.training.kept_actor_step' "$run/card.json")
    steps=("$kept")
    if [ "$a" != g-ppo ] && { [ "$topk" -gt 1 ] || [ "$by" = reward ]; }; then
      if [ ! -d "$run/evals" ]; then
        echo "select-seeds.sh: $run has no evals/ (trained before snapshots were written); retrain it or use TOPK=1" >&2
        exit 2
      fi
      if [ "$by" = tcr ]; then
        # the next best-scored steps after the kept one (ties: the earlier)
        mapfile -t more < <(jq -r --argjson k "$kept" --argjson n "$((topk - 1))" \
          '[.curve[] | select(.step != $k)] | sort_by(-.eval_tcr, .step) | .[:$n][] | .step' "$run/card.json")
        steps+=("${more[@]}")
      else
        # the run kept its best quick-evaluation TCR, not return: the K
        # best returns (ties: the earlier), the kept actor among them or not
        mapfile -t steps < <(jq -r --argjson n "$topk" \
          '[.curve[]] | sort_by(-.eval_return, .step) | .[:$n][] | .step' "$run/card.json")
      fi
    fi
    for step in "${steps[@]}"; do
      if [ "$step" = "$kept" ]; then
        dir="$run"
      else
        name="step-$(printf %06d "$step")"
        dir="$run/rescored/$name"
        mkdir -p "$dir"
        snap="$run/evals/$name.safetensors"
        [ "$dir/actor.safetensors" -nt "$snap" ] || cp "$snap" "$dir/actor.safetensors"
        [ "$dir/card.json" -nt "$run/card.json" ] || cp "$run/card.json" "$dir/card.json"
      fi
      val=$(validate "$dir")
      q=$(jq --argjson st "$step" --arg r "$rank" '[.curve[] | select(.step == $st) | .[$r]][0]' "$run/card.json")
      scores=$(jq --argjson s "$s" --argjson st "$step" --argjson q "$q" --argjson t "$val" --arg by "$score" \
        '. + [{"seed": $s, "step": $st, ("quick_eval_" + (if $by == "tcr" then "tcr" else "return" end)): $q, ("validation_" + $by): $t}]' <<< "$scores")
      if jq -e --argjson t "$val" --argjson b "$best_val" -n '$t > $b' > /dev/null; then
        best_dir=$dir best_val=$val best_seed=$s best_step=$step
      fi
    done
  done
  run="runs/seeds/$a-s$best_seed"
  card=$(cat "$run/card.json")
  # the card's Table I figures, for this actor under this card's masks
  "$bin" eval --methods "$best_dir" --trials 50 --seed 0 --out "$best_dir/evaluation" > /dev/null
  card=$(jq --slurpfile t "$best_dir/evaluation/table.json" --arg m "$a" \
    '.evaluation.rows = [$t[0].rows[] | .method = $m]' <<< "$card")
  rm -rf "${out:?}/$a"
  mkdir -p "$out/$a"
  cp "$best_dir/actor.safetensors" "$out/$a/"
  cp "$run/curve.png" "$out/$a/"
  # the commit the chosen run was trained with (runs/seeds/*/source, written
  # by scripts/train-models.sh), null for a run made without the script
  src=null
  [ -f "$run/source" ] && src=$(jq -R . < "$run/source")
  runs_of=$(for v in "${validation[@]}"; do printf '%s' "; guidec eval --seed ${v%:*} --trials ${v#*:}"; done)
  scored="with the best mean $measure, weighted by trials, over the validation episodes, run as it ships (under the fix masks in its card: fix_floor, fix_min_u): ${runs_of#; }"
  if [ "$by" = reward ]; then
    rule="of seeds 0, 1 and 2, each run's $topk actors of its periodic evaluations with the best quick-evaluation return (G-PPO its final actor), the one $scored"
    selection='{"rule": $rule, "candidates": $scores, "kept_seed": $seed, "kept_step": $step}'
  elif [ "$topk" -gt 1 ]; then
    rule="of seeds 0, 1 and 2, each run's $topk best-scored actors of its periodic evaluations (G-PPO its final actor), the one $scored"
    selection='{"rule": $rule, "candidates": $scores, "kept_seed": $seed, "kept_step": $step}'
  else
    rule="of seeds 0, 1 and 2 ($(jq '.training.steps' <<< "$card") steps each), the kept actor $scored"
    selection='{"rule": $rule, "seeds": [$scores[] | {seed, validation_tcr}], "kept_seed": $seed}'
  fi
  jq --argjson scores "$scores" --argjson seed "$best_seed" --argjson step "$best_step" \
    --argjson src "$src" --arg rule "$rule" \
    ".training.source = \$src | .selection = $selection" \
    <<< "$card" > "$out/$a/card.json"
  echo "$a: kept seed $best_seed, step $best_step (validation $measure $best_val)"
done

# #5's figure on unseen lakes, in G-SAC's and SAC's cards, for the models
# now in OUT (a method not in OUT is looked up as guidec run looks it up)
generated=()
for a in "$@"; do
  case "$a" in g-sac | sac) generated+=("$a") ;; esac
done
if [ ${#generated[@]} -gt 0 ]; then
  args=(--methods g-sac,sac --trials 40 --map generated --lakes 20 --seed 0)
  cmd="guidec eval ${args[*]}"
  tmp=$(mktemp -d)
  GUIDEC_MODELS="$out" "$bin" eval "${args[@]}" --out "$tmp" > /dev/null
  for a in "${generated[@]}"; do
    jq --slurpfile t "$tmp/table.json" --arg m "$a" --arg cmd "$cmd" \
      '.evaluation_generated_lakes = {"command": $cmd, "goal_aim": .evaluation.goal_aim, "rows": [$t[0].rows[] | select(.method == $m)]}' \
      "$out/$a/card.json" > "$tmp/card.json"
    mv "$tmp/card.json" "$out/$a/card.json"
  done
  rm -rf "$tmp"
fi
