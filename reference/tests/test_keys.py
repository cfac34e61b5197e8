"""State-dict names, shapes and dtypes against the committed key lists and the SPEC appendix."""

import math
import os
import re

import pytest

from structformer_ref.keys import KEYS_DIR, key_lines, original_models

from conftest import ROOT

SPEC = os.path.join(os.path.dirname(ROOT), "shared", "SPEC.md")


@pytest.mark.parametrize("name", ["pose_generator", "selection_network"])
def test_keys_match_committed_list(name):
    model = original_models()[name]
    with open(os.path.join(KEYS_DIR, f"{name}.txt")) as fh:
        committed = fh.read().splitlines()
    assert key_lines(model) == committed


def _spec_blocks():
    with open(SPEC) as fh:
        return re.findall(r"```\n(object_encoder.*?)```", fh.read(), re.S)


@pytest.mark.skipif(not os.path.exists(SPEC), reason="shared/SPEC.md not beside the repository")
@pytest.mark.parametrize("index,name,count,elements", [(0, "pose_generator", 348, 11754074),
                                                        (1, "selection_network", 193, 3135257)])
def test_keys_match_spec_appendix(index, name, count, elements):
    want = []
    for line in _spec_blocks()[index].strip().splitlines():
        key, shape, i64 = re.match(r"(\S+) \[([\d,]*)\]( int64)?", line).groups()
        dims = [int(v) for v in shape.split(",")] if shape else []
        layers = range(8) if "layers.N" in key else [None]
        for n in layers:
            want.append((key.replace("layers.N", f"layers.{n}") if n is not None else key, dims,
                         "int64" if i64 else "float32"))
    sd = original_models()[name].state_dict()
    got = [(k, list(t.shape), str(t.dtype).replace("torch.", "")) for k, t in sd.items()]
    assert sorted(got) == sorted(want)
    assert len(got) == count
    # the SPEC counts elements of the float tensors
    assert sum(math.prod(s) for _, s, dt in got if dt == "float32") == elements


def test_q_and_k_share_storage():
    sd = original_models()["pose_generator"].state_dict()
    for sa in ("sa1", "sa2"):
        q = sd[f"object_encoder.pt_last.{sa}.q_conv.weight"]
        k = sd[f"object_encoder.pt_last.{sa}.k_conv.weight"]
        assert q.data_ptr() == k.data_ptr()
