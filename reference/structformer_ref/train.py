"""Train a StructFormer network on the shards of `firmware-sim gen-data` (firmware-sim/DATA.md).

    python -m structformer_ref.train --kind pose|selection --data DIR --out MODEL_DIR
        [--layers N] [--hidden N] [--num-pts N] [--epochs N] [--batch-size 32] [--lr 1e-4]
        [--l2 1e-4] [--warmup 10] [--lr-restart 3000] [--time-budget-min M] [--threads N]
        [--seed S] [--resume] [--encode-padding]

The original procedure (train_structformer.py / train_object_selection_network.py):
- losses: selection = focal loss (gamma 2) on the real objects' logits; pose = the model's
  criterion (MSE per x, y, z plus rotation-matrix MSE / theta_loss_divide 3, padding ignored)
  with teacher forcing (each decoder slot gets the ground-truth previous pose);
- dropout as configured, in train mode (PCT dp1, sampler heads, selection encoder 0.2);
- Adam(lr, weight_decay = l2), gradient norm clipped to 1.0, lr per epoch from
  GradualWarmupScheduler(multiplier 1, total_epoch = warmup) then CosineAnnealingLR(T_max = lr_restart):
  lr(e) = lr * e / warmup for e <= warmup (so epoch 0 trains with lr 0, as the original does),
  then lr * (1 + cos(pi * (e - warmup - 1) / lr_restart)) / 2; warmup 0 means no warm-up;
- the pose encoder runs separately on the query and on the other objects (two BatchNorm batches).

For speed (CPU): FPS/kNN are precomputed once per object (data.SceneSet.groups), the two
grouping stages run as pct.local_op_fused, and only the real objects are encoded (the original
also encodes its all-zero padding clouds, which then enter the BatchNorm batch statistics;
--encode-padding restores that).

MODEL_DIR gets model.tar (best validation loss; the original layout {epoch, model_state_dict,
optimizer_state_dict, scheduler_state_dict}), last.tar (what --resume needs), config.yaml (the
original OmegaConf schema), type_vocabs.json, log.csv and train_args.json.
"""

import argparse
import copy
import csv
import json
import math
import os
import shutil
import sys
import time
import warnings

import numpy as np
import torch
import yaml

from . import data as D
from .checkpoint import POSE_CONFIG, SELECTION_CONFIG, build_model, focal_loss
from .rotation import rotation_of12, symmetric_rotation_error
from .tokenizer import Tokenizer

warnings.filterwarnings("ignore", message=".*enable_nested_tensor.*")
warnings.filterwarnings("ignore", message=".*mismatched key_padding_mask.*")
warnings.filterwarnings("ignore", message=".*Sparse.*")

GRAD_CLIP = 1.0  # the original train_model's grad_clipping default
ARCH_ARGS = ("kind", "layers", "hidden", "num_pts", "batch_size", "lr", "l2", "warmup", "lr_restart", "seed",
             "encode_padding")
# what each epoch trains on and for: a resumed run must keep these too (the values stand for runs
# recorded before the option existed)
LOSS_ARGS = {"pos_weight": 1.0, "struct_pos_weight": None, "repeat_reference": [], "sym_loss": False,
             "asym_rot_weight": 1.0, "freeze_bn": False, "class_aux_weight": 0.0, "class_aux_lr": 1e-3,
             "pos_weight_for": []}


# --- learning-rate schedule ---------------------------------------------------------------------

