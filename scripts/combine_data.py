#!/usr/bin/env python3
"""Combine gen-data directories into one training set without copying shards.

    python3 scripts/combine_data.py OUT BASE EXTRA [EXTRA ...]

OUT/train holds symlinks to BASE's train shards followed by every EXTRA's train shards
(renumbered shard_00000, ...); OUT/val and OUT/test are symlinks to BASE's, so validation and
the held-out test split stay exactly BASE's. OUT/manifest.json is BASE's with the train split's
counts and files updated and a `combined_from` entry naming the sources. Used for the
class-reference data of selection stage 5 (`gen-data --reference direct_class,same_class`).
Standard library only.
"""
import glob
import json
import os
import shutil
import sys


def train_shards(d):
    files = sorted(glob.glob(os.path.join(d, "train", "shard_*.safetensors")))
    if not files:
        sys.exit(f"{d}: no train/shard_*.safetensors")
    return files


def main(argv):
    if len(argv) < 3:
        sys.exit(__doc__)
    out, base, extras = os.path.abspath(argv[0]), os.path.abspath(argv[1]), [os.path.abspath(a) for a in argv[2:]]
    manifests = {d: json.load(open(os.path.join(d, "manifest.json"))) for d in [base] + extras}
    m = manifests[base]
    for d, e in manifests.items():
        for key in ("num_pts", "max_objects", "max_query", "max_other", "vocab", "explicit_comparators", "format"):
            if e.get(key) != m.get(key):
                sys.exit(f"{d}: manifest {key} {e.get(key)!r} differs from {base}'s {m.get(key)!r}")
        if open(os.path.join(d, "type_vocabs.json")).read() != open(os.path.join(base, "type_vocabs.json")).read():
            sys.exit(f"{d}: type_vocabs.json differs from {base}'s")
    if os.path.exists(out) and os.listdir(out):
        sys.exit(f"{out} exists and is not empty")
    os.makedirs(os.path.join(out, "train"), exist_ok=True)
    for sp in ("val", "test"):
        os.symlink(os.path.join(base, sp), os.path.join(out, sp))
    src = train_shards(base) + [f for d in extras for f in train_shards(d)]
    files = []
    for i, p in enumerate(src):
        name = f"train/shard_{i:05d}.safetensors"
        os.symlink(p, os.path.join(out, name))
        files.append(name)
    tr = m["splits"]["train"]
    tr.update(files=files, shards=len(files))
    for d in extras:
        e = manifests[d]["splits"]["train"]
        tr["scenes"] += e["scenes"]
        per = tr.setdefault("per_structure", {})
        for k, n in e.get("per_structure", {}).items():
            per[k] = per.get(k, 0) + n
    m["combined_from"] = {"base": base, "extra_train": {d: manifests[d].get("references", "all reference types") for d in extras}}
    with open(os.path.join(out, "manifest.json"), "w") as f:
        json.dump(m, f, indent=1)
        f.write("\n")
    shutil.copy(os.path.join(base, "type_vocabs.json"), out)
    print(f"{out}: {tr['scenes']} train scenes in {len(files)} shards {tr['per_structure']}")


if __name__ == "__main__":
    main(sys.argv[1:])
