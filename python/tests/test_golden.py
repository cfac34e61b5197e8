"""The shipped model on the real test scenes of tests/golden/default_cases (written by the
PyTorch reference of the trained checkpoints): the same bounds as tests/default_model.rs."""

import numpy as np
import pytest
from safetensors.numpy import load_file

import structformer as sf

# measured max 0.0354 (logits) and 0.0040 (poses): docs/quantization.md
LOGIT_TOL = 0.05
POSE_TOL = 0.05
# the one output past POSE_TOL (as in tests/default_model.rs): the third object's rotation in
# this circle, moved 0.106 by the int8 weights' rounding alone (docs/quantization.md)
POSE_EXCEPTIONS = {"pose_real_test_circle_0.safetensors": 0.11}


def cases(repo, prefix):
    files = sorted((repo / "tests" / "golden" / "default_cases").glob(prefix + "*.safetensors"))
    assert len(files) >= 8, f"golden cases {prefix}* missing"
    return files


def test_selection_matches_the_reference(repo, model):
    for f in cases(repo, "sel_"):
        c = load_file(str(f))
        s = model.select(list(c["xyzs"]), list(c["rgbs"]), c["sentence"].astype(np.int64))
        assert s.logits.dtype == np.float32 and s.logits.shape == c["logits"].shape
        err = np.abs(s.logits - c["logits"]).max()
        assert err <= LOGIT_TOL, f"{f.name}: logits off by {err}"
        assert (s.selected == (s.logits > 0)).all()
        confident = np.abs(c["logits"]) > 0.5
        assert (s.selected[confident] == (c["logits"][confident] > 0)).all(), f"{f.name}: a confident decision differs"


def test_poses_match_the_reference(repo, model):
    for f in cases(repo, "pose_"):
        c = load_file(str(f))
        p = model.poses(list(c["xyzs"]), list(c["other_xyzs"]), c["sentence"])
        k = len(c["xyzs"])
        assert p.objects.shape == (k, 12) and p.rotation.shape == (k, 3, 3) and p.translation.shape == (k, 3)
        err = max(np.abs(p.structure - c["struct_pose"]).max(), np.abs(p.objects - c["obj_poses"]).max())
        tol = POSE_EXCEPTIONS.get(f.name, POSE_TOL)
        assert err <= tol, f"{f.name}: poses off by {err}"
        # the world motion is the composition the runtime documents: p' = T_s (R_k (p - c_k) + t_k)
        rs, ts = p.structure[3:].reshape(3, 3), p.structure[:3]
        for j in range(k):
            rk, tk = p.objects[j, 3:].reshape(3, 3), p.objects[j, :3]
            np.testing.assert_allclose(p.rotation[j], rs @ rk, atol=1e-5)
            np.testing.assert_allclose(p.translation[j], rs @ (tk - rk @ p.centroids[j]) + ts, atol=1e-5)
            np.testing.assert_allclose(p.place_at[j], rs @ tk + ts, atol=1e-5)


def test_the_same_inputs_give_the_same_bits(repo, model):
    c = load_file(str(cases(repo, "pose_")[0]))
    q, o = list(c["xyzs"]), list(c["other_xyzs"])
    a = model.poses(q, o, c["sentence"])
    b = model.poses(q, o, c["sentence"])
    assert a.objects.tobytes() == b.objects.tobytes() and a.structure.tobytes() == b.structure.tobytes()
    # a dropout sample is the same bits whatever the number of samples decoded with it
    two = model.poses(q, o, c["sentence"], seed=7, samples=2)
    four = model.poses(q, o, c["sentence"], seed=7, samples=4)
    assert len(two) == 2 and len(four) == 4
    for x, y in zip(two, four):
        assert x.objects.tobytes() == y.objects.tobytes()
    assert two[0].objects.tobytes() != two[1].objects.tobytes()
    assert a.objects.tobytes() != two[0].objects.tobytes()


def test_a_second_model_object_gives_the_same_bits(repo, model):
    c = load_file(str(cases(repo, "sel_")[0]))
    other = sf.Model((repo / "models" / "default.sfw").read_bytes())
    args = (list(c["xyzs"]), list(c["rgbs"]), c["sentence"])
    assert model.select(*args).logits.tobytes() == other.select(*args).logits.tobytes()
    assert other.arena_bytes > 0
