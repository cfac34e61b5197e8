"""Training data: the safetensors shards of `firmware-sim gen-data` (format: firmware-sim/DATA.md).

A split (all shards of DIR/split) is held compactly: per-scene arrays plus one flat array of the
REAL objects' clouds (scene order, index order), cut to the first `num_pts` points (the data's
point order is random, so a prefix is a uniform subsample). Batches for the two networks are
built from it the way the original datasets lay them out:

- selection: all real objects in index order, padded to `max_num_all_objects` (11); the 9-token
  sentence; labels 1 query / 0 other, padding ignored;
- pose: query objects (is_query = 1) in index order, padded to 7; the other real objects in index
  order, padded to 5; the 5-token sentence; targets struct_pose [12] and obj_poses [7][12]
  (zeros for padding; with teacher forcing they are also the decoder's pose inputs).

Farthest point sampling and kNN depend only on an object's centred xyz, never on a parameter:
`groups()` computes them once per object (pct.precompute_groups, with the inverse neighbour
lists the fused training path needs) and caches them in memory and, when writable, in
DIR/split/groups_np{num_pts}.pt.
"""

import glob
import json
import os
import sys

import numpy as np
import torch
from safetensors import safe_open

from .pct import precompute_groups

MAX_ALL, MAX_QUERY, MAX_OTHER = 11, 7, 5
SEL_LEN, STRUCT_LEN = 9, 5
STRUCTURES = ("circle", "line", "tower", "dinner")
REFERENCE_TYPES = ("direct_class", "direct_color", "direct_material", "same_class", "same_color",
                   "same_material", "height_less", "height_greater", "height_equal", "volume_less",
                   "volume_greater", "volume_equal")


def load_manifest(data_dir):
    path = os.path.join(data_dir, "manifest.json")
    if not os.path.exists(path):
        return {}
    with open(path) as fh:
        return json.load(fh)


def vocab_path(data_dir):
    name = load_manifest(data_dir).get("vocab", "type_vocabs.json")
    return os.path.join(data_dir, name)


