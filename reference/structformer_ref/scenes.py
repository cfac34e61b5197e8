"""Synthetic table-top objects as a depth camera sees them, for golden cases and smoke training.

Points lie on the camera-facing surfaces of boxes, cylinders and spheres standing on the
table (z = 0), with depth-proportional sensor noise, resampled to a fixed count the way the
original `get_pts` does (with replacement when the view has too few points, which makes
duplicate points).
"""

import numpy as np

CAMERA = np.array([-0.2, 0.0, 0.9])  # behind and above the robot base, looking at the table
COLORS = {"blue": (0.1, 0.2, 0.9), "cyan": (0.1, 0.85, 0.9), "green": (0.15, 0.8, 0.2),
          "magenta": (0.85, 0.15, 0.8), "red": (0.9, 0.1, 0.1), "yellow": (0.95, 0.9, 0.1)}


def _surface_samples(rng, kind, size, n):
    """Points and outward normals on a primitive centred at the origin, bottom at z = 0."""
    sx, sy, sz = size
    if kind == "box":
        faces = rng.integers(0, 5, n)  # 4 sides + top; the bottom rests on the table
        u, v = rng.uniform(-0.5, 0.5, n), rng.uniform(-0.5, 0.5, n)
        p = np.zeros((n, 3))
        nrm = np.zeros((n, 3))
        for f, (ax, sgn) in enumerate([(0, 1), (0, -1), (1, 1), (1, -1), (2, 1)]):
            m = faces == f
            if ax == 0:
                q = np.stack([np.full(m.sum(), sgn * sx / 2), u[m] * sy, (v[m] + 0.5) * sz], 1)
            elif ax == 1:
                q = np.stack([u[m] * sx, np.full(m.sum(), sgn * sy / 2), (v[m] + 0.5) * sz], 1)
            else:
                q = np.stack([u[m] * sx, v[m] * sy, np.full(m.sum(), sz)], 1)
            p[m] = q
            nrm[m, ax] = sgn
        return p, nrm
    if kind == "cylinder":
        top = rng.uniform(size=n) < 0.25
        th = rng.uniform(0, 2 * np.pi, n)
        r = np.where(top, np.sqrt(rng.uniform(size=n)), 1.0)
        p = np.stack([r * np.cos(th) * sx / 2, r * np.sin(th) * sy / 2,
                      np.where(top, sz, rng.uniform(0, sz, n))], 1)
        nrm = np.where(top[:, None], [0.0, 0.0, 1.0], np.stack([np.cos(th), np.sin(th), np.zeros(n)], 1))
        return p, nrm
    if kind == "sphere":
        d = rng.normal(size=(n, 3))
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        d[:, 2] = np.abs(d[:, 2])  # a dome: bowls and lamps seen from above
        return d * np.array([sx, sy, sz]) * np.array([0.5, 0.5, 1.0]), d
    raise ValueError(kind)


def object_cloud(rng, kind, size, position, yaw, color, num_pts=1024, visible_points=None, noise=0.002):
    """One object's partial-view cloud: (xyz [num_pts, 3], rgb [num_pts, 3]) float32.

    visible_points: how many distinct surface points the sensor sees (fewer than num_pts
    gives duplicates after resampling)."""
    want = visible_points or num_pts * 3
    pts, nrm = _surface_samples(rng, kind, size, want * 3)
    c, s = np.cos(yaw), np.sin(yaw)
    rot = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    pts = pts @ rot.T + np.asarray(position, dtype=float)
    nrm = nrm @ rot.T
    facing = np.einsum("ij,ij->i", nrm, CAMERA - pts) > 0
    pts = pts[facing][:want]
    depth = np.linalg.norm(pts - CAMERA, axis=1, keepdims=True)
    pts = pts + rng.normal(size=pts.shape) * noise * depth
    pick = rng.choice(len(pts), num_pts, replace=len(pts) < num_pts)
    pts = pts[pick]
    base = np.asarray(COLORS.get(color, color), dtype=float)
    rgb = np.clip(base + rng.normal(scale=0.03, size=(num_pts, 3)), 0.0, 1.0)
    return pts.astype(np.float32), rgb.astype(np.float32)


def random_object(rng, num_pts=1024, size_range=(0.04, 0.15), region=((0.3, 0.75), (-0.4, 0.4)),
                  visible_points=None, color=None):
    kind = rng.choice(["box", "cylinder", "sphere"])
    w = rng.uniform(*size_range)
    size = (w, w * rng.uniform(0.6, 1.4), w * rng.uniform(0.5, 2.0))
    pos = (rng.uniform(*region[0]), rng.uniform(*region[1]), 0.0)
    color = color or rng.choice(list(COLORS))
    return object_cloud(rng, kind, size, pos, rng.uniform(-np.pi, np.pi), color, num_pts, visible_points)


def random_scene(rng, n, num_pts=1024, **kw):
    objs = [random_object(rng, num_pts, **kw) for _ in range(n)]
    return [o[0] for o in objs], [o[1] for o in objs]
