"""Golden-format cases (contract §7) from real scenes of a gen-data split and trained models.

    python -m structformer_ref.cases_from_data --selection-dir M --pose-dir M --data DIR \
        --split test --per-structure 6 --out CASES

For the first `per-structure` scenes of each structure type in the split: one selection case
(all objects, the scene's 9-token sentence, the reference's logits) and one deterministic pose
case (the ground-truth query objects, the others, the 5-token sentence, the reference's
autoregressive poses). `weights-tool conform MODEL.sfw CASES/*.safetensors` then measures a
converted (e.g. quantised) model against the PyTorch reference on real scenes.
"""

import argparse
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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--selection-dir", required=True)
    ap.add_argument("--pose-dir", required=True)
    ap.add_argument("--data", required=True)
    ap.add_argument("--split", default="test")
    ap.add_argument("--per-structure", type=int, default=6)
    ap.add_argument("--out", required=True)
    ap.add_argument("--threads", type=int, default=1)
    a = ap.parse_args(argv)
    torch.set_num_threads(a.threads)
    with torch.no_grad():
        names = export(a.selection_dir, a.pose_dir, a.data, a.split, a.per_structure, a.out)
    print(f"wrote {2 * len(names)} cases to {a.out}")


if __name__ == "__main__":
    main()
