"""Write an original-layout StructFormer model directory (contract §1).

    python -m structformer_ref.checkpoint --kind pose --layers 2 --out DIR

The directory gets `model.tar` (zip-format torch.save of epoch, model, optimizer and scheduler
state after a few real Adam steps), `config.yaml` in the original OmegaConf schema, and the
vocabulary file. Parameters are moved away from their defaults (BatchNorm statistics and affine
parameters, LayerNorm affine parameters) and the output heads are scaled so outputs are of
order 1: a folding or layer bug in a converter must show in the outputs.
"""

import argparse
import json
import os
import shutil
import sys
import warnings

import numpy as np
import torch
import torch.nn as nn
import yaml

from .models import (PriorContinuousOutEncoderDecoderStructPCT6DDropoutAllObjects,
                     RearrangeObjectsPredictorPCT)
from .scenes import random_scene
from .tokenizer import Tokenizer

warnings.filterwarnings("ignore", message=".*enable_nested_tensor.*")
warnings.filterwarnings("ignore", message=".*mismatched key_padding_mask.*")

DEFAULT_VOCAB = os.path.join(os.path.dirname(__file__), "..", "..", "models", "type_vocabs.json")

# The original configs (configs/structformer.yaml, object_selection_network.yaml), layer count aside.
POSE_CONFIG = {
    "random_seed": 1, "device": "cpu", "obj_xytheta_relative": False,
    "save_model": True, "save_best_model": True,
    "dataset": {"batch_size": 32, "max_num_shape_parameters": 5, "max_num_objects": 7,
                "max_num_other_objects": 5, "max_num_rearrange_features": 0, "max_num_anchor_features": 0,
                "num_pts": 1024, "num_workers": 4, "pin_memory": True, "use_structure_frame": True},
    "model": {"name": "structformer", "num_attention_heads": 8, "encoder_hidden_dim": 512,
              "encoder_dropout": 0.0, "encoder_activation": "relu", "encoder_num_layers": 8,
              "structure_dropout": 0.5, "object_dropout": 0.1, "theta_loss_divide": 3, "ignore_rgb": True},
    "training": {"learning_rate": 0.0001, "max_epochs": 200, "l2": 0.0001, "lr_restart": 3000, "warmup": 10},
}
SELECTION_CONFIG = {
    "random_seed": 1, "device": "cpu", "save_model": True, "save_best_model": True,
    "dataset": {"batch_size": 64, "max_num_all_objects": 11, "max_num_shape_parameters": 5,
                "max_num_rearrange_features": 1, "max_num_anchor_features": 3, "num_pts": 1024,
                "num_workers": 4, "pin_memory": True},
    "model": {"name": "object_selection_network", "num_attention_heads": 8, "encoder_hidden_dim": 32,
              "encoder_dropout": 0.2, "encoder_activation": "relu", "encoder_num_layers": 8,
              "use_focal_loss": True, "focal_loss_gamma": 2},
    "training": {"learning_rate": 0.0001, "max_epochs": 200, "l2": 0.0001, "lr_restart": 3000, "warmup": 10},
}


def build_model(cfg, vocab_size):
    m = cfg["model"]
    if m["name"] == "structformer":
        return PriorContinuousOutEncoderDecoderStructPCT6DDropoutAllObjects(
            vocab_size, num_attention_heads=m["num_attention_heads"], encoder_hidden_dim=m["encoder_hidden_dim"],
            encoder_dropout=m["encoder_dropout"], encoder_activation=m["encoder_activation"],
            encoder_num_layers=m["encoder_num_layers"], structure_dropout=m["structure_dropout"],
            object_dropout=m["object_dropout"], theta_loss_divide=m.get("theta_loss_divide"),
            ignore_rgb=m["ignore_rgb"])
    if m["name"] == "object_selection_network":
        return RearrangeObjectsPredictorPCT(
            vocab_size, num_attention_heads=m["num_attention_heads"], encoder_hidden_dim=m["encoder_hidden_dim"],
            encoder_dropout=m["encoder_dropout"], encoder_activation=m["encoder_activation"],
            encoder_num_layers=m["encoder_num_layers"], max_num_all_objects=cfg["dataset"]["max_num_all_objects"])
    raise ValueError(f"unknown model.name {m['name']!r}")


def load_model_dir(model_dir, vocab_file=None):
    """(cfg dict, tokenizer, model in eval mode) from an original-layout directory."""
    with open(os.path.join(model_dir, "config.yaml")) as fh:
        cfg = yaml.safe_load(fh)
    if vocab_file is None:
        local = sorted(f for f in os.listdir(model_dir) if f.startswith("type_vocabs") and f.endswith(".json"))
        vocab_file = os.path.join(model_dir, local[0]) if local else cfg["dataset"]["vocab_dir"]
    tok = Tokenizer(vocab_file)
    model = build_model(cfg, len(tok))
    ckpt = torch.load(os.path.join(model_dir, "model.tar"), map_location="cpu", weights_only=True)
    model.load_state_dict(ckpt["model_state_dict"])
    model.eval()
    return cfg, tok, model


