"""Turn a `.sfw` model file back into original-layout model directories (contract §1).

    python -m structformer_ref.from_sfw ../models/default.sfw --out DIR [--vocab FILE]

writes `DIR/selection` and/or `DIR/pose`, one per network in the file, each with `model.tar`
(zip-format torch.save of {epoch, model_state_dict, optimizer_state_dict, scheduler_state_dict}),
`config.yaml` (the OmegaConf schema `checkpoint.py` writes) and `type_vocabs.json`: what
`train.py --init-from DIR/pose` loads to fine-tune, and what `weights-tool convert` reads.

Why: the f32 checkpoints behind the shipped int8 `models/default.sfw` were not kept, so a
fine-tune has to start from its dequantised weights (f16 and `q * row scale`, exactly as the
runtime computes them).

The file is parsed here, following `runtime/FORMAT.md` and the serde structs of
`runtime/src/format.rs` field by field; magic, version, length and CRC-32 are checked. The
conversion of `weights-tool/src/convert.rs` is undone:
- each folded BatchNorm keeps the folded conv/linear (`W'`, `b'`) and becomes identity in eval
  mode (gamma 1, running mean 0, running_var = `IDENTITY_VAR`, so gamma / sqrt(var + 1e-5) rounds
  to exactly 1 in f32); `b'` goes to the BN's beta where the conv/linear has no bias
  (trans_conv has one: there `b'` is its bias and beta is 0). Such a BN is identity only in eval
  mode: train with `train.py --freeze-bn`, or its batch statistics replace the folded ones;
- `qk_conv.weight` becomes both `q_conv.weight` and `k_conv.weight` (one shared matrix);
- what the converter dropped because the forward pass never reads it is filled in
  deterministically (see `_dropped`), so that `load_state_dict(strict=True)` works.
The vocabulary file cannot be rebuilt from the header (it lacks the JSON's discrete values,
comparator values and key position, and any pose-type entries), so `--vocab` is copied after
checking that it tokenises to exactly the file's token list, comparators and types.
"""

import argparse
import copy
import json
import os
import shutil
import struct
import sys
import warnings
import zlib

import numpy as np
import torch
import yaml

from .checkpoint import DEFAULT_VOCAB, POSE_CONFIG, SELECTION_CONFIG, build_model
from .tokenizer import POSE_TYPES, Tokenizer

warnings.filterwarnings("ignore", message=".*enable_nested_tensor.*")

MAGIC = b"SFWMODEL"
FORMAT_VERSION = 1
PREAMBLE_LEN = 32
TENSOR_ALIGN = 64
BN_EPS = 1e-5  # PyTorch's BatchNorm default, the one the converter folded with


class SfwError(ValueError):
    pass


# --- postcard records (serde data model) ----------------------------------------------------------