class WarmupCosine:
    """GradualWarmupScheduler(multiplier=1, total_epoch=warmup, after_scheduler=CosineAnnealingLR(T_max))
    stepped once per epoch, in closed form. Its state dict is a plain CosineAnnealingLR one
    (numbers and lists only, nothing pickled) plus `warmup` and `multiplier`."""

    def __init__(self, optimizer, base_lr, warmup, t_max):
        self.optimizer, self.base_lr, self.warmup, self.t_max = optimizer, float(base_lr), int(warmup), int(t_max)
        self.last_epoch = 0
        self._apply()

    def lr_at(self, epoch):
        if self.warmup > 0 and epoch <= self.warmup:
            return self.base_lr * float(epoch) / self.warmup
        j = epoch - self.warmup - 1 if self.warmup > 0 else epoch
        return self.base_lr * (1 + math.cos(math.pi * j / self.t_max)) / 2

    def _apply(self):
        for g in self.optimizer.param_groups:
            g["lr"] = self.lr_at(self.last_epoch)

    def get_last_lr(self):
        return [g["lr"] for g in self.optimizer.param_groups]

    def step(self):
        self.last_epoch += 1
        self._apply()

    def state_dict(self):
        return {"T_max": self.t_max, "eta_min": 0.0, "base_lrs": [self.base_lr], "last_epoch": self.last_epoch,
                "_step_count": self.last_epoch + 1, "_is_initial": False, "_get_lr_called_within_step": False,
                "_last_lr": self.get_last_lr(), "warmup": self.warmup, "multiplier": 1.0}

    def load_state_dict(self, sd):
        self.last_epoch = int(sd["last_epoch"])
        self._apply()


# --- configuration --------------------------------------------------------------------------------

def make_config(args, data_dir, out_dir, num_pts):
    cfg = copy.deepcopy(POSE_CONFIG if args.kind == "pose" else SELECTION_CONFIG)
    cfg["random_seed"] = args.seed
    m, d, t = cfg["model"], cfg["dataset"], cfg["training"]
    m["encoder_num_layers"] = args.layers
    m["encoder_hidden_dim"] = args.hidden
    d["num_pts"] = num_pts
    d["batch_size"] = args.batch_size
    d["num_workers"] = 0
    d["vocab_dir"] = os.path.abspath(os.path.join(out_dir, "type_vocabs.json"))
    d["dirs"] = [os.path.abspath(data_dir)]
    d["index_dirs"] = ["manifest.json"]
    t.update({"learning_rate": args.lr, "l2": args.l2, "max_epochs": args.epochs, "lr_restart": args.lr_restart,
              "warmup": args.warmup})
    cfg["experiment_dir"] = os.path.abspath(out_dir)
    return cfg


# --- one batch -------------------------------------------------------------------------------------

def selection_forward(model, ds, scenes, fused=True, encode_padding=False):
    """Logits [B, 11], labels [B, 11], valid [B, 11] (real objects) for `scenes`."""
    b = ds.selection_batch(scenes)
    n_pad = int(b["pad"].sum()) if encode_padding else 0
    emb = D.embed_objects(model, ds, b["ids"], n_pad, fused)
    m = len(b["ids"])
    obj = D.scatter_slots(emb[:m], b["b"], b["slot"], b["pad"], emb[m:] if n_pad else None)
    logits = model(None, None, b["pad"], b["sentence"], b["sentence_pad"], obj_emb=obj)
    return logits, b["labels"], ~b["pad"]


def selection_loss(logits, labels, valid, gamma=2.0):
    return focal_loss(logits[valid], labels[valid], gamma)


def _group_emb(model, ds, ids, bi, si, pad, fused, encode_padding):
    n_pad = int(pad.sum()) if encode_padding else 0
    if len(ids) + n_pad == 0:
        return torch.zeros(pad.shape + (240,))
    emb = D.embed_objects(model, ds, ids, n_pad, fused)
    m = len(ids)
    return D.scatter_slots(emb[:m], bi, si, pad, emb[m:] if n_pad else None)


def pose_embeddings(model, ds, b, fused=True, encode_padding=False):
    # two encoder calls, as the original's encode_pc(xyzs) and encode_pc(other_xyzs)
    q = _group_emb(model, ds, b["q_ids"], b["qb"], b["qs"], b["qpad"], fused, encode_padding)
    o = _group_emb(model, ds, b["o_ids"], b["ob"], b["os"], b["opad"], fused, encode_padding)
    return q, o