class SceneSet:
    """All scenes of one split. Per-scene tensors are indexed by scene; object tensors by the
    flat real-object index `obj_start[s] + slot`."""

    def __init__(self, data_dir, split, num_pts=None, rgb=True, cache=True):
        self.data_dir, self.split = data_dir, split
        self.dir = os.path.join(data_dir, split)
        self.shards = sorted(glob.glob(os.path.join(self.dir, "shard_*.safetensors")))
        if not self.shards:
            raise FileNotFoundError(f"no shard_*.safetensors in {self.dir}")
        self.cache = cache
        per_scene = {k: [] for k in ("num_objects", "is_query", "selection_sentence", "structure_sentence",
                                     "struct_pose", "obj_poses", "structure_kind", "reference_type",
                                     "num_query", "seed", "centroids", "symmetry", "class")}
        xyz, col = [], []
        data_pts = None
        for path in self.shards:
            with safe_open(path, "pt") as f:
                keys = set(f.keys())
                n_obj = f.get_tensor("num_objects").long()
                shape = f.get_slice("xyzs").get_shape()
                data_pts = shape[2] if data_pts is None else data_pts
                if shape[2] != data_pts:
                    raise ValueError(f"{path}: {shape[2]} points per object, other shards {data_pts}")
                p = data_pts if num_pts is None else num_pts
                if p > data_pts:
                    raise ValueError(f"num_pts {p} > the data's {data_pts} points per object")
                real = torch.arange(shape[1])[None, :] < n_obj[:, None]          # [S, 11]
                xyz.append(f.get_slice("xyzs")[:, :, :p, :][real])
                if rgb:
                    col.append(f.get_slice("rgbs")[:, :, :p, :][real])
                for k in per_scene:
                    if k in keys:
                        per_scene[k].append(f.get_tensor(k))
                    elif k not in ("seed", "centroids", "symmetry", "class"):  # symmetry: v2; class: v4
                        raise KeyError(f"{path}: tensor {k!r} missing")
        self.data_pts = data_pts
        self.num_pts = data_pts if num_pts is None else num_pts
        for k, v in per_scene.items():
            setattr(self, k, torch.cat(v) if v else None)
        self.num_objects = self.num_objects.long()
        self.is_query = self.is_query.long()
        self.num_query = self.num_query.long()
        self.selection_sentence = self.selection_sentence.long()
        self.structure_sentence = self.structure_sentence.long()
        self.structure_kind = self.structure_kind.long()
        self.reference_type = self.reference_type.long()
        self.xyz = torch.cat(xyz).contiguous().float()
        self.rgb = torch.cat(col).contiguous().float() if rgb else None
        self.obj_start = torch.cumsum(self.num_objects, 0) - self.num_objects
        # per real object (flat index, as xyz): its class index into the manifest's `classes`
        # (format v4; None before)
        self.obj_class = None
        if getattr(self, "class") is not None:
            cls = getattr(self, "class").long()
            real = torch.arange(cls.shape[1])[None, :] < self.num_objects[:, None]
            self.obj_class = cls[real]
            if bool((self.obj_class < 0).any()):
                raise ValueError(f"{self.dir}: a real object without a class")
        self._groups = None
        n_scenes = len(self.num_objects)
        # pose-model layout: query objects in index order, then the others
        self.query_ids = torch.full((n_scenes, MAX_QUERY), -1, dtype=torch.long)
        self.other_ids = torch.full((n_scenes, MAX_OTHER), -1, dtype=torch.long)
        self.query_slot = torch.full((n_scenes, MAX_QUERY), -1, dtype=torch.long)
        self.pose_ok = torch.zeros(n_scenes, dtype=torch.bool)
        iq = self.is_query.numpy()
        for s in range(n_scenes):
            n, start = int(self.num_objects[s]), int(self.obj_start[s])
            q = [i for i in range(n) if iq[s, i] == 1]
            o = [i for i in range(n) if iq[s, i] != 1]
            if len(q) != int(self.num_query[s]):
                raise ValueError(f"scene {s}: num_query {int(self.num_query[s])} but {len(q)} is_query labels")
            if 1 <= len(q) <= MAX_QUERY and len(o) <= MAX_OTHER:
                self.pose_ok[s] = True
                self.query_ids[s, :len(q)] = torch.tensor(q) + start
                self.query_slot[s, :len(q)] = torch.tensor(q)
                if o:
                    self.other_ids[s, :len(o)] = torch.tensor(o) + start
        self.pose_scenes = torch.nonzero(self.pose_ok).flatten()

    def __len__(self):
        return len(self.num_objects)

    # --- grouping indices -------------------------------------------------------------------
    def _cache_path(self):
        return os.path.join(self.dir, f"groups_np{self.num_pts}.pt")

    def _shard_key(self):
        return [[os.path.basename(p), os.path.getsize(p), int(os.path.getmtime(p))] for p in self.shards]

    def groups(self, verbose=True):
        """The 8 grouping tensors of every real object (int16, see pct.precompute_groups)."""
        if self._groups is not None:
            return self._groups
        path = self._cache_path()
        if self.cache and os.path.exists(path):
            try:
                blob = torch.load(path, map_location="cpu", weights_only=True)
                if blob.get("shards") == self._shard_key() and blob.get("num_pts") == self.num_pts:
                    self._groups = tuple(blob["groups"])
                    return self._groups
            except Exception as exc:  # a stale or partial cache is recomputed
                print(f"ignoring {path}: {exc}", file=sys.stderr)
        n = len(self.xyz)
        outs = [[] for _ in range(8)]
        chunk = 1024
        for i in range(0, n, chunk):
            g = precompute_groups(self.xyz[i:i + chunk], inverse=True)
            for o, t in zip(outs, g):
                o.append(t.to(torch.int16))
            if verbose:
                print(f"\r{self.split}: grouping indices {min(i + chunk, n)}/{n} objects", end="", file=sys.stderr)
        if verbose:
            print(file=sys.stderr)
        self._groups = tuple(torch.cat(o) for o in outs)
        if self.cache:
            try:
                tmp = path + ".tmp"
                torch.save({"shards": self._shard_key(), "num_pts": self.num_pts, "groups": list(self._groups)}, tmp)
                os.replace(tmp, path)
            except OSError as exc:
                print(f"could not write {path}: {exc}", file=sys.stderr)
        return self._groups

    def object_groups(self, ids):
        return tuple(g[ids] for g in self.groups())

    # --- batches --------------------------------------------------------------------------
    def selection_batch(self, scenes):
        """Real-object ids plus the padded layout of the selection network for `scenes` [B]."""
        scenes = torch.as_tensor(scenes, dtype=torch.long)
        n = self.num_objects[scenes]
        slot = torch.arange(MAX_ALL)[None, :]
        pad = slot >= n[:, None]                                   # [B, 11] True = padding
        b_idx, s_idx = torch.nonzero(~pad, as_tuple=True)
        ids = self.obj_start[scenes][b_idx] + s_idx
        sent = self.selection_sentence[scenes]
        labels = self.is_query[scenes].clamp(min=0).float()
        return {"scenes": scenes, "ids": ids, "b": b_idx, "slot": s_idx, "pad": pad,
                "sentence": sent, "sentence_pad": sent == 0, "labels": labels}

    def pose_batch(self, scenes):
        """Query/other object ids and the padded layout of the pose generator for `scenes` [B]."""
        scenes = torch.as_tensor(scenes, dtype=torch.long)
        if not bool(self.pose_ok[scenes].all()):
            raise ValueError("pose_batch: a scene outside the pose model's limits")
        q, o = self.query_ids[scenes], self.other_ids[scenes]
        qpad, opad = q < 0, o < 0
        qb, qs = torch.nonzero(~qpad, as_tuple=True)
        ob, os_ = torch.nonzero(~opad, as_tuple=True)
        bsz = len(scenes)
        obj_poses = torch.zeros(bsz, MAX_QUERY, 12)
        obj_poses[qb, qs] = self.obj_poses[scenes[qb], self.query_slot[scenes][qb, qs]]
        sent = self.structure_sentence[scenes]
        # per query slot: the object's symmetry order about its z axis (-1 padding or unknown)
        obj_sym = torch.full((bsz, MAX_QUERY), -1, dtype=torch.long)
        if self.symmetry is not None:
            obj_sym[qb, qs] = self.symmetry[scenes[qb], self.query_slot[scenes][qb, qs]].long()
        return {"obj_symmetry": obj_sym, "scenes": scenes, "structure_kind": self.structure_kind[scenes], "q_ids": q[qb, qs], "qb": qb, "qs": qs, "o_ids": o[ob, os_], "ob": ob,
                "os": os_, "qpad": qpad, "opad": opad, "sentence": sent, "sentence_pad": sent == 0,
                "struct_pose": self.struct_pose[scenes].float(), "obj_poses": obj_poses}

    def padded_selection(self, scenes):
        """The original's tensors: all-zero clouds in the padding slots."""
        b = self.selection_batch(scenes)
        bsz = len(b["scenes"])
        xyz = torch.zeros(bsz, MAX_ALL, self.num_pts, 3)
        rgb = torch.zeros(bsz, MAX_ALL, self.num_pts, 3)
        xyz[b["b"], b["slot"]] = self.xyz[b["ids"]]
        if self.rgb is not None:
            rgb[b["b"], b["slot"]] = self.rgb[b["ids"]]
        return xyz, rgb, b

    def padded_pose(self, scenes):
        b = self.pose_batch(scenes)
        bsz = len(b["scenes"])
        out = []
        for ids, bi, si, m in ((b["q_ids"], b["qb"], b["qs"], MAX_QUERY), (b["o_ids"], b["ob"], b["os"], MAX_OTHER)):
            x = torch.zeros(bsz, m, self.num_pts, 3)
            c = torch.zeros(bsz, m, self.num_pts, 3)
            x[bi, si] = self.xyz[ids]
            if self.rgb is not None:
                c[bi, si] = self.rgb[ids]
            out += [x, c]
        return (*out, b)


