#!/usr/bin/env python3
"""Markdown summary of one or more `firmware-sim eval --json` files, side by side.

    python3 scripts/summarize_eval.py target/eval_oracle.json target/eval_model.json

Per structure: success under each file's deciding criteria, selection right, structure built
(instruction criteria), goals reached, physically valid, and the most common failure reasons
(first clause of each failure message, numbers stripped). Then, over all files together,
selection right by the kind of referent the instruction names (a colour, a class, "the same
colour as the X", "taller than the X", ...), and whether wrong selections add or miss objects."""
import collections
import json
import re
import sys


def referent(e):
    """The kind of referent: the first selection token after the structure's own tokens."""
    t = e["selection_tokens"][len(e["structure_tokens"])]
    kind, _, value = t.partition(":")
    if value == "MASK":
        return f"same {kind} as"
    return f"{kind} {value}" if kind in ("height", "volumn") else kind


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
    eps = [e for r in runs for e in r["episodes"]]
    print("\n| referent | episodes | selection right | adds objects | misses objects | both |")
    print("|---|---:|---:|---:|---:|---:|")
    for ref in sorted({referent(e) for e in eps}):
        mine = [e for e in eps if referent(e) == ref]
        way = collections.Counter()
        for e in mine:
            if not e["selection_correct"]:
                got, want = next(f for f in e["failures"] if f.startswith("selection "))[10:].split(" != ")
                got, want = set(json.loads(got)), set(json.loads(want))
                way["adds" if got > want else "misses" if got < want else "both"] += 1
        right = sum(e["selection_correct"] for e in mine)
        print(f"| {ref} | {len(mine)} | {right} ({right / len(mine):.0%}) | {way['adds']} | {way['misses']} | {way['both']} |")


if __name__ == "__main__":
    if len(sys.argv) < 2:
        sys.exit(__doc__)
    main(sys.argv[1:])
