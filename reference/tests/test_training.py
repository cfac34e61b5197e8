"""Precomputed grouping in the PCT, data layout, training, resuming and evaluation on a tiny
synthetic data set (tests/synth_shards.py writes it in the gen-data shard format)."""

import copy
import csv
import json
import os

import numpy as np
import pytest
import torch

from structformer_ref import data as D
from structformer_ref import evaluate, inference, train
from structformer_ref.checkpoint import load_model_dir
from structformer_ref.pct import PointTransformerEncoderSmall, precompute_groups
from structformer_ref.scenes import random_scene

from conftest import VOCAB
from synth_shards import write_dataset

NUM_PTS = 128


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    return write_dataset(str(tmp_path_factory.mktemp("data") / "tiny"), VOCAB,
                         {"train": 24, "val": 8, "test": 8}, num_pts=NUM_PTS, seed=3, shard_size=10)


def _clouds(seed, n, num_pts=256, dup=False):
    x, c = random_scene(np.random.default_rng(seed), n, num_pts)
    x, c = torch.as_tensor(np.stack(x)), torch.as_tensor(np.stack(c))
    if dup:  # duplicate points, as resampling with replacement makes
        x[0, num_pts // 2:] = x[0, :num_pts - num_pts // 2].clone()
    return x, c


def _randomised_encoder(input_dim, seed=0):
    torch.manual_seed(seed)
    enc = PointTransformerEncoderSmall(256, input_dim)
    with torch.no_grad():
        for m in enc.modules():
            if isinstance(m, torch.nn.BatchNorm1d):
                m.weight.copy_(torch.randn_like(m.weight))
                m.bias.copy_(torch.randn_like(m.bias))
                m.running_mean.copy_(0.1 * torch.randn_like(m.running_mean))
                m.running_var.copy_(torch.rand_like(m.running_var) + 0.5)
    return enc


@pytest.mark.parametrize("input_dim", [3, 6])
@pytest.mark.parametrize("training", [False, True])
def test_precomputed_groups_equal_default_path_exactly(input_dim, training):
    x, c = _clouds(1, 6, dup=True)
    x[5] = 0.0  # an all-zero padding cloud: every distance ties
    f = c if input_dim == 6 else None
    enc = _randomised_encoder(input_dim)
    enc2 = copy.deepcopy(enc)
    enc.train(training)
    enc2.train(training)
    enc.dp1.eval()
    enc2.dp1.eval()
    groups = precompute_groups(x)
    ca, fa = enc(x, f)
    cb, fb = enc2(x, f, tuple(g.to(torch.int16) for g in groups))
    assert torch.equal(ca, cb) and torch.equal(fa, fb)
    if training:  # BatchNorm running statistics move identically too
        for a, b in zip(enc.buffers(), enc2.buffers()):
            assert torch.equal(a, b)


def test_neighbour_sum_backward_is_the_transposed_bag_sum():
    from structformer_ref.pct import _NeighbourSum, inverse_neighbours
    g = torch.Generator().manual_seed(0)
    bsz, n, s, k = 3, 20, 6, 4
    knn = torch.stack([torch.stack([torch.randperm(n - 3, generator=g)[:k] for _ in range(s)])
                       for _ in range(bsz)])  # the last 3 points of each object are never neighbours
    order, counts = inverse_neighbours(knn, n)
    base = torch.arange(bsz)
    bags = (knn + (base * n).view(bsz, 1, 1)).reshape(-1, k)
    inv_idx = ((order // k) + (base * s).view(bsz, 1)).reshape(-1)
    cnt = counts.reshape(-1)
    u = torch.randn(bsz * n, 5, dtype=torch.float64, requires_grad=True, generator=g)
    w = torch.randn(bsz * s, 5, dtype=torch.float64, generator=g)
    (_NeighbourSum.apply(u, bags, inv_idx, torch.cumsum(cnt, 0) - cnt) * w).sum().backward()
    mine, u.grad = u.grad, None
    (torch.nn.functional.embedding_bag(bags, u, mode="sum") * w).sum().backward()
    assert torch.allclose(mine, u.grad)


def test_fused_path_matches_default_forward_and_gradients():
    x, c = _clouds(2, 8)
    enc = _randomised_encoder(6, seed=1)
    fused = copy.deepcopy(enc)
    fused.fused = True
    groups = precompute_groups(x, inverse=True)
    for training in (True, False):
        enc.train(training)
        fused.train(training)
        enc.dp1.eval()
        fused.dp1.eval()
        a = enc(x, c)[1]
        b = fused(x, c, groups)[1]
        assert torch.allclose(a, b, atol=1e-4, rtol=1e-4), (a - b).abs().max()
        if training:
            a.square().sum().backward()
            b.square().sum().backward()
            for (name, p), q in zip(enc.named_parameters(), fused.parameters()):
                if name.endswith(("v_conv.bias", "trans_conv.bias")):
                    continue  # biases right before a BatchNorm: zero gradient up to rounding
                # the first layers see where near-tied neighbour maxima route their gradient
                # (a different but equally valid subgradient): a few 1e-3 relative
                rel = float((p.grad - q.grad).norm()) / (float(p.grad.norm()) + 1e-8)
                assert rel < (5e-3 if name.startswith(("conv1", "bn1", "gather_local_0")) else 1e-4), name
            for a_buf, b_buf in zip(enc.buffers(), fused.buffers()):
                assert torch.allclose(a_buf.float(), b_buf.float(), atol=1e-4, rtol=1e-4)


def test_scene_set_layout(tiny):
    ds = D.SceneSet(tiny, "train", num_pts=64, cache=False)
    assert ds.xyz.shape[1:] == (64, 3) and len(ds.xyz) == int(ds.num_objects.sum())
    s = int(ds.pose_scenes[0])
    b = ds.pose_batch([s])
    iq = ds.is_query[s]
    q = [i for i in range(int(ds.num_objects[s])) if iq[i] == 1]
    o = [i for i in range(int(ds.num_objects[s])) if iq[i] == 0]
    start = int(ds.obj_start[s])
    assert b["q_ids"].tolist() == [start + i for i in q]
    assert b["o_ids"].tolist() == [start + i for i in o]
    assert torch.equal(b["obj_poses"][0, :len(q)], ds.obj_poses[s, q])
    assert b["qpad"][0].tolist() == [k >= len(q) for k in range(7)]
    # the first num_pts points of the data
    from safetensors import safe_open
    with safe_open(ds.shards[0], "pt") as f:
        raw = f.get_tensor("xyzs")
    assert torch.equal(ds.xyz[0], raw[0, 0, :64])
    # one class per real object (flat, as xyz), format v4
    with safe_open(ds.shards[0], "pt") as f:
        cls, n0 = f.get_tensor("class"), int(f.get_tensor("num_objects")[0])
    assert ds.obj_class[:n0].tolist() == cls[0, :n0].tolist() and len(ds.obj_class) == len(ds.xyz)
    # padded tensors as the original builds them
    qx, qc, ox, oc, b2 = ds.padded_pose([s])
    assert torch.equal(qx[0, :len(q)], raw[s, q, :64]) and float(qx[0, len(q):].abs().sum()) == 0


def _train(tiny, out, kind, epochs, extra=()):
    argv = ["--kind", kind, "--data", tiny, "--out", str(out), "--layers", "1", "--hidden", "64",
            "--epochs", str(epochs), "--batch-size", "8", "--warmup", "0", "--lr", "1e-3", "--seed", "5"]
    train.main(argv + list(extra))
    with open(os.path.join(out, "log.csv")) as fh:
        return list(csv.DictReader(fh))


@pytest.fixture(scope="module")
def trained(tiny, tmp_path_factory):
    root = tmp_path_factory.mktemp("models")
    logs = {k: _train(tiny, root / k, k, 2) for k in ("pose", "selection")}
    return root, logs


@pytest.mark.parametrize("kind", ["pose", "selection"])
def test_two_epochs_learn_and_save_original_layout(trained, kind):
    root, logs = trained
    log = logs[kind]
    assert [int(r["epoch"]) for r in log] == [0, 1]
    assert float(log[1]["train_loss"]) < float(log[0]["train_loss"])
    if kind == "pose":  # teacher-forced object rotation error modulo symmetry, in degrees
        assert 0 <= float(log[1]["val_obj_rot_deg"]) <= 180
    d = root / kind
    ck = torch.load(d / "model.tar", map_location="cpu", weights_only=True)
    assert set(ck) == {"epoch", "model_state_dict", "optimizer_state_dict", "scheduler_state_dict"}
    sd = ck["scheduler_state_dict"]
    assert sd["T_max"] == 3000 and isinstance(sd["last_epoch"], int)
    assert all(isinstance(v, (int, float, list, str, bool)) for v in sd.values())
    cfg, tok, model = load_model_dir(str(d))
    assert cfg["model"]["encoder_num_layers"] == 1 and cfg["dataset"]["num_pts"] == NUM_PTS
    assert cfg["dataset"]["vocab_dir"] == os.path.abspath(d / "type_vocabs.json")
    assert cfg["model"]["name"] == ("structformer" if kind == "pose" else "object_selection_network")


def test_resume_gives_the_uninterrupted_run(tiny, trained, tmp_path):
    root, logs = trained
    out = tmp_path / "pose"
    _train(tiny, out, "pose", 1)
    log = _train(tiny, out, "pose", 2, ["--resume"])
    full = torch.load(root / "pose" / "last.tar", map_location="cpu", weights_only=True)
    resumed = torch.load(out / "last.tar", map_location="cpu", weights_only=True)
    for k, v in full["model_state_dict"].items():
        assert torch.equal(v, resumed["model_state_dict"][k]), k
    for a, b in zip(full["optimizer_state_dict"]["state"].values(), resumed["optimizer_state_dict"]["state"].values()):
        assert torch.equal(a["exp_avg"], b["exp_avg"])
    keys = ("epoch", "lr", "train_loss", "val_loss", "val_obj_pos_cm")
    assert [{k: r[k] for k in keys} for r in log] == [{k: r[k] for k in keys} for r in logs["pose"]]
    # a resume that would train on other scenes or another loss is refused
    for extra, name in ((["--repeat-reference", "volume_equal=2"], "repeat_reference"), (["--pos-weight", "3"], "pos_weight")):
        with pytest.raises(SystemExit, match=name):
            _train(tiny, out, "pose", 3, ["--resume"] + extra)


def test_batched_decoding_matches_reference_decoding(tiny, trained):
    root, _ = trained
    cfg, tok, model = load_model_dir(str(root / "pose"))
    ds = D.SceneSet(tiny, "test", NUM_PTS, rgb=False)
    scenes = ds.pose_scenes[:4]
    sp, op, b = evaluate.decode_batch(model, ds, scenes)
    for j, s in enumerate(scenes.tolist()):
        q, o = b["q_ids"][b["qb"] == j], b["o_ids"][b["ob"] == j]
        ids = ds.structure_sentence[s].tolist()
        rs, ro = inference.decode_incremental(model, list(ds.xyz[q].numpy()), None, list(ds.xyz[o].numpy()), None,
                                              ids, num_pts=NUM_PTS)
        assert torch.allclose(sp[j], rs, atol=1e-4)
        assert torch.allclose(op[j, :len(q)], ro, atol=1e-4)


def test_evaluate_writes_tables(tiny, trained, tmp_path):
    root, _ = trained
    out = tmp_path / "eval.json"
    md = tmp_path / "eval.md"
    evaluate.main(["--pose", str(root / "pose"), "--selection", str(root / "selection"), "--data", tiny,
                   "--json", str(out), "--markdown", str(md)])
    res = json.loads(out.read_text())
    assert res["pose"]["by_structure"]["all"]["scenes"] == 8
    assert set(res["pose"]["by_structure"]) <= {"circle", "line", "tower", "dinner", "all"}
    sel = res["selection"]["by_reference_type"]["all"]
    assert sel["objects"] > 0 and 0 <= sel["scene_accuracy"] <= 1
    assert "obj rot (deg)" in md.read_text() and "shape pos (cm)" in md.read_text()
    row = res["pose"]["by_structure"]["all"]
    # modulo symmetry never exceeds the plain rotation error
    assert row["obj_rot_sym_deg"] is not None and row["obj_rot_sym_deg"] <= row["obj_rot_deg"] + 1e-9


def test_pose_errors_in_world_frame():
    # structure rotated 90 degrees: a structure-frame offset along x is a world offset along y
    rz = torch.tensor([[0.0, -1, 0], [1, 0, 0], [0, 0, 1]])
    eye = torch.eye(3)
    sp = torch.cat([torch.tensor([0.5, 0.0, 0.0]), rz.reshape(-1)])[None]
    sg = sp.clone()
    op = torch.cat([torch.tensor([0.1, 0.0, 0.0]), eye.reshape(-1)])[None, None]
    og = torch.cat([torch.tensor([0.0, 0.0, 0.0]), rz.reshape(-1)])[None, None]
    valid = torch.ones(1, 1, dtype=torch.bool)
    s_pos, s_rot, o_pos, o_rot, _, o_shape, o_sym, k_sym = evaluate.pose_errors(sp, op, sg, og, valid)
    assert float(s_pos) == 0 and float(s_rot) < 1e-3
    assert abs(float(o_pos) - 10.0) < 1e-4 and abs(float(o_rot) - 90.0) < 1e-3
    # the same offset in the structure frame; no symmetry known: the plain error
    assert abs(float(o_shape) - 10.0) < 1e-4 and abs(float(o_sym) - 90.0) < 1e-3
    # within the structure frame: R_k = I against R_k = Rz(90)
    assert abs(float(k_sym) - 90.0) < 1e-3
    # a quarter turn about z: nothing for a round or 4-fold object, still 90 for a 2-fold one
    for sym, want in ((0, 0.0), (1, 90.0), (2, 90.0), (4, 0.0)):
        got = evaluate.pose_errors(sp, op, sg, og, valid, torch.tensor([[sym]]))[6]
        assert abs(float(got) - want) < 1e-3, (sym, float(got))


def test_struct_pos_weight_scales_only_the_structure_position(trained):
    root, _ = trained
    _, _, model = load_model_dir(str(root / "pose"))
    g = torch.Generator().manual_seed(3)
    sp, op = torch.randn(2, 9, generator=g), torch.randn(2, 3, 9, generator=g)
    sg, og = model.to_pose12(torch.randn(2, 9, generator=g)), model.to_pose12(torch.randn(2, 3, 9, generator=g))
    valid = torch.tensor([[True, True, False], [True, False, False]])
    s_pos = ((sp[:, :3] - sg[:, :3]) ** 2).mean(dim=0).sum()
    o_pos = ((op[valid][:, :3] - og[valid][:, :3]) ** 2).mean(dim=0).sum()
    base = model.criterion(sp, op, sg, og, valid, 1.0)
    # default: the structure position shares pos_weight
    assert torch.isclose(model.criterion(sp, op, sg, og, valid, 5.0), base + 4 * (s_pos + o_pos))
    assert torch.isclose(model.criterion(sp, op, sg, og, valid, 5.0, 5.0), base + 4 * (s_pos + o_pos))
    # its own weight: only the structure's position term changes
    assert torch.isclose(model.criterion(sp, op, sg, og, valid, 5.0, 0.5), base + 4 * o_pos - 0.5 * s_pos)


def _no_dropout_train_mode(model):
    model.train()
    for m in model.modules():
        if isinstance(m, torch.nn.Dropout):
            m.eval()
        if hasattr(m, "dropout_rate"):
            m.dropout_rate = 0.0
        if isinstance(m, torch.nn.MultiheadAttention):
            m.dropout = 0.0


@pytest.mark.parametrize("kind", ["pose", "selection"])
def test_fast_training_forward_is_the_original_forward(tiny, trained, kind):
    """Precomputed grouping + fused stages + padding encoded in a separate order give the
    original's padded train-mode forward (dropout off for the comparison; BatchNorm on batch
    statistics); without --encode-padding only the BatchNorm batch differs."""
    root, _ = trained
    cfg, tok, model = load_model_dir(str(root / kind))
    ds = D.SceneSet(tiny, "train", NUM_PTS, rgb=kind == "selection")
    _no_dropout_train_mode(model)
    scenes = ds.pose_scenes[:6] if kind == "pose" else torch.arange(6)
    with torch.no_grad():
        if kind == "pose":
            qx, qc, ox, oc, b = ds.padded_pose(scenes)
            s0, o0 = model(qx, None, b["qpad"], ox, None, b["opad"], b["sentence"], b["sentence_pad"],
                           b["struct_pose"], b["obj_poses"])
            s1, o1, _ = train.pose_forward(model, ds, scenes, fused=True, encode_padding=True)
            v = ~b["qpad"]
            assert torch.allclose(s0, s1, atol=1e-4) and torch.allclose(o0[v], o1[v], atol=1e-4)
        else:
            x, c, b = ds.padded_selection(scenes)
            l0 = model(x, c, b["pad"], b["sentence"], b["sentence_pad"])
            l1, _, v = train.selection_forward(model, ds, scenes, fused=True, encode_padding=True)
            assert torch.allclose(l0[v], l1[v], atol=1e-4)


def test_repeat_reference_repeats_only_the_named_types():
    from structformer_ref.train import epoch_scenes, parse_repeats
    names = list(D.REFERENCE_TYPES)
    reps = parse_repeats(["volume_equal=3", "same_class=2"], names)
    assert reps == {names.index("volume_equal"): 3, names.index("same_class"): 2}
    ref = torch.tensor([names.index(n) for n in ("direct_color", "volume_equal", "same_class", "volume_equal")])
    scenes = torch.tensor([3, 1, 0])  # a subset, in any order (pose skips scenes)
    got = epoch_scenes(scenes, ref, reps)
    assert got.tolist() == [3, 3, 3, 1, 1, 1, 0]
    assert epoch_scenes(scenes, ref, {}) is scenes
    for bad in (["volume_equal"], ["nonsense=2"], ["volume_equal=0"], ["volume_equal=x"]):
        with pytest.raises(SystemExit):
            parse_repeats(bad, names)


def test_sym_loss_forgives_only_the_turns_an_objects_symmetry_hides(trained):
    root, _ = trained
    _, _, model = load_model_dir(str(root / "pose"))
    g = torch.Generator().manual_seed(4)
    sp, sg = torch.randn(1, 9, generator=g), model.to_pose12(torch.randn(1, 9, generator=g))
    op = torch.randn(1, 3, 9, generator=g)
    pred = model.to_pose12(op)
    # labels: the prediction itself turned a half turn about the object's z axis
    half = torch.tensor([[-1.0, 0, 0], [0, -1.0, 0], [0, 0, 1.0]])
    og = pred.clone()
    og[..., 3:] = (pred[..., 3:].reshape(1, 3, 3, 3) @ half).reshape(1, 3, 9)
    valid = torch.ones(1, 3, dtype=torch.bool)
    sym = torch.tensor([[2, 1, 0]])
    div = model.theta_loss_divide
    exact = model.criterion(sp, op, sg, pred, valid, 1.0)  # everything right: only the structure's loss
    plain = model.criterion(sp, op, sg, og, valid, 1.0)
    per_obj = ((pred[0, :, 3:] - og[0, :, 3:]) ** 2).mean(-1)
    assert torch.isclose(plain, exact + per_obj.mean() / div)
    # the 2-fold object's half turn is forgiven, the asymmetric one's is not; a round object's
    # label has no yaw to forgive (the data make it 0), so it keeps the plain error
    got = model.criterion(sp, op, sg, og, valid, 1.0, None, sym, True)
    assert torch.isclose(got, exact + (per_obj[1] + per_obj[2]) / 3 / div, atol=1e-6)
    # a symmetry tensor alone changes nothing; the asymmetric weight scales only symmetry 1
    assert torch.isclose(model.criterion(sp, op, sg, og, valid, 1.0, None, sym, False), plain)
    got = model.criterion(sp, op, sg, og, valid, 1.0, None, sym, True, 3.0)
    assert torch.isclose(got, exact + (3 * per_obj[1] + per_obj[2]) / 3 / div, atol=1e-6)


def test_class_aux_loss_trains_a_probe_outside_the_original_layout(tiny, trained, tmp_path):
    root, logs = trained
    out = tmp_path / "aux"
    log = _train(tiny, out, "pose", 2, ["--class-aux-weight", "1"])
    acc = [float(r["val_utensil_acc"]) for r in log]
    assert all(0 <= a <= 1 for a in acc) and all(0 <= float(r["val_class_acc"]) <= 1 for r in log)
    # model.tar keeps the original layout; the probe and its optimizer live in last.tar
    ck = torch.load(out / "model.tar", map_location="cpu", weights_only=True)
    assert set(ck) == {"epoch", "model_state_dict", "optimizer_state_dict", "scheduler_state_dict"}
    plain = torch.load(root / "pose" / "model.tar", map_location="cpu", weights_only=True)
    assert set(ck["model_state_dict"]) == set(plain["model_state_dict"])
    last = torch.load(out / "last.tar", map_location="cpu", weights_only=True)
    assert last["aux_state_dict"]["weight"].shape == (35, 240)
    # the probe's loss reaches the encoder: same seed and data, other encoder weights
    enc = "object_encoder.conv1.weight"
    full = torch.load(root / "pose" / "last.tar", map_location="cpu", weights_only=True)
    assert not torch.equal(last["model_state_dict"][enc], full["model_state_dict"][enc])
    # the validation loss (which picks model.tar) is the pose loss alone: epoch 0 of both runs
    # starts from the same weights, so only the training differs
    assert log[0]["val_loss"] != "" and float(log[0]["val_loss"]) > 0
    # resuming restores the probe: the resumed run equals the uninterrupted one
    out2 = tmp_path / "aux2"
    _train(tiny, out2, "pose", 1, ["--class-aux-weight", "1"])
    _train(tiny, out2, "pose", 2, ["--class-aux-weight", "1", "--resume"])
    resumed = torch.load(out2 / "last.tar", map_location="cpu", weights_only=True)
    assert torch.equal(resumed["aux_state_dict"]["weight"], last["aux_state_dict"]["weight"])
    assert torch.equal(resumed["model_state_dict"][enc], last["model_state_dict"][enc])
    with pytest.raises(SystemExit, match="class_aux_weight"):
        _train(tiny, out2, "pose", 3, ["--resume"])


def test_class_aux_loss_needs_classes_in_the_data(tmp_path):
    old = write_dataset(str(tmp_path / "v3"), VOCAB, {"train": 8, "val": 4}, num_pts=NUM_PTS, seed=4,
                        with_class=False)
    assert D.SceneSet(old, "train", NUM_PTS, rgb=False).obj_class is None
    with pytest.raises(SystemExit, match="format v4"):
        _train(old, tmp_path / "m", "pose", 1, ["--class-aux-weight", "1"])
    with pytest.raises(SystemExit, match="pose only"):
        _train(old, tmp_path / "s", "selection", 1, ["--class-aux-weight", "1"])


def test_class_probe_trains_the_encoder_on_the_named_classes(tiny, trained, capsys):
    from structformer_ref import class_probe
    root, _ = trained
    class_probe.main(["--model", str(root / "pose"), "--data", tiny, "--epochs", "1"])
    out = capsys.readouterr().out
    assert "Fork, Knife, Spoon:" in out and "epoch 0: train loss" in out
    accs = [float(t.split()[0].rstrip(",")) for t in out.split("val acc ")[1:]]
    assert len(accs) == 2 and all(0 <= x <= 1 for x in accs)
    with pytest.raises(SystemExit, match="Teaspoon"):
        class_probe.main(["--model", str(root / "pose"), "--data", tiny, "--classes", "Fork,Teaspoon"])
