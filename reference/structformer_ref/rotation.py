"""6D rotation representation (Zhou et al. 2019) as the original uses it."""

import torch


def rotation_from_6d(x):
    """x [..., 6] = (a, b) -> R [..., 3, 3] with columns e1, e2, e3 (SPEC section 5)."""
    a, b = x[..., 0:3], x[..., 3:6]
    e1 = a / torch.clamp(torch.linalg.vector_norm(a, dim=-1, keepdim=True), min=1e-8)
    e3 = torch.cross(e1, b, dim=-1)
    e3 = e3 / torch.clamp(torch.linalg.vector_norm(e3, dim=-1, keepdim=True), min=1e-8)
    e2 = torch.cross(e3, e1, dim=-1)
    return torch.stack([e1, e2, e3], dim=-1)


def pose12(xyz, rot):
    """(x, y, z) and R -> the 12-number pose: x, y, z, R row-major."""
    return torch.cat([xyz, rot.reshape(rot.shape[:-2] + (9,))], dim=-1)


def geodesic_distance(r1, r2):
    """Rotation angle (rad) between batches of rotation matrices."""
    m = r1 @ r2.transpose(-1, -2)
    cos = (m.diagonal(dim1=-2, dim2=-1).sum(-1) - 1.0) / 2.0
    return torch.arccos(torch.clamp(cos, -1.0, 1.0))
