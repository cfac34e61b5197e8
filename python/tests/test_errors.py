"""Every failure is a typed exception; runtime errors carry the runtime's stable code, the
same number as the C ABI's status of that name."""

import re

import numpy as np
import pytest
from safetensors.numpy import load_file

import structformer as sf


@pytest.fixture(scope="module")
def scene(repo):
    c = load_file(str(repo / "tests" / "golden" / "default_cases" / "sel_real_test_line_0.safetensors"))
    return list(c["xyzs"]), list(c["rgbs"]), c["sentence"]


def c_status_codes(repo):
    header = (repo / "runtime" / "capi" / "include" / "structformer.h").read_text()
    return {name: int(v) for name, v in re.findall(r"SF_STATUS_([A-Z_0-9]+) = (\d+)", header)}


def snake(variant):
    return re.sub(r"(?<!^)(?=[A-Z])", "_", variant).upper()


def check(exc_info, cls, code, repo):
    e = exc_info.value
    assert type(e) is cls, repr(e)
    assert e.code == code, (e.code, str(e))
    assert c_status_codes(repo)[snake(e.variant)] == code, e.variant
    assert isinstance(e, sf.StructFormerError)


def test_load_errors(repo):
    with pytest.raises(sf.LoadError) as e:
        sf.Model(b"not a model at all, just bytes")
    check(e, sf.LoadError, 1, repo)
    data = bytearray((repo / "models" / "default.sfw").read_bytes())
    data[len(data) // 2] ^= 0x40
    with pytest.raises(sf.LoadError) as e:
        sf.Model(bytes(data))
    check(e, sf.LoadError, 4, repo)
    with pytest.raises(sf.LoadError) as e:
        sf.Model(bytes(data[:1000]))
    assert e.value.code in (3, 5), str(e.value)


def test_run_errors(repo, model, scene):
    xyz, rgb, sentence = scene
    with pytest.raises(sf.RunError) as e:
        model.select([x[:100] for x in xyz], [c[:100] for c in rgb], sentence)
    check(e, sf.RunError, 17, repo)
    bad = [x.copy() for x in xyz]
    bad[2][5, 1] = np.nan
    with pytest.raises(sf.RunError) as e:
        model.select(bad, rgb, sentence)
    check(e, sf.RunError, 15, repo)
    assert "object 2" in str(e.value)
    with pytest.raises(sf.RunError) as e:
        model.select(xyz, None, sentence)
    check(e, sf.RunError, 18, repo)
    with pytest.raises(sf.RunError) as e:
        model.select(xyz * 3, rgb * 3, sentence)
    check(e, sf.RunError, 19, repo)
    with pytest.raises(sf.RunError) as e:
        model.select(xyz, rgb, [5000] + [0] * 8)
    check(e, sf.RunError, 20, repo)
    with pytest.raises(sf.RunError) as e:
        model.select([np.zeros((0, 3))], [np.zeros((0, 3))], sentence)
    check(e, sf.RunError, 16, repo)


def test_bad_instructions_are_instruction_errors(model, scene):
    xyz, rgb, _ = scene
    for kwargs, words in [
        (dict(instruction="put the blue things in a pyramid"), "pyramid"),
        (dict(instruction="make a circle"), "which objects"),
        (dict(shape="circle", select="color:purple"), "blue, cyan"),
        (dict(shape="tower", size="large", select="color:blue"), "no size"),
        (dict(shape="line", select="height:greater"), "anchor"),
        (dict(instruction=["shape:line"] * 3), "3 tokens"),
        (dict(instruction=["shape:hexagon"] + ["PAD"] * 8), "no token shape:hexagon"),
    ]:
        with pytest.raises(sf.InstructionError) as e:
            model.select(xyz, rgb, **kwargs)
        assert words in str(e.value), (kwargs, str(e.value))
        assert e.value.code is None and isinstance(e.value, ValueError)


def test_bad_arrays_are_value_errors(model, scene):
    xyz, rgb, sentence = scene
    with pytest.raises(ValueError, match="must be an"):
        model.select([x[:, :2] for x in xyz], rgb, sentence)
    with pytest.raises(ValueError, match="colours for"):
        model.select(xyz, [c[:10] for c in rgb], sentence)
    with pytest.raises(ValueError, match="colour arrays"):
        model.select(xyz, rgb[:2], sentence)