def pose_forward(model, ds, scenes, fused=True, encode_padding=False, aux=None):
    """Teacher-forced raw outputs struct [B, 9], objects [B, 7, 9] and the batch; with an
    `aux` head, b["aux_logits"] / b["aux_class"] are its class logits and labels for every
    real object (query objects, then the others)."""
    b = ds.pose_batch(scenes)
    q, o = pose_embeddings(model, ds, b, fused, encode_padding)
    s_raw, o_raw = model(None, None, b["qpad"], None, None, b["opad"], b["sentence"], b["sentence_pad"],
                         b["struct_pose"], b["obj_poses"], obj_emb=q, other_emb=o)
    if aux is not None:
        emb = torch.cat([q[b["qb"], b["qs"]], o[b["ob"], b["os"]]])
        b["aux_logits"] = aux(emb)
        b["aux_class"] = ds.obj_class[torch.cat([b["q_ids"], b["o_ids"]])]
    return s_raw, o_raw, b


def class_aux_head(n_classes):
    """A linear probe on the pose network's point cloud embeddings (240-d) that is trained with
    them: `--class-aux-weight` adds its cross-entropy to the loss, so the encoder must keep what
    tells classes apart. Why: fork, knife and spoon differ by millimetres of head width, and the
    pose-loss gradient alone left the encoder blind to it (docs/training.md, "Table settings").
    The head is not part of the model's state dict (model.tar keeps the original layout)."""
    return torch.nn.Linear(240, n_classes)


# --- epochs ----------------------------------------------------------------------------------------

_last_progress = [0.0]


def _progress(msg, final=False):
    """A carriage-return progress line on stderr, at most twice a second."""
    now = time.perf_counter()
    if final or now - _last_progress[0] >= 0.5:
        _last_progress[0] = now
        print("\r" + msg + " " * 8, end="\n" if final else "", file=sys.stderr, flush=True)


def set_train_mode(model, freeze_bn=False):
    """model.train(); with freeze_bn every BatchNorm stays in eval mode: normalised with its
    running statistics, which are not updated (its affine parameters still train)."""
    model.train()
    if freeze_bn:
        for m in model.modules():
            if isinstance(m, torch.nn.modules.batchnorm._BatchNorm):
                m.eval()


def train_epoch(model, kind, ds, order, bsz, opt, args, epoch, aux=None):
    set_train_mode(model, getattr(args, "freeze_bn", False))
    params = [p for p in model.parameters() if p.requires_grad]
    if aux is not None:
        aux.train()
        params += list(aux.parameters())
    total, count = 0.0, 0
    n_batches = (len(order) + bsz - 1) // bsz
    t0 = time.perf_counter()
    for i in range(n_batches):
        scenes = order[i * bsz:(i + 1) * bsz]
        opt.zero_grad()
        if kind == "selection":
            logits, labels, valid = selection_forward(model, ds, scenes, True, args.encode_padding)
            loss = selection_loss(logits, labels, valid)
        else:
            s_raw, o_raw, b = pose_forward(model, ds, scenes, True, args.encode_padding, aux)
            loss = pose_loss(model, s_raw, o_raw, b, args)
            if aux is not None:
                loss = loss + args.class_aux_weight * torch.nn.functional.cross_entropy(b["aux_logits"], b["aux_class"])
        loss.backward()
        torch.nn.utils.clip_grad_norm_(params, GRAD_CLIP)
        opt.step()
        total += loss.item() * len(scenes)
        count += len(scenes)
        dt = time.perf_counter() - t0
        _progress(f"epoch {epoch} [{i + 1}/{n_batches}] loss {total / count:.4f}  {dt / (i + 1):.2f} s/step",
                  final=i + 1 == n_batches)
    return total / max(count, 1)


