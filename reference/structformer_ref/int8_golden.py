"""Golden int8 cases: the runtime's int8 arithmetic emulated exactly (`int8_scheme`).

    python -m structformer_ref.int8_golden --sfw GOLDEN_INT8.sfw --cases tests/golden/cases \\
        --out tests/golden/int8_cases

GOLDEN_INT8.sfw is `weights-tool convert tests/golden/selection tests/golden/pose --quant int8`
(the weights are an input here: this module computes, it does not quantise). For every case of
`--cases` (the f32 golden cases' inputs), the outputs of the reference networks holding the
file's weights, with every int8 matrix computed as the runtime's int8 kernel computes it, are
written under the same name; the file's CRC-32 goes into each case's metadata, so a case can
tell that it belongs to another file, and so does each output's `sensitivity`: how far the
emulation itself moves when the object embeddings change in their last bits (`sensitivity`
below). `linear_cases.safetensors` holds single int8 matrix
products (random inputs, rounding ties, zero blocks, every block shape), which the runtime's
kernels must reproduce bit for bit.
"""

import argparse
import glob
import json
import os
import struct
import sys
import warnings

import numpy as np
import torch

from . import inference
from .from_sfw import FOLDED, read_sfw, state_dict_from_sfw
from .golden import save_file
from .int8_scheme import Emulation, QB, linear

warnings.filterwarnings("ignore", message=".*enable_nested_tensor.*")
warnings.filterwarnings("ignore", message=".*mismatched key_padding_mask.*")


def load_safetensors(path):
    with open(path, "rb") as fh:
        n = struct.unpack("<Q", fh.read(8))[0]
        header = json.loads(fh.read(n))
        data = fh.read()
    meta = header.pop("__metadata__", {})
    dt = {"F32": np.float32, "I64": np.int64, "I32": np.int32, "I8": np.int8}
    out = {k: torch.as_tensor(np.frombuffer(data, dt[v["dtype"]], int(np.prod(v["shape"], dtype=np.int64)),
                                            v["data_offsets"][0]).reshape(v["shape"]).copy())
           for k, v in header.items()}
    return out, meta


def int8_params(model, sfw, kind):
    """{parameter: (q, sw)} for every int8 matrix of network `kind` in the parsed file."""
    params = dict(model.named_parameters())
    out = {}
    prefix = kind + "/"
    for name, (q, sw) in sfw["int8"].items():
        if not name.startswith(prefix):
            continue
        n = name[len(prefix):]
        base = n[:-len(".weight")]
        if base in FOLDED:
            n = FOLDED[base][0] + ".weight"
        n = n.replace(".qk_conv.", ".q_conv.")
        out[params[n]] = (q, sw)
    return out


def networks(sfw):
    nets = {}
    for net in sfw["networks"]:
        cfg, _, model = state_dict_from_sfw(sfw, net)
        model.eval()
        nets[net["kind"]] = (cfg, model, int8_params(model, sfw, net["kind"]))
    return nets


def run_case(nets, tensors, meta):
    kind = meta["kind"]
    cfg, model, mats = nets[kind]
    d, m = cfg["dataset"], cfg["model"]
    with torch.no_grad(), Emulation(model, mats):
        if kind == "selection":
            xyzs, rgbs = list(tensors["xyzs"]), list(tensors["rgbs"])
            logits = inference.select(model, xyzs, rgbs, tensors["sentence"].tolist(), d["max_num_all_objects"])
            return {"logits": logits.float().contiguous()}
        qx = list(tensors["xyzs"])
        ox = list(tensors["other_xyzs"])
        qc = list(tensors["rgbs"]) if "rgbs" in tensors else None
        oc = list(tensors["other_rgbs"]) if "other_rgbs" in tensors else None
        args = (qx, qc, ox, oc, tensors["sentence"].tolist(), d["max_num_objects"], d["max_num_other_objects"],
                d["num_pts"])
        if meta.get("dropout", "off") == "off":
            sp, op = inference.decode_incremental(model, *args)
        else:
            seed, samples = int(meta["seed"]), int(meta["samples"])
            sm, om = inference.sampler_masks(seed, samples, len(qx), m["structure_dropout"], m["object_dropout"])
            outs = [inference.decode_incremental(model, *args, masks=(sm[b], om[b])) for b in range(samples)]
            sp, op = torch.stack([o[0] for o in outs]), torch.stack([o[1] for o in outs])
        return {"struct_pose": sp.float().contiguous(), "obj_poses": op.float().contiguous()}


