"""Export golden cases (contract §7) from original-layout model directories.

    python -m structformer_ref.golden --selection-dir tests/golden/selection \\
        --pose-dir tests/golden/pose --out tests/golden/cases

Pose outputs are computed the original's way: one full forward pass of the whole network per
decoding step (`inference.decode_full`). Sampled cases use the contract's counter-based masks (§5).
Also writes `tokenizer_cases.json`: structured instructions and the ids they must give.
"""

import argparse
import json
import os
import sys
import warnings

import numpy as np
import torch

from . import inference
from .checkpoint import load_model_dir
from .scenes import random_object
from .tokenizer import TokenizeError, Tokenizer

warnings.filterwarnings("ignore", message=".*enable_nested_tensor.*")
warnings.filterwarnings("ignore", message=".*mismatched key_padding_mask.*")

TINY = dict(size_range=(0.01, 0.01))
LARGE = dict(size_range=(0.30, 0.30))


def objects(rng, specs, num_pts):
    """specs: list of kwargs dicts for scenes.random_object -> (xyzs, rgbs)."""
    out = [random_object(rng, num_pts, **s) for s in specs]
    return [o[0] for o in out], [o[1] for o in out]


# name, structure (shape, yaw, x, y, radius), query feature, anchor features, object specs, explicit comparators
SELECTION_CASES = [
    ("sel_single_object", ("circle", 0.3, 0.5, 0.0, 0.12), ("color", "red"), [], [{}], False),
    ("sel_max_objects_relational", ("line", -1.2, 0.6, 0.2, 0.15), ("height", "less"),
     [("class", "Mug"), ("color", "blue"), ("material", "glass")], [{}] * 11, False),
    ("sel_same_color_tower_pad_radius", ("tower", 2.0, 0.45, -0.1, None), ("color", None),
     [("class", "Bowl"), ("material", "metal")], [{}] * 5, False),
    ("sel_duplicate_points", ("line", 0.0, 0.5, 0.3, 0.2), ("material", "metal"), [],
     [dict(visible_points=40), dict(visible_points=300), {}, dict(visible_points=5)], False),
    ("sel_tiny_and_large", ("dinner", -2.5, 0.55, 0.0, None), ("class", "Bowl"), [],
     [TINY, LARGE, {}, TINY, LARGE, {}], False),
    ("sel_explicit_comparator", ("circle", 1.0, 0.4, -0.25, 0.25), ("volumn", "greater"),
     [("class", "Cup")], [{}] * 7, True),
]

# name, structure, query specs, other specs, rgbs stored, dropout (None or (seed, samples))
POSE_CASES = [
    ("pose_single_object", ("circle", 0.5, 0.5, 0.1, 0.1), [{}], [], False, None),
    ("pose_max_objects", ("line", -0.7, 0.6, -0.2, 0.18), [{}] * 7, [{}] * 5, True, None),
    ("pose_no_others_tower_pad_radius", ("tower", 1.5, 0.45, 0.0, None), [{}] * 3, [], False, None),
    ("pose_duplicate_points_dinner", ("dinner", 3.0, 0.5, 0.25, None),
     [dict(visible_points=30), {}, dict(visible_points=200), {}], [dict(visible_points=8), {}], False, None),
    ("pose_tiny_and_large", ("circle", -3.0, 0.55, -0.3, 0.28), [TINY, LARGE], [{}, TINY, LARGE], True, None),
    ("pose_rgb_ignored", ("circle", 2.2, 0.4, 0.05, 0.05), [{}] * 5, [{}] * 5, True, None),
    ("pose_sampled_circle", ("circle", 0.0, 0.5, 0.0, 0.15), [{}] * 3, [{}] * 2, False, (7, 4)),
    ("pose_sampled_max_objects", ("line", 1.3, 0.65, 0.1, 0.2), [{}] * 7, [{}] * 5, True, (123456789, 3)),
]


