"""The runtime's int8 arithmetic (docs/contract.md, "Int8 arithmetic"), emulated exactly.

An int8 matrix of a `.sfw` file holds `q[o][i]` (int8, |q| <= 127) and one f32 scale `sw[o]`
per output row. The runtime multiplies it with int8 activations:

1. each input row is cut into blocks of QB = 64 columns (the last one shorter); per block,
   `m = max|x|`, `inv = 127 / m` (f32), `qx = rint(x * inv)` (f32 multiply, round half to
   even, clamped to [-127, 127]) and `sx = m / 127` (f32); an all-zero block has `qx = 0`,
   `sx = 0`;
2. per block, the exact integer sum `acc_b = sum qx * q` (|acc_b| < 2^24);
3. the f32 epilogue, in this order: `t = acc_0 * sx_0`, then `t = t + acc_b * sx_b` for
   b = 1, 2, ... (each `acc_b` converted to f32 exactly, each product and sum rounded to f32),
   then `y = t * sw[o]`, then `y = y + bias[o]` where the layer has a bias.

`linear` below computes exactly that, so its result equals the runtime's kernel bit for bit
on any SIMD path. `Emulation` runs a whole reference network with every int8 matrix of a file
computed this way (and f16 matrices as their exact f32 values): the golden int8 cases in
`tests/golden/int8_cases/` come from it (`python -m structformer_ref.int8_golden`).
"""

import contextlib

import numpy as np
import torch
import torch.nn.functional as F

QB = 64
# below this max|x| (2^-120) a block quantises to zeros with scale 0, so 127 / max|x| is finite
TINY_BLOCK = float(np.float32(2.0 ** -120))


