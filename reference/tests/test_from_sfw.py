"""from_sfw: parsing checks, exact-identity BatchNorms, and the round trip checkpoint -> .sfw ->
checkpoint giving the same outputs (the golden 2-layer checkpoints, whose BatchNorm statistics
are far from their defaults, so a wrong un-fold shows)."""

import json
import os
import subprocess
from collections import OrderedDict

import numpy as np
import pytest
import torch
import torch.nn.functional as F

from structformer_ref import from_sfw, inference
from structformer_ref.checkpoint import load_model_dir
from structformer_ref.scenes import random_scene

from conftest import GOLDEN, ROOT, VOCAB

pytestmark = pytest.mark.filterwarnings("ignore:.*enable_nested_tensor")

DEFAULT_SFW = os.path.join(ROOT, "models", "default.sfw")


def _weights_tool():
    for p in (os.environ.get("WEIGHTS_TOOL"), os.path.join(ROOT, "target", "release", "weights-tool"),
              os.path.join(ROOT, "target", "debug", "weights-tool")):
        if p and os.access(p, os.X_OK):
            return p
    return None


def test_identity_batchnorm_is_exact():
    x = torch.randn(3, 64, 50, generator=torch.Generator().manual_seed(0)) * 10
    var = torch.full((64,), float(from_sfw.IDENTITY_VAR))
    y = F.batch_norm(x, torch.zeros(64), var, torch.ones(64), torch.zeros(64), False, 0.1, from_sfw.BN_EPS)
    assert torch.equal(x, y)


def test_parser_rejects_damaged_files():
    with open(DEFAULT_SFW, "rb") as fh:
        good = bytearray(fh.read())
    sfw = from_sfw.parse_sfw(bytes(good))
    assert {n["kind"] for n in sfw["networks"]} == {"selection", "pose"}
    assert len(sfw["tokens"]) == sfw["networks"][0]["vocab_size"]
    for at, what in ((0, "magic"), (8, "version"), (len(good) - 1, "CRC")):
        bad = bytearray(good)
        bad[at] ^= 1
        with pytest.raises(from_sfw.SfwError, match=what):
            from_sfw.parse_sfw(bytes(bad))
    with pytest.raises(from_sfw.SfwError, match="truncated"):
        from_sfw.parse_sfw(bytes(good[:-1]))


def test_vocab_must_match(tmp_path):
    sfw = from_sfw.read_sfw(DEFAULT_SFW)
    from_sfw.check_vocab(sfw, VOCAB)
    with open(VOCAB) as fh:
        v = json.load(fh, object_pairs_hook=OrderedDict)
    v["color"].pop("red")
    other = tmp_path / "v.json"
    other.write_text(json.dumps(v))
    with pytest.raises(from_sfw.SfwError, match="does not match"):
        from_sfw.check_vocab(sfw, str(other))


def max_output_difference(dir_a, dir_b, seed=0):
    """Largest |difference| of selection logits and decoded poses (deterministic and sampled
    dropout) between two model directories of each kind, eval mode, same random inputs."""
    rng = np.random.default_rng(seed)
    out = {}
    for kind in ("selection", "pose"):
        (cfg, tok, a), (_, _, b) = (load_model_dir(os.path.join(d, kind)) for d in (dir_a, dir_b))
        npts = cfg["dataset"]["num_pts"]
        worst = 0.0
        for n in (3, 8):
            x, c = random_scene(rng, n, npts)
            if kind == "selection":
                ids = [int(i) for i in rng.integers(2, len(tok), 9)]
                ra = [inference.select(a, x, c, ids, cfg["dataset"]["max_num_all_objects"])]
                rb = [inference.select(b, x, c, ids, cfg["dataset"]["max_num_all_objects"])]
            else:
                nq = n // 2
                ids = tok.structure_sentence("circle", 0.4, 0.5, 0.0, 0.1)
                sm, om = inference.sampler_masks(seed + n, 1, nq, 0.5, 0.1)
                ra, rb = [], []
                for masks in (None, (sm[0], om[0])):
                    args = (x[:nq], c[:nq], x[nq:], c[nq:], ids, 7, 5, npts, masks)
                    ra += inference.decode_full(a, *args)
                    rb += inference.decode_full(b, *args)
            worst = max(worst, max(float((p - q).abs().max()) for p, q in zip(ra, rb)))
        out[kind] = worst
    return out


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    tool = _weights_tool()
    if tool is None:
        pytest.skip("weights-tool binary not found (cargo build --release -p weights-tool, or set WEIGHTS_TOOL); "
                    "it writes the .sfw this test reads back")
    tmp = tmp_path_factory.mktemp("from_sfw")
    sfw = tmp / "golden_f32.sfw"
    subprocess.run([tool, "convert", os.path.join(GOLDEN, "selection"), os.path.join(GOLDEN, "pose"),
                    "-o", str(sfw)], check=True, capture_output=True)
    from_sfw.export(str(sfw), str(tmp / "export"), VOCAB)
    return tool, sfw, tmp / "export"