def pose_loss(model, s_raw, o_raw, b, args=None):
    """The pose criterion with the loss options of `args` (LOSS_ARGS' defaults when None)."""
    opt = LOSS_ARGS | ({k: getattr(args, k) for k in LOSS_ARGS} if args is not None else {})
    sym = None
    if opt["sym_loss"] or opt["asym_rot_weight"] != 1.0:
        sym = b["obj_symmetry"]
        if not bool((sym[~b["qpad"]] >= 0).all()):
            raise SystemExit("--sym-loss / --asym-rot-weight need every object's symmetry (gen-data format v2 or later)")
    pos_weight = opt["pos_weight"]
    if opt["pos_weight_for"]:
        if opt["struct_pos_weight"] is None:
            raise SystemExit("--pos-weight-for needs --struct-pos-weight (the structure's own weight)")
        # one weight per scene by its structure: [B, 1], broadcast over the query slots
        per_kind = torch.full((len(D.STRUCTURES),), float(pos_weight))
        for spec in opt["pos_weight_for"]:
            name, _, w = spec.partition("=")
            per_kind[D.STRUCTURES.index(name)] = float(w)
        pos_weight = per_kind[b["structure_kind"]][:, None].expand_as(b["qpad"])
    return model.criterion(s_raw, o_raw, b["struct_pose"], b["obj_poses"], ~b["qpad"], pos_weight,
                           opt["struct_pos_weight"], sym, opt["sym_loss"], opt["asym_rot_weight"])


@torch.no_grad()
def validate(model, kind, ds, bsz, encode_padding=False, fused=True, args=None, aux=None, utensils=()):
    """Validation loss (the training loss in eval mode, teacher forced; without the auxiliary
    class loss, so the best model is chosen by the poses alone) and metrics; with `aux`, also
    its class accuracy over every real object and over the classes `utensils`."""
    model.eval()
    if aux is not None:
        aux.eval()
    hit = n_cls = hit_u = n_u = 0
    total, count = 0.0, 0
    if kind == "selection":
        tp = fp = fn = correct = n_obj = 0
        for i in range(0, len(ds), bsz):
            scenes = torch.arange(i, min(i + bsz, len(ds)))
            logits, labels, valid = selection_forward(model, ds, scenes, fused, encode_padding)
            total += float(selection_loss(logits, labels, valid)) * len(scenes)
            count += len(scenes)
            pred = (logits > 0)[valid]
            gt = labels[valid] > 0.5
            tp += int((pred & gt).sum())
            fp += int((pred & ~gt).sum())
            fn += int((~pred & gt).sum())
            correct += int((pred == gt).sum())
            n_obj += int(valid.sum())
        prec = tp / max(tp + fp, 1)
        rec = tp / max(tp + fn, 1)
        f1 = 2 * prec * rec / max(prec + rec, 1e-12)
        return total / max(count, 1), {"acc": correct / max(n_obj, 1), "precision": prec, "recall": rec, "f1": f1}
    scenes_all = ds.pose_scenes
    s_err, o_err, r_err, n_o = 0.0, 0.0, 0.0, 0
    for i in range(0, len(scenes_all), bsz):
        scenes = scenes_all[i:i + bsz]
        s_raw, o_raw, b = pose_forward(model, ds, scenes, fused, encode_padding, aux)
        total += float(pose_loss(model, s_raw, o_raw, b, args)) * len(scenes)
        if aux is not None:
            ok = b["aux_logits"].argmax(-1) == b["aux_class"]
            u = torch.isin(b["aux_class"], torch.tensor(list(utensils), dtype=torch.long))
            hit, n_cls, hit_u, n_u = hit + int(ok.sum()), n_cls + len(ok), hit_u + int(ok[u].sum()), n_u + int(u.sum())
        count += len(scenes)
        s_err += float((s_raw[:, :3] - b["struct_pose"][:, :3]).norm(dim=-1).sum())
        valid = ~b["qpad"]
        o_err += float((o_raw[..., :3] - b["obj_poses"][..., :3]).norm(dim=-1)[valid].sum())
        rot = symmetric_rotation_error(rotation_of12(model.to_pose12(o_raw)), rotation_of12(b["obj_poses"]),
                                       b["obj_symmetry"])
        r_err += float(torch.rad2deg(rot)[valid].sum())
        n_o += int(valid.sum())
    metrics = {"struct_pos_cm": 100 * s_err / max(count, 1), "obj_pos_cm": 100 * o_err / max(n_o, 1),
               "obj_rot_deg": r_err / max(n_o, 1)}
    if aux is not None:
        metrics |= {"class_acc": hit / max(n_cls, 1), "utensil_acc": hit_u / max(n_u, 1)}
    return total / max(count, 1), metrics


