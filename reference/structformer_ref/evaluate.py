"""Evaluate trained networks on a split of the gen-data shards.

    python -m structformer_ref.evaluate --pose MODEL_DIR --selection MODEL_DIR --data DIR
        [--split test] --json OUT [--markdown OUT.md] [--comparator-as-mask] [--threads N]

(a) The paper's Table II: per structure type, the mean position error (cm) and geodesic rotation
    error (degrees, arccos((tr(R_pred^T R_gt) - 1) / 2)) of the structure frame and of the objects.
    Decoding is deterministic (dropout off) and autoregressive: each prediction is the next
    slot's pose input (the original's one full pass per step, batched over scenes), the pose
    model given the ground-truth query objects in decoding order. An object's position error is
    the distance between the predicted and the true goal centroid in the WORLD frame
    (T_s t_k), its rotation error that of the world rotation R_s R_k. Two more columns separate
    the shape from the structure frame, which the instruction's bins fix only loosely: "shape
    pos", the distance between predicted and true t_k (each in its own structure frame), and
    "obj rot sym", the rotation error modulo the object's symmetry about its own (upright) z
    axis (format v2 data: round objects count only tilt, n-fold ones the nearest of n turns),
    and "shape rot sym", the same for R_k alone (the object's turn within the structure frame:
    what makes it tangent to a circle or across a line whatever the frame's own error).
(b) Selection precision / recall / F1 (selected iff logit > 0) per reference type and overall,
    plus the share of scenes whose whole selection is right and, on format v4 data, which
    classes were added or missed under which referent (`confusions`).
Either model may be left out. Object encodings use the precomputed-grouping path of pct.py,
which is bit-identical to the default one; only real objects are encoded (padding does not
change any result in eval mode).
"""

import argparse
import json
import math
import os
import sys
import warnings

import torch

from . import data as D
from .checkpoint import load_model_dir
from .rotation import geodesic_distance, rotation_of12, symmetric_rotation_error
from .tokenizer import Tokenizer

warnings.filterwarnings("ignore", message=".*enable_nested_tensor.*")
warnings.filterwarnings("ignore", message=".*mismatched key_padding_mask.*")


def _check_vocab(model_dir, data_dir):
    a = Tokenizer(os.path.join(model_dir, "type_vocabs.json")).tokens if os.path.exists(
        os.path.join(model_dir, "type_vocabs.json")) else None
    b = Tokenizer(D.vocab_path(data_dir)).tokens
    if a is not None and a != b:
        raise SystemExit(f"{model_dir}: vocabulary differs from the data's ({D.vocab_path(data_dir)})")


def _mask_comparators(ids, tok):
    """Map explicit comparator tokens (`height:less`) to `type:MASK`, as original checkpoints expect."""
    table = torch.arange(len(tok))
    for name, i in tok.vocab.items():
        typ, _, val = name.partition(":")
        if val in tok.comparators:
            table[i] = tok.vocab[f"{typ}:MASK"]
    return table[ids]


@torch.no_grad()
def decode_batch(model, ds, scenes):
    """Deterministic autoregressive decoding of `scenes`: struct poses [B, 12], object poses
    [B, 7, 12] (query slots in decoding order; padding rows are meaningless) and the batch."""
    from .train import pose_embeddings
    model.eval()
    b = ds.pose_batch(scenes)
    q, o = pose_embeddings(model, ds, b, fused=False)
    bsz = len(b["scenes"])
    struct_in = torch.zeros(bsz, 12)
    obj_in = torch.zeros(bsz, D.MAX_QUERY, 12)
    n_q = int((~b["qpad"]).sum(1).max())
    struct_pose = None
    for step in range(n_q + 1):
        s_raw, o_raw = model(None, None, b["qpad"], None, None, b["opad"], b["sentence"], b["sentence_pad"],
                             struct_in, obj_in, obj_emb=q, other_emb=o)
        if step == 0:
            struct_pose = model.to_pose12(s_raw)
            struct_in = struct_pose.clone()
        else:
            obj_in = obj_in.clone()
            obj_in[:, step - 1] = model.to_pose12(o_raw[:, step - 1])
    return struct_pose, obj_in, b


