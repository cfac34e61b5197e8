"""Padding invariance, full versus incremental decoding, rotations, dropout masks, golden files."""

import glob
import os

import numpy as np
import pytest
import torch
from safetensors import safe_open

from structformer_ref import inference
from structformer_ref.models import causal_mask
from structformer_ref.pct import farthest_point_sample, squared_distance
from structformer_ref.rotation import rotation_from_6d
from structformer_ref.sampler_masks import dropout_scale, mix, uniform
from structformer_ref.scenes import random_scene

from conftest import GOLDEN


def _scene(seed, n):
    return random_scene(np.random.default_rng(seed), n)


def test_selection_padding_invariance(golden_models):
    cfg, tok, model = golden_models["selection"]
    x, c = _scene(1, 4)
    ids = [80, 89, 95, 102, 0, 42, 8, 40, 0]
    base = inference.select(model, x, c, ids, 11)
    # more padding slots, and garbage (not zeros) in them, must not change a real object's logit
    bigger = inference.select(model, x, c, ids, 6)
    gx, gc = _scene(2, 7)
    xs, cs, pad = inference._pad_objects(x + gx, c + gc, 11)
    pad[0, 4:] = True
    s, spad = inference.sentence_tensor(ids)
    with torch.no_grad():
        garbage = model(xs, cs, pad, s, spad)[0, :4]
    assert torch.allclose(base, bigger, atol=1e-5)
    assert torch.allclose(base, garbage, atol=1e-5)


def test_pose_padding_invariance(golden_models):
    cfg, tok, model = golden_models["pose"]
    x, c = _scene(3, 5)
    ids = tok.structure_sentence("circle", 0.4, 0.5, 0.0, 0.1)
    full = inference.decode_full(model, x[:3], c[:3], x[3:], c[3:], ids, 7, 5)
    tight = inference.decode_full(model, x[:3], c[:3], x[3:], c[3:], ids, 3, 2)
    for a, b in zip(full, tight):
        assert torch.allclose(a, b, atol=1e-5)


@pytest.mark.parametrize("sampled", [False, True])
def test_full_and_incremental_decoding_agree(golden_models, sampled):
    cfg, tok, model = golden_models["pose"]
    x, c = _scene(4, 7)
    ids = tok.structure_sentence("line", -0.5, 0.6, 0.1, 0.2)
    masks = None
    if sampled:
        sm, om = inference.sampler_masks(99, 1, 4, 0.5, 0.1)
        masks = (sm[0], om[0])
    full = inference.decode_full(model, x[:4], c[:4], x[4:], c[4:], ids, masks=masks)
    inc = inference.decode_incremental(model, x[:4], c[:4], x[4:], c[4:], ids, masks=masks)
    for a, b in zip(full, inc):
        assert torch.allclose(a, b, atol=2e-5), (a - b).abs().max()


def test_causal_mask_blocks_the_future():
    m = causal_mask(4)
    assert torch.isinf(m[0, 1]) and m[1, 0] == 0 and m[3, 3] == 0


def test_rotation_is_orthonormal():
    g = torch.Generator().manual_seed(0)
    r = rotation_from_6d(torch.randn(1000, 6, generator=g) * 3)
    eye = torch.eye(3).expand(1000, 3, 3)
    assert torch.allclose(r.transpose(1, 2) @ r, eye, atol=1e-5)
    assert torch.allclose(torch.linalg.det(r), torch.ones(1000), atol=1e-5)
    # the first column is the normalised first 3-vector
    a = torch.tensor([[2.0, 0.0, 0.0, 0.0, 5.0, 0.0]])
    assert torch.allclose(rotation_from_6d(a)[0], torch.eye(3), atol=1e-6)


def test_mix_is_splitmix64_finaliser():
    # The first output of SplitMix64 seeded with 0 (published reference value).
    assert mix(0x9E3779B97F4A7C15) == 0xE220A8397B1DCDAF


