"""Point cloud transformer object encoder (contract §2), original module names.

Differences from the original, both fixed by the contract's determinism conventions (§2):
- farthest point sampling starts at index 0 instead of a random index;
- squared distances are `(dx*dx + dy*dy) + dz*dz`, evaluated in that order, and
  neighbours are sorted stably (ties to the lower index).
The object centre is the mean computed in float64 and rounded to float32, so the
centred points (and with them every FPS/kNN choice) are bit-identical to any
implementation that follows the same rule, whatever its summation order.
"""

import torch
import torch.nn as nn
import torch.nn.functional as F


def squared_distance(a, b):
    """a [B, S, 3], b [B, N, 3] -> [B, S, N], summed x, y, z in that order."""
    d = a[:, :, None, :] - b[:, None, :, :]
    sq = d * d
    return (sq[..., 0] + sq[..., 1]) + sq[..., 2]


def farthest_point_sample(xyz, npoint):
    """xyz [B, N, 3] -> indices [B, npoint]; starts at 0, ties to the lowest index."""
    bsz, n, _ = xyz.shape
    idx = torch.zeros(bsz, npoint, dtype=torch.long, device=xyz.device)
    running = torch.full((bsz, n), float("inf"), dtype=xyz.dtype, device=xyz.device)
    farthest = torch.zeros(bsz, dtype=torch.long, device=xyz.device)
    batch = torch.arange(bsz, device=xyz.device)
    for i in range(npoint):
        idx[:, i] = farthest
        centre = xyz[batch, farthest, :].view(bsz, 1, 3)
        d = squared_distance(centre, xyz)[:, 0, :]
        running = torch.minimum(running, d)
        # torch.argmax returns the first maximal index.
        farthest = torch.argmax(running, dim=-1)
    return idx


def index_points(points, idx):
    """points [B, N, C], idx [B, ...] -> [B, ..., C]."""
    bsz = points.shape[0]
    batch = torch.arange(bsz, device=points.device).view((bsz,) + (1,) * (idx.dim() - 1))
    return points[batch, idx, :]


def group_indices(npoint, nsample, xyz):
    """FPS centres [B, npoint] and their nearest neighbours [B, npoint, nsample] (stable order)."""
    fps_idx = farthest_point_sample(xyz, npoint)
    new_xyz = index_points(xyz, fps_idx)
    dists = squared_distance(new_xyz, xyz)
    idx = torch.argsort(dists, dim=-1, stable=True)[:, :, :nsample]
    return fps_idx, idx, new_xyz


def sample_and_group(npoint, nsample, xyz, points, indices=None):
    """indices: (fps_idx, knn_idx) computed beforehand by `group_indices` on the same xyz, or None."""
    bsz = xyz.shape[0]
    if indices is None:
        fps_idx, idx, new_xyz = group_indices(npoint, nsample, xyz)
    else:
        fps_idx, idx = indices
        new_xyz = index_points(xyz, fps_idx)
    new_points = index_points(points, fps_idx)
    grouped = index_points(points, idx)
    centre_feat = new_points.view(bsz, npoint, 1, -1)
    grouped_norm = grouped - centre_feat
    feats = torch.cat([grouped_norm, centre_feat.expand(-1, -1, nsample, -1)], dim=-1)
    return new_xyz, feats


class Local_op(nn.Module):
    def __init__(self, in_channels, out_channels):
        super().__init__()
        self.conv1 = nn.Conv1d(in_channels, out_channels, kernel_size=1, bias=False)
        self.bn1 = nn.BatchNorm1d(out_channels)
        self.relu = nn.ReLU()

    def forward(self, x):
        b, n, s, d = x.size()
        x = x.permute(0, 1, 3, 2).reshape(-1, d, s)
        x = self.relu(self.bn1(self.conv1(x)))
        x = torch.max(x, 2)[0]
        return x.reshape(b, n, -1).permute(0, 2, 1)


def inverse_neighbours(knn_idx, n):
    """For each point, the centres whose neighbour list holds it (what the backward of a
    neighbour sum needs). knn_idx [B, S, K] -> (order [B, S*K], counts [B, n]): `order` lists
    the flat (centre, slot) positions sorted by point (stably), `counts[b, p]` how many there are."""
    bsz = knn_idx.shape[0]
    flat = knn_idx.reshape(bsz, -1)
    order = torch.argsort(flat, dim=1, stable=True)
    counts = torch.zeros(bsz, n, dtype=torch.long).scatter_add_(1, flat, torch.ones_like(flat))
    return order, counts