def _rot(p):
    return rotation_of12(p).double()


def world_motions(struct_pose, obj_poses):
    """Each object's goal centroid in the world, T_s t_k [B, Q, 3], and its world motion
    R_s R_k [B, Q, 3, 3] (float64)."""
    rs = _rot(struct_pose)
    w = torch.einsum("bij,bkj->bki", rs, obj_poses[..., :3].double()) + struct_pose[:, None, :3].double()
    return w, rs[:, None] @ _rot(obj_poses)


def pose_errors(struct_pred, obj_pred, struct_gt, obj_gt, valid, symmetry=None):
    """Per scene structure errors (cm, deg) and per real object world-frame errors (cm, deg),
    structure-frame position errors (cm) and rotation errors modulo symmetry (deg)."""
    rs_p, rs_g = _rot(struct_pred), _rot(struct_gt)
    ts_p, ts_g = struct_pred[:, :3].double(), struct_gt[:, :3].double()
    s_pos = 100 * (ts_p - ts_g).norm(dim=-1)
    s_rot = torch.rad2deg(geodesic_distance(rs_p, rs_g))
    rk_p, rk_g = _rot(obj_pred), _rot(obj_gt)
    w_p, rw_p = world_motions(struct_pred, obj_pred)
    w_g, rw_g = world_motions(struct_gt, obj_gt)
    o_pos = 100 * (w_p - w_g).norm(dim=-1)
    o_shape = 100 * (obj_pred[..., :3].double() - obj_gt[..., :3].double()).norm(dim=-1)
    o_rot = torch.rad2deg(geodesic_distance(rw_p, rw_g))
    sym = symmetry if symmetry is not None else torch.full(valid.shape, -1, dtype=torch.long)
    o_rot_sym = torch.rad2deg(symmetric_rotation_error(rw_p, rw_g, sym))
    o_shape_rot = torch.rad2deg(symmetric_rotation_error(rk_p, rk_g, sym))
    return (s_pos, s_rot, o_pos[valid], o_rot[valid], valid.nonzero()[:, 0], o_shape[valid], o_rot_sym[valid],
            o_shape_rot[valid])


def evaluate_pose(model_dir, data_dir, split, batch_size=32, log=True):
    _check_vocab(model_dir, data_dir)
    cfg, tok, model = load_model_dir(model_dir)
    ds = D.SceneSet(data_dir, split, cfg["dataset"]["num_pts"], rgb=not cfg["model"]["ignore_rgb"])
    ds.groups(verbose=log)
    scenes_all = ds.pose_scenes
    acc = {k: [] for k in ("s_pos", "s_rot", "o_pos", "o_rot", "o_kind", "kind", "o_shape", "o_rot_sym",
                           "o_shape_rot")}
    has_sym = ds.symmetry is not None
    for i in range(0, len(scenes_all), batch_size):
        scenes = scenes_all[i:i + batch_size]
        sp, op, b = decode_batch(model, ds, scenes)
        s_pos, s_rot, o_pos, o_rot, o_scene, o_shape, o_rot_sym, o_shape_rot = pose_errors(
            sp, op, b["struct_pose"], b["obj_poses"], ~b["qpad"], b["obj_symmetry"])
        kind = ds.structure_kind[scenes]
        for k, v in (("s_pos", s_pos), ("s_rot", s_rot), ("o_pos", o_pos), ("o_rot", o_rot),
                     ("o_shape", o_shape), ("o_rot_sym", o_rot_sym), ("o_shape_rot", o_shape_rot),
                     ("kind", kind), ("o_kind", kind[o_scene])):
            acc[k].append(v)
        if log:
            print(f"\rpose: {min(i + batch_size, len(scenes_all))}/{len(scenes_all)} scenes", end="", file=sys.stderr)
    if log:
        print(file=sys.stderr)
    cat = {k: torch.cat(v) if v else torch.zeros(0) for k, v in acc.items()}
    rows = {}
    for ki, name in list(enumerate(D.STRUCTURES)) + [(None, "all")]:
        sm = torch.ones_like(cat["kind"], dtype=torch.bool) if ki is None else cat["kind"] == ki
        om = torch.ones_like(cat["o_kind"], dtype=torch.bool) if ki is None else cat["o_kind"] == ki
        if int(sm.sum()) == 0:
            continue

        def mean(x, m):
            return float(x[m].mean()) if int(m.sum()) else float("nan")

        rows[name] = {"scenes": int(sm.sum()), "objects": int(om.sum()),
                      "struct_pos_cm": mean(cat["s_pos"], sm), "struct_rot_deg": mean(cat["s_rot"], sm),
                      "obj_pos_cm": mean(cat["o_pos"], om), "obj_rot_deg": mean(cat["o_rot"], om),
                      "shape_pos_cm": mean(cat["o_shape"], om),
                      "obj_rot_sym_deg": mean(cat["o_rot_sym"], om) if has_sym else None,
                      "shape_rot_sym_deg": mean(cat["o_shape_rot"], om) if has_sym else None}
    skipped = len(ds) - len(scenes_all)
    return {"model": os.path.abspath(model_dir), "split": split, "scenes_skipped": skipped, "by_structure": rows}