def test_round_trip_outputs(exported):
    _, _, out = exported
    diffs = max_output_difference(GOLDEN, str(out))
    print("max |output difference|", diffs)
    assert diffs["selection"] < 1e-4 and diffs["pose"] < 1e-4, diffs


def test_round_trip_reconverts_to_the_same_tensors(exported, tmp_path):
    tool, sfw, out = exported
    again = tmp_path / "again.sfw"
    subprocess.run([tool, "convert", str(out / "selection"), str(out / "pose"), "-o", str(again)],
                   check=True, capture_output=True)
    a, b = from_sfw.read_sfw(str(sfw)), from_sfw.read_sfw(str(again))
    assert a["networks"] == b["networks"] and a["tokens"] == b["tokens"]
    for k, v in a["tensors"].items():
        assert np.allclose(v, b["tensors"][k], rtol=1e-6, atol=0), k


def test_export_loads_for_training(exported):
    """What train.py --init-from reads: model_state_dict, strict."""
    _, _, out = exported
    for kind in ("selection", "pose"):
        ck = torch.load(os.path.join(out, kind, "model.tar"), map_location="cpu", weights_only=True)
        assert set(ck) == {"epoch", "model_state_dict", "optimizer_state_dict", "scheduler_state_dict"}
        cfg, tok, model = load_model_dir(str(out / kind))
        model.load_state_dict(ck["model_state_dict"], strict=True)


def test_freeze_bn_keeps_running_statistics():
    from structformer_ref.pct import PointTransformerEncoderSmall
    from structformer_ref.train import set_train_mode
    torch.manual_seed(0)
    enc = PointTransformerEncoderSmall(256, 3)
    before = {k: v.clone() for k, v in enc.state_dict().items() if "running" in k}
    set_train_mode(enc, freeze_bn=True)
    assert enc.training and not enc.bn1.training and enc.dp1.training
    x = torch.as_tensor(np.stack(random_scene(np.random.default_rng(0), 2, 256)[0]))
    enc(x)[1].sum().backward()
    assert all(torch.equal(v, enc.state_dict()[k]) for k, v in before.items())
    assert enc.bn1.weight.grad is not None


def test_fine_tune_from_export(exported, tmp_path):
    """train.py --init-from an export with --freeze-bn: starts from the file's weights, and the
    BatchNorms stay identity (their running statistics are never updated)."""
    from structformer_ref import train
    from synth_shards import write_dataset
    _, _, out = exported
    data = write_dataset(str(tmp_path / "tiny"), VOCAB, {"train": 8, "val": 4, "test": 2}, num_pts=128,
                         seed=3, shard_size=10)
    train.main(["--kind", "selection", "--data", data, "--out", str(tmp_path / "ft"), "--layers", "2",
                "--hidden", "32", "--epochs", "1", "--batch-size", "4", "--warmup", "0", "--seed", "5",
                "--init-from", str(out / "selection"), "--freeze-bn"])
    sd = torch.load(tmp_path / "ft" / "last.tar", map_location="cpu", weights_only=True)["model_state_dict"]
    start = torch.load(out / "selection" / "model.tar", map_location="cpu", weights_only=True)["model_state_dict"]
    for k, v in sd.items():
        if "running" in k:
            assert torch.equal(v, start[k]), k
    assert not torch.equal(sd["rearrange_object_fier.6.weight"], start["rearrange_object_fier.6.weight"])