class _NeighbourSum(torch.autograd.Function):
    """usum[c] = sum over the K neighbours of centre c of u[nbr]; both directions are bag sums."""

    @staticmethod
    def forward(ctx, u, bags, inv_idx, inv_offsets):
        ctx.save_for_backward(inv_idx, inv_offsets)
        ctx.n_rows = u.shape[0]
        return F.embedding_bag(bags, u, mode="sum")

    @staticmethod
    def backward(ctx, grad):
        inv_idx, inv_offsets = ctx.saved_tensors
        g = F.embedding_bag(inv_idx, grad.contiguous(), inv_offsets, mode="sum")
        return g, None, None, None


def local_op_fused(op, points, centre_idx, knn_idx, inverse=None):
    """`op(grouped)` of `sample_and_group` without building the grouped tensor (training speed).

    points [B, N, C] per-point features, centre_idx [B, S], knn_idx [B, S, K] (long),
    inverse: `inverse_neighbours(knn_idx, N)` or None (then computed here) -> [B, C_out, S].
    Algebraically equal to the default path, not bit-equal (summation order differs):
    conv1 of [h_n - h_c, h_c] is `Wa h_n + (Wb - Wa) h_c` (W = [Wa, Wb]); BatchNorm is a per-channel
    affine map, so with ReLU it commutes with the max over the K neighbours (the min where the
    scale is negative); the batch statistics over all B*S*K positions come from neighbour counts
    and per-centre neighbour sums. The [B, S, K, 2C] tensor is never built, forward or backward.
    (Where duplicate points tie for a maximum, the gradient may pick another of them than
    `torch.max` does: an equally valid subgradient.)
    """
    bsz, n, c = points.shape
    s, k = knn_idx.shape[1], knn_idx.shape[2]
    w = op.conv1.weight[:, :, 0]
    wa, wb = w[:, :c], w[:, c:]
    u = points.reshape(-1, c) @ wa.t()                                    # [B*N, Co]
    centres = index_points(points, centre_idx)                            # [B, S, C]
    v = centres.reshape(-1, c) @ (wb - wa).t()                            # [B*S, Co]
    base = torch.arange(bsz, device=knn_idx.device)
    bags = (knn_idx + (base * n).view(bsz, 1, 1)).reshape(-1, k)
    bn = op.bn1
    if bn.training:
        m = bsz * s * k
        if inverse is None:
            inverse = inverse_neighbours(knn_idx, n)
        order, counts = inverse
        # flat position -> its centre row; bags of the points in point order
        inv_idx = ((order // k) + (base * s).view(bsz, 1)).reshape(-1)
        count = counts.reshape(-1)
        inv_offsets = torch.cumsum(count, 0) - count
        countf = count.to(u.dtype)[:, None]
        # shift by detached means for a well-conditioned variance (it is shift invariant)
        su, sv = u.detach().mean(0), v.detach().mean(0)
        u0, v0 = u - su, v - sv
        usum = _NeighbourSum.apply(u0, bags, inv_idx, inv_offsets)        # [B*S, Co]
        sum_z = (countf * u0).sum(0) + k * v0.sum(0)
        sum_z2 = (countf * u0 * u0).sum(0) + 2.0 * (v0 * usum).sum(0) + k * (v0 * v0).sum(0)
        mean0 = sum_z / m
        var = (sum_z2 / m - mean0 * mean0).clamp(min=0.0)
        mean = mean0 + (su + sv)
        with torch.no_grad():
            bn.num_batches_tracked.add_(1)
            mom = bn.momentum if bn.momentum is not None else 1.0 / float(bn.num_batches_tracked)
            bn.running_mean.mul_(1 - mom).add_(mom * mean)
            bn.running_var.mul_(1 - mom).add_(mom * var * (m / max(m - 1, 1)))
    else:
        mean, var = bn.running_mean, bn.running_var
    scale = bn.weight / torch.sqrt(var + bn.eps)
    # max over the neighbours where the scale is >= 0, min (= -max of -u) where it is negative
    sign = torch.where(scale.detach() >= 0, 1.0, -1.0).to(u.dtype)
    zsel = sign * F.embedding_bag(bags, u * sign, mode="max") + v         # [B*S, Co]
    out = torch.relu((zsel - mean) * scale + bn.bias)
    return out.reshape(bsz, s, -1).permute(0, 2, 1)


class SA_Layer(nn.Module):
    """Offset attention with the original's shared q/k matrix and column renormalisation."""

    def __init__(self, channels):
        super().__init__()
        self.q_conv = nn.Conv1d(channels, channels // 4, 1, bias=False)
        self.k_conv = nn.Conv1d(channels, channels // 4, 1, bias=False)
        self.q_conv.weight = self.k_conv.weight
        self.v_conv = nn.Conv1d(channels, channels, 1)
        self.trans_conv = nn.Conv1d(channels, channels, 1)
        self.after_norm = nn.BatchNorm1d(channels)
        self.act = nn.ReLU()
        self.softmax = nn.Softmax(dim=-1)

    def forward(self, x):
        x_q = self.q_conv(x).permute(0, 2, 1)
        x_k = self.k_conv(x)
        x_v = self.v_conv(x)
        energy = x_q @ x_k
        attention = self.softmax(energy)
        attention = attention / (1e-9 + attention.sum(dim=1, keepdim=True))
        x_r = x_v @ attention
        x_r = self.act(self.after_norm(self.trans_conv(x - x_r)))
        return x + x_r


class StackedAttention(nn.Module):
    def __init__(self, channels=64):
        super().__init__()
        self.conv1 = nn.Conv1d(channels, channels, kernel_size=1, bias=False)
        self.conv2 = nn.Conv1d(channels, channels, kernel_size=1, bias=False)
        self.bn1 = nn.BatchNorm1d(channels)
        self.bn2 = nn.BatchNorm1d(channels)
        self.sa1 = SA_Layer(channels)
        self.sa2 = SA_Layer(channels)
        self.relu = nn.ReLU()

    def forward(self, x):
        x = self.relu(self.bn1(self.conv1(x)))
        x = self.relu(self.bn2(self.conv2(x)))
        x1 = self.sa1(x)
        x2 = self.sa2(x1)
        return torch.cat((x1, x2), dim=1)


def object_centre(xyz):
    """Mean over points in float64, rounded to float32 (see module docstring)."""
    return xyz.double().mean(dim=1).to(xyz.dtype)


def _squared_distance_lean(a, b):
    """`squared_distance` with the same float operations in the same order (so bit-equal),
    without the [B, S, N, 3] intermediate."""
    dx = a[:, :, None, 0] - b[:, None, :, 0]
    dy = a[:, :, None, 1] - b[:, None, :, 1]
    dz = a[:, :, None, 2] - b[:, None, :, 2]
    return (dx * dx + dy * dy) + dz * dz


def _group_indices_lean(npoint, nsample, xyz):
    """`group_indices` with the same results, faster: the stable sort of the distances becomes a
    top-k of unique int64 keys (the bits of the non-negative float32 distance, then the index),
    which orders exactly as the stable sort does."""
    bsz, n, _ = xyz.shape
    fps_idx = farthest_point_sample(xyz, npoint)
    new_xyz = index_points(xyz, fps_idx)
    d = _squared_distance_lean(new_xyz, xyz)
    shift = max(1, (n - 1).bit_length())
    key = (d.view(torch.int32).to(torch.int64) << shift) | torch.arange(n, device=xyz.device)
    idx = torch.topk(key, nsample, dim=-1, largest=False, sorted=True).indices
    return fps_idx, idx, new_xyz


@torch.no_grad()
def precompute_groups(xyz, chunk=256, inverse=False):
    """Grouping indices of both stages for objects xyz [B, N, 3] (world frame, uncentred).

    They depend on the centred coordinates only, never on a parameter, so training computes them
    once per object. Returns (fps0 [B, 128], knn0 [B, 128, 32], fps1 [B, 32], knn1 [B, 32, 16]),
    int64; `PointTransformerEncoderSmall.forward(..., groups=...)` then gives exactly the
    results of the default path. inverse=True appends `inverse_neighbours` of both stages
    (order0 [B, 4096], counts0 [B, N], order1 [B, 512], counts1 [B, 128]) for the fused path.
    """
    (n0, k0), (n1, k1) = PointTransformerEncoderSmall.GROUPS
    outs = [[] for _ in range(8 if inverse else 4)]
    for i in range(0, xyz.shape[0], chunk):
        x = xyz[i:i + chunk]
        p = x - object_centre(x).view(-1, 1, 3)
        f0, g0, new_xyz = _group_indices_lean(n0, k0, p)
        f1, g1, _ = _group_indices_lean(n1, k1, new_xyz)
        res = (f0, g0, f1, g1)
        if inverse:
            res = res + inverse_neighbours(g0, x.shape[1]) + inverse_neighbours(g1, n0)
        for o, t in zip(outs, res):
            o.append(t)
    if not outs[0]:
        n = xyz.shape[1]
        empty = ((0, n0), (0, n0, k0), (0, n1), (0, n1, k1), (0, n0 * k0), (0, n), (0, n1 * k1), (0, n0))
        return tuple(torch.zeros(sh, dtype=torch.long) for sh in empty[:len(outs)])
    return tuple(torch.cat(o) for o in outs)


class PointTransformerEncoderSmall(nn.Module):
    # Sample sizes of the two grouping stages: (centres, neighbours).
    GROUPS = ((128, 32), (32, 16))

    def __init__(self, output_dim=256, input_dim=6, mean_center=True):
        super().__init__()
        self.mean_center = mean_center
        self.conv1 = nn.Conv1d(input_dim, 64, kernel_size=1, bias=False)
        self.bn1 = nn.BatchNorm1d(64)
        self.gather_local_0 = Local_op(in_channels=128, out_channels=64)
        self.gather_local_1 = Local_op(in_channels=128, out_channels=64)
        self.pt_last = StackedAttention(channels=64)
        self.relu = nn.ReLU()
        self.conv_fuse = nn.Sequential(
            nn.Conv1d(192, 256, kernel_size=1, bias=False),
            nn.BatchNorm1d(256),
            nn.LeakyReLU(negative_slope=0.2),
        )
        self.linear1 = nn.Linear(256, 256, bias=False)
        self.bn6 = nn.BatchNorm1d(256)
        self.dp1 = nn.Dropout(p=0.5)
        self.linear2 = nn.Linear(256, output_dim)

    # Set True (training) to run the grouping stages with `local_op_fused`; needs `groups`, which
    # may then carry 4 more tensors, `inverse_neighbours` of both stages (see precompute_groups).
    fused = False

    def forward(self, xyz, f=None, groups=None):
        """xyz [B, N, 3], f [B, N, 3] or None -> (centre [B, 3], feature [B, 256]).

        groups: None (compute FPS and kNN here) or the 4 index tensors `precompute_groups(xyz)`
        returns for these objects (long or any integer dtype), which skips that work and gives
        bit-identical results.
        """
        center = object_centre(xyz)
        if self.mean_center:
            xyz = xyz - center.view(-1, 1, 3)
        x = xyz if f is None else torch.cat([xyz, f], dim=2)
        return center, self.pct(x, groups)

    def pct(self, x, groups=None):
        xyz = x[..., :3]
        bsz = x.shape[0]
        x = self.relu(self.bn1(self.conv1(x.permute(0, 2, 1)))).permute(0, 2, 1)
        (n0, k0), (n1, k1) = self.GROUPS
        g0 = g1 = None
        if groups is not None:
            f0, k0i, f1, k1i = (g.long() for g in groups[:4])
            g0, g1 = (f0, k0i), (f1, k1i)
        if self.fused and groups is not None:
            inv = [None, None]
            if len(groups) == 8:
                inv = [tuple(t.long() for t in groups[4:6]), tuple(t.long() for t in groups[6:8])]
            feature_0 = local_op_fused(self.gather_local_0, x, f0, k0i, inv[0])
            feature_1 = local_op_fused(self.gather_local_1, feature_0.permute(0, 2, 1), f1, k1i, inv[1])
        else:
            new_xyz, grouped = sample_and_group(n0, k0, xyz, x, g0)
            feature_0 = self.gather_local_0(grouped)
            _, grouped = sample_and_group(n1, k1, new_xyz, feature_0.permute(0, 2, 1), g1)
            feature_1 = self.gather_local_1(grouped)
        x = self.pt_last(feature_1)
        x = torch.cat([x, feature_1], dim=1)
        x = self.conv_fuse(x)
        x = torch.max(x, 2)[0].view(bsz, -1)
        x = self.relu(self.bn6(self.linear1(x)))
        x = self.dp1(x)
        return self.linear2(x)