def evaluate_selection(model_dir, data_dir, split, batch_size=32, comparator_as_mask=False, log=True):
    from .train import selection_forward
    _check_vocab(model_dir, data_dir)
    cfg, tok, model = load_model_dir(model_dir)
    ds = D.SceneSet(data_dir, split, cfg["dataset"]["num_pts"], rgb=True)
    if comparator_as_mask:
        ds.selection_sentence = _mask_comparators(ds.selection_sentence, tok)
    ds.groups(verbose=log)
    manifest = D.load_manifest(data_dir)
    names = manifest.get("reference_types") or list(D.REFERENCE_TYPES)
    classes = manifest.get("classes") if ds.obj_class is not None else None
    stats, confusions = {}, {}
    model.eval()
    with torch.no_grad():
        for i in range(0, len(ds), batch_size):
            scenes = torch.arange(i, min(i + batch_size, len(ds)))
            logits, labels, valid = selection_forward(model, ds, scenes, fused=False)
            pred, gt = logits > 0, labels > 0.5
            for j, s in enumerate(scenes.tolist()):
                v = valid[j]
                p, g = pred[j][v], gt[j][v]
                for key in (names[int(ds.reference_type[s])], "all"):
                    st = stats.setdefault(key, {"scenes": 0, "objects": 0, "tp": 0, "fp": 0, "fn": 0, "exact": 0})
                    st["scenes"] += 1
                    st["objects"] += int(v.sum())
                    st["tp"] += int((p & g).sum())
                    st["fp"] += int((p & ~g).sum())
                    st["fn"] += int((~p & g).sum())
                    st["exact"] += int(bool((p == g).all()))
                if classes is not None and not bool((p == g).all()):
                    # which classes were wanted and which were added or missed: the referents
                    # and look-alikes the network confuses (format v4 data only)
                    cls = ds.obj_class[ds.obj_start[s] + torch.arange(len(p))]
                    wanted = "+".join(sorted({classes[c] for c in cls[g].tolist()}))
                    for kind, m in (("added", p & ~g), ("missed", ~p & g)):
                        for c in cls[m].tolist():
                            key = f"{names[int(ds.reference_type[s])]}: {wanted} {kind} {classes[c]}"
                            confusions[key] = confusions.get(key, 0) + 1
            if log:
                print(f"\rselection: {min(i + batch_size, len(ds))}/{len(ds)} scenes", end="", file=sys.stderr)
    if log:
        print(file=sys.stderr)
    rows = {}
    order = [n for n in names if n in stats] + ["all"]
    for key in order:
        st = stats[key]
        prec = st["tp"] / (st["tp"] + st["fp"]) if st["tp"] + st["fp"] else float("nan")
        rec = st["tp"] / (st["tp"] + st["fn"]) if st["tp"] + st["fn"] else float("nan")
        f1 = 2 * prec * rec / (prec + rec) if prec + rec > 0 else float("nan")
        rows[key] = dict(st, precision=prec, recall=rec, f1=f1, scene_accuracy=st["exact"] / st["scenes"])
    top = dict(sorted(confusions.items(), key=lambda kv: (-kv[1], kv[0])))
    return {"model": os.path.abspath(model_dir), "split": split, "comparator_as_mask": comparator_as_mask,
            "by_reference_type": rows, "confusions": top}


