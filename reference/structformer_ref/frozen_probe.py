"""A linear probe on a network's frozen point cloud features: logistic regression (L-BFGS, three
L2 weights) from the 240-d embeddings of the forks, knives and spoons of a gen-data directory's
train split, scored on its val split (other scenes). Prints each weight's accuracy and the
validation confusion matrix.

    python -m structformer_ref.frozen_probe MODEL_DIR DATA_DIR

MODEL_DIR: an original-layout model directory (`from_sfw` writes one from a .sfw); DATA_DIR:
gen-data format v4 (object classes). Unlike `class_probe`, the encoder is not trained: this is
what the network's features already tell apart (docs/training.md, "The cutlery").
"""
import sys
import time

import torch

from . import data as D
from .checkpoint import load_model_dir
from .pct import precompute_groups


def main(argv=None):
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) != 2:
        raise SystemExit(__doc__)

    torch.set_num_threads(1)
    cfg, _, model = load_model_dir(argv[0])
    model.eval()
    data = argv[1]
    classes = D.load_manifest(data).get("classes")
    names = ["Fork", "Knife", "Spoon"]
    want = [classes.index(c) for c in names]
    num_pts = cfg["dataset"]["num_pts"]
    enc = model.object_encoder
    wants_rgb = enc.conv1.in_channels == 6

    def feats(split):
        ds = D.SceneSet(data, split, num_pts, rgb=wants_rgb)
        ids = torch.nonzero(torch.isin(ds.obj_class, torch.tensor(want))).flatten()
        y = torch.tensor([want.index(int(c)) for c in ds.obj_class[ids]])
        out = []
        t0 = time.time()
        with torch.no_grad():
            for i in range(0, len(ids), 256):
                b = ids[i:i + 256]
                xyz = ds.xyz[b]
                col = ds.rgb[b] if wants_rgb else None
                enc.fused = False
                out.append(model.encode_pc(xyz, col, precompute_groups(xyz)))
        print(f"{split}: {len(ids)} utensils {torch.bincount(y, minlength=3).tolist()} embedded in {time.time() - t0:.0f} s", flush=True)
        return torch.cat(out), y

    xtr, ytr = feats("train")
    xva, yva = feats("val")
    mu, sd = xtr.mean(0), xtr.std(0) + 1e-6
    xtr, xva = (xtr - mu) / sd, (xva - mu) / sd
    for wd in [1e-4, 1e-3, 1e-2]:
        torch.manual_seed(0)
        head = torch.nn.Linear(xtr.shape[1], 3)
        opt = torch.optim.LBFGS(head.parameters(), max_iter=500, line_search_fn="strong_wolfe")

        def closure():
            opt.zero_grad()
            loss = torch.nn.functional.cross_entropy(head(xtr), ytr) + wd * head.weight.pow(2).sum()
            loss.backward()
            return loss

        opt.step(closure)
        with torch.no_grad():
            tr = (head(xtr).argmax(-1) == ytr).float().mean().item()
            va = (head(xva).argmax(-1) == yva).float().mean().item()
            conf = torch.zeros(3, 3, dtype=torch.long)
            for a, b in zip(yva.tolist(), head(xva).argmax(-1).tolist()):
                conf[a, b] += 1
        print(f"L2 {wd:g}: train acc {tr:.3f}, val acc {va:.3f}; val confusion (rows true F/K/S) {conf.tolist()}", flush=True)
    chance = torch.bincount(yva, minlength=3).max().item() / len(yva)
    print(f"val majority class: {chance:.3f}")


if __name__ == "__main__":
    main()
