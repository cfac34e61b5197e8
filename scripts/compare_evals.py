#!/usr/bin/env python3
"""Episode-by-episode comparison of `firmware-sim eval --json` runs of the same episodes.

    python3 scripts/compare_evals.py BASE.json OTHER.json [MORE.json ...]

BASE and OTHER may each be several files joined with commas (e.g. one per seed), taken in
order. Per structure: successes of each side, the episodes OTHER gains and loses against
BASE and, where OTHER is best-of-B planning (`--best-of`), how often the critic kept the
deterministic plan (candidate 0). An episode where it did must be BASE's episode exactly
(times aside) when BASE is the deterministic run; the script counts those that are not.
For the episodes where the critic chose a sample, it also counts gains, losses and no change
by the physical term whose cost fell most from candidate 0 to the chosen one."""
import collections
import json
import sys

ORDER = ["circle", "line", "tower", "dinner"]
# left out of the episode comparison (the link record: what a faulty link went through)
TIMES = {"sim_time_s", "wall_time_s", "plan_time_s", "critic", "link"}
# the physical terms of a score row [table, collision, support, structure, total]
PHYSICAL = ["table", "collision", "support"]


def episodes(arg):
    out, planning = [], set()
    for path in arg.split(","):
        run = json.load(open(path))
        out += run["episodes"]
        planning.add(run.get("planning"))
    return out, planning


def same_episode(x, y):
    strip = lambda e: {k: v for k, v in e.items() if k not in TIMES}
    return strip(x) == strip(y) and x["sim_time_s"] == y["sim_time_s"]


def compare(base, other):
    (a, planning), (b, _) = episodes(base), episodes(other)
    if [(e["structure"], e["seed"]) for e in a] != [(e["structure"], e["seed"]) for e in b]:
        sys.exit(f"{base} and {other} do not hold the same episodes")
    rows = collections.defaultdict(collections.Counter)
    by_term = collections.defaultdict(collections.Counter)
    for x, y in zip(a, b):
        r = rows[x["structure"]]
        r["n"] += 1
        r["base"] += x["success"]
        r["other"] += y["success"]
        r["gains"] += y["success"] and not x["success"]
        r["losses"] += x["success"] and not y["success"]
        r["scored"] += y.get("critic") is not None
        if y.get("critic") is not None and y["critic"]["chosen"] == 0:
            r["kept"] += 1
            if not same_episode(x, y):
                r["kept_differs"] += 1
        elif y.get("critic") is not None:
            sc = y["critic"]["scores"]
            first, chosen = sc[0], sc[y["critic"]["chosen"]]
            term = max(range(len(PHYSICAL)), key=lambda t: first[t] - chosen[t])
            outcome = "gains" if y["success"] > x["success"] else "losses" if y["success"] < x["success"] else "same"
            by_term[PHYSICAL[term]][outcome] += 1
    print(f"\n{base} -> {other}\n")
    print("| structure | episodes | base | other | gains | losses | deterministic plan kept |")
    print("|---|---:|---:|---:|---:|---:|---:|")
    total = collections.Counter()
    for k in sorted(rows, key=ORDER.index):
        r = rows[k]
        total.update(r)
        kept = r["kept"] if r["scored"] else "n/a"
        print(f"| {k} | {r['n']} | {r['base']} | {r['other']} | +{r['gains']} | -{r['losses']} | {kept} |")
    t = total
    kept = t["kept"] if t["scored"] else "n/a"
    print(f"| all | {t['n']} | {t['base']} | {t['other']} | +{t['gains']} | -{t['losses']} | {kept} |")
    if t["kept"]:
        note = "must be 0: BASE is the deterministic run" if planning == {"deterministic"} else "0 if BASE is the deterministic run"
        print(f"\nEpisodes that kept the deterministic plan yet differ from BASE's: {t['kept_differs']} ({note})")
        if planning == {"deterministic"} and t["kept_differs"]:
            return 1
    if by_term:
        print("\nSwitched episodes by the physical term whose cost fell most:\n")
        print("| term | gains | losses | no change |")
        print("|---|---:|---:|---:|")
        for k in PHYSICAL:
            c = by_term[k]
            print(f"| `{k}` | {c['gains']} | {c['losses']} | {c['same']} |")
    return 0


def main(args):
    if len(args) < 2 or "-h" in args or "--help" in args:
        print(__doc__)
        return 0 if args and ("-h" in args or "--help" in args) else 2
    return max(compare(args[0], other) for other in args[1:])


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