def _f(x, nd=2):
    return "n/a" if x is None or (isinstance(x, float) and math.isnan(x)) else f"{x:.{nd}f}"


def markdown(result):
    out = []
    if "pose" in result:
        p = result["pose"]
        out += [f"### Pose generator on `{p['split']}` (deterministic autoregressive decoding)", "",
                "| structure | scenes | objects | struct pos (cm) | struct rot (deg) | obj pos (cm) | obj rot (deg) "
                "| shape pos (cm) | obj rot sym (deg) | shape rot sym (deg) |",
                "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
        for name, r in p["by_structure"].items():
            out.append(f"| {name} | {r['scenes']} | {r['objects']} | {_f(r['struct_pos_cm'])} | "
                       f"{_f(r['struct_rot_deg'])} | {_f(r['obj_pos_cm'])} | {_f(r['obj_rot_deg'])} | "
                       f"{_f(r.get('shape_pos_cm'))} | {_f(r.get('obj_rot_sym_deg'))} | "
                       f"{_f(r.get('shape_rot_sym_deg'))} |")
        out.append("")
    if "selection" in result:
        s = result["selection"]
        out += [f"### Object selection on `{s['split']}` (selected iff logit > 0)", "",
                "| reference | scenes | objects | precision | recall | F1 | scenes all right |",
                "|---|---:|---:|---:|---:|---:|---:|"]
        for name, r in s["by_reference_type"].items():
            out.append(f"| {name} | {r['scenes']} | {r['objects']} | {_f(r['precision'], 3)} | "
                       f"{_f(r['recall'], 3)} | {_f(r['f1'], 3)} | {_f(r['scene_accuracy'], 3)} |")
        out.append("")
        if s.get("confusions"):
            out += ["Wrong selections (reference: the wanted classes, then an object added or missed):", ""]
            out += [f"- {k}: {n}" for k, n in list(s["confusions"].items())[:20]]
            out.append("")
    return "\n".join(out)


def _clean(x):
    """NaN (an empty class) -> null, so the JSON is standard."""
    if isinstance(x, dict):
        return {k: _clean(v) for k, v in x.items()}
    if isinstance(x, float) and math.isnan(x):
        return None
    return x


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pose", help="pose generator model directory")
    ap.add_argument("--selection", help="selection network model directory")
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--json", required=True, help="write the results here")
    ap.add_argument("--markdown", help="also write markdown tables here")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--comparator-as-mask", action="store_true",
                    help="map comparator tokens to type:MASK (original checkpoints' tokenizer quirk)")
    a = ap.parse_args(argv)
    if not a.pose and not a.selection:
        ap.error("give --pose and/or --selection")
    torch.set_num_threads(a.threads)
    result = {"data": os.path.abspath(a.data), "split": a.split}
    if a.pose:
        result["pose"] = evaluate_pose(a.pose, a.data, a.split, a.batch_size)
    if a.selection:
        result["selection"] = evaluate_selection(a.selection, a.data, a.split, a.batch_size, a.comparator_as_mask)
    with open(a.json, "w") as fh:
        json.dump(_clean(result), fh, indent=1)
    md = markdown(result)
    if a.markdown:
        with open(a.markdown, "w") as fh:
            fh.write(md + "\n")
    print(md)
    return result


if __name__ == "__main__":
    main()
