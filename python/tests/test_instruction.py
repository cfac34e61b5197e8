"""Instructions: English, keywords and tokens give the same sentence, with the defaults of
`firmware-sim plan` reported."""

import pytest

import structformer as sf


def test_english_and_keywords_give_the_same_tokens(model):
    e = model.instruction("Please put the blue objects in a large circle on the left")
    k = model.instruction(shape="circle", size="large", y="left", select="color:blue")
    assert e == k
    assert e.tokens == ["shape:circle", "rotation:2", "position_x:1", "position_y:2", "radius:2", "color:blue", "PAD", "PAD", "PAD"]
    assert e.defaults_applied == ["x middle (not given)", "facing north (not given)"]
    assert e.ids == [model.vocabulary.index(t) for t in e.tokens]
    assert e.ids[6:] == [0, 0, 0]


def test_relations_fill_the_anchor(model):
    t = model.instruction("stack the objects taller than the red mug into a tower").tokens
    assert t[4:] == ["PAD", "height:greater", "class:Mug", "color:red", "material:MASK"]
    t = model.instruction(shape="line", select="same:material", anchor="material:glass").tokens
    assert t[4:6] == ["radius:1", "material:MASK"] and t[6:] == ["class:MASK", "color:MASK", "material:glass"]
    assert model.instruction(shape="dinner", select="volume:less", anchor=["class:Plate"]).tokens[5] == "volumn:less"


def test_parse_reports_only_what_the_sentence_says():
    p = sf.parse("put all the blue things in a line on the left")
    assert p["shape"] == "shape:line" and p["query"] == "color:blue" and p["position_y"] == "position_y:2"
    assert p["radius"] is None and p["rotation"] is None and p["anchor"]["class"] is None
    with pytest.raises(sf.InstructionError, match="unknown word"):
        sf.parse("put the blue things in a wobble")
    # what the model cannot express is refused saying what it can do
    with pytest.raises(sf.InstructionError, match="only circles, lines, towers and table settings"):
        sf.parse("put the blue things in a zigzag")
    assert sf.parse("grab the blue things and use them to make a circle")["shape"] == "shape:circle"


def test_sentence_forms_agree(model, repo):
    import numpy as np
    from safetensors.numpy import load_file

    c = load_file(str(repo / "tests" / "golden" / "default_cases" / "sel_real_test_circle_1.safetensors"))
    xyz, rgb = list(c["xyzs"]), list(c["rgbs"])
    ids = [int(i) for i in c["sentence"]]
    tokens = [model.vocabulary[i] for i in ids]
    by_ids = model.select(xyz, rgb, ids)
    assert model.select(xyz, rgb, tokens).logits.tobytes() == by_ids.logits.tobytes()
    assert model.select(xyz, rgb, np.asarray(ids)).logits.tobytes() == by_ids.logits.tobytes()
    # a 3-D array is one object per row as well
    assert model.select(np.stack(xyz), np.stack(rgb), ids).logits.tobytes() == by_ids.logits.tobytes()