_ZERO_GROUPS = {}


def zero_object_groups(num_pts):
    """Grouping indices of an all-zero (padding) cloud, for encoding padding as the original does."""
    if num_pts not in _ZERO_GROUPS:
        _ZERO_GROUPS[num_pts] = tuple(t.to(torch.int16) for t in
                                      precompute_groups(torch.zeros(1, num_pts, 3), inverse=True))
    return _ZERO_GROUPS[num_pts]


def embed_objects(model, ds, ids, n_pad=0, fused=True):
    """Embeddings [M, 240] of the flat real objects `ids`, then of `n_pad` all-zero padding
    clouds (the original encodes its padding too, and its BatchNorm statistics see it), in one
    encoder call with precomputed grouping. fused: the training path (pct.local_op_fused);
    False gives exactly the default path's results."""
    m = len(ids)
    if m + n_pad == 0:
        return torch.zeros(0, 240)
    enc = model.object_encoder
    xyz = ds.xyz[ids]
    groups = ds.object_groups(ids)
    wants_rgb = enc.conv1.in_channels == 6
    col = ds.rgb[ids] if wants_rgb else None
    if n_pad:
        zg = zero_object_groups(ds.num_pts)
        xyz = torch.cat([xyz, xyz.new_zeros(n_pad, ds.num_pts, 3)])
        groups = tuple(torch.cat([g, z.expand((n_pad,) + z.shape[1:])]) for g, z in zip(groups, zg))
        if col is not None:
            col = torch.cat([col, col.new_zeros(n_pad, ds.num_pts, 3)])
    if not fused:
        groups = groups[:4]
    enc.fused = fused
    try:
        return model.encode_pc(xyz, col, groups)
    finally:
        enc.fused = False


def scatter_slots(emb, b_idx, s_idx, pad, pad_emb=None):
    """Real objects' emb [M, D] -> [B, slots, D] in the slots (b_idx, s_idx); the padding slots
    (pad [B, slots] True) get zeros, or `pad_emb` [pad.sum(), D] in row-major slot order."""
    bsz, slots = pad.shape
    out = emb.new_zeros(bsz, slots, emb.shape[-1])
    if len(b_idx):
        out = out.index_put((b_idx, s_idx), emb)
    if pad_emb is not None and len(pad_emb):
        pb, ps = torch.nonzero(pad, as_tuple=True)
        out = out.index_put((pb, ps), pad_emb)
    return out
