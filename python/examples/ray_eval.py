"""One evaluation spread over a Ray cluster: one Ray task per shard (`firmware-sim eval
--shard I/N`), then `firmware-sim merge`, and (with --check) the single run it must equal.

    pip install ray
    cargo build --release -p firmware-sim
    python python/examples/ray_eval.py --planner oracle --structure tower --episodes 4 --shards 2 --check

`ray.init()` with no address starts a local Ray instance, the same scheduler a cluster runs;
with `--address` (or RAY_ADDRESS) the tasks go to an existing cluster, whose nodes need the
repository at the same path. Each task runs one single-threaded shard (`--jobs 1`: Ray hands
out the cores). Wall-clock times aside, the merged JSON is the single run's, bit for bit.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
from pathlib import Path

import ray

REPO = Path(__file__).resolve().parents[2]
UNTIMED = {"wall_time_s", "plan_time_s", "mean_wall_time_s", "mean_plan_time_s"}


def untimed(v):
    if isinstance(v, dict):
        return {k: untimed(x) for k, x in v.items() if k not in UNTIMED}
    if isinstance(v, list):
        return [untimed(x) for x in v]
    return v


@ray.remote(num_cpus=1)
def run_shard(binary: str, args: list, index: int, count: int, out: str) -> str:
    """One shard of the run, written to `out`; returns `out`."""
    subprocess.run([binary, "eval", *args, "--jobs", "1", "--shard", f"{index}/{count}", "--json", out],
                   check=True, cwd=REPO, stdout=subprocess.DEVNULL)
    return out


def main() -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--planner", default="oracle", choices=["oracle", "model"])
    p.add_argument("--structure", default="all")
    p.add_argument("--episodes", type=int, default=4)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--shards", type=int, default=2)
    p.add_argument("--out", default=None, help="merged JSON (default: a temporary file)")
    p.add_argument("--address", default=None, help="an existing Ray cluster (default: start one here)")
    p.add_argument("--check", action="store_true", help="also run the evaluation in one process and compare")
    p.add_argument("--firmware-sim", default=str(REPO / "target" / "release" / "firmware-sim"))
    a = p.parse_args()

    args = ["--planner", a.planner, "--structure", a.structure, "--episodes", str(a.episodes), "--seed", str(a.seed)]
    work = Path(tempfile.mkdtemp(prefix="ray_eval_"))
    merged = a.out or str(work / "merged.json")
    ray.init(address=a.address, include_dashboard=False, log_to_driver=False)
    shards = ray.get([run_shard.remote(a.firmware_sim, args, i, a.shards, str(work / f"shard{i}.json")) for i in range(a.shards)])
    subprocess.run([a.firmware_sim, "merge", *shards, "--json", merged], check=True, cwd=REPO)
    doc = json.loads(Path(merged).read_text())
    print(f"{len(doc['episodes'])} episodes in {a.shards} Ray tasks, success rate {doc['success_rate']:.3f}: {merged}")
    if a.check:
        single = work / "single.json"
        subprocess.run([a.firmware_sim, "eval", *args, "--jobs", "1", "--json", str(single)], check=True, cwd=REPO, stdout=subprocess.DEVNULL)
        same = untimed(doc) == untimed(json.loads(single.read_text()))
        print("merged JSON equals the single run (wall-clock times aside):", same)
        return 0 if same else 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