# --- saving ----------------------------------------------------------------------------------------

def _atomic_save(obj, path):
    tmp = path + ".tmp"
    torch.save(obj, tmp)
    os.replace(tmp, path)


def write_model_files(out, cfg, vocab_src):
    os.makedirs(out, exist_ok=True)
    dst = os.path.join(out, "type_vocabs.json")
    if os.path.abspath(vocab_src) != os.path.abspath(dst):
        shutil.copyfile(vocab_src, dst)
    with open(os.path.join(out, "config.yaml"), "w") as fh:
        yaml.safe_dump(cfg, fh, default_flow_style=False, sort_keys=False)


def _log_fields(kind, aux=False):
    extra = ["val_acc", "val_precision", "val_recall", "val_f1"] if kind == "selection" else \
        ["val_struct_pos_cm", "val_obj_pos_cm", "val_obj_rot_deg"] + (["val_class_acc", "val_utensil_acc"] if aux else [])
    return ["epoch", "lr", "train_loss", "val_loss"] + extra + ["best", "epoch_s", "elapsed_s"]


def _rewrite_log(path, kind, keep_upto, aux=False):
    """Keep the log rows of epochs <= keep_upto (a resumed run redoes later ones)."""
    rows = []
    if os.path.exists(path):
        with open(path) as fh:
            rows = [r for r in csv.DictReader(fh) if int(r["epoch"]) <= keep_upto]
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=_log_fields(kind, aux))
        w.writeheader()
        w.writerows(rows)


# --- main ------------------------------------------------------------------------------------------

def parse_args(argv=None):
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--kind", choices=["pose", "selection"], required=True)
    ap.add_argument("--data", required=True, help="gen-data output directory (manifest.json, train/, val/)")
    ap.add_argument("--out", required=True, help="model directory to write")
    ap.add_argument("--layers", type=int, default=8, help="transformer layers (original: 8)")
    ap.add_argument("--hidden", type=int, default=None,
                    help="encoder_hidden_dim, the feed-forward width (default 512 pose, 32 selection)")
    ap.add_argument("--num-pts", type=int, default=None,
                    help="points per object: the first N of the data's (default: all of them)")
    ap.add_argument("--epochs", type=int, default=200, help="maximum epochs (original: 200)")
    ap.add_argument("--batch-size", type=int, default=32)
    ap.add_argument("--lr", type=float, default=1e-4)
    ap.add_argument("--l2", type=float, default=1e-4, help="Adam weight decay")
    ap.add_argument("--warmup", type=int, default=10, help="linear warm-up epochs (epoch 0 has lr 0); 0: none")
    ap.add_argument("--lr-restart", type=int, default=3000, help="CosineAnnealingLR T_max, in epochs")
    ap.add_argument("--time-budget-min", type=float, default=None,
                    help="stop after the epoch that crosses this many minutes (everything saved; --resume goes on)")
    ap.add_argument("--threads", type=int, default=1)
    ap.add_argument("--seed", type=int, default=1, help="original random_seed: 1")
    ap.add_argument("--resume", action="store_true", help="continue from MODEL_DIR/last.tar")
    ap.add_argument("--encode-padding", action="store_true",
                    help="also encode the all-zero padding clouds, as the original (slower; BatchNorm sees them)")
    ap.add_argument("--no-cache", action="store_true", help="do not read or write DIR/split/groups_np*.pt")
    ap.add_argument("--pos-weight", type=float, default=1.0,
                    help="weight of the objects' position MSE in the pose loss (original: 1; also the structure's unless "
                         "--struct-pos-weight is given). In metres it is far smaller than the rotation term; "
                         "too high a weight, though, keeps the rotations from being learnt (20: not at all)")
    ap.add_argument("--struct-pos-weight", type=float, default=None,
                    help="weight of the structure's position MSE (default: --pos-weight). The structure position "
                         "is fixed by the instruction only to a third of the table, so a high weight lets its "
                         "irreducible error dominate the gradient and the object rotations are not learnt")
    ap.add_argument("--init-from", help="start from this model directory's model.tar weights (fresh optimizer and schedule)")
    ap.add_argument("--freeze-bn", action="store_true",
                    help="keep every BatchNorm in eval mode while training: running statistics frozen, affine "
                         "parameters still trained. Needed with --init-from a from_sfw export, whose BatchNorms "
                         "are identity (folded into the convs) only with their running statistics")
    ap.add_argument("--class-aux-weight", type=float, default=0.0,
                    help="pose: add this weight times the cross-entropy of a linear class probe on the point "
                         "cloud embeddings of every real object, trained with them (needs gen-data format v4's "
                         "`class`; the probe is saved in last.tar, not in model.tar). 0: off")
    ap.add_argument("--class-aux-lr", type=float, default=1e-3,
                    help="the class probe's own Adam learning rate, constant (default 1e-3: a probe at the "
                         "model's fine-tuning rate fits too slowly for its loss to say what the features lack)")
    ap.add_argument("--sym-loss", action="store_true",
                    help="pose: an n-fold symmetric object's rotation loss is the smallest over its n equivalent "
                         "labels. The data's canonical label jumps by a half turn where a box's turn crosses +-90 "
                         "degrees; near there the plain loss can only be met by averaging the two")
    ap.add_argument("--pos-weight-for", action="append", default=[], metavar="STRUCTURE=W",
                    help="pose: the objects' position weight in scenes of STRUCTURE (circle, line, tower, "
                         "dinner) instead of --pos-weight; repeatable. A table setting's utensils need a "
                         "high one (their places differ by class), a circle's rotations a low one")
    ap.add_argument("--asym-rot-weight", type=float, default=1.0,
                    help="pose: weight of asymmetric objects' rotation loss (utensils, teapots, caps; symmetry 1), "
                         "which must tell front from back: a circle needs them all turned the same way round")
    ap.add_argument("--repeat-reference", action="append", default=[], metavar="TYPE=K",
                    help="show the training scenes whose instruction uses reference TYPE (one of the manifest's "
                         "reference_types, e.g. volume_equal) K times per epoch instead of once; repeatable. "
                         "The rare relational references (8%% of scenes) are where the selection fails")
    a = ap.parse_args(argv)
    if a.hidden is None:
        a.hidden = 512 if a.kind == "pose" else 32
    return a