_DTYPES = {torch.float32: "F32", torch.int64: "I64"}


def save_file(tensors, path, metadata):
    """Write a safetensors file with a sorted header, so regenerating gives identical bytes
    (the safetensors package orders the metadata by hash)."""
    header, blobs, offset = {"__metadata__": dict(sorted(metadata.items()))}, [], 0
    for name in sorted(tensors):
        t = tensors[name].contiguous()
        data = t.numpy().astype(t.numpy().dtype.newbyteorder("<")).tobytes()
        header[name] = {"dtype": _DTYPES[t.dtype], "shape": list(t.shape), "data_offsets": [offset, offset + len(data)]}
        blobs.append(data)
        offset += len(data)
    raw = json.dumps(header, separators=(",", ":")).encode()
    raw += b" " * (-len(raw) % 8)
    with open(path, "wb") as fh:
        fh.write(len(raw).to_bytes(8, "little"))
        fh.write(raw)
        for b in blobs:
            fh.write(b)


def _t(a):
    return torch.as_tensor(np.asarray(a, dtype=np.float32)).contiguous()


def _stack(clouds, num_pts):
    return _t(np.stack(clouds)) if clouds else torch.zeros(0, num_pts, 3)


def export_selection(model_dir, out, seed):
    cfg, tok, model = load_model_dir(model_dir)
    d = cfg["dataset"]
    written = []
    for i, (name, struct, query, anchor, specs, explicit) in enumerate(SELECTION_CASES):
        rng = np.random.default_rng([seed, 1, i])
        t = Tokenizer(tok.type_vocabs, comparator_as_mask=not explicit)
        ids = t.selection_sentence(t.structure_sentence(*struct), query, anchor)
        xyzs, rgbs = objects(rng, specs, d["num_pts"])
        logits = inference.select(model, xyzs, rgbs, ids, d["max_num_all_objects"])
        tensors = {"xyzs": _stack(xyzs, d["num_pts"]), "rgbs": _stack(rgbs, d["num_pts"]),
                   "sentence": torch.as_tensor(ids, dtype=torch.int64), "logits": logits.float().contiguous()}
        meta = {"kind": "selection", "fps_start": "0", "description": name,
                "comparator_tokens": "explicit" if explicit else "original"}
        path = os.path.join(out, f"{name}.safetensors")
        save_file(tensors, path, metadata=meta)
        written.append((name, f"{len(xyzs)} objects, logits {np.round(logits.numpy(), 3).tolist()}"))
    return written


def export_pose(model_dir, out, seed):
    cfg, tok, model = load_model_dir(model_dir)
    d, m = cfg["dataset"], cfg["model"]
    written = []
    for i, (name, struct, qspecs, ospecs, with_rgb, dropout) in enumerate(POSE_CASES):
        rng = np.random.default_rng([seed, 2, i])
        ids = tok.structure_sentence(*struct)
        qx, qc = objects(rng, qspecs, d["num_pts"])
        ox, oc = objects(rng, ospecs, d["num_pts"])
        args = (qx, qc, ox, oc, ids, d["max_num_objects"], d["max_num_other_objects"], d["num_pts"])
        meta = {"kind": "pose", "fps_start": "0", "description": name}
        if dropout is None:
            sp, op = inference.decode_full(model, *args)
            meta["dropout"] = "off"
        else:
            s_seed, samples = dropout
            sm, om = inference.sampler_masks(s_seed, samples, len(qx), m["structure_dropout"], m["object_dropout"])
            outs = [inference.decode_full(model, *args, masks=(sm[b], om[b])) for b in range(samples)]
            sp = torch.stack([o[0] for o in outs])
            op = torch.stack([o[1] for o in outs])
            meta.update({"dropout": "sampled", "seed": str(s_seed), "samples": str(samples)})
        tensors = {"xyzs": _stack(qx, d["num_pts"]), "other_xyzs": _stack(ox, d["num_pts"]),
                   "sentence": torch.as_tensor(ids, dtype=torch.int64),
                   "struct_pose": sp.float().contiguous(), "obj_poses": op.float().contiguous()}
        if with_rgb:
            tensors["rgbs"] = _stack(qc, d["num_pts"])
            tensors["other_rgbs"] = _stack(oc, d["num_pts"])
        path = os.path.join(out, f"{name}.safetensors")
        save_file(tensors, path, metadata=meta)
        written.append((name, f"{len(qx)} query + {len(ox)} other, dropout {meta['dropout']}"))
    return written