class _Reader:
    """Postcard primitives: u8 and bool are one raw byte, u16..u64 unsigned LEB128 varints,
    f32/f64 raw little-endian, strings a varint length then UTF-8, enums a varint variant index
    then the variant's fields, fixed arrays and structs their fields in order, no prefix."""

    def __init__(self, buf, start, end):
        self.buf, self.pos, self.end = buf, start, end

    def _take(self, n, what):
        if self.pos + n > self.end:
            raise SfwError(f"header truncated reading {what} at byte {self.pos}")
        b = self.buf[self.pos:self.pos + n]
        self.pos += n
        return b

    def varint(self, bits, what):
        v, shift = 0, 0
        for _ in range((bits + 6) // 7):
            byte = self._take(1, what)[0]
            v |= (byte & 0x7F) << shift
            shift += 7
            if not byte & 0x80:
                if v >> bits:
                    raise SfwError(f"{what}: varint {v} does not fit u{bits}")
                return v
        raise SfwError(f"{what}: varint longer than u{bits} allows")

    def u32(self, what):
        return self.varint(32, what)

    def u64(self, what):
        return self.varint(64, what)

    def u8(self, what):
        return self._take(1, what)[0]

    def bool(self, what):
        b = self.u8(what)
        if b > 1:
            raise SfwError(f"{what}: bool byte {b}")
        return b == 1

    def f32(self, what):
        return struct.unpack("<f", self._take(4, what))[0]

    def f64(self, what):
        return struct.unpack("<d", self._take(8, what))[0]

    def str(self, what):
        n = self.u64(what)
        try:
            return bytes(self._take(n, what)).decode("utf-8")
        except UnicodeDecodeError as e:
            raise SfwError(f"{what}: invalid UTF-8 ({e})") from None

    def variant(self, names, what):
        i = self.u32(what)
        if i >= len(names):
            raise SfwError(f"{what}: enum variant {i} unknown (expected one of {names})")
        return names[i]


def _file_header(r):
    # FileHeader { producer, comparator_as_mask, n_networks, n_comparators, n_types, n_tokens, n_tensors }
    return {"producer": r.str("producer"), "comparator_as_mask": r.bool("comparator_as_mask"),
            "n_networks": r.u32("n_networks"), "n_comparators": r.u32("n_comparators"),
            "n_types": r.u32("n_types"), "n_tokens": r.u32("n_tokens"), "n_tensors": r.u32("n_tensors")}


def _network_config(r):
    # NetworkConfig, field order of runtime/src/format.rs; NetworkKind { Selection, Pose }
    c = {"kind": r.variant(["selection", "pose"], "network kind")}
    for k in ("num_layers", "num_heads", "d_model", "ff_dim"):
        c[k] = r.u32(k)
    for k in ("encoder_dropout", "structure_dropout", "object_dropout"):
        c[k] = r.f32(k)
    c["num_pts"] = r.u32("num_pts")
    c["use_rgb"] = r.bool("use_rgb")
    c["pct_samples"] = [r.u32("pct_samples"), r.u32("pct_samples")]
    c["pct_neighbours"] = [r.u32("pct_neighbours"), r.u32("pct_neighbours")]
    for k in ("max_objects", "max_other_objects", "sentence_len", "vocab_size", "position_rows"):
        c[k] = r.u32(k)
    return c


def _type_desc(r):
    # TypeDesc { name, kind: TypeKind { Discrete, Continuous { min: f64, max: f64, bins: u32 } } }
    name = r.str("type name")
    if r.variant(["discrete", "continuous"], f"type {name} kind") == "discrete":
        return {"name": name, "kind": "discrete"}
    return {"name": name, "kind": "continuous", "min": r.f64("min"), "max": r.f64("max"), "bins": r.u32("bins")}


def _tensor_entry(r):
    # TensorEntry { name, dtype: DType { F32, F16, I8RowScaled { scales_offset: u64 } },
    #               shape: Shape { rank: u8, dims: [u32; 4] }, offset: u64, len: u64 }
    t = {"name": r.str("tensor name")}
    t["dtype"] = r.variant(["f32", "f16", "i8"], f"{t['name']} dtype")
    if t["dtype"] == "i8":
        t["scales_offset"] = r.u64("scales_offset")
    rank = r.u8("rank")
    dims = [r.u32("dims") for _ in range(4)]
    if rank > 4:
        raise SfwError(f"{t['name']}: rank {rank}")
    t["shape"] = dims[:rank]
    t["offset"], t["len"] = r.u64("offset"), r.u64("len")
    return t


# --- the file ---------------------------------------------------------------------------------------

def read_sfw(path):
    """{'file', 'networks', 'comparators', 'types', 'tokens', 'tensors': {name: f32 ndarray},
    'int8': {name: (q int8 ndarray [rows, cols], row scales f32 ndarray)}}. Quantised matrices
    come back dequantised in 'tensors' (as the runtime's f32-activation path computes them), and
    int8 ones also as stored in 'int8' (for `int8_scheme`)."""
    with open(path, "rb") as fh:
        buf = fh.read()
    return parse_sfw(buf, path)


def parse_sfw(buf, what="model file"):
    if len(buf) < PREAMBLE_LEN or buf[:8] != MAGIC:
        raise SfwError(f"{what}: not a .sfw model file (magic {bytes(buf[:8])!r}, expected {MAGIC!r})")
    version, header_len, file_len, crc, reserved = struct.unpack_from("<IIQII", buf, 8)
    if version != FORMAT_VERSION:
        raise SfwError(f"{what}: format version {version}, this reader knows {FORMAT_VERSION}")
    if reserved != 0:
        raise SfwError(f"{what}: reserved preamble field is {reserved}, must be 0")
    if file_len > len(buf):
        raise SfwError(f"{what}: truncated: file_len {file_len}, only {len(buf)} bytes")
    header_end = PREAMBLE_LEN + header_len
    if header_end > file_len:
        raise SfwError(f"{what}: header ({header_len} bytes) runs past file_len {file_len}")
    computed = zlib.crc32(buf[PREAMBLE_LEN:file_len])
    if computed != crc:
        raise SfwError(f"{what}: CRC-32 mismatch (stored {crc:08x}, computed {computed:08x}): file corrupted")

    r = _Reader(buf, PREAMBLE_LEN, header_end)
    fh = _file_header(r)
    if fh["n_networks"] not in (1, 2):
        raise SfwError(f"{what}: {fh['n_networks']} networks")
    nets = [_network_config(r) for _ in range(fh["n_networks"])]
    if len({n["kind"] for n in nets}) != len(nets):
        raise SfwError(f"{what}: two networks of the same kind")
    comparators = [r.str("comparator") for _ in range(fh["n_comparators"])]
    types = [_type_desc(r) for _ in range(fh["n_types"])]
    tokens = [r.str("token") for _ in range(fh["n_tokens"])]
    entries = [_tensor_entry(r) for _ in range(fh["n_tensors"])]
    if r.pos != header_end:
        raise SfwError(f"{what}: {header_end - r.pos} header bytes left after the records")

    tensors, int8 = {}, {}
    for t in entries:
        name, n = t["name"], int(np.prod(t["shape"], dtype=np.int64))
        esize = {"f32": 4, "f16": 2, "i8": 1}[t["dtype"]]
        if n * esize != t["len"] or t["offset"] % TENSOR_ALIGN or t["offset"] < header_end \
                or t["offset"] + t["len"] > file_len:
            raise SfwError(f"{what}: tensor {name}: bad entry (offset {t['offset']}, len {t['len']}, shape {t['shape']})")
        if name in tensors:
            raise SfwError(f"{what}: tensor {name} twice")
        raw = np.frombuffer(buf, {"f32": "<f4", "f16": "<f2", "i8": "i1"}[t["dtype"]], n, t["offset"])
        if t["dtype"] == "i8":
            rows, so = t["shape"][0], t["scales_offset"]
            if len(t["shape"]) != 2 or so % TENSOR_ALIGN or so + 4 * rows > file_len:
                raise SfwError(f"{what}: tensor {name}: bad int8 scales (offset {so}, shape {t['shape']})")
            scale = np.frombuffer(buf, "<f4", rows, so).astype(np.float32)
            # `q as f32 * scale[r]`: one f32 multiply, as the runtime
            val = raw.reshape(rows, -1).astype(np.float32) * scale[:, None]
            int8[name] = (raw.reshape(rows, -1).copy(), scale.copy())
        else:
            val = raw.astype(np.float32)  # f16 -> f32 is exact
        val = val.reshape(t["shape"])
        if not np.isfinite(val).all():
            raise SfwError(f"{what}: tensor {name} has non-finite values")
        tensors[name] = val
    return {"file": fh, "networks": nets, "comparators": comparators, "types": types, "tokens": tokens,
            "entries": entries, "tensors": tensors, "int8": int8}


# --- undoing weights-tool convert -----------------------------------------------------------------

def _identity_var():
    """The f32 running_var nearest to making gamma / sqrt(var + eps) == 1 (1 - eps rounded, or a
    neighbour): then an eval-mode BatchNorm with gamma 1, mean 0, beta 0 returns its input
    bit-exactly, and a re-conversion scales the weights by 1 + 7e-9 (below half an f32 ulp)."""
    v = np.float32(1.0 - BN_EPS)
    cands = [np.nextafter(v, np.float32(0)), v, np.nextafter(v, np.float32(2))]
    return min(cands, key=lambda c: abs(1.0 / np.sqrt(float(c) + BN_EPS) - 1.0))


IDENTITY_VAR = _identity_var()

OE = "object_encoder"
# runtime conv/linear -> (original conv/linear, its BatchNorm, whether the original layer has a bias)
FOLDED = {f"{OE}.conv1": (f"{OE}.conv1", f"{OE}.bn1", False),
          f"{OE}.gather_local_0.conv1": (f"{OE}.gather_local_0.conv1", f"{OE}.gather_local_0.bn1", False),
          f"{OE}.gather_local_1.conv1": (f"{OE}.gather_local_1.conv1", f"{OE}.gather_local_1.bn1", False),
          f"{OE}.pt_last.conv1": (f"{OE}.pt_last.conv1", f"{OE}.pt_last.bn1", False),
          f"{OE}.pt_last.conv2": (f"{OE}.pt_last.conv2", f"{OE}.pt_last.bn2", False),
          f"{OE}.pt_last.sa1.trans_conv": (f"{OE}.pt_last.sa1.trans_conv", f"{OE}.pt_last.sa1.after_norm", True),
          f"{OE}.pt_last.sa2.trans_conv": (f"{OE}.pt_last.sa2.trans_conv", f"{OE}.pt_last.sa2.after_norm", True),
          f"{OE}.conv_fuse": (f"{OE}.conv_fuse.0", f"{OE}.conv_fuse.1", False),
          f"{OE}.linear1": (f"{OE}.linear1", f"{OE}.bn6", False)}


def _dropped(name, kind):
    """Whether the converter dropped this original key (convert.rs `folded_or_dropped`)."""
    return (name.endswith(".num_batches_tracked") or name.startswith(("struct_dist.linear2.", "obj_dist.linear2."))
            or (kind == "selection" and name.startswith("mlp.encode_position.")))


def _dropped_value(name, template):
    """Values for keys the forward pass never reads: the samplers' linear2 (DropoutSampler
    applies `linear` twice) and the selection network's encode_position (uses_pt=False) get
    zeros, except LayerNorm weights (encode_position.1/.4), which get their default init 1;
    num_batches_tracked gets 0 (only momentum=None would read it). Deterministic, unlike the
    modules' random default init, and zero gradients keep the zeros while training."""
    if name.startswith("mlp.encode_position.") and name.split(".")[2] in ("1", "4") and name.endswith(".weight"):
        return torch.ones_like(template)
    return torch.zeros_like(template)


def _model_config(net):
    """config.yaml content (checkpoint.py's schema) from a NetworkConfig."""
    kind = net["kind"]
    cfg = copy.deepcopy(POSE_CONFIG if kind == "pose" else SELECTION_CONFIG)
    def rate(v):  # the file stores f32: the shortest decimal giving the same f32 (0.2, not 0.2000000030)
        return float(str(np.float32(v)))

    m, d = cfg["model"], cfg["dataset"]
    m.update({"num_attention_heads": net["num_heads"], "encoder_hidden_dim": net["ff_dim"],
              "encoder_dropout": rate(net["encoder_dropout"]), "encoder_num_layers": net["num_layers"]})
    d["num_pts"] = net["num_pts"]
    if kind == "pose":
        m.update({"structure_dropout": rate(net["structure_dropout"]), "object_dropout": rate(net["object_dropout"]),
                  "ignore_rgb": not net["use_rgb"]})
        d["max_num_objects"], d["max_num_other_objects"] = net["max_objects"], net["max_other_objects"]
    else:
        d["max_num_all_objects"] = net["max_objects"]
    return cfg


def _check_supported(net):
    """What the reference model classes hard-code (the runtime accepts more)."""
    want = {"d_model": 256, "pct_samples": [128, 32], "pct_neighbours": [32, 16],
            "sentence_len": 9 if net["kind"] == "selection" else 5}
    if net["kind"] == "selection":
        want.update(use_rgb=True, max_other_objects=0)
    bad = [f"{k} = {net[k]} (the reference needs {v})" for k, v in want.items() if net[k] != v]
    if bad:
        raise SfwError(f"{net['kind']} network: " + "; ".join(bad))


def state_dict_from_sfw(sfw, net):
    """(config dict, original-layout state dict, reference model holding it) of one network."""
    kind = net["kind"]
    _check_supported(net)
    cfg = _model_config(net)
    model = build_model(cfg, net["vocab_size"])
    template = model.state_dict()
    prefix = kind + "/"
    rt = {k[len(prefix):]: v for k, v in sfw["tensors"].items() if k.startswith(prefix)}
    out = {}

    def put(name, arr):
        if name not in template:
            raise SfwError(f"{kind}: {name} is not a key of the reference model")
        t = torch.from_numpy(np.ascontiguousarray(arr, dtype=np.float32).copy())
        want = tuple(template[name].shape)
        # the same shape, or a 1x1 conv weight the converter squeezed ([o][i] for [o, i, 1])
        if tuple(t.shape) != want and not (len(want) == 3 and want[2] == 1 and tuple(t.shape) == want[:2]):
            raise SfwError(f"{kind}: {name} has shape {tuple(t.shape)}, the model needs {want}")
        out[name] = t.reshape(want)

    def take(name):
        if name not in rt:
            raise SfwError(f"{kind}: tensor {prefix}{name} missing from the file")
        return rt.pop(name)

    for dst, (layer, bn, has_bias) in FOLDED.items():
        w, b = take(f"{dst}.weight"), take(f"{dst}.bias")
        c = b.shape[0]
        put(f"{layer}.weight", w)
        if has_bias:
            put(f"{layer}.bias", b)
        put(f"{bn}.bias", np.zeros(c, np.float32) if has_bias else b)
        put(f"{bn}.weight", np.ones(c, np.float32))
        put(f"{bn}.running_mean", np.zeros(c, np.float32))
        put(f"{bn}.running_var", np.full(c, IDENTITY_VAR, np.float32))
    for sa in ("sa1", "sa2"):
        qk = take(f"{OE}.pt_last.{sa}.qk_conv.weight")
        put(f"{OE}.pt_last.{sa}.q_conv.weight", qk)
        put(f"{OE}.pt_last.{sa}.k_conv.weight", qk)
    # everything else has its original name (v_conv, linear2, the MLP, transformer, heads, embeddings)
    for name in list(rt):
        put(name, take(name))
    for name, t in template.items():
        if name not in out and _dropped(name, kind):
            out[name] = _dropped_value(name, t)
    missing = [k for k in template if k not in out]
    if missing:
        raise SfwError(f"{kind}: no value for {missing}")
    model.load_state_dict(out, strict=True)  # the check train.py --init-from makes
    return cfg, out, model


def check_vocab(sfw, vocab_file):
    """Raises unless `vocab_file` gives exactly the file's tokens, comparators and types."""
    tok = Tokenizer(vocab_file)
    if not sfw["tokens"]:
        sizes = {n["vocab_size"] for n in sfw["networks"]}
        if sizes != {len(tok)}:
            raise SfwError(f"{vocab_file}: {len(tok)} tokens, the file's word_embeddings have {sorted(sizes)} rows")
        print(f"warning: the file holds no vocabulary; {vocab_file} checked by size only", file=sys.stderr)
        return
    problems = []
    if tok.tokens != sfw["tokens"]:
        diff = next((i for i, (a, b) in enumerate(zip(tok.tokens, sfw["tokens"])) if a != b),
                    min(len(tok.tokens), len(sfw["tokens"])))
        problems.append(f"tokens differ at id {diff} ({len(tok.tokens)} vs the file's {len(sfw['tokens'])})")
    if tok.comparators != sfw["comparators"]:
        problems.append(f"comparators {tok.comparators} vs the file's {sfw['comparators']}")
    types = []
    for typ, spec in tok.type_vocabs.items():
        if typ == "comparator" or typ in POSE_TYPES:
            continue
        if typ in tok.discrete:
            types.append({"name": typ, "kind": "discrete"})
        else:
            lo, hi, bins = tok.continuous[typ]
            types.append({"name": typ, "kind": "continuous", "min": lo, "max": hi, "bins": bins})
    if types != sfw["types"]:
        problems.append("type list or continuous ranges differ")
    if problems:
        raise SfwError(f"{vocab_file} does not match the model file's vocabulary: " + "; ".join(problems)
                       + ". Pass the type_vocabs json the model was converted from (--vocab).")


def fresh_training_state(model, cfg):
    """A new Adam and warm-up/cosine schedule as train.py makes them (no moments: the file has none)."""
    from .train import WarmupCosine
    t = cfg["training"]
    opt = torch.optim.Adam(model.parameters(), lr=t["learning_rate"], weight_decay=t["l2"])
    sched = WarmupCosine(opt, t["learning_rate"], t["warmup"], t["lr_restart"])
    return opt.state_dict(), sched.state_dict()


def export(sfw_path, out_dir, vocab_file):
    """Writes out_dir/<kind> for every network of the file; returns (parsed file, [dirs])."""
    sfw = read_sfw(sfw_path)
    check_vocab(sfw, vocab_file)
    dirs = []
    for net in sfw["networks"]:
        cfg, sd, model = state_dict_from_sfw(sfw, net)
        d = os.path.join(out_dir, net["kind"])
        os.makedirs(d, exist_ok=True)
        vocab_out = os.path.join(d, "type_vocabs.json")
        shutil.copyfile(vocab_file, vocab_out)
        cfg["dataset"]["vocab_dir"] = os.path.abspath(vocab_out)
        cfg["experiment_dir"] = os.path.abspath(d)
        opt_sd, sched_sd = fresh_training_state(model, cfg)
        # epoch 0: the file does not record how long the network was trained
        torch.save({"epoch": 0, "model_state_dict": sd, "optimizer_state_dict": opt_sd,
                    "scheduler_state_dict": sched_sd}, os.path.join(d, "model.tar"))
        with open(os.path.join(d, "config.yaml"), "w") as fh:
            yaml.safe_dump(cfg, fh, default_flow_style=False, sort_keys=False)
        dirs.append(d)
    return sfw, dirs


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("sfw", help=".sfw model file (e.g. ../models/default.sfw)")
    ap.add_argument("--out", required=True, help="directory to write selection/ and pose/ into")
    ap.add_argument("--vocab", default=os.path.normpath(DEFAULT_VOCAB),
                    help="type_vocabs json, checked against the file's tokens and copied (default: models/type_vocabs.json)")
    a = ap.parse_args(argv)
    try:
        sfw, dirs = export(a.sfw, a.out, a.vocab)
    except (SfwError, OSError, json.JSONDecodeError) as e:
        raise SystemExit(f"error: {e}")
    fh = sfw["file"]
    flag = "" if fh["comparator_as_mask"] else " --explicit-comparators"
    dtypes = sorted({e["dtype"] for e in sfw["entries"]})
    print(f"{a.sfw}: producer {fh['producer']!r}, weights {'/'.join(dtypes)}, "
          f"comparator_as_mask {fh['comparator_as_mask']}")
    for net, d in zip(sfw["networks"], dirs):
        print(f"wrote {d}: {net['num_layers']} layers, ff {net['ff_dim']}, num_pts {net['num_pts']}; "
              f"fine-tune: train.py --kind {net['kind']} --init-from {d} --layers {net['num_layers']} "
              f"--hidden {net['ff_dim']} --freeze-bn ...")
    print(f"re-convert: weights-tool convert {' '.join(dirs)}{flag} --quant int8 -o OUT.sfw"
          + ("" if fh["comparator_as_mask"] else "   (--explicit-comparators: the file's comparator_as_mask is false)"))


if __name__ == "__main__":
    main()