def test_dropout_masks_follow_formula():
    p = 0.5
    m = dropout_scale(42, 2, 3, p)
    for j in (0, 17, 255):
        u = uniform(42, 2, 3, j)
        assert 0.0 <= u < 1.0
        assert m[j] == (np.float32(2.0) if u >= np.float32(p) else 0.0)
    kept = (dropout_scale(7, 0, 1, 0.1) > 0).mean()
    assert 0.8 < kept < 0.97
    assert not np.array_equal(dropout_scale(7, 0, 1, 0.5), dropout_scale(7, 1, 1, 0.5))


def test_fps_starts_at_zero_and_breaks_ties_low():
    pts = torch.tensor([[[0.0, 0, 0], [1, 0, 0], [-1, 0, 0], [1, 0, 0]]])
    idx = farthest_point_sample(pts, 3)[0].tolist()
    assert idx[0] == 0 and idx[1] == 1 and idx[2] == 2
    d = squared_distance(pts[:, :1], pts)[0, 0]
    assert d.tolist() == [0.0, 1.0, 1.0, 1.0]


def _cases():
    return sorted(glob.glob(os.path.join(GOLDEN, "cases", "*.safetensors")))


def test_golden_suite_is_complete():
    kinds = {"selection": 0, "off": 0, "sampled": 0}
    for path in _cases():
        with safe_open(path, "pt") as f:
            md = f.metadata()
            assert md["fps_start"] == "0"
            kinds["selection" if md["kind"] == "selection" else md["dropout"]] += 1
            if md.get("dropout") == "sampled":
                assert int(md["samples"]) >= 3
    assert kinds["selection"] >= 6 and kinds["off"] >= 6 and kinds["sampled"] >= 2


@pytest.mark.parametrize("path", _cases(), ids=lambda p: os.path.basename(p))
def test_golden_cases_reproduce(golden_models, path):
    """The committed cases are what the reference computes from the committed checkpoints."""
    with safe_open(path, "pt") as f:
        md = f.metadata()
        t = {k: f.get_tensor(k) for k in f.keys()}
    if md["kind"] == "selection":
        cfg, tok, model = golden_models["selection"]
        logits = inference.select(model, list(t["xyzs"].numpy()), list(t["rgbs"].numpy()), t["sentence"].tolist())
        assert torch.allclose(logits, t["logits"], atol=1e-5)
        return
    cfg, tok, model = golden_models["pose"]
    q, o = list(t["xyzs"].numpy()), list(t["other_xyzs"].numpy())
    args = (q, None, o, None, t["sentence"].tolist())
    if md["dropout"] == "off":
        outs = [inference.decode_incremental(model, *args)]
        want = [(t["struct_pose"], t["obj_poses"])]
    else:
        b = int(md["samples"])
        sm, om = inference.sampler_masks(int(md["seed"]), b, len(q), 0.5, 0.1)
        outs = [inference.decode_incremental(model, *args, masks=(sm[i], om[i])) for i in range(b)]
        want = [(t["struct_pose"][i], t["obj_poses"][i]) for i in range(b)]
    for (sp, op), (ws, wo) in zip(outs, want):
        assert torch.allclose(sp, ws, atol=1e-4) and torch.allclose(op, wo, atol=1e-4)
        r = op[:, 3:].reshape(-1, 3, 3)
        assert torch.allclose(r @ r.transpose(1, 2), torch.eye(3).expand(len(r), 3, 3), atol=1e-5)


def test_world_motion_moves_centroid_to_target():
    pts = np.random.default_rng(0).normal(size=(64, 3)).astype(np.float32)
    ident = torch.tensor([0.1, 0.2, 0.3, 1, 0, 0, 0, 1, 0, 0, 0, 1], dtype=torch.float32)
    obj = torch.tensor([0.5, 0.0, 0.0, 0, -1, 0, 1, 0, 0, 0, 0, 1], dtype=torch.float32)
    moved = inference.world_motion(ident, obj, pts)
    assert torch.allclose(moved.mean(0), torch.tensor([0.6, 0.2, 0.3]), atol=1e-5)
