#!/usr/bin/env python3
"""Compare `guidec eval` runs trial by trial: the decision rule's arithmetic.

An executor, planner or TSUM change is scored on the pooled validation set
(docs/experiments.md, "Pooled validation"): `guidec eval --seed 1000
--trials 30` and `--seed 2000 --trials 50`, once with the shipped binary and
once with the change. This script pairs each trial of a new run with the
same trial (method, task type, trial number) of the base run of the same
set and prints, per method, the pooled mean TCR of both, the trials that
went up and down with the two-sided sign test's p on those counts (how
often a change that moves trials at random would split them at least this
unevenly), and the GPS fixes per episode:

    scripts/compare-evals.py --base runs/v1000 runs/v2000 --new runs/v1000-x runs/v2000-x
    scripts/compare-evals.py --base runs/v1000 --new runs/v1000-x --changed   # and list the trials that moved,
                                                                              # each with the criteria met now, missed now, still missed

`--misses DIR ...` instead counts each method's unmet criteria by kind
(corridor left, goal or end point missed, keep-out broken, area covered
short, other), from the `unmet` lines of `trials.jsonl`.

Only the standard library: it reads `DIR/trials.jsonl` and nothing else.
"""

import argparse
import json
import math
import re
import signal
import sys
from collections import Counter, defaultdict


def load(folder):
    """The trials of one `guidec eval` output folder, keyed by (method, task type, trial)."""
    path = f"{folder}/trials.jsonl"
    try:
        with open(path, encoding="utf-8") as f:
            rows = [json.loads(line) for line in f if line.strip()]
    except OSError as e:
        sys.exit(f"compare-evals: cannot read {path}: {e}")
    except json.JSONDecodeError as e:
        sys.exit(f"compare-evals: {path} is not JSON lines: {e}")
    return {(t["method"], t["task_type"], t["trial"]): t for t in rows}


def sign_test(up, down):
    """Two-sided exact sign test: the chance that `up + down` fair coin flips
    split at least as unevenly as `up` against `down`."""
    n = up + down
    if n == 0:
        return 1.0
    k = min(up, down)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2**n
    return min(1.0, 2 * tail)


def kind(unmet):
    """The kind of one unmet criterion, from the completion evaluator's wording."""
    if "corridor" in unmet:
        return "corridor"
    if "closest approach" in unmet or unmet.startswith("objective end") or unmet.startswith("objective start"):
        return "goal"
    if "came within" in unmet:
        return "keep-out"
    if "covered" in unmet:
        return "coverage"
    return "other"


def misses(folders):
    counts = defaultdict(Counter)
    order = []
    for folder in folders:
        for (method, _, _), t in load(folder).items():
            if method not in order:
                order.append(method)
            for u in t.get("unmet", []):
                counts[method][kind(u)] += 1
    kinds = ["corridor", "goal", "keep-out", "coverage", "other"]
    print("| method | " + " | ".join(kinds) + " |")
    print("|---|" + "---|" * len(kinds))
    for m in order:
        print(f"| {m} | " + " | ".join(str(counts[m][k]) for k in kinds) + " |")


def criteria_moved(base_unmet, new_unmet):
    """The criteria of one trial that moved: ("met now:", its base miss) for
    each miss the new run no longer has, ("missed now:", the new miss) for
    each it adds, and ("still missed:", the new miss) where a miss is the
    same but for its figures (how far, how much covered, when, where).
    Misses equal in both runs are left out; the rest are paired in order."""

    def key(u):
        return re.sub(r"-?\d+(\.\d+)?", "#", u)

    b, n = list(base_unmet), list(new_unmet)
    for u in list(b):
        if u in n:
            b.remove(u)
            n.remove(u)
    out = []
    for u in list(n):
        same = next((v for v in b if key(v) == key(u)), None)
        if same is not None:
            b.remove(same)
            n.remove(u)
            out.append((u, "still missed:"))
    return [(u, "met now:    ") for u in b] + [(u, "missed now: ") for u in n] + out


def compare(base_folders, new_folders, changed):
    if len(base_folders) != len(new_folders):
        sys.exit("compare-evals: give one --base folder for each --new folder, in the same order")
    base, new = {}, {}
    for i, (b, n) in enumerate(zip(base_folders, new_folders)):
        base.update({(i, *k): v for k, v in load(b).items()})
        new.update({(i, *k): v for k, v in load(n).items()})
    methods = []
    for k in new:
        if k[1] not in methods:
            methods.append(k[1])
    print(f"{'method':10s} {'trials':>6s}  {'base':>7s} {'new':>7s} {'change':>7s}  {'up':>3s} {'down':>4s} {'p':>5s}  fixes")
    moved = []
    for m in methods:
        keys = [k for k in new if k[1] == m and k in base]
        if not keys:
            print(f"{m:10s} no paired trials in the base runs")
            continue
        bt = 100 * sum(base[k]["tcr"] for k in keys) / len(keys)
        nt = 100 * sum(new[k]["tcr"] for k in keys) / len(keys)
        bf = sum(base[k]["fixes"] for k in keys) / len(keys)
        nf = sum(new[k]["fixes"] for k in keys) / len(keys)
        up = [k for k in keys if new[k]["tcr"] > base[k]["tcr"] + 1e-9]
        down = [k for k in keys if new[k]["tcr"] < base[k]["tcr"] - 1e-9]
        moved += up + down
        print(
            f"{m:10s} {len(keys):6d}  {bt:7.2f} {nt:7.2f} {nt - bt:+7.2f}  {len(up):3d} {len(down):4d} {sign_test(len(up), len(down)):5.2f}  {bf:5.1f} -> {nf:5.1f}"
        )
    if changed:
        for k in sorted(moved):
            b, n = base[k], new[k]
            print(f"  set {k[0]} {k[1]} {k[2]}/{k[3]}: {b['tcr']:.2f} -> {n['tcr']:.2f}  {n.get('mission', '')}")
            for line, what in criteria_moved(b["unmet"], n["unmet"]):
                print(f"      {what} {line}")


def main():
    # `| head` ends the output quietly, as guidec's own binary does
    signal.signal(signal.SIGPIPE, signal.SIG_DFL)
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--base", nargs="+", metavar="DIR", help="eval folders of the shipped binary, one per set")
    p.add_argument("--new", nargs="+", metavar="DIR", help="eval folders of the change, the same sets in the same order")
    p.add_argument("--changed", action="store_true", help="also list every trial whose TCR moved")
    p.add_argument("--misses", nargs="+", metavar="DIR", help="count unmet criteria by kind instead")
    a = p.parse_args()
    if a.misses:
        misses(a.misses)
    elif a.base and a.new:
        compare(a.base, a.new, a.changed)
    else:
        p.error("give --base and --new, or --misses")


if __name__ == "__main__":
    main()