def parse_repeats(specs, names):
    """{reference type index: K} from --repeat-reference TYPE=K strings."""
    out = {}
    for spec in specs:
        name, sep, k = spec.partition("=")
        if not sep or name not in names:
            raise SystemExit(f"--repeat-reference {spec!r}: expected TYPE=K with TYPE one of {', '.join(names)}")
        if not k.isdigit() or int(k) < 1:
            raise SystemExit(f"--repeat-reference {spec!r}: K must be a whole number >= 1")
        out[names.index(name)] = int(k)
    return out


class AuxStep:
    """The model's optimizer, stepping the class probe's own optimizer with it (kept apart so
    model.tar's optimizer state stays the original's)."""

    def __init__(self, opt, aux_opt):
        self.opt, self.aux_opt = opt, aux_opt

    def zero_grad(self):
        self.opt.zero_grad()
        if self.aux_opt is not None:
            self.aux_opt.zero_grad()

    def step(self):
        self.opt.step()
        if self.aux_opt is not None:
            self.aux_opt.step()


def epoch_scenes(scenes, reference_type, repeats):
    """The training scenes of one epoch, before shuffling: each scene once, or K times where its
    reference type has a repeat K."""
    if not repeats:
        return scenes
    k = torch.ones(len(scenes), dtype=torch.long)
    ref = reference_type[scenes]
    for t, r in repeats.items():
        k[ref == t] = r
    return torch.repeat_interleave(scenes, k)


