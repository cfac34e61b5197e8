"""A tiny synthetic data set in the shard format of firmware-sim/DATA.md (tests only).

Learnable on purpose: query objects are red, the others blue, and the selection sentence asks
for red; goal poses are a circle of the sentence's radius bin around the structure frame.
"""

import json
import os
import shutil

import numpy as np
import torch
from safetensors.torch import save_file

from structformer_ref.scenes import random_object
from structformer_ref.tokenizer import Tokenizer


# firmware-sim's task::objects::CLASSES
CLASSES = ["Bag", "Basket", "BeerBottle", "Book", "Bottle", "Bowl", "Box", "Calculator", "Can", "Candle", "Cap",
           "CellPhone", "Controller", "Cup", "Donut", "Flashlight", "Fork", "Glasses", "Hammer", "Jar", "Keyboard",
           "Knife", "Lamp", "Laptop", "Marker", "Mouse", "Mug", "Pan", "Pen", "Plate", "Pot", "Remote", "Scissors",
           "Spoon", "Teapot"]


def _rz(yaw):
    c, s = np.cos(yaw), np.sin(yaw)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]], dtype=np.float64)


def _scene(rng, tok, num_pts, n=None, nq=None, with_class=True):
    n = int(rng.integers(3, 9)) if n is None else n
    nq = int(rng.integers(max(1, n - 5), min(n, 7) + 1)) if nq is None else nq
    is_q = np.zeros(n, dtype=np.int64)
    is_q[rng.permutation(n)[:nq]] = 1
    xyzs = np.zeros((11, num_pts, 3), np.float32)
    rgbs = np.zeros((11, num_pts, 3), np.float32)
    cents = np.zeros((11, 3), np.float32)
    for i in range(n):
        x, c = random_object(rng, num_pts, color="red" if is_q[i] else "blue")
        xyzs[i], rgbs[i] = x, c
        cents[i] = x.astype(np.float64).mean(0).astype(np.float32)
    kind = int(rng.integers(0, 2))  # circle or line
    shape = ("circle", "line")[kind]
    yaw = float(rng.uniform(-3.0, 3.0))
    px, py, radius = float(rng.uniform(0.3, 0.7)), float(rng.uniform(-0.3, 0.3)), float(rng.uniform(0.05, 0.25))
    struct_ids = tok.structure_sentence(shape, yaw, px, py, radius)
    sel = tok.selection_sentence(struct_ids, ("color", "red"))
    rs = _rz(yaw)
    struct_pose = np.concatenate([[px, py, 0.0], rs.reshape(-1)]).astype(np.float32)
    obj_poses = np.zeros((11, 12), np.float32)
    k = 0
    for i in range(n):
        if not is_q[i]:
            continue
        if shape == "circle":
            a = 2 * np.pi * k / nq
            t = [radius * np.cos(a), radius * np.sin(a), 0.05]
        else:
            t = [0.0, -radius + 2 * radius * k / max(nq - 1, 1), 0.05]
        rk = _rz(float(rng.uniform(-0.3, 0.3)))
        obj_poses[i] = np.concatenate([t, rk.reshape(-1)])
        k += 1
    return dict(xyzs=xyzs, rgbs=rgbs, num_objects=n, is_query=np.concatenate([is_q, -np.ones(11 - n, np.int64)]),
                centroids=cents, selection_sentence=np.asarray(sel, np.int64),
                structure_sentence=np.asarray(struct_ids, np.int64), struct_pose=struct_pose, obj_poses=obj_poses,
                structure_kind=kind, reference_type=1, seed=int(rng.integers(1 << 62)), num_query=nq,
                symmetry=np.array([i % 3 if i < n else -1 for i in range(11)], np.int64),
                # Fork, Knife, Spoon in turn (format v4)
                **({"class": np.array([(16, 21, 33)[i % 3] if i < n else -1 for i in range(11)], np.int64)}
                   if with_class else {}))


def write_dataset(out, vocab, splits=None, num_pts=128, seed=0, shard_size=16, n_objects=None, n_query=None,
                  with_class=True):
    """Write DIR/manifest.json, DIR/type_vocabs.json and DIR/{split}/shard_*.safetensors
    (n_objects / n_query: fixed counts per scene instead of random ones)."""
    splits = splits or {"train": 32, "val": 8, "test": 8}
    rng = np.random.default_rng(seed)
    os.makedirs(out, exist_ok=True)
    shutil.copyfile(vocab, os.path.join(out, "type_vocabs.json"))
    tok = Tokenizer(os.path.join(out, "type_vocabs.json"), comparator_as_mask=False)
    info = {}
    for split, n_scenes in splits.items():
        os.makedirs(os.path.join(out, split), exist_ok=True)
        scenes = [_scene(rng, tok, num_pts, n_objects, n_query, with_class) for _ in range(n_scenes)]
        shards = 0
        for start in range(0, n_scenes, shard_size):
            part = scenes[start:start + shard_size]
            tensors = {k: torch.as_tensor(np.stack([np.asarray(s[k]) for s in part])) for k in part[0]}
            save_file({k: v.contiguous() for k, v in tensors.items()},
                      os.path.join(out, split, f"shard_{shards:05d}.safetensors"))
            shards += 1
        info[split] = {"scenes": n_scenes, "shards": shards}
    manifest = {"num_pts": num_pts, "max_objects": 11, "max_query": 7, "vocab": "type_vocabs.json",
                "explicit_comparators": True, "splits": info, "structures": ["circle", "line"], "seed": seed,
                "reference_types": ["direct_class", "direct_color", "direct_material", "same_class", "same_color",
                                    "same_material", "height_less", "height_greater", "height_equal",
                                    "volume_less", "volume_greater", "volume_equal"]}
    if with_class:
        manifest["classes"] = CLASSES
    with open(os.path.join(out, "manifest.json"), "w") as fh:
        json.dump(manifest, fh, indent=1)
    return out
