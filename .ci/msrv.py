"""Checks each crate's declared `rust-version` against its locked dependencies.

For every member of the workspace in the current directory, the dependencies it needs to
build (normal and build, for its host and every target; dev-dependencies excluded) are
collected from `cargo metadata --locked`, and the crate fails if one of them declares a
newer `rust-version` than the crate itself: cargo would refuse to build it with that
toolchain. The crate's own code is checked against its `rust-version` by clippy
(`incompatible_msrv`, in `.ci/lint.sh`). Usage: python3 .ci/msrv.py (in a workspace root).
"""
import json
import subprocess
import sys


def version(v):
    return tuple(int(x) for x in v.split(".")) + (0,) * (3 - len(v.split(".")))


meta = json.loads(subprocess.run(
    ["cargo", "metadata", "--locked", "--format-version", "1"],
    check=True, capture_output=True, text=True).stdout)
packages = {p["id"]: p for p in meta["packages"]}
deps = {}
for node in meta["resolve"]["nodes"]:
    deps[node["id"]] = [d["pkg"] for d in node["deps"]
                        if any(k["kind"] in (None, "build") for k in d["dep_kinds"])]
fail = False
for member in meta["workspace_members"]:
    own = packages[member].get("rust_version")
    name = packages[member]["name"]
    if own is None:
        print(f"{name}: no rust-version declared")
        fail = True
        continue
    seen, todo = set(), list(deps[member])
    while todo:
        d = todo.pop()
        if d not in seen:
            seen.add(d)
            todo.extend(deps[d])
    need = [(version(packages[d]["rust_version"]), packages[d]["name"], packages[d]["version"])
            for d in seen if packages[d].get("rust_version")]
    worst = max(need, default=((0, 0, 0), "nothing", ""))
    if worst[0] > version(own):
        print(f"{name}: rust-version {own}, but {worst[1]} {worst[2]} needs "
              f"{'.'.join(map(str, worst[0]))}")
        fail = True
    else:
        print(f"{name}: rust-version {own}; its dependencies need at most "
              f"{'.'.join(map(str, worst[0]))} ({worst[1]})")
sys.exit(1 if fail else 0)
