"""Point cloud transformer object encoder (SPEC section 2), original module names.

Differences from the original, both fixed by the SPEC's determinism conventions:
- farthest point sampling starts at index 0 instead of a random index;
- squared distances are `(dx*dx + dy*dy) + dz*dz`, evaluated in that order, and
  neighbours are sorted stably (ties to the lower index).
The object centre is the mean computed in float64 and rounded to float32, so the
centred points (and with them every FPS/kNN choice) are bit-identical to any
implementation that follows the same rule, whatever its summation order.
"""

import torch
import torch.nn as nn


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


def sample_and_group(npoint, nsample, xyz, points):
    bsz = xyz.shape[0]
    fps_idx = farthest_point_sample(xyz, npoint)
    new_xyz = index_points(xyz, fps_idx)
    new_points = index_points(points, fps_idx)
    dists = squared_distance(new_xyz, xyz)
    idx = torch.argsort(dists, dim=-1, stable=True)[:, :, :nsample]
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

    def forward(self, xyz, f=None):
        """xyz [B, N, 3], f [B, N, 3] or None -> (centre [B, 3], feature [B, 256])."""
        center = object_centre(xyz)
        if self.mean_center:
            xyz = xyz - center.view(-1, 1, 3)
        x = xyz if f is None else torch.cat([xyz, f], dim=2)
        return center, self.pct(x)

    def pct(self, x):
        xyz = x[..., :3]
        bsz = x.shape[0]
        x = self.relu(self.bn1(self.conv1(x.permute(0, 2, 1)))).permute(0, 2, 1)
        (n0, k0), (n1, k1) = self.GROUPS
        new_xyz, grouped = sample_and_group(n0, k0, xyz, x)
        feature_0 = self.gather_local_0(grouped)
        _, grouped = sample_and_group(n1, k1, new_xyz, feature_0.permute(0, 2, 1))
        feature_1 = self.gather_local_1(grouped)
        x = self.pt_last(feature_1)
        x = torch.cat([x, feature_1], dim=1)
        x = self.conv_fuse(x)
        x = torch.max(x, 2)[0].view(bsz, -1)
        x = self.relu(self.bn6(self.linear1(x)))
        x = self.dp1(x)
        return self.linear2(x)
