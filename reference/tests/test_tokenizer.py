"""Token ids against contract §6, written out independently of the Tokenizer's loop."""

import json
from collections import OrderedDict

import pytest

from structformer_ref.tokenizer import Tokenizer, TokenizeError

from conftest import VOCAB

SMALL = OrderedDict([
    ("class", OrderedDict([("Mug", 0), ("Bowl", 1)])),
    ("comparator", OrderedDict([("less", 1), ("greater", 2), ("equal", 3)])),
    ("obj_x", [0.0, 1.0, 10]),
    ("height", [0.0, 0.5, 2]),
    ("shape", OrderedDict([("circle", 0), ("tower", 1)])),
    ("struct_ry", [-3.14, 3.14, 4]),
])


def test_small_vocab_ids():
    tok = Tokenizer(SMALL)
    assert tok.tokens == ["PAD", "CLS", "class:MASK", "class:Mug", "class:Bowl",
                          "height:MASK", "height:less", "height:greater", "height:equal", "height:0", "height:1",
                          "shape:MASK", "shape:circle", "shape:tower"]


def test_comparator_switch():
    original = Tokenizer(SMALL)
    explicit = Tokenizer(SMALL, comparator_as_mask=False)
    assert original.tokenize("less", "height") == original.vocab["height:MASK"]
    assert original.tokenize("greater", "height") == original.tokenize("equal", "height")
    assert explicit.tokenize("less", "height") == 6
    assert explicit.tokenize("equal", "height") == 8


def test_bins():
    tok = Tokenizer(SMALL)
    assert tok.tokenize(0.0, "height") == tok.vocab["height:0"]
    assert tok.tokenize(0.2499, "height") == tok.vocab["height:0"]
    assert tok.tokenize(0.25, "height") == tok.vocab["height:1"]
    assert tok.tokenize(0.5, "height") == tok.vocab["height:1"]  # max clamps to the last bin
    for bad in (-0.01, 0.51, float("nan")):
        with pytest.raises(TokenizeError):
            tok.tokenize(bad, "height")
    with pytest.raises(TokenizeError):
        tok.tokenize("Cup", "class")
    with pytest.raises(TokenizeError):
        tok.tokenize("x", "weight")


def test_project_vocabulary_covers_table_one():
    with open(VOCAB) as fh:
        v = json.load(fh, object_pairs_hook=OrderedDict)
    assert len(v["class"]) == 35
    assert list(v["material"]) == ["glass", "metal", "plastic"]
    assert list(v["color"]) == ["blue", "cyan", "green", "magenta", "red", "yellow"]
    assert list(v["comparator"]) == ["less", "greater", "equal"]
    assert list(v["shape"]) == ["circle", "line", "tower", "dinner"]
    assert v["rotation"][2] == 4 and v["position_x"][2] == 3 and v["position_y"][2] == 3 and v["radius"][2] == 3
    tok = Tokenizer(v)
    assert tok.vocab["PAD"] == 0 and tok.vocab["CLS"] == 1 and tok.tokens[2] == "class:MASK"


def test_sentences():
    tok = Tokenizer(VOCAB)
    tower = tok.structure_sentence("tower", 0.0, 0.5, 0.0)
    assert len(tower) == 5 and tower[4] == 0
    sel = tok.selection_sentence(tower, ("color", None), [("class", "Mug")])
    assert sel[5] == tok.vocab["color:MASK"] and sel[6] == tok.vocab["class:Mug"] and sel[7:] == [0, 0]
    with pytest.raises(TokenizeError):
        tok.structure_sentence("circle", 0.0, 0.5, 0.0)  # a circle needs its radius
    with pytest.raises(TokenizeError):
        tok.selection_sentence(tower, ("color", None), [])
