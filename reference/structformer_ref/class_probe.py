"""Can a network's point cloud encoder learn to tell classes apart? Trains the encoder of a model
directory together with a linear head on the objects of the named classes only, and prints the
validation accuracy per epoch.

    python -m structformer_ref.class_probe --model DIR --data DIR --classes Fork,Knife,Spoon

Why: the pose network places fork, knife and spoon at the mean of their three places, and a
linear probe on its frozen features tells them apart in 0.61 of cases (docs/training.md, "Table
settings"). This measures how far and how fast training the encoder itself gets. DIR is an
original-layout model directory (`from_sfw` writes one from a .sfw; its BatchNorms are identity
only in eval mode, so they stay frozen here); the data must be gen-data format v4 (classes).
"""

import argparse
import time

import numpy as np
import torch

from . import data as D
from .checkpoint import load_model_dir
from .train import set_train_mode


def labelled(data, split, num_pts, want):
    ds = D.SceneSet(data, split, num_pts, rgb=False)
    if ds.obj_class is None:
        raise SystemExit(f"{data}/{split}: no object classes (gen-data format v4 needed)")
    ds.groups(verbose=False)
    ids = torch.nonzero(torch.isin(ds.obj_class, torch.tensor(want))).flatten()
    y = torch.tensor([want.index(int(c)) for c in ds.obj_class[ids]], dtype=torch.long)
    return ds, ids, y


def accuracy(model, head, ds, ids, y, bsz=256):
    model.eval()
    hit = 0
    with torch.no_grad():
        for i in range(0, len(ids), bsz):
            hit += int((head(D.embed_objects(model, ds, ids[i:i + bsz], 0, True)).argmax(-1) == y[i:i + bsz]).sum())
    return hit / max(len(ids), 1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", required=True, help="original-layout model directory (its encoder is trained)")
    ap.add_argument("--data", required=True, help="gen-data directory (format v4) with train/ and val/")
    ap.add_argument("--classes", default="Fork,Knife,Spoon", help="comma-separated class names (default: the utensils)")
    ap.add_argument("--lr", type=float, default=1e-4, help="the encoder's Adam learning rate (the head's: 1e-3)")
    ap.add_argument("--epochs", type=int, default=4)
    ap.add_argument("--batch-size", type=int, default=64)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    torch.manual_seed(a.seed)
    cfg, _, model = load_model_dir(a.model)
    classes = D.load_manifest(a.data).get("classes") or []
    names = a.classes.split(",")
    missing = [c for c in names if c not in classes]
    if missing:
        raise SystemExit(f"--classes: {', '.join(missing)} not in the data's class list")
    want = [classes.index(c) for c in names]
    num_pts = cfg["dataset"]["num_pts"]
    tr, tri, ytr = labelled(a.data, "train", num_pts, want)
    va, vai, yva = labelled(a.data, "val", num_pts, want)
    head = torch.nn.Linear(240, len(want))
    opt = torch.optim.Adam([{"params": model.object_encoder.parameters(), "lr": a.lr},
                            {"params": head.parameters(), "lr": 1e-3}])
    print(f"{', '.join(names)}: {len(tri)} training and {len(vai)} validation objects; "
          f"untrained head: val acc {accuracy(model, head, va, vai, yva):.3f}", flush=True)
    for ep in range(a.epochs):
        set_train_mode(model, freeze_bn=True)
        t0, total = time.time(), 0.0
        perm = torch.as_tensor(np.random.default_rng([a.seed, ep]).permutation(len(tri)))
        for i in range(0, len(tri), a.batch_size):
            b = perm[i:i + a.batch_size]
            loss = torch.nn.functional.cross_entropy(head(D.embed_objects(model, tr, tri[b], 0, True)), ytr[b])
            opt.zero_grad()
            loss.backward()
            opt.step()
            total += float(loss.detach()) * len(b)
        print(f"epoch {ep}: train loss {total / len(tri):.3f}, val acc {accuracy(model, head, va, vai, yva):.3f} "
              f"({time.time() - t0:.0f} s)", flush=True)


if __name__ == "__main__":
    main()