def main(argv=None):
    args = parse_args(argv)
    t_start = time.perf_counter()
    torch.set_num_threads(args.threads)
    out = args.out
    os.makedirs(out, exist_ok=True)
    last_path = os.path.join(out, "last.tar")
    if args.resume:
        if not os.path.exists(last_path):
            raise SystemExit(f"--resume: no {last_path}")
        with open(os.path.join(out, "train_args.json")) as fh:
            prev = json.load(fh)
        # the data layout and architecture must match the interrupted run; epochs/budget may change
        if args.num_pts is None:
            args.num_pts = prev.get("num_pts")
        before = {k: prev.get(k) for k in ARCH_ARGS} | {k: prev.get(k, v) for k, v in LOSS_ARGS.items()}
        bad = [k for k in before if before[k] != getattr(args, k)]
        if bad:
            raise SystemExit("--resume with different " + ", ".join(
                f"{k} ({before[k]} before, {getattr(args, k)} now)" for k in bad))

    # checked before the data load and grouping cache, which take minutes
    manifest = D.load_manifest(args.data)
    names = list(manifest.get("reference_types") or D.REFERENCE_TYPES)
    repeats = parse_repeats(args.repeat_reference, names)
    rgb = args.kind == "selection"
    train = D.SceneSet(args.data, "train", args.num_pts, rgb=rgb, cache=not args.no_cache)
    num_pts = train.num_pts
    args.num_pts = num_pts
    try:
        val = D.SceneSet(args.data, "val", num_pts, rgb=rgb, cache=not args.no_cache)
    except FileNotFoundError:
        val = None
        print("no validation split: model.tar is the best by training loss", file=sys.stderr)
    aux, aux_opt, utensils = None, None, ()
    if args.class_aux_weight:
        classes = manifest.get("classes")
        if args.kind != "pose" or train.obj_class is None or not classes:
            raise SystemExit("--class-aux-weight: pose only, on data with object classes (gen-data format v4)")
        utensils = tuple(classes.index(c) for c in ("Fork", "Knife", "Spoon") if c in classes)
        torch.manual_seed(args.seed + 1)
        aux = class_aux_head(len(classes))
        aux_opt = torch.optim.Adam(aux.parameters(), lr=args.class_aux_lr, weight_decay=args.l2)
    train.groups()
    if val is not None:
        val.groups()

    vocab_src = D.vocab_path(args.data)
    tok = Tokenizer(vocab_src)
    cfg = make_config(args, args.data, out, num_pts)
    write_model_files(out, cfg, vocab_src)
    with open(os.path.join(out, "train_args.json"), "w") as fh:
        json.dump(dict(vars(args), explicit_comparators=manifest.get("explicit_comparators"),
                       manifest=manifest), fh, indent=1)

    torch.manual_seed(args.seed)
    model = build_model(cfg, len(tok))
    opt = torch.optim.Adam(model.parameters(), lr=args.lr, weight_decay=args.l2)
    sched = WarmupCosine(opt, args.lr, args.warmup, args.lr_restart)
    start_epoch, best_val, best_epoch = 0, float("inf"), -1
    log_path = os.path.join(out, "log.csv")
    if args.init_from and not args.resume:
        ck = torch.load(os.path.join(args.init_from, "model.tar"), map_location="cpu", weights_only=True)
        model.load_state_dict(ck["model_state_dict"])
        print(f"initialised from {args.init_from}/model.tar (epoch {ck.get('epoch')})", file=sys.stderr)
    if args.resume:
        ck = torch.load(last_path, map_location="cpu", weights_only=True)
        model.load_state_dict(ck["model_state_dict"])
        opt.load_state_dict(ck["optimizer_state_dict"])
        sched.load_state_dict(ck["scheduler_state_dict"])
        torch.set_rng_state(ck["torch_rng_state"])
        start_epoch = int(ck["epoch"]) + 1
        best_val, best_epoch = float(ck["best_val"]), int(ck["best_epoch"])
        if aux is not None:
            aux.load_state_dict(ck["aux_state_dict"])
            aux_opt.load_state_dict(ck["aux_optimizer_state_dict"])
        _rewrite_log(log_path, args.kind, start_epoch - 1, aux is not None)
        print(f"resuming at epoch {start_epoch} (best val {best_val:.5f} at epoch {best_epoch})", file=sys.stderr)
    else:
        _rewrite_log(log_path, args.kind, -1, aux is not None)

    scenes = torch.arange(len(train)) if args.kind == "selection" else train.pose_scenes
    if len(scenes) < len(train):
        print(f"pose: {len(train) - len(scenes)} training scenes skipped (more than {D.MAX_QUERY} query or "
              f"{D.MAX_OTHER} other objects, or none to move)", file=sys.stderr)
    n_params = sum(p.numel() for p in model.parameters())
    print(f"{args.kind}: {n_params} parameters, {len(scenes)} training scenes, {len(train.xyz)} objects, "
          f"num_pts {num_pts}, layers {args.layers}, hidden {args.hidden}", file=sys.stderr)
    if repeats:
        n = len(scenes)
        scenes = epoch_scenes(scenes, train.reference_type, repeats)
        print(f"{len(scenes)} scene presentations per epoch ({n} scenes; repeated: "
              + ", ".join(f"{names[t]} x{k}" for t, k in sorted(repeats.items())) + ")", file=sys.stderr)
    prior = 0.0
    if args.resume and os.path.exists(log_path):
        with open(log_path) as fh:
            rows = list(csv.DictReader(fh))
        prior = float(rows[-1]["elapsed_s"]) if rows else 0.0
    for epoch in range(start_epoch, args.epochs):
        t_epoch = time.perf_counter()
        lr = opt.param_groups[0]["lr"]
        perm = torch.as_tensor(np.random.default_rng([args.seed, epoch]).permutation(len(scenes)))
        order = scenes[perm]
        train_loss = train_epoch(model, args.kind, train, order, args.batch_size, AuxStep(opt, aux_opt), args,
                                 epoch, aux)
        sched.step()  # the original steps its warm-up scheduler once per epoch, after training
        rng_state = torch.get_rng_state()
        if val is not None:
            val_loss, metrics = validate(model, args.kind, val, args.batch_size, args.encode_padding, args=args,
                                         aux=aux, utensils=utensils)
        else:
            val_loss, metrics = train_loss, {}
        best = val_loss < best_val
        if best:
            best_val, best_epoch = val_loss, epoch
            _atomic_save({"epoch": epoch, "model_state_dict": model.state_dict(),
                          "optimizer_state_dict": opt.state_dict(), "scheduler_state_dict": sched.state_dict()},
                         os.path.join(out, "model.tar"))
        _atomic_save({"epoch": epoch, "model_state_dict": model.state_dict(),
                      "optimizer_state_dict": opt.state_dict(), "scheduler_state_dict": sched.state_dict(),
                      "torch_rng_state": rng_state, "best_val": best_val, "best_epoch": best_epoch}
                     | ({"aux_state_dict": aux.state_dict(), "aux_optimizer_state_dict": aux_opt.state_dict()}
                        if aux is not None else {}),
                     last_path)
        epoch_s = time.perf_counter() - t_epoch
        elapsed = prior + (time.perf_counter() - t_start)
        row = {"epoch": epoch, "lr": f"{lr:.6g}", "train_loss": f"{train_loss:.6f}", "val_loss": f"{val_loss:.6f}",
               "best": int(best), "epoch_s": f"{epoch_s:.1f}", "elapsed_s": f"{elapsed:.1f}"}
        row.update({f"val_{k}": f"{v:.4f}" for k, v in metrics.items()})
        with open(log_path, "a", newline="") as fh:
            csv.DictWriter(fh, fieldnames=_log_fields(args.kind, aux is not None)).writerow(row)
        shown = "  ".join(f"{k} {v:.4f}" for k, v in metrics.items())
        print(f"epoch {epoch:3d}  lr {lr:.2e}  train {train_loss:.5f}  val {val_loss:.5f}  {shown}  "
              f"({epoch_s:.0f} s){'  *best' if best else ''}", flush=True)
        if args.time_budget_min is not None and time.perf_counter() - t_start >= 60 * args.time_budget_min:
            print(f"time budget of {args.time_budget_min} min reached after epoch {epoch}; "
                  f"--resume continues", file=sys.stderr)
            break
    if best_epoch < 0:
        print("no epoch ran", file=sys.stderr)
    return best_val


if __name__ == "__main__":
    main()