def quantise(x):
    """x float32 [..., k] -> (qx int64 [..., nb, QB] zero-padded, sx float32 [..., nb])."""
    x = x.to(torch.float32)
    k = x.shape[-1]
    nb = max(1, -(-k // QB))
    pad = nb * QB - k
    if pad:
        x = torch.cat([x, x.new_zeros(x.shape[:-1] + (pad,))], dim=-1)
    xb = x.reshape(x.shape[:-1] + (nb, QB))
    m = xb.abs().amax(dim=-1)
    live = m >= TINY_BLOCK
    inv = torch.where(live, torch.tensor(127.0, dtype=torch.float32) / torch.where(live, m, 1.0), 0.0)
    q = torch.round(xb * inv[..., None]).clamp(-127.0, 127.0).to(torch.int64)
    return q, torch.where(live, m / torch.tensor(127.0, dtype=torch.float32), 0.0)


def linear(x, q, sw, bias=None):
    """x float32 [..., k], q int [out, k], sw float32 [out], bias float32 [out] or None ->
    y float32 [..., out], the runtime's int8 kernel exactly."""
    lead, k = x.shape[:-1], x.shape[-1]
    out = q.shape[0]
    qx, sx = quantise(x.reshape(-1, k))                       # [R, nb, QB], [R, nb]
    nb = qx.shape[1]
    qw = q.to(torch.int64)
    if nb * QB != k:
        qw = torch.cat([qw, qw.new_zeros(out, nb * QB - k)], dim=1)
    qw = qw.reshape(out, nb, QB)
    acc = torch.einsum("rbi,obi->rob", qx, qw)                # exact int64 sums [R, out, nb]
    assert int(acc.abs().max()) < 2 ** 24 if acc.numel() else True
    accf = acc.to(torch.float32)
    t = accf[:, :, 0] * sx[:, None, 0]
    for b in range(1, nb):
        t = t + accf[:, :, b] * sx[:, None, b]
    y = t * sw.to(torch.float32)[None, :]
    if bias is not None:
        y = y + bias.to(torch.float32)[None, :]
    return y.reshape(lead + (out,))


class _Registry:
    """The int8 matrices of a model, found again from the weight tensor a layer passes to
    `F.linear` / `F.conv1d` (also a row slice of one, as multi-head attention splits its packed
    projection)."""

    def __init__(self):
        self.entries = []  # (start pointer, end pointer, row bytes, q [rows, cols], sw [rows])

    def add(self, param, q, sw):
        rows, cols = q.shape
        assert param.numel() == rows * cols and param.is_contiguous(), "int8 matrix shape"
        p = param.data_ptr()
        self.entries.append((p, p + rows * cols * 4, cols * 4, q, sw))

    def find(self, w):
        if w is None or w.dtype != torch.float32:
            return None
        p = w.data_ptr()
        for start, end, row_bytes, q, sw in self.entries:
            if start <= p < end:
                cols = row_bytes // 4
                r0, rem = divmod(p - start, row_bytes)
                rows = w.numel() // cols
                assert rem == 0 and w.numel() == rows * cols, "int8 matrix: a view that is not a row block"
                return q[r0:r0 + rows], sw[r0:r0 + rows]
        return None


class Emulation(contextlib.AbstractContextManager):
    """Within `with Emulation(model, int8_matrices):`, the reference model computes every
    registered matrix with the runtime's int8 arithmetic, and its point cloud encoder's gather
    convs the way the runtime decomposes them (below).

    int8_matrices: {parameter: (q int8 ndarray [rows, cols], sw f32 ndarray [rows])}.
    """

    def __init__(self, model, int8_matrices):
        self.model = model
        self.reg = _Registry()
        self.by_param = {}
        for param, (q, sw) in int8_matrices.items():
            qt = torch.as_tensor(np.asarray(q, dtype=np.int64))
            st = torch.as_tensor(np.asarray(sw, dtype=np.float32))
            self.reg.add(param, qt, st)
            self.by_param[param.data_ptr()] = (qt, st)

    def __enter__(self):
        self._linear, self._conv1d = F.linear, F.conv1d
        reg = self.reg
        orig_linear, orig_conv1d = self._linear, self._conv1d

        def linear_(input, weight, bias=None):
            hit = reg.find(weight)
            if hit is None:
                return orig_linear(input, weight, bias)
            return linear(input, hit[0], hit[1], bias)

        def conv1d_(input, weight, bias=None, stride=1, padding=0, dilation=1, groups=1):
            hit = reg.find(weight) if weight.dim() == 3 and weight.shape[2] == 1 else None
            if hit is None:
                return orig_conv1d(input, weight, bias, stride, padding, dilation, groups)
            y = linear(input.transpose(1, 2), hit[0], hit[1], bias)
            return y.transpose(1, 2)

        F.linear, F.conv1d = linear_, conv1d_
        enc = self.model.object_encoder
        self._local_ops = []
        for op in (enc.gather_local_0, enc.gather_local_1):
            hit = self.by_param.get(op.conv1.weight.data_ptr())
            if hit is not None:
                self._local_ops.append(op)
                op._int8 = hit
        if self._local_ops:
            self._pct = type(enc).pct
            enc.pct = lambda x, groups=None, _enc=enc: _pct_int8(_enc, x, groups)
        return self

    def __exit__(self, *exc):
        F.linear, F.conv1d = self._linear, self._conv1d
        if self._local_ops:
            del self.model.object_encoder.pct
            for op in self._local_ops:
                del op._int8
        return False


def _gather_int8(op, points, centre_idx, knn_idx):
    """One grouping stage as the runtime computes it (layers/pct.rs): the conv of
    `[h_n - h_c, h_c]` is `W1 h_n + (W2 - W1) h_c + b`, so `P = W1 h` per point,
    `Q_c = (W2 h_c + b) - P_c` per centre, and `relu(max_n P_n + Q_c)`: each product in int8
    with its own activation quantisation. points [B, N, C], centre_idx [B, S],
    knn_idx [B, S, K] -> [B, C_out, S]."""
    q, sw = op._int8
    c = points.shape[-1]
    bn = op.bn1
    # the folded bias of a BatchNorm made identity by from_sfw (mean 0, gamma 1, 1/sqrt(var+eps) = 1)
    assert torch.all(bn.running_mean == 0) and torch.all(bn.weight == 1)
    b = bn.bias.detach().to(torch.float32)
    p = linear(points, q[:, :c], sw)                                       # [B, N, Co]
    bidx = torch.arange(points.shape[0])[:, None]
    hc = points[bidx, centre_idx]                                          # [B, S, C]
    qc = linear(hc, q[:, c:], sw, b) - p[bidx, centre_idx]                 # [B, S, Co]
    pn = p[bidx[:, :, None], knn_idx]                                      # [B, S, K, Co]
    out = torch.relu(pn.amax(dim=2) + qc)
    return out.permute(0, 2, 1)


def _pct_int8(enc, x, groups=None):
    """`PointTransformerEncoderSmall.pct` with the gather convs of `_gather_int8`."""
    from .pct import group_indices
    xyz = x[..., :3]
    bsz = x.shape[0]
    x = enc.relu(enc.bn1(enc.conv1(x.permute(0, 2, 1)))).permute(0, 2, 1)
    (n0, k0), (n1, k1) = enc.GROUPS
    if groups is None:
        f0, k0i, new_xyz = group_indices(n0, k0, xyz)
        f1, k1i, _ = group_indices(n1, k1, new_xyz)
    else:
        f0, k0i, f1, k1i = (g.long() for g in groups[:4])
    feature_0 = _gather_int8(enc.gather_local_0, x, f0, k0i)
    feature_1 = _gather_int8(enc.gather_local_1, feature_0.permute(0, 2, 1), f1, k1i)
    x = enc.pt_last(feature_1)
    x = torch.cat([x, feature_1], dim=1)
    x = enc.conv_fuse(x)
    x = torch.max(x, 2)[0].view(bsz, -1)
    x = enc.relu(enc.bn6(enc.linear1(x)))
    return enc.linear2(x)
