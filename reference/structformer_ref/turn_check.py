"""Offline check of the simulator's turn rules on decoded poses.

    python -m structformer_ref.turn_check --pose MODEL_DIR --data DIR [--split test]
        [--structure circle|line] [--tol-deg 20]

`firmware-sim`'s instruction criteria (`criteria.rs`) want every non-round object of a circle
tangent to it (yaw = its angle about the objects' mean + pi/2, modulo its symmetry) and every
one of a line turned across it (yaw = line direction - pi/2, either way round). This applies
the same rules to the pose generator's deterministic autoregressive decoding on a split (the
true query objects, so selection errors do not enter), without the simulator: the final yaw of
object k is yaw(R_s R_k) plus its observed yaw, and the goal's satisfies the rule exactly, so
the rule's error is

    yaw(pred world motion) - yaw(true world motion) - (rule direction at the predicted
    positions - the same at the true positions)

wrapped to the object's symmetry (a half turn for lines). Prints per symmetry order how many
objects are more than `tol` off, how many scenes have one, and a histogram: a wrong-way-round
asymmetric object shows up at 140-180 degrees.
"""

import argparse
import math
import sys
from collections import Counter

import torch

from . import data as D
from .checkpoint import load_model_dir
from .evaluate import decode_batch, world_motions


def _wrap(a, per):
    return (a + per / 2) % per - per / 2


def _world(struct_pose, obj_poses):
    """World centroids [B, Q, 3] and yaws [B, Q] of the motions R_s R_k."""
    w, rw = world_motions(struct_pose, obj_poses)
    return w, torch.atan2(rw[..., 1, 0], rw[..., 0, 0])


def _line_direction(xy):
    d = xy - xy.mean(0)
    _, vec = torch.linalg.eigh(d.T @ d)
    return math.atan2(float(vec[1, -1]), float(vec[0, -1]))


def rule_errors(kind, struct_pred, obj_pred, struct_gt, obj_gt, valid, symmetry):
    """Per non-round real object: (scene row, symmetry, error in rad) of the turn rule of
    `kind` ("circle" or "line") for predicted against true poses."""
    wp, yp = _world(struct_pred, obj_pred)
    wg, yg = _world(struct_gt, obj_gt)
    out = []
    for j in range(valid.shape[0]):
        m = valid[j]
        if int(m.sum()) < 2:
            continue
        xp, xg = wp[j][m][:, :2], wg[j][m][:, :2]
        if kind == "line":
            shift = _line_direction(xp) - _line_direction(xg)
        cp, cg = xp.mean(0), xg.mean(0)
        for k in range(int(m.sum())):
            sym = int(symmetry[j, k])
            if sym == 0:
                continue
            if kind == "line":
                per = math.pi
            else:
                per = 2 * math.pi / max(sym, 1)
                shift = (math.atan2(float(xp[k, 1] - cp[1]), float(xp[k, 0] - cp[0]))
                         - math.atan2(float(xg[k, 1] - cg[1]), float(xg[k, 0] - cg[0])))
            out.append((j, sym, _wrap(float(yp[j, k] - yg[j, k]) - shift, per)))
    return out


def check(model_dir, data_dir, split, kind, tol_deg=20.0, batch_size=32):
    cfg, _, model = load_model_dir(model_dir)
    ds = D.SceneSet(data_dir, split, cfg["dataset"]["num_pts"], rgb=not cfg["model"]["ignore_rgb"])
    if ds.symmetry is None:
        raise SystemExit(f"{data_dir}: no symmetry tensor (gen-data format v2 or later needed)")
    ds.groups(verbose=False)
    ki = D.STRUCTURES.index(kind)
    scenes = [s for s in ds.pose_scenes if int(ds.structure_kind[s]) == ki]
    rows = []
    for i in range(0, len(scenes), batch_size):
        sc = scenes[i:i + batch_size]
        sp, op, b = decode_batch(model, ds, sc)
        for j, sym, e in rule_errors(kind, sp, op, b["struct_pose"], b["obj_poses"], ~b["qpad"], b["obj_symmetry"]):
            rows.append((int(sc[j]), sym, abs(math.degrees(e))))
    by_sym = {}
    for sym in sorted({r[1] for r in rows}):
        errs = [r[2] for r in rows if r[1] == sym]
        by_sym[sym] = {"objects": len(errs), "mean_deg": sum(errs) / len(errs),
                       "over_tol": sum(e > tol_deg for e in errs),
                       "histogram_20deg": sorted(Counter(int(e // 20) * 20 for e in errs).items())}
    return {"structure": kind, "split": split, "scenes": len(scenes), "objects": len(rows),
            "scenes_over_tol": len({r[0] for r in rows if r[2] > tol_deg}), "by_symmetry": by_sym}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--pose", required=True, help="pose generator model directory")
    ap.add_argument("--data", required=True, help="gen-data directory")
    ap.add_argument("--split", default="test")
    ap.add_argument("--structure", default="circle", choices=["circle", "line"])
    ap.add_argument("--tol-deg", type=float, default=20.0, help="the criteria's YAW_TOL (20 degrees)")
    ap.add_argument("--threads", type=int, default=1)
    args = ap.parse_args(argv)
    torch.set_num_threads(args.threads)
    r = check(args.pose, args.data, args.split, args.structure, args.tol_deg)
    print(f"{r['structure']} {r['split']}: {r['scenes_over_tol']}/{r['scenes']} scenes with a non-round object "
          f"more than {args.tol_deg:g} deg off the rule ({r['objects']} non-round objects)")
    for sym, v in r["by_symmetry"].items():
        print(f"  symmetry {sym}: {v['over_tol']}/{v['objects']} off, mean {v['mean_deg']:.1f} deg, "
              f"by 20 deg: {v['histogram_20deg']}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
