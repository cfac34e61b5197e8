"""Golden-format cases (contract §7) from real scenes of a gen-data split and trained models.

    python -m structformer_ref.cases_from_data --selection-dir M --pose-dir M --data DIR \
        --split test --per-structure 6 --out CASES

For the first `per-structure` scenes of each structure type in the split: one selection case
(all objects, the scene's 9-token sentence, the reference's logits) and one deterministic pose
case (the ground-truth query objects, the others, the 5-token sentence, the reference's
autoregressive poses). `weights-tool conform MODEL.sfw CASES/*.safetensors` then measures a
converted (e.g. quantised) model against the PyTorch reference on real scenes.

    python -m structformer_ref.cases_from_data --pose-dir M --refresh-pose CASES

recomputes the reference poses of CASES/pose_*.safetensors with pose model M and keeps their
inputs (clouds, sentence) and metadata: the cases of a fine-tuned pose network on the same
scenes, while the selection cases stay those of the unchanged selection network.
"""

import argparse
import glob
import os

import torch

from . import inference
from .checkpoint import load_model_dir
from .data import SceneSet
from .golden import save_file

KINDS = ["circle", "line", "tower", "dinner"]


def scene_objects(ds, s):
    n, start = int(ds.num_objects[s]), int(ds.obj_start[s])
    return ds.xyz[start:start + n], ds.rgb[start:start + n]


def export(selection_dir, pose_dir, data_dir, split, per_structure, out):
    os.makedirs(out, exist_ok=True)
    _, _, sel = load_model_dir(selection_dir)
    pcfg, _, pose = load_model_dir(pose_dir)
    d = pcfg["dataset"]
    ds = SceneSet(data_dir, split, num_pts=d["num_pts"], rgb=True, cache=False)
    written = []
    for k, kind in enumerate(KINDS):
        scenes = [s for s in range(len(ds)) if int(ds.structure_kind[s]) == k and bool(ds.pose_ok[s])][:per_structure]
        for j, s in enumerate(scenes):
            xyz, rgb = scene_objects(ds, s)
            sent = ds.selection_sentence[s].tolist()
            logits = inference.select(sel, list(xyz), list(rgb), sent)
            name = f"real_{split}_{kind}_{j}"
            save_file({"xyzs": xyz.contiguous(), "rgbs": rgb.contiguous(),
                       "sentence": torch.as_tensor(sent, dtype=torch.int64),
                       "logits": logits.float().contiguous()},
                      os.path.join(out, f"sel_{name}.safetensors"),
                      {"kind": "selection", "fps_start": "0", "description": f"{name} scene {s}",
                       "comparator_tokens": "explicit"})
            iq = ds.is_query[s, :xyz.shape[0]]
            q = [i for i in range(xyz.shape[0]) if int(iq[i]) == 1]
            o = [i for i in range(xyz.shape[0]) if int(iq[i]) != 1]
            qx, ox = [xyz[i] for i in q], [xyz[i] for i in o]
            ssent = ds.structure_sentence[s].tolist()
            sp, op = inference.decode_full(pose, qx, None, ox, None, ssent,
                                           d["max_num_objects"], d["max_num_other_objects"], d["num_pts"])
            other = torch.stack(ox) if ox else torch.zeros(0, d["num_pts"], 3)
            save_file({"xyzs": torch.stack(qx).contiguous(), "other_xyzs": other.contiguous(),
                       "sentence": torch.as_tensor(ssent, dtype=torch.int64),
                       "struct_pose": sp.float().contiguous(), "obj_poses": op.float().contiguous()},
                      os.path.join(out, f"pose_{name}.safetensors"),
                      {"kind": "pose", "fps_start": "0", "dropout": "off", "description": f"{name} scene {s}"})
            written.append(name)
    return written


def refresh_pose(pose_dir, cases):
    """Rewrites each CASES/pose_*.safetensors with `pose_dir`'s deterministic poses."""
    from safetensors import safe_open
    pcfg, _, pose = load_model_dir(pose_dir)
    d = pcfg["dataset"]
    paths = sorted(glob.glob(os.path.join(cases, "pose_*.safetensors")))
    if not paths:
        raise SystemExit(f"{cases}: no pose_*.safetensors")
    for path in paths:
        with safe_open(path, "pt") as f:
            meta = f.metadata()
            t = {k: f.get_tensor(k) for k in f.keys()}
        qx, ox = list(t["xyzs"]), list(t["other_xyzs"])
        sp, op = inference.decode_full(pose, qx, None, ox, None, t["sentence"].tolist(),
                                       d["max_num_objects"], d["max_num_other_objects"], d["num_pts"])
        t["struct_pose"], t["obj_poses"] = sp.float().contiguous(), op.float().contiguous()
        save_file(t, path, meta)
    return paths


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--selection-dir")
    ap.add_argument("--pose-dir", required=True)
    ap.add_argument("--data")
    ap.add_argument("--split", default="test")
    ap.add_argument("--per-structure", type=int, default=6)
    ap.add_argument("--out")
    ap.add_argument("--refresh-pose", metavar="CASES",
                    help="recompute the poses of CASES/pose_*.safetensors with --pose-dir, inputs kept")
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    if a.refresh_pose:
        with torch.no_grad():
            paths = refresh_pose(a.pose_dir, a.refresh_pose)
        print(f"rewrote {len(paths)} pose cases in {a.refresh_pose}")
        return
    if not (a.selection_dir and a.data and a.out):
        ap.error("--selection-dir, --data and --out are needed unless --refresh-pose")
    with torch.no_grad():
        names = export(a.selection_dir, a.pose_dir, a.data, a.split, a.per_structure, a.out)
    print(f"wrote {2 * len(names)} cases to {a.out}")


if __name__ == "__main__":
    main()
