"""Running the networks on unpadded objects, the way the original does it.

- Inputs are padded to the configured maxima with all-zero objects, as the original datasets do.
- Pose decoding re-runs the WHOLE network once per step (`decode_full`), feeding each
  prediction back as the next slot's pose input; `decode_incremental` is the cheaper
  equivalent (encode once, causal decoder on a growing target) used only to test that claim.
"""

import numpy as np
import torch

from .models import causal_mask
from .sampler_masks import dropout_scale


def _pad_objects(xyzs, rgbs, max_n):
    """xyzs: list of [P, 3] arrays -> (padded [1, max_n, P, 3], rgbs likewise, pad mask [1, max_n])."""
    n = len(xyzs)
    if n > max_n:
        raise ValueError(f"{n} objects, at most {max_n}")
    n_pts = xyzs[0].shape[0] if n else None
    if n_pts is None:
        raise ValueError("need the point count; pass num_pts")
    out_x = torch.zeros(1, max_n, n_pts, 3)
    out_c = torch.zeros(1, max_n, n_pts, 3)
    for i in range(n):
        out_x[0, i] = torch.as_tensor(np.asarray(xyzs[i], dtype=np.float32))
        if rgbs is not None:
            out_c[0, i] = torch.as_tensor(np.asarray(rgbs[i], dtype=np.float32))
    pad = torch.ones(1, max_n, dtype=torch.bool)
    pad[0, :n] = False
    return out_x, out_c, pad


def pad_group(xyzs, rgbs, max_n, num_pts):
    if len(xyzs) == 0:
        return torch.zeros(1, max_n, num_pts, 3), torch.zeros(1, max_n, num_pts, 3), \
            torch.ones(1, max_n, dtype=torch.bool)
    return _pad_objects(xyzs, rgbs, max_n)


def sentence_tensor(ids, pad_id=0):
    s = torch.as_tensor([list(ids)], dtype=torch.long)
    return s, s == pad_id


@torch.no_grad()
def select(model, xyzs, rgbs, sentence_ids, max_num_all_objects=11):
    """Selection logits [n] for the given objects (list of [P, 3] arrays)."""
    model.eval()
    x, c, pad = _pad_objects(xyzs, rgbs, max_num_all_objects)
    s, spad = sentence_tensor(sentence_ids)
    return model(x, c, pad, s, spad)[0, :len(xyzs)]


def sampler_masks(seed, samples, n_query, p_struct, p_obj):
    """Contract §5 masks for every sample and step: struct [B, 256], objects [B, n_query, 256]."""
    sm = np.stack([dropout_scale(seed, b, 0, p_struct) for b in range(samples)])
    om = np.stack([np.stack([dropout_scale(seed, b, k + 1, p_obj) for k in range(n_query)])
                   for b in range(samples)]) if n_query else np.zeros((samples, 0, 256), np.float32)
    return torch.as_tensor(sm), torch.as_tensor(om)


def _inputs(model, query_xyzs, query_rgbs, other_xyzs, other_rgbs, sentence_ids, max_q, max_o, num_pts):
    qx, qc, qpad = pad_group(query_xyzs, query_rgbs, max_q, num_pts)
    ox, oc, opad = pad_group(other_xyzs, other_rgbs, max_o, num_pts)
    s, spad = sentence_tensor(sentence_ids)
    return qx, qc, qpad, ox, oc, opad, s, spad


