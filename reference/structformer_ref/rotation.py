"""6D rotation representation (Zhou et al. 2019) as the original uses it, and rotation errors."""

import math

import torch


def rotation_from_6d(x):
    """x [..., 6] = (a, b) -> R [..., 3, 3] with columns e1, e2, e3 (contract §5)."""
    a, b = x[..., 0:3], x[..., 3:6]
    e1 = a / torch.clamp(torch.linalg.vector_norm(a, dim=-1, keepdim=True), min=1e-8)
    e3 = torch.cross(e1, b, dim=-1)
    e3 = e3 / torch.clamp(torch.linalg.vector_norm(e3, dim=-1, keepdim=True), min=1e-8)
    e2 = torch.cross(e3, e1, dim=-1)
    return torch.stack([e1, e2, e3], dim=-1)


def pose12(xyz, rot):
    """(x, y, z) and R -> the 12-number pose: x, y, z, R row-major."""
    return torch.cat([xyz, rot.reshape(rot.shape[:-2] + (9,))], dim=-1)


def rotation_of12(p):
    """The rotation R [..., 3, 3] of 12-number poses p [..., 12] (inverse of pose12's R)."""
    return p[..., 3:].reshape(p.shape[:-1] + (3, 3))


def geodesic_distance(r1, r2):
    """Rotation angle (rad) between batches of rotation matrices."""
    m = r1 @ r2.transpose(-1, -2)
    cos = (m.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0
    return torch.arccos(torch.clamp(cos, -1.0, 1.0))


def _rz(theta):
    c, s = torch.cos(theta), torch.sin(theta)
    z, o = torch.zeros_like(c), torch.ones_like(c)
    return torch.stack([torch.stack([c, -s, z], -1), torch.stack([s, c, z], -1), torch.stack([z, z, o], -1)], -2)


def min_over_turns(err, r_gt, symmetry, base):
    """`base` [...] (an error against the labels r_gt [..., 3, 3]) with every n-fold entry
    (symmetry n > 1) replaced by the smallest of err(r_gt Rz(2 pi m / n)) over its n turns
    (m = 0 is base itself): the error against the nearest equivalent label."""
    out = base
    for n in sorted({int(v) for v in symmetry.flatten().tolist() if int(v) > 1}):
        best = base
        for m in range(1, n):
            best = torch.minimum(best, err(r_gt @ _rz(torch.full(base.shape, 2 * math.pi * m / n, dtype=r_gt.dtype))))
        out = torch.where(symmetry == n, best, out)
    return out


def symmetric_rotation_error(r_pred, r_gt, symmetry):
    """Angle (rad) between the motions r_pred and r_gt [..., 3, 3] modulo an object's symmetry
    about its own z axis. The object ends at R R_i; its equivalent goals are r_gt R_i Rz(theta),
    and with R_i a pure yaw (objects stand upright when observed) R_i Rz = Rz R_i, so the error is
    min over the group of angle(r_pred, r_gt Rz(theta)). symmetry [...]: 0 round (only the tilt
    counts: the angle between the turned z axes), 1 or negative (unknown) none, n n-fold."""
    out = min_over_turns(lambda g: geodesic_distance(r_pred, g), r_gt, symmetry, geodesic_distance(r_pred, r_gt))
    round_ = symmetry == 0
    if bool(round_.any()):
        zp, zg = r_pred[..., :, 2], r_gt[..., :, 2]
        out = torch.where(round_, torch.arccos(torch.clamp((zp * zg).sum(-1), -1.0, 1.0)), out)
    return out
