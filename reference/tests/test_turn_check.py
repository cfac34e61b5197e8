import math

import torch

from structformer_ref.turn_check import rule_errors


def _pose(x, y, yaw):
    c, s = math.cos(yaw), math.sin(yaw)
    return torch.tensor([x, y, 0.0, c, -s, 0.0, s, c, 0.0, 0.0, 0.0, 1.0])


def _scene(struct_yaw, obj):
    """One scene: structure frame at (0.5, 0.1) turned struct_yaw; obj: [(x, y, yaw)] in it."""
    return _pose(0.5, 0.1, struct_yaw)[None], torch.stack([_pose(*o) for o in obj])[None]


def _circle(turns):
    return [(0.1 * math.cos(a), 0.1 * math.sin(a), a + math.pi / 2 + t) for a, t in zip((0.0, 2.1, 4.2), turns)]


def test_circle_rule_sees_only_what_the_simulator_would():
    sg, og = _scene(0.3, _circle((0, 0, 0)))
    valid = torch.ones(1, 3, dtype=torch.bool)
    sym = torch.tensor([[1, 2, 0]])
    # the whole circle turned (frame and all): still tangent
    sp, op = _scene(1.1, _circle((0, 0, 0)))
    assert all(abs(e) < 1e-6 for _, _, e in rule_errors("circle", sp, op, sg, og, valid, sym))
    # objects turned 30 and 180 degrees: the asymmetric one is off by both, the two-fold one
    # only by 30, the round one not judged
    for t, want in ((math.radians(30), (30, 30)), (math.pi, (180, 0))):
        sp, op = _scene(0.3, _circle((t, t, t)))
        got = [(s, round(abs(math.degrees(e)))) for _, s, e in rule_errors("circle", sp, op, sg, og, valid, sym)]
        assert got == [(1, want[0]), (2, want[1])], got


def test_line_rule_forgives_a_half_turn_and_follows_the_predicted_line():
    line = [(-0.1, 0.0, -math.pi / 2), (0.0, 0.0, -math.pi / 2), (0.1, 0.0, -math.pi / 2)]
    sg, og = _scene(0.0, line)
    valid = torch.ones(1, 3, dtype=torch.bool)
    sym = torch.tensor([[1, 1, 2]])
    flipped = [(x, y, yaw + math.pi * (i == 0)) for i, (x, y, yaw) in enumerate(line)]
    sp, op = _scene(0.0, flipped)
    assert all(abs(e) < 1e-6 for _, _, e in rule_errors("line", sp, op, sg, og, valid, sym))
    # the objects keep their turn but lie along a line 25 degrees off: each is 25 degrees off it
    a = math.radians(25)
    skew = [(x * math.cos(a), x * math.sin(a), yaw) for x, _, yaw in line]
    sp, op = _scene(0.0, skew)
    assert all(abs(abs(math.degrees(e)) - 25) < 1e-4 for _, _, e in rule_errors("line", sp, op, sg, og, valid, sym))