def _pc_batch(rng, n_scenes, n_obj, num_pts):
    xs, cs = [], []
    for _ in range(n_scenes):
        x, c = random_scene(rng, n_obj, num_pts)
        xs.append(np.stack(x))
        cs.append(np.stack(c))
    return torch.as_tensor(np.stack(xs)), torch.as_tensor(np.stack(cs))


def _batchnorms(model):
    return [m for m in model.modules() if isinstance(m, nn.BatchNorm1d)]


@torch.no_grad()
def randomise(model, rng, calib_xyz, calib_rgb):
    """Move normalisation parameters away from their defaults, BatchNorm statistics included."""
    gen = torch.Generator().manual_seed(int(rng.integers(1 << 31)))

    def rnd(shape, lo, hi):
        return lo + (hi - lo) * torch.rand(shape, generator=gen)

    for m in model.modules():
        if isinstance(m, nn.LayerNorm):
            m.weight.copy_(rnd(m.weight.shape, 0.7, 1.3))
            m.bias.copy_(0.1 * torch.randn(m.bias.shape, generator=gen))
    # Calibrate running statistics on realistic objects (cumulative average), then perturb them,
    # so eval-mode activations stay sane but every BN must be folded correctly.
    bns = _batchnorms(model)
    for bn in bns:
        bn.reset_running_stats()
        bn.momentum = None
    model.train()
    enc = model.object_encoder
    n_pts = calib_xyz.shape[-2]
    flat_x = calib_xyz.reshape(-1, n_pts, 3)
    flat_c = calib_rgb.reshape(-1, n_pts, 3)
    enc(flat_x, None if enc.conv1.in_channels == 3 else flat_c)
    for bn in bns:
        bn.momentum = 0.1
        std = bn.running_var.sqrt()
        bn.running_mean.add_(0.2 * std * torch.randn(bn.running_mean.shape, generator=gen))
        bn.running_var.mul_(rnd(bn.running_var.shape, 0.6, 1.6))
        bn.weight.copy_(rnd(bn.weight.shape, 0.6, 1.4))
        bn.bias.copy_(0.2 * torch.randn(bn.bias.shape, generator=gen))
    model.eval()


def focal_loss(logits, targets, gamma=2.0):
    bce = nn.functional.binary_cross_entropy_with_logits(logits, targets, reduction="none")
    return ((1 - torch.exp(-bce)) ** gamma * bce).mean()


def optimizer_steps(model, kind, rng, cfg, steps, tok):
    """A few real Adam steps on random data with the original losses (BatchNorm kept frozen).

    The pose generator fine-tunes its decoder-side inputs and heads only, with the rest frozen:
    Adam moments for all 3.9 M parameters would not fit the 25 MB budget of a committed checkpoint.
    """
    t = cfg["training"]
    if kind == "pose":
        trainable = ("struct_dist", "obj_dist", "position_encoder", "start_token_embeddings",
                     "point_cloud_downscale", "token_type_embeddings", "position_embeddings")
        for name, p in model.named_parameters():
            p.requires_grad_(name.split(".")[0] in trainable)
    params = [p for p in model.parameters() if p.requires_grad]
    opt = torch.optim.Adam(params, lr=t["learning_rate"], weight_decay=t["l2"])
    sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=t["lr_restart"])
    model.train()
    for bn in _batchnorms(model):
        bn.eval()
    d = cfg["dataset"]
    for _ in range(steps):
        opt.zero_grad()
        if kind == "selection":
            n = d["max_num_all_objects"]
            x, c = _pc_batch(rng, 2, n, d["num_pts"])
            pad = torch.zeros(2, n, dtype=torch.bool)
            pad[0, 7:] = True
            sent = torch.as_tensor(rng.integers(2, len(tok), (2, 9)))
            spad = torch.zeros(2, 9, dtype=torch.bool)
            logits = model(x, c, pad, sent, spad)
            labels = torch.as_tensor(rng.integers(0, 2, (2, n)), dtype=torch.float32)
            loss = focal_loss(logits[~pad], labels[~pad], cfg["model"]["focal_loss_gamma"])
        else:
            nq, no = d["max_num_objects"], d["max_num_other_objects"]
            x, c = _pc_batch(rng, 2, nq + no, d["num_pts"])
            qpad = torch.zeros(2, nq, dtype=torch.bool)
            qpad[1, 3:] = True
            opad = torch.zeros(2, no, dtype=torch.bool)
            sent = torch.as_tensor(rng.integers(2, len(tok), (2, 5)))
            spad = torch.zeros(2, 5, dtype=torch.bool)
            gt_s = torch.randn(2, 12)
            gt_o = torch.randn(2, nq, 12)
            s_raw, o_raw = model(x[:, :nq], c[:, :nq], qpad, x[:, nq:], c[:, nq:], opad, sent, spad, gt_s, gt_o)
            loss = model.criterion(s_raw, o_raw, gt_s, gt_o, ~qpad)
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, 1.0)
        opt.step()
        sched.step()
    for p in model.parameters():
        p.requires_grad_(True)
    model.eval()
    return opt, sched


