"""A simulated scene exported as PLY files (`firmware-sim export-scene`), read in Python and
planned, gives exactly the JSON `firmware-sim plan` prints for the same files: same tokens,
defaults, selection and every number to the float32 bit.

The command is `$FIRMWARE_SIM`, or the workspace's target/release/firmware-sim (CI builds it
first); without either the test is skipped, saying so."""

import json
import os
import subprocess
from pathlib import Path

import numpy as np
import pytest

import structformer as sf


@pytest.fixture(scope="module")
def cli(repo):
    given = os.environ.get("FIRMWARE_SIM")
    path = Path(given) if given else repo / "target" / "release" / "firmware-sim"
    if not path.exists():
        if given:
            pytest.fail(f"FIRMWARE_SIM={given} does not exist")
        pytest.skip(f"{path} not built (cargo build --release -p firmware-sim)")
    return str(path)


def as_f32(v):
    """Numbers to float32 (both sides hold float32 values), structure kept."""
    if isinstance(v, dict):
        return {k: as_f32(x) for k, x in v.items()}
    if isinstance(v, list):
        return [as_f32(x) for x in v]
    if isinstance(v, float):
        return np.float32(v).tobytes()
    return v


def export(cli, tmp_path, seed, num_pts):
    out = tmp_path / f"scene{seed}_{num_pts}"
    subprocess.run([cli, "export-scene", "--seed", str(seed), "--out", str(out), "--num-pts", str(num_pts)],
                   check=True, capture_output=True, text=True)
    return out


def cli_plan(cli, scene, args, model):
    r = subprocess.run([cli, "plan", str(scene), "--model", str(model), *args], check=True, capture_output=True, text=True)
    return json.loads(r.stdout)


@pytest.mark.parametrize(
    "seed, num_pts, args, python",
    [
        (5, 512, ["--instruction", "put the objects with the same class as the cyan glass bag in a small line, facing south"],
         dict(instruction="put the objects with the same class as the cyan glass bag in a small line, facing south")),
        (3, 512, ["--shape", "circle", "--size", "large", "--select", "color:blue"],
         dict(shape="circle", size="large", select="color:blue")),
        # other point counts: both sides resample with the same seeded stream
        (8, 300, ["--shape", "tower", "--select", "height:less", "--anchor", "color:red", "--seed", "4"],
         dict(shape="tower", select="height:less", anchor=["color:red"], seed=4)),
        (9, 700, ["--instruction", "line up the red objects on the right"], dict(instruction="line up the red objects on the right")),
    ],
)
def test_exported_scene_plans_as_the_command_does(cli, tmp_path, repo, model, seed, num_pts, args, python):
    scene = export(cli, tmp_path, seed, num_pts)
    files = sf.ply.scene_files(scene)
    points, colours = sf.read_scene(scene)
    assert all(len(p) == num_pts for p in points)
    want = cli_plan(cli, scene, args, repo / "models" / "default.sfw")
    plan = model.plan(points, colours, **python)
    got = plan.to_json(files=[str(f) for f in files])
    assert as_f32(got) == as_f32(want), json.dumps(got)[:2000]
    # a real plan, not an empty one: something selected and placed
    assert len(plan.selection) > 0 and plan.poses.rotation.shape == (len(plan.selection), 3, 3)
