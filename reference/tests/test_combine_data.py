"""scripts/combine_data.py: a training split made of several gen-data directories loads as
their concatenation, with validation and test exactly the base's."""

import importlib.util
import json
import os

import pytest
import torch

from structformer_ref import data as D

from conftest import VOCAB
from synth_shards import write_dataset

_spec = importlib.util.spec_from_file_location(
    "combine_data", os.path.join(os.path.dirname(__file__), "..", "..", "scripts", "combine_data.py"))
combine_data = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(combine_data)


def test_the_combined_train_split_is_base_then_extras(tmp_path):
    base = write_dataset(str(tmp_path / "base"), VOCAB, {"train": 12, "val": 4, "test": 4}, num_pts=64, seed=1, shard_size=5)
    extra = write_dataset(str(tmp_path / "extra"), VOCAB, {"train": 7}, num_pts=64, seed=2, shard_size=5)
    out = str(tmp_path / "combined")
    combine_data.main([out, base, extra])
    tr, b, e = (D.SceneSet(d, "train", cache=False) for d in (out, base, extra))
    assert len(tr) == 19
    nb = len(b.xyz)
    assert torch.equal(tr.xyz[:nb], b.xyz) and torch.equal(tr.xyz[nb:], e.xyz)
    assert torch.equal(tr.selection_sentence, torch.cat([b.selection_sentence, e.selection_sentence]))
    for sp in ("val", "test"):
        assert torch.equal(D.SceneSet(out, sp, cache=False).xyz, D.SceneSet(base, sp, cache=False).xyz)
    m = json.load(open(os.path.join(out, "manifest.json")))
    assert m["splits"]["train"]["scenes"] == 19 and m["splits"]["train"]["shards"] == 5
    assert m["splits"]["train"]["files"][-1] == "train/shard_00004.safetensors"
    assert m["combined_from"]["base"] == os.path.abspath(base)
    # an existing non-empty output is refused, as is data with another point count
    with pytest.raises(SystemExit, match="not empty"):
        combine_data.main([out, base, extra])
    other = write_dataset(str(tmp_path / "other"), VOCAB, {"train": 3}, num_pts=32, seed=3)
    with pytest.raises(SystemExit, match="num_pts"):
        combine_data.main([str(tmp_path / "c2"), base, other])