@torch.no_grad()
def scale_heads(model, kind, rng, cfg, tok):
    """Rescale the last layers so outputs are of order 1 on realistic inputs."""
    d = cfg["dataset"]
    gen = torch.Generator().manual_seed(int(rng.integers(1 << 31)))
    if kind == "selection":
        n = 8
        x, c = _pc_batch(rng, 2, n, d["num_pts"])
        sent = torch.as_tensor(rng.integers(2, len(tok), (2, 9)))
        logits = model(x, c, torch.zeros(2, n, dtype=torch.bool), sent, torch.zeros(2, 9, dtype=torch.bool))
        last = model.rearrange_object_fier[6]
        factor = 2.0 / max(float(logits.std()), 1e-6)
        last.weight.mul_(factor)
        # centre the logits near 0 so both decisions occur
        last.bias.copy_((last.bias - logits.mean()) * factor + 0.3)
        return
    # Halve the pose feedback weights: at the default init, each decoding step amplified the
    # previous step's rounding noise ~2x (1e-4 after 7 objects), which would eat the tolerance.
    model.position_encoder[0].weight.mul_(0.5)
    nq, no = 4, 3
    x, c = _pc_batch(rng, 2, nq + no, d["num_pts"])
    qpad = torch.zeros(2, nq, dtype=torch.bool)
    opad = torch.zeros(2, no, dtype=torch.bool)
    sent = torch.as_tensor(rng.integers(2, len(tok), (2, 5)))
    s_raw, o_raw = model(x[:, :nq], c[:, :nq], qpad, x[:, nq:], c[:, nq:], opad, sent, torch.zeros(2, 5, dtype=torch.bool),
                         torch.randn(2, 12), torch.randn(2, nq, 12))
    for head, raw in ((model.struct_dist, s_raw.reshape(-1, 9)), (model.obj_dist, o_raw.reshape(-1, 9))):
        factor = 0.5 / raw.std(0).clamp(min=1e-6)
        head.predict.weight.mul_(factor[:, None])
        head.predict.bias.copy_((head.predict.bias - raw.mean(0)) * factor + 0.3 * torch.randn(9, generator=gen))


def write_model_dir(kind, out, layers, vocab_file, seed, steps=3):
    rng = np.random.default_rng(seed)
    torch.manual_seed(seed)
    torch.set_num_threads(1)  # bit-reproducible reductions
    cfg = json.loads(json.dumps(POSE_CONFIG if kind == "pose" else SELECTION_CONFIG))
    cfg["model"]["encoder_num_layers"] = layers
    os.makedirs(out, exist_ok=True)
    vocab_out = os.path.join(out, "type_vocabs.json")
    shutil.copyfile(vocab_file, vocab_out)
    tok = Tokenizer(vocab_out)
    # Training machines record absolute paths; converters must not depend on them.
    cfg["dataset"]["vocab_dir"] = os.path.abspath(vocab_out)
    cfg["dataset"]["dirs"] = ["/data/structformer/examples_circle_new_objects/result"]
    cfg["dataset"]["index_dirs"] = ["index_34k"]
    cfg["experiment_dir"] = os.path.abspath(out)

    model = build_model(cfg, len(tok))
    d = cfg["dataset"]
    n_calib = d.get("max_num_all_objects") or d["max_num_objects"]
    cx, cc = _pc_batch(rng, 2, n_calib, d["num_pts"])
    randomise(model, rng, cx, cc)
    opt, sched = optimizer_steps(model, kind, rng, cfg, steps, tok)
    scale_heads(model, kind, rng, cfg, tok)

    torch.save({"epoch": steps, "model_state_dict": model.state_dict(),
                "optimizer_state_dict": opt.state_dict(), "scheduler_state_dict": sched.state_dict()},
               os.path.join(out, "model.tar"))
    with open(os.path.join(out, "config.yaml"), "w") as fh:
        yaml.safe_dump(cfg, fh, default_flow_style=False, sort_keys=False)
    return model


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kind", choices=["pose", "selection"], required=True,
                    help="pose: the pose generator (structformer); selection: the object selection network")
    ap.add_argument("--layers", type=int, default=8, help="transformer layers (original: 8)")
    ap.add_argument("--vocab", default=os.path.normpath(DEFAULT_VOCAB), help="type_vocabs json to use and copy")
    ap.add_argument("--seed", type=int, default=0, help="seed of every random choice (default 0)")
    ap.add_argument("--steps", type=int, default=3, help="real optimizer steps before saving (default 3)")
    ap.add_argument("--out", required=True, help="model directory to write")
    a = ap.parse_args(argv)
    write_model_dir(a.kind, a.out, a.layers, a.vocab, a.seed, a.steps)
    size = os.path.getsize(os.path.join(a.out, "model.tar"))
    print(f"wrote {a.out}: model.tar {size / 1e6:.1f} MB", file=sys.stderr)


if __name__ == "__main__":
    main()
