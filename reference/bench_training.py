"""Time training steps of both networks on CPU: seconds per scene per optimizer step
(forward + backward + Adam, batch 32), the way `structformer_ref.train` runs them.

    python reference/bench_training.py [--threads 1] [--objects 8] [--query 4] [--steps 3] [--baseline]

Data: synthetic scenes in the gen-data shard format (tests/synth_shards.py) with a fixed number
of real objects (default 8; the pose model gets `--query` of them as query objects, the rest as
other objects). --baseline also times the default PCT path (FPS/kNN every step, grouped
tensors, padding encoded), i.e. the original's procedure.
"""

import argparse
import os
import sys
import tempfile
import time
import warnings

import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
sys.path.insert(0, os.path.join(HERE, "tests"))
from structformer_ref import data as D  # noqa: E402
from structformer_ref import train  # noqa: E402
from structformer_ref.checkpoint import POSE_CONFIG, SELECTION_CONFIG, build_model  # noqa: E402
from structformer_ref.tokenizer import Tokenizer  # noqa: E402
from synth_shards import write_dataset  # noqa: E402

warnings.filterwarnings("ignore")
VOCAB = os.path.join(os.path.dirname(HERE), "models", "type_vocabs.json")


def time_steps(kind, layers, num_pts, ds, steps, bsz, baseline):
    cfg = POSE_CONFIG if kind == "pose" else SELECTION_CONFIG
    cfg = {**cfg, "model": {**cfg["model"], "encoder_num_layers": layers}}
    torch.manual_seed(0)
    model = build_model(cfg, len(Tokenizer(VOCAB)))
    opt = torch.optim.Adam(model.parameters(), lr=1e-4, weight_decay=1e-4)
    model.train()
    scenes = torch.arange(bsz)

    def step():
        opt.zero_grad()
        if kind == "selection":
            if baseline:
                x, c, b = ds.padded_selection(scenes)
                logits = model(x, c, b["pad"], b["sentence"], b["sentence_pad"])
                labels, valid = b["labels"], ~b["pad"]
            else:
                logits, labels, valid = train.selection_forward(model, ds, scenes)
            loss = train.selection_loss(logits, labels, valid)
        else:
            if baseline:
                qx, qc, ox, oc, b = ds.padded_pose(scenes)
                s_raw, o_raw = model(qx, None, b["qpad"], ox, None, b["opad"], b["sentence"], b["sentence_pad"],
                                     b["struct_pose"], b["obj_poses"])
            else:
                s_raw, o_raw, b = train.pose_forward(model, ds, scenes)
            loss = model.criterion(s_raw, o_raw, b["struct_pose"], b["obj_poses"], ~b["qpad"])
        loss.backward()
        torch.nn.utils.clip_grad_norm_(model.parameters(), 1.0)
        opt.step()

    step()
    t = time.perf_counter()
    for _ in range(steps):
        step()
    return (time.perf_counter() - t) / steps / bsz


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--objects", type=int, default=8)
    ap.add_argument("--query", type=int, default=4)
    ap.add_argument("--steps", type=int, default=3)
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--baseline", action="store_true")
    ap.add_argument("--configs", default="pose:4:512,pose:2:512,pose:4:256,pose:2:256,selection:2:512,selection:2:256")
    a = ap.parse_args()
    torch.set_num_threads(a.threads)
    with tempfile.TemporaryDirectory() as tmp:
        write_dataset(tmp, VOCAB, {"train": a.batch_size}, num_pts=512, n_objects=a.objects, n_query=a.query)
        sets = {}
        print(f"| network | layers | num_pts | s per scene-step | {'baseline (default path) |' if a.baseline else ''}")
        print(f"|---|---:|---:|---:|{'---:|' if a.baseline else ''}")
        for c in a.configs.split(","):
            kind, layers, num_pts = c.split(":")
            layers, num_pts = int(layers), int(num_pts)
            key = (num_pts, kind == "selection")
            if key not in sets:
                sets[key] = D.SceneSet(tmp, "train", num_pts, rgb=kind == "selection", cache=False)
                sets[key].groups(verbose=False)
            fast = time_steps(kind, layers, num_pts, sets[key], a.steps, a.batch_size, False)
            line = f"| {kind} | {layers} | {num_pts} | {fast:.4f} |"
            if a.baseline:
                base = time_steps(kind, layers, num_pts, sets[key], max(1, a.steps // 3), a.batch_size, True)
                line += f" {base:.4f} |"
            print(line, flush=True)


if __name__ == "__main__":
    main()
