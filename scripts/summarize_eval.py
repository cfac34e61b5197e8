#!/usr/bin/env python3
"""Markdown summary of one or more `firmware-sim eval --json` files, side by side.

    python3 scripts/summarize_eval.py target/eval_oracle.json target/eval_model.json

Per structure: success under each file's deciding criteria, selection right, structure built
(instruction criteria), goals reached, physically valid, and the most common failure reasons
(first clause of each failure message, numbers stripped)."""
import collections
import json
import re
import sys


def reason(f):
    f = re.sub(r"^instruction: ", "", f)
    f = re.sub(r"object \d+ \(([A-Za-z]+)\)", "object", f)
    f = re.sub(r"object \d+", "object", f)
    f = re.sub(r"-?\d+(\.\d+)?(e-?\d+)?", "#", f)
    f = re.sub(r"\[[^\]]*\]", "[..]", f)
    return f.split(":")[0].strip()


def main(paths):
    runs = [json.load(open(p)) for p in paths]
    kinds = sorted({k for r in runs for k in r["per_structure"]}, key=["circle", "line", "tower", "dinner"].index)
    print("| structure | planner (criteria) | episodes | success | selection right | structure built | goals reached | physically valid |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for k in kinds:
        for r in runs:
            eps = [e for e in r["episodes"] if e["structure"] == k]
            n = len(eps)
            c = lambda key: sum(1 for e in eps if e[key])
            print(f"| {k} | {r['planner']} ({r.get('criteria', 'goal')}) | {n} | {c('success')}/{n} | {c('selection_correct')} | "
                  f"{c('structure_built')} | {c('goals_reached')} | {c('physically_valid')} |")
    for r in runs:
        print(f"\nmost common failure reasons, {r['planner']} ({r.get('criteria', 'goal')}):\n")
        for k in kinds:
            cnt = collections.Counter()
            for e in r["episodes"]:
                if e["structure"] == k and not e["success"]:
                    for f in set(reason(x) for x in e["failures"]):
                        cnt[f] += 1
            print(f"- {k}: " + ("; ".join(f"{f} ({n})" for f, n in cnt.most_common(5)) or "none"))


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