def sensitivity(nets, tensors, meta, outs, seeds=8, rel=1e-6):
    """{output: largest change of the emulated output under changes in the last bits of its
    float values}: every object embedding scaled by (1 + rel * N(0, 1)) elementwise (`seeds`
    draws), and every point coordinate moved by one ulp up or down at random (`seeds` draws).
    That is how far a difference in the float layers' last bits (the runtime rounds them in
    another order) can move this case, by moving an activation across a rounding boundary of
    its int8 quantisation, in the point cloud encoder or after it."""
    model = nets[meta["kind"]][1]
    orig = type(model).encode_pc
    worst = {k: 0.0 for k in outs}

    def note(moved):
        for k in outs:
            worst[k] = max(worst[k], float((moved[k] - outs[k]).abs().max()))

    for seed in range(seeds):
        g = torch.Generator().manual_seed(seed)

        def enc(self, *args, _g=g, **kw):
            e = orig(self, *args, **kw)
            return e * (1 + rel * torch.randn(e.shape, generator=_g))

        model.encode_pc = enc.__get__(model)
        try:
            note(run_case(nets, tensors, meta))
        finally:
            del model.encode_pc
        g = torch.Generator().manual_seed(1000 + seed)
        moved = dict(tensors)
        for k in ("xyzs", "other_xyzs"):
            if k in tensors and tensors[k].numel():
                x = tensors[k]
                up = torch.randint(0, 2, x.shape, generator=g).bool()
                moved[k] = torch.where(up, torch.nextafter(x, torch.full_like(x, np.inf)),
                                       torch.nextafter(x, torch.full_like(x, -np.inf)))
        note(run_case(nets, moved, meta))
    return worst


def linear_cases(seed):
    """Single int8 matrix products: (x, q, sw, bias, y) per shape, flattened into one file."""
    rng = np.random.default_rng(seed)
    shapes = [(1, 1, 1), (3, 3, 64), (5, 12, 120), (4, 63, 7), (6, 64, 64), (7, 65, 9), (2, 100, 33),
              (9, 128, 16), (4, 192, 256), (3, 240, 256), (5, 256, 768), (2, 511, 5), (4, 512, 8),
              (3, 513, 6), (2, 1100, 4)]
    tensors = {}
    for i, (rows, k, out) in enumerate(shapes):
        x = rng.standard_normal((rows, k)).astype(np.float32) * np.float32(10.0 ** rng.uniform(-4, 3))
        if k >= 2 * QB and rows > 1:
            x[1, QB:2 * QB] = 0.0                       # an all-zero block
        if rows > 2:
            # rounding ties: with max|x| = 127 the block's inverse scale is 1, so x.5 is a tie
            x[2, :min(k, QB)] = np.float32(0.5) + np.arange(min(k, QB), dtype=np.float32) % 7 - 3
            x[2, 0] = 127.0
        x[0, :1] = np.float32(rng.choice([1e-30, 3e5]))  # a tiny or a huge outlier
        if k >= QB and rows > 3:
            x[3, :QB] = np.float32(3e-38) * np.sign(x[3, :QB])  # a block below TINY_BLOCK
            x[3, 1] = np.float32(2.0 ** -120)                     # one at it
        q = rng.integers(-127, 128, (out, k)).astype(np.int8)
        q[0, :] = 127
        sw = (rng.uniform(1e-4, 0.05, out)).astype(np.float32)
        bias = rng.standard_normal(out).astype(np.float32) if i % 2 == 0 else None
        y = linear(torch.from_numpy(x), torch.from_numpy(q.astype(np.int64)), torch.from_numpy(sw),
                   None if bias is None else torch.from_numpy(bias))
        p = f"c{i:02d}_"
        tensors[p + "x"] = torch.from_numpy(x)
        tensors[p + "q"] = torch.from_numpy(q.astype(np.int64))
        tensors[p + "sw"] = torch.from_numpy(sw)
        if bias is not None:
            tensors[p + "bias"] = torch.from_numpy(bias)
        tensors[p + "y"] = y.contiguous()
    return tensors, len(shapes)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--sfw", required=True, help="the golden checkpoints converted with --quant int8")
    ap.add_argument("--cases", required=True, help="directory of golden cases whose inputs to use")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--seed", type=int, default=0, help="seed of the single-matrix cases")
    ap.add_argument("--no-linear", action="store_true", help="skip linear_cases.safetensors")
    a = ap.parse_args(argv)
    torch.set_num_threads(1)
    os.makedirs(a.out, exist_ok=True)
    sfw = read_sfw(a.sfw)
    crc = f"{struct.unpack_from('<I', open(a.sfw, 'rb').read(32), 24)[0]:08x}"
    nets = networks(sfw)
    for path in sorted(glob.glob(os.path.join(a.cases, "*.safetensors"))):
        tensors, meta = load_safetensors(path)
        if meta.get("kind") not in nets:
            continue
        outs = run_case(nets, tensors, meta)
        keep = {k: v for k, v in tensors.items() if k not in outs}
        sens = sensitivity(nets, tensors, meta, outs)
        meta = dict(meta, arithmetic="int8 emulation (structformer_ref.int8_scheme)", model_crc32=crc,
                    **{f"sensitivity_{k}": f"{v:.6e}" for k, v in sens.items()})
        name = os.path.basename(path)
        save_file({**keep, **outs}, os.path.join(a.out, name), metadata=meta)
        print(f"{name}: {', '.join(f'{k} {tuple(v.shape)} sensitivity {sens[k]:.1e}' for k, v in outs.items())}",
              file=sys.stderr)
    if not a.no_linear:
        tensors, n = linear_cases(a.seed)
        save_file(tensors, os.path.join(a.out, "linear_cases.safetensors"),
                  metadata={"kind": "int8_linear", "cases": str(n), "block": str(QB)})
        print(f"linear_cases.safetensors: {n} products", file=sys.stderr)


if __name__ == "__main__":
    main()
