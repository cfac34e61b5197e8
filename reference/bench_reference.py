"""Time the PyTorch reference on the benchmark inputs, the original's way (one full pass per
decoding step), in the original configuration (8 layers), on one thread.

    ~/.venvs/structformer/bin/python reference/bench_reference.py [--repeats 5] [--json OUT]

Inputs are the golden cases the Rust criterion benchmarks read: `sel_max_objects_relational`
(11 objects) and `pose_max_objects` (7 query + 5 other objects); weights are random (timing
does not depend on their values). Prints the median wall time of each benchmark in ms.
"""

import argparse
import json
import os
import statistics
import sys
import time
import warnings

import torch
from safetensors import safe_open

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from structformer_ref import inference  # noqa: E402
from structformer_ref.keys import original_models  # noqa: E402

warnings.filterwarnings("ignore")
ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CASES = os.path.join(ROOT, "tests", "golden", "cases")


def load(name):
    with safe_open(os.path.join(CASES, name + ".safetensors"), "pt") as f:
        return {k: f.get_tensor(k) for k in f.keys()}


def timed(fn, repeats):
    fn()  # warm-up
    out = []
    for _ in range(repeats):
        t = time.perf_counter()
        fn()
        out.append((time.perf_counter() - t) * 1e3)
    return statistics.median(out)


@torch.no_grad()
def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--json", help="also write the results here")
    a = ap.parse_args()
    torch.set_num_threads(1)
    torch.manual_seed(0)
    models = original_models(vocab_size=111)
    pose, sel = models["pose_generator"].eval(), models["selection_network"].eval()
    s, p = load("sel_max_objects_relational"), load("pose_max_objects")
    sx, sc = list(s["xyzs"].numpy()), list(s["rgbs"].numpy())
    qx, ox = list(p["xyzs"].numpy()), list(p["other_xyzs"].numpy())
    ids = p["sentence"].tolist()
    one = s["xyzs"][:1], s["rgbs"][:1]

    def pose_batch(samples):
        masks = inference.sampler_masks(1, samples, len(qx), 0.5, 0.1)
        # the original decodes B samples as one batch of B scenes, one full pass per step
        qx_b, qc_b, qpad, ox_b, oc_b, opad, sent, spad = inference._inputs(
            pose, qx, None, ox, None, ids, 7, 5, 1024)
        rep = lambda t: t.expand((samples,) + t.shape[1:]).contiguous()  # noqa: E731
        args = [rep(t) for t in (qx_b, qc_b, qpad, ox_b, oc_b, opad, sent, spad)]
        struct_in, obj_in = torch.zeros(samples, 12), torch.zeros(samples, 7, 12)
        om = torch.zeros(samples, 7, 256)
        om[:, :len(qx)] = masks[1]
        for step in range(len(qx) + 1):
            sr, orw = pose(*args, struct_in, obj_in, masks[0], om)
            if step == 0:
                struct_in = pose.to_pose12(sr)
            else:
                obj_in = obj_in.clone()
                obj_in[:, step - 1] = pose.to_pose12(orw[:, step - 1])

    results = {
        "pct_one_object": timed(lambda: sel.object_encoder(*one), a.repeats),
        "selection_11_objects": timed(lambda: inference.select(sel, sx, sc, s["sentence"].tolist()), a.repeats),
        "pose_7q_5o_b1": timed(lambda: inference.decode_full(pose, qx, None, ox, None, ids), a.repeats),
        "pose_7q_5o_b8": timed(lambda: pose_batch(8), a.repeats),
    }
    results["full_pipeline"] = timed(lambda: (inference.select(sel, sx, sc, s["sentence"].tolist()),
                                              inference.decode_full(pose, qx, None, ox, None, ids)), a.repeats)
    for k, v in results.items():
        print(f"{k:24s} {v:9.1f} ms")
    if a.json:
        with open(a.json, "w") as fh:
            json.dump({"unit": "ms", "threads": 1, "torch": torch.__version__, "results": results}, fh, indent=1)


if __name__ == "__main__":
    main()