def tokenizer_cases(vocab_file):
    """Structured instructions and their ids in both comparator modes, plus rejected ones."""
    instructions = [
        {"structure": ["circle", 0.3, 0.5, 0.0, 0.12], "query": ["color", "red"], "anchor": []},
        {"structure": ["line", -1.2, 0.6, 0.2, 0.15], "query": ["height", "less"],
         "anchor": [["class", "Mug"], ["color", "blue"], ["material", "glass"]]},
        {"structure": ["tower", 2.0, 0.45, -0.1, None], "query": ["color", None],
         "anchor": [["class", "Bowl"], ["material", "metal"]]},
        {"structure": ["dinner", -3.141593, 0.0, -0.5, None], "query": ["volumn", "equal"],
         "anchor": [["class", "Teapot"]]},
        {"structure": ["circle", 3.141593, 1.0, 0.5, 0.3], "query": ["class", "Scissors"], "anchor": []},
        {"structure": ["line", 0.0, 0.3333334, 0.0, 0.1], "query": ["volumn", "greater"], "anchor": [["color", "cyan"]]},
        {"structure": ["circle", 0.0, 0.5, 0.0, 0.35], "query": ["color", "red"], "anchor": []},
        {"structure": ["circle", 0.0, 0.5, 0.0, 0.1], "query": ["color", "purple"], "anchor": []},
        {"structure": ["hexagon", 0.0, 0.5, 0.0, 0.1], "query": ["color", "red"], "anchor": []},
        {"structure": ["circle", 0.0, 1.5, 0.0, 0.1], "query": ["color", "red"], "anchor": []},
        {"structure": ["circle", 0.0, 0.5, 0.0, 0.1], "query": ["weight", "less"], "anchor": [["class", "Cup"]]},
    ]
    cases = []
    for ins in instructions:
        for explicit in (False, True):
            t = Tokenizer(vocab_file, comparator_as_mask=not explicit)
            case = dict(ins, comparator_tokens="explicit" if explicit else "original")
            try:
                s = t.structure_sentence(*ins["structure"])
                case["structure_ids"] = s
                case["selection_ids"] = t.selection_sentence(s, tuple(ins["query"]), [tuple(a) for a in ins["anchor"]])
            except TokenizeError as e:
                case["error"] = str(e)
            cases.append(case)
    tok = Tokenizer(vocab_file)
    return {"vocab_size": len(tok), "tokens": tok.tokens, "cases": cases}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--selection-dir", required=True, help="original-layout selection network directory")
    ap.add_argument("--pose-dir", required=True, help="original-layout pose generator directory")
    ap.add_argument("--out", required=True, help="directory for the .safetensors cases")
    ap.add_argument("--seed", type=int, default=0, help="seed of the synthetic scenes (default 0)")
    a = ap.parse_args(argv)
    os.makedirs(a.out, exist_ok=True)
    torch.set_num_threads(1)
    rows = export_selection(a.selection_dir, a.out, a.seed) + export_pose(a.pose_dir, a.out, a.seed)
    vocab = os.path.join(a.selection_dir, "type_vocabs.json")
    with open(os.path.join(a.out, "tokenizer_cases.json"), "w") as fh:
        json.dump(tokenizer_cases(vocab), fh, indent=1)
        fh.write("\n")
    for name, what in rows:
        print(f"{name}: {what}", file=sys.stderr)


if __name__ == "__main__":
    main()