@torch.no_grad()
def decode_full(model, query_xyzs, query_rgbs, other_xyzs, other_rgbs, sentence_ids,
                max_q=7, max_o=5, num_pts=1024, masks=None):
    """The original's procedure: one full pass per decoding step.

    masks: None (deterministic: dropout off) or (struct [256], objects [n_query, 256]) of one sample.
    Returns (struct pose [12], object poses [n_query, 12]).
    """
    model.eval()
    n_q = len(query_xyzs)
    qx, qc, qpad, ox, oc, opad, s, spad = _inputs(model, query_xyzs, query_rgbs, other_xyzs, other_rgbs,
                                                  sentence_ids, max_q, max_o, num_pts)
    struct_in = torch.zeros(1, 12)
    obj_in = torch.zeros(1, max_q, 12)
    sm = om = None
    if masks is not None:
        sm = masks[0][None, :]
        om = torch.zeros(1, max_q, 256)
        om[0, :n_q] = masks[1]
    struct_pose = None
    obj_poses = []
    for step in range(n_q + 1):
        struct_raw, obj_raw = model(qx, qc, qpad, ox, oc, opad, s, spad, struct_in, obj_in, sm, om)
        if step == 0:
            struct_pose = model.to_pose12(struct_raw[0])
            struct_in = struct_pose[None, :].clone()
        else:
            pose = model.to_pose12(obj_raw[0, step - 1])
            obj_poses.append(pose)
            obj_in = obj_in.clone()
            obj_in[0, step - 1] = pose
    objs = torch.stack(obj_poses) if obj_poses else torch.zeros(0, 12)
    return struct_pose, objs


@torch.no_grad()
def decode_incremental(model, query_xyzs, query_rgbs, other_xyzs, other_rgbs, sentence_ids,
                       max_q=7, max_o=5, num_pts=1024, masks=None):
    """Encode once, then run the causal decoder on the first step+1 target slots only."""
    model.eval()
    n_q = len(query_xyzs)
    qx, qc, qpad, ox, oc, opad, s, spad = _inputs(model, query_xyzs, query_rgbs, other_xyzs, other_rgbs,
                                                  sentence_ids, max_q, max_o, num_pts)
    obj_emb = model.encode_pc(qx, qc)
    other_emb = model.encode_pc(ox, oc)
    n_w = s.shape[1]
    pos = model.position_embeddings(torch.cat([torch.arange(n_w), torch.arange(max_o), torch.arange(max_q)]))[None]
    typ = model.token_type_embeddings(torch.cat([torch.zeros(n_w, dtype=torch.long),
                                                 torch.ones(max_o, dtype=torch.long),
                                                 torch.full((max_q,), 2, dtype=torch.long)]))[None]
    src = torch.cat([torch.cat([model.word_embeddings(s), other_emb, obj_emb], dim=1), pos, typ], dim=-1)
    src_pad = torch.cat([spad, opad, qpad], dim=1)
    memory = model.encoder.encoder(src.transpose(0, 1), src_key_padding_mask=src_pad)

    start = torch.cat([model.start_token_embeddings.weight[0], model.position_embeddings.weight[0],
                       model.token_type_embeddings.weight[3]])
    slots = [start]
    prev_pose = None
    struct_pose, obj_poses = None, []
    for step in range(n_q + 1):
        tgt = torch.stack(slots)[:, None, :]
        out = model.encoder.decoder(tgt, memory, tgt_mask=causal_mask(len(slots)),
                                    memory_key_padding_mask=src_pad)[-1, 0]
        if step == 0:
            raw = model.struct_dist(out, None if masks is None else masks[0])
        else:
            raw = model.obj_dist(out, None if masks is None else masks[1][step - 1])
        prev_pose = model.to_pose12(raw)
        if step == 0:
            struct_pose = prev_pose
        else:
            obj_poses.append(prev_pose)
        if step < n_q:
            k = step
            slots.append(torch.cat([model.position_encoder(prev_pose), model.point_cloud_downscale(obj_emb[0, k]),
                                    model.position_embeddings.weight[k], model.token_type_embeddings.weight[2]]))
    objs = torch.stack(obj_poses) if obj_poses else torch.zeros(0, 12)
    return struct_pose, objs


def world_motion(struct_pose, obj_pose, points):
    """p' = T_s (R_k (p - c_k) + t_k), with c_k the float64-mean centroid of the object's points."""
    pts = torch.as_tensor(np.asarray(points, dtype=np.float32))
    c = pts.double().mean(0).float()
    rs, ts = struct_pose[3:].reshape(3, 3), struct_pose[:3]
    rk, tk = obj_pose[3:].reshape(3, 3), obj_pose[:3]
    local = (pts - c) @ rk.T + tk
    return local @ rs.T + ts
