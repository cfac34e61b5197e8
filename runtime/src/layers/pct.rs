//! Contract §2: point cloud transformer object encoder, BatchNorms folded at conversion.
//!
//! Memory plan per object (N points, S1/K1, S2/K2 grouping sizes):
//! the grouped features `[S1][K1][128]` are never materialised. The gather conv of
//! `[h_n - h_c, h_c]` is `W1 h_n + (W2 - W1) h_c + b`, so `P = W1 h` is computed once per
//! point and per centre only `Q_c = (W2 h_c + b) - P_c`; and because ReLU (and LeakyReLU) is
//! monotone, `max_n relu(P_n + Q_c) = relu(max_n P_n + Q_c)` exactly.

use crate::arena::{mul, row, row_mut, Arena, Floats};
use crate::error::LoadError;
use crate::error::RunError;
use crate::kernels::CopyChecked;
use crate::kernels::{self, dot, leaky, linear_ex_w, linear_w, relu, Layout};
use crate::limits::{within, MAX_ABS_COLOUR, MAX_ABS_COORD};
use crate::weights::{dec, name, Lin, Loader, TensorSource, Wt};

/// One offset-attention layer of `pt_last` (after_norm folded into `trans`).
#[derive(Clone, Copy, Debug)]
pub struct SaW<'a> {
    /// Shared q/k projection `[16][64]`, no bias.
    pub qk: Lin<'a>,
    pub v: Lin<'a>,
    pub trans: Lin<'a>,
}

/// Point cloud transformer object encoder, BatchNorms folded.
#[derive(Clone, Copy, Debug)]
pub struct PctW<'a> {
    pub conv1: Lin<'a>,
    pub gl0: Lin<'a>,
    pub gl1: Lin<'a>,
    pub pt_conv1: Lin<'a>,
    pub pt_conv2: Lin<'a>,
    pub sa: [SaW<'a>; 2],
    pub fuse: Lin<'a>,
    pub linear1: Lin<'a>,
    pub linear2: Lin<'a>,
}

impl<'a> SaW<'a> {
    /// One of the PCT's two offset-attention layers (`k` = 1 or 2).
    pub(crate) fn load<S: TensorSource<'a>>(
        l: &mut Loader<'_, 'a, S>,
        oe: &str,
        k: usize,
    ) -> Result<Self, LoadError> {
        Ok(SaW {
            qk: l.lin(
                &name(&[oe, ".pt_last.sa", &dec(k), ".qk_conv"])?,
                16,
                64,
                false,
            )?,
            v: l.lin(
                &name(&[oe, ".pt_last.sa", &dec(k), ".v_conv"])?,
                64,
                64,
                true,
            )?,
            trans: l.lin(
                &name(&[oe, ".pt_last.sa", &dec(k), ".trans_conv"])?,
                64,
                64,
                true,
            )?,
        })
    }
}

impl<'a> PctW<'a> {
    /// The encoder for `c` input channels (3, or 6 with colours).
    pub(crate) fn load<S: TensorSource<'a>>(
        l: &mut Loader<'_, 'a, S>,
        c: usize,
    ) -> Result<Self, LoadError> {
        let oe = "object_encoder";
        let conv1 = l.lin(&name(&[oe, ".conv1"])?, 64, c, true)?;
        let gl0 = l.lin(&name(&[oe, ".gather_local_0.conv1"])?, 64, 128, true)?;
        let gl1 = l.lin(&name(&[oe, ".gather_local_1.conv1"])?, 64, 128, true)?;
        let pt_conv1 = l.lin(&name(&[oe, ".pt_last.conv1"])?, 64, 64, true)?;
        let pt_conv2 = l.lin(&name(&[oe, ".pt_last.conv2"])?, 64, 64, true)?;
        let sa1 = SaW::load(l, oe, 1)?;
        let sa2 = SaW::load(l, oe, 2)?;
        let fuse = l.lin(&name(&[oe, ".conv_fuse"])?, 256, 192, true)?;
        let linear1 = l.lin(&name(&[oe, ".linear1"])?, 256, 256, true)?;
        let linear2 = l.lin(&name(&[oe, ".linear2"])?, 256, 256, true)?;
        Ok(PctW {
            conv1,
            gl0,
            gl1,
            pt_conv1,
            pt_conv2,
            sa: [sa1, sa2],
            fuse,
            linear1,
            linear2,
        })
    }
}

/// Largest supported FPS sample count (stage 1).
pub const MAX_CENTRES: usize = 1024;
/// Largest supported kNN neighbourhood.
pub const MAX_NEIGHBOURS: usize = 128;
/// Largest supported `num_pts` (`limits::MAX_NUM_PTS`).
pub const MAX_POINTS: usize = crate::limits::MAX_NUM_PTS as usize;
/// Points processed per block when computing per-point features.
const BLOCK: usize = 32;
/// Initial running-minimum distance of FPS (as the reference: +inf).
const FPS_INIT: f32 = f32::INFINITY;

/// Sizes of one object encoder.
#[derive(Clone, Copy, Debug)]
pub struct PctDims {
    pub n: usize,
    pub c: usize,
    pub s1: usize,
    pub k1: usize,
    pub s2: usize,
    pub k2: usize,
}

impl PctDims {
    /// The dimensions a network configuration gives.
    pub fn of(c: &crate::format::NetworkConfig) -> Self {
        PctDims {
            n: c.num_pts as usize,
            c: c.in_channels(),
            s1: c.pct_samples[0] as usize,
            k1: c.pct_neighbours[0] as usize,
            s2: c.pct_samples[1] as usize,
            k2: c.pct_neighbours[1] as usize,
        }
    }
}

/// Output of the object encoder.
#[derive(Clone, Copy, Debug)]
pub struct Encoded {
    pub center: [f32; 3],
    pub feature: [f32; 256],
}

/// f32 elements of arena scratch [`encode`] needs.
pub fn scratch_floats(d: &PctDims) -> Result<usize, RunError> {
    let blk = BLOCK.min(d.n);
    let outer = Floats(0)
        .plus(mul(d.n, 3)?)?
        .plus(mul(d.s1, 3)?)?
        .plus(mul(d.s1, 64)?)?
        .plus(mul(d.s2, 64)?)?
        .plus(d.s1)?; // stage-1 centre indices
    let g1 = Floats(0)
        .plus(d.n)?
        .plus(mul(d.n, 64)?)?
        .plus(mul(blk, 64)?)?
        .plus(mul(blk, d.c)?)?
        .plus(QBLOCK * 64)?
        .plus(QBLOCK * 64)?
        .plus(mul(d.c, 64)?)?
        .plus(4096)?
        .plus(order_floats(d.n)?)?;
    let g2 = Floats(0)
        .plus(d.s1)?
        .plus(QBLOCK * 64)?
        .plus(mul(d.s1, 64)?)?
        .plus(QBLOCK * 64)?
        .plus(4096)?
        .plus(d.s2)?; // stage-2 centre indices
    let m = d.s2;
    let sa = Floats(0)
        .plus(mul(m, 16)?)?
        .plus(mul(m, m)?)?
        .plus(mul(m, 64)?)?
        .plus(mul(m, 64)?)?
        .plus(m)?
        .plus(4096)?;
    let fuse = Floats(0)
        .plus(mul(m, 192)?)?
        .plus(mul(m, 256)?)?
        .plus(256)?
        .plus(256)?;
    let pt = Floats(0).plus(mul(m, 256)?)?;
    let pt = pt.plus(sa.max(fuse).max(Floats(4096)).0)?;
    outer.plus(g1.max(g2).max(pt).0).map(|f| f.0)
}

/// Checks one object's inputs (count, finiteness, colours).
pub fn validate(
    object: usize,
    xyz: &[[f32; 3]],
    rgb: Option<&[[f32; 3]]>,
    d: &PctDims,
    use_rgb: bool,
) -> Result<(), RunError> {
    let object = u16::try_from(object).unwrap_or(u16::MAX);
    if xyz.is_empty() {
        return Err(RunError::EmptyObject { object });
    }
    if xyz.len() != d.n {
        return Err(RunError::PointCount {
            object,
            given: u32::try_from(xyz.len()).unwrap_or(u32::MAX),
            expected: u32::try_from(d.n).unwrap_or(u32::MAX),
        });
    }
    for (i, p) in xyz.iter().enumerate() {
        check_point(object, i, p, MAX_ABS_COORD)?;
    }
    if use_rgb {
        let rgb = rgb.ok_or(RunError::MissingRgb { object })?;
        if rgb.len() != xyz.len() {
            return Err(RunError::MissingRgb { object });
        }
        for (i, p) in rgb.iter().enumerate() {
            check_point(object, i, p, MAX_ABS_COLOUR)?;
        }
    }
    Ok(())
}

/// Non-finite values and finite ones beyond `max` are different errors.
fn check_point(object: u16, i: usize, p: &[f32; 3], max: f32) -> Result<(), RunError> {
    if within(p, max) {
        return Ok(());
    }
    let point = u32::try_from(i).unwrap_or(u32::MAX);
    if p.iter().all(|v| v.is_finite()) {
        Err(RunError::PointOutOfRange { object, point })
    } else {
        Err(RunError::NonFinitePoint { object, point })
    }
}

/// Object centre as agreed with the reference: f32 coordinates summed as f64 in point order,
/// divided by N in f64, cast to f32. The one f64 computation of inference (f32 sums round
/// differently); kept out of line so the Cortex-M symbol checks (`.ci/f64-calls.sh`) can
/// name it as the only caller of the soft-double helpers there.
#[inline(never)]
pub fn center(xyz: &[[f32; 3]]) -> [f32; 3] {
    let mut s = [0.0f64; 3];
    for p in xyz {
        s[0] += p[0] as f64;
        s[1] += p[1] as f64;
        s[2] += p[2] as f64;
    }
    let n = xyz.len().max(1) as f64;
    [(s[0] / n) as f32, (s[1] / n) as f32, (s[2] / n) as f32]
}

/// Squared distance `(dx*dx + dy*dy) + dz*dz` in f32, no FMA.
#[inline(always)]
pub fn dist2(a: &[f32; 3], b: &[f32; 3]) -> f32 {
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    let dz = a[2] - b[2];
    (dx * dx + dy * dy) + dz * dz
}

/// Points stored as separate x, y, z arrays (so distance loops vectorise).
#[derive(Clone, Copy, Debug)]
pub struct Soa<'a> {
    pub x: &'a [f32],
    pub y: &'a [f32],
    pub z: &'a [f32],
}

impl<'a> Soa<'a> {
    /// Splits a `[3 * n]` buffer into x, y, z thirds.
    pub fn from_flat(buf: &'a [f32], n: usize) -> Result<Self, RunError> {
        let x = buf.get(..n).ok_or(RunError::BadLayout)?;
        let y = buf.get(n..2 * n).ok_or(RunError::BadLayout)?;
        let z = buf.get(2 * n..3 * n).ok_or(RunError::BadLayout)?;
        Ok(Soa { x, y, z })
    }
    pub fn len(&self) -> usize {
        self.x.len().min(self.y.len()).min(self.z.len())
    }
    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }
    pub fn get(&self, i: usize) -> Result<[f32; 3], RunError> {
        match (self.x.get(i), self.y.get(i), self.z.get(i)) {
            (Some(a), Some(b), Some(c)) => Ok([*a, *b, *c]),
            _ => Err(RunError::BadLayout),
        }
    }
    /// `out[j] = dist2(p_j, c)` for every point.
    #[inline]
    pub fn dists(&self, c: &[f32; 3], out: &mut [f32]) {
        for (((o, a), b), cz) in out
            .iter_mut()
            .zip(self.x.iter())
            .zip(self.y.iter())
            .zip(self.z.iter())
        {
            let dx = *a - c[0];
            let dy = *b - c[1];
            let dz = *cz - c[2];
            *o = (dx * dx + dy * dy) + dz * dz;
        }
    }
}

/// Farthest point sampling: first index 0, then the point with the largest running-minimum
/// squared distance, ties to the lowest index. `dist`: one f32 per point.
///
/// Per sample, one pass computes the distances, updates the running minimum and keeps the
/// largest value in 8 lanes; a second finds the first chunk of 8 whose largest value is the
/// overall one, and the first index in it holding that value.
pub fn fps(pts: &Soa<'_>, dist: &mut [f32], out: &mut [u32]) -> Result<(), RunError> {
    let n = pts.len();
    let dist = dist.get_mut(..n).ok_or(RunError::BadLayout)?;
    // n is the shortest coordinate's length, so these cannot fail
    let (xs, ys, zs) = (
        pts.x.get(..n).ok_or(RunError::Internal)?,
        pts.y.get(..n).ok_or(RunError::Internal)?,
        pts.z.get(..n).ok_or(RunError::Internal)?,
    );
    dist.fill(FPS_INIT);
    let mut far = 0usize;
    for slot in out.iter_mut() {
        *slot = u32::try_from(far).map_err(|_| RunError::Internal)?;
        let c = pts.get(far)?;
        let mut m = [f32::NEG_INFINITY; 8];
        let mut dc = dist.chunks_exact_mut(8);
        let (xc, yc, zc) = (xs.chunks_exact(8), ys.chunks_exact(8), zs.chunks_exact(8));
        let (xr, yr, zr) = (xc.remainder(), yc.remainder(), zc.remainder());
        for (((d8, x8), y8), z8) in (&mut dc).zip(xc).zip(yc).zip(zc) {
            fps_lanes(&mut m, d8, x8, y8, z8, &c);
        }
        fps_lanes(&mut m, dc.into_remainder(), xr, yr, zr, &c);
        let best = m
            .iter()
            .fold(f32::NEG_INFINITY, |a, &b| if b > a { b } else { a });
        let (ci, chunk) = dist
            .chunks(8)
            .enumerate()
            .find(|(_, c8)| max8(c8) == best)
            .ok_or(RunError::Internal)?;
        far = ci * 8
            + chunk
                .iter()
                .position(|&v| v == best)
                .ok_or(RunError::Internal)?;
    }
    Ok(())
}

/// One chunk of [`fps`]: distance to `c`, running minimum `d`, lane maxima `m`. Branch-free
/// selects (vectorise); min and max are exact, no NaN: inputs are finite.
#[inline(always)]
fn fps_lanes(m: &mut [f32; 8], d: &mut [f32], x: &[f32], y: &[f32], z: &[f32], c: &[f32; 3]) {
    for ((((a, d), x), y), z) in m.iter_mut().zip(d.iter_mut()).zip(x).zip(y).zip(z) {
        let (dx, dy, dz) = (*x - c[0], *y - c[1], *z - c[2]);
        let t = (dx * dx + dy * dy) + dz * dz;
        let v = if t < *d { t } else { *d };
        *d = v;
        *a = if v > *a { v } else { *a };
    }
}

/// The set of the `k` nearest points of `pts` to `c` (squared distance, ties to the lower
/// index). `scratch` must hold one f32 per point. Writes indices (in no particular order) to
/// `out[..k]` and returns `k` (or fewer if `pts` has fewer points).
pub fn knn(
    pts: &Soa<'_>,
    c: &[f32; 3],
    k: usize,
    out: &mut [u32; MAX_NEIGHBOURS],
    scratch: &mut [f32],
) -> usize {
    knn_ordered(pts, None, 0, c, k, out, scratch)
}

/// Points permuted into a spatially coherent order (coarse Morton cells, counting sort), so
/// that a scan starting at the query's own position meets near points first: the k-NN
/// threshold tightens early and almost every later point is rejected by one vector compare.
/// The result does not depend on the order: neighbours are keyed by their original index.
#[derive(Clone, Copy, Debug)]
pub struct Ordered<'a> {
    /// Permuted coordinates.
    pub pts: Soa<'a>,
    /// `orig[pos]`: original index (as `f32::from_bits`).
    pub orig: &'a [f32],
    /// `pos_of[i]`: position of original point `i` (as `f32::from_bits`).
    pub pos_of: &'a [f32],
}

/// Morton cells per axis (bits).
const MORTON_BITS: u32 = 3;
const MORTON_CELLS: usize = 1 << (3 * MORTON_BITS);

/// f32 elements [`order_points`] takes from the arena.
pub fn order_floats(n: usize) -> Result<usize, RunError> {
    Floats(0)
        .plus(mul(n, 3)?)?
        .plus(n)?
        .plus(n)?
        .plus(n)
        .map(|f| f.0)
}

fn morton_cell(v: [f32; 3], lo: &[f32; 3], inv: &[f32; 3]) -> usize {
    let mut code = 0usize;
    for axis in 0..3 {
        let q = (v[axis] - lo[axis]) * inv[axis];
        let q = if q >= 0.0 { q as usize } else { 0 }; // NaN-free: finite inputs
        let q = q.min((1 << MORTON_BITS) - 1);
        for b in 0..MORTON_BITS as usize {
            code |= ((q >> b) & 1) << (3 * b + axis);
        }
    }
    code
}

/// Builds the spatial order of `p`.
pub fn order_points<'a>(p: &Soa<'_>, arena: &mut Arena<'a>) -> Result<Ordered<'a>, RunError> {
    let n = p.len();
    let buf = arena.take(mul(n, 3)?)?;
    let orig = arena.take(n)?;
    let pos_of = arena.take(n)?;
    let cell = arena.take(n)?;
    let mut lo = [f32::INFINITY; 3];
    let mut hi = [f32::NEG_INFINITY; 3];
    for i in 0..n {
        let v = p.get(i)?;
        for a in 0..3 {
            lo[a] = lo[a].min(v[a]);
            hi[a] = hi[a].max(v[a]);
        }
    }
    let mut inv = [0.0f32; 3];
    for a in 0..3 {
        let ext = hi[a] - lo[a];
        inv[a] = if ext > 0.0 && ext.is_finite() {
            (1u32 << MORTON_BITS) as f32 / ext
        } else {
            0.0
        };
    }
    // counting sort by cell (stable: ascending original index within a cell)
    let mut cnt = [0u32; MORTON_CELLS + 1];
    for (i, cl) in cell.iter_mut().enumerate() {
        let m = morton_cell(p.get(i)?, &lo, &inv);
        *cl = f32::from_bits(m as u32);
        if let Some(c) = cnt.get_mut(m + 1) {
            *c += 1;
        }
    }
    for m in 0..MORTON_CELLS {
        let prev = cnt[m];
        cnt[m + 1] += prev;
    }
    for (i, cl) in cell.iter().enumerate() {
        let m = cl.to_bits() as usize;
        let slot = cnt.get_mut(m).ok_or(RunError::Internal)?;
        let pos = *slot as usize;
        *slot += 1;
        *orig.get_mut(pos).ok_or(RunError::Internal)? = f32::from_bits(i as u32);
        *pos_of.get_mut(i).ok_or(RunError::Internal)? = f32::from_bits(pos as u32);
    }
    let (xs, rest) = buf.split_at_mut_checked(n).ok_or(RunError::Internal)?;
    let (ys, zs) = rest.split_at_mut_checked(n).ok_or(RunError::Internal)?;
    for (pos, o) in orig.iter().enumerate() {
        let v = p.get(o.to_bits() as usize)?;
        if let (Some(x), Some(y), Some(z)) = (xs.get_mut(pos), ys.get_mut(pos), zs.get_mut(pos)) {
            *x = v[0];
            *y = v[1];
            *z = v[2];
        }
    }
    Ok(Ordered {
        pts: Soa {
            x: xs,
            y: ys,
            z: zs,
        },
        orig,
        pos_of,
    })
}

/// [`knn`] over points in any order: `orig` maps positions to original indices (identity if
/// `None`); the scan starts at position `start` and wraps around.
#[allow(clippy::too_many_arguments)]
pub fn knn_ordered(
    pts: &Soa<'_>,
    orig: Option<&[f32]>,
    start: usize,
    c: &[f32; 3],
    k: usize,
    out: &mut [u32; MAX_NEIGHBOURS],
    scratch: &mut [f32],
) -> usize {
    let n = pts.len().min(scratch.len());
    let k = k.min(MAX_NEIGHBOURS).min(n);
    if k == 0 {
        return 0;
    }
    let Some(dists) = scratch.get_mut(..n) else {
        return 0;
    };
    pts.dists(c, dists);
    let start = start.min(n);
    let idx_of = |pos: usize| -> u64 {
        match orig {
            Some(o) => o
                .get(pos)
                .map(|v| v.to_bits() as u64)
                .unwrap_or(u64::from(u32::MAX)),
            None => pos as u64,
        }
    };
    // Keys `(distance bits << 32) | original index`: squared distances are >= +0, so their
    // bit patterns order like their values and the key order is exactly "by distance, ties
    // to the lower index". A max-heap of the k smallest keys gives exactly that set,
    // whatever the visiting order.
    let mut heap = [u64::MAX; MAX_NEIGHBOURS];
    let Some(heap) = heap.get_mut(..k) else {
        return 0;
    };
    let mut filled = 0usize;
    let mut worst = f32::INFINITY;
    // visit a window around the start first (spatial neighbours in the order), then the rest
    let a = start.saturating_sub(k);
    let b = start.saturating_add(k).min(n);
    let Some((left, rest)) = dists.split_at_checked(a) else {
        return 0;
    };
    let Some((mid, right)) = rest.split_at_checked(b - a) else {
        return 0;
    };
    for (part, base) in [(mid, a), (right, b), (left, 0usize)] {
        let mut pos0 = base;
        for chunk in part.chunks(8) {
            let p0 = pos0;
            pos0 += chunk.len();
            if filled == k {
                // whole chunk rejected at once (its minimum, a vectorised select tree) in the
                // common case; kept at equality because an equal distance with a lower
                // original index must still enter
                if min8(chunk) > worst {
                    continue;
                }
            }
            for (jj, &d) in chunk.iter().enumerate() {
                let key = ((d.to_bits() as u64) << 32) | idx_of(p0 + jj);
                if filled < k {
                    if let Some(h) = heap.get_mut(filled) {
                        *h = key;
                    }
                    filled += 1;
                    if filled == k {
                        for i in (0..k / 2).rev() {
                            sift_down(heap, i);
                        }
                        worst = f32::from_bits((heap.first().copied().unwrap_or(0) >> 32) as u32);
                    }
                } else if key < heap.first().copied().unwrap_or(0) {
                    if let Some(root) = heap.first_mut() {
                        *root = key;
                    }
                    sift_down(heap, 0);
                    worst = f32::from_bits((heap.first().copied().unwrap_or(0) >> 32) as u32);
                }
            }
        }
    }
    for (o, key) in out.iter_mut().zip(heap.iter()) {
        *o = *key as u32;
    }
    k
}

/// Smallest value of a chunk of at most 8 (`+inf` if empty): a select tree on a full chunk
/// (vectorises), exact and order-independent (no NaN: inputs are finite).
#[inline(always)]
fn min8(c: &[f32]) -> f32 {
    let m = |a: f32, b: f32| if b < a { b } else { a };
    match <&[f32; 8]>::try_from(c) {
        Ok(v) => {
            let a = [m(v[0], v[4]), m(v[1], v[5]), m(v[2], v[6]), m(v[3], v[7])];
            m(m(a[0], a[2]), m(a[1], a[3]))
        }
        Err(_) => c.iter().fold(f32::INFINITY, |a, &b| m(a, b)),
    }
}

/// Largest value of a chunk of at most 8 (`-inf` if empty), as [`min8`].
#[inline(always)]
fn max8(c: &[f32]) -> f32 {
    let m = |a: f32, b: f32| if b > a { b } else { a };
    match <&[f32; 8]>::try_from(c) {
        Ok(v) => {
            let a = [m(v[0], v[4]), m(v[1], v[5]), m(v[2], v[6]), m(v[3], v[7])];
            m(m(a[0], a[2]), m(a[1], a[3]))
        }
        Err(_) => c.iter().fold(f32::NEG_INFINITY, |a, &b| m(a, b)),
    }
}

/// Restores the max-heap property below `i`.
#[inline]
fn sift_down(h: &mut [u64], mut i: usize) {
    let n = h.len();
    let Some(&key) = h.get(i) else { return };
    loop {
        let l = 2 * i + 1;
        if l >= n {
            break;
        }
        let (Some(&lv), rv) = (h.get(l), h.get(l + 1)) else {
            break;
        };
        let (c, cv) = match rv {
            Some(&rv) if rv > lv => (l + 1, rv),
            _ => (l, lv),
        };
        if cv > key {
            if let Some(slot) = h.get_mut(i) {
                *slot = cv;
            }
            i = c;
        } else {
            break;
        }
    }
    if let Some(slot) = h.get_mut(i) {
        *slot = key;
    }
}

/// Whether a matrix computes in int8 (then it runs through the row kernel, which quantises
/// each input row once; float weights use the transposed outer-product kernel).
fn int8(w: &Wt<'_>) -> bool {
    matches!(w, Wt::I8 { .. })
}

/// `y = x W^T + b`: int8 matrices through the int8 row kernel, float ones through the
/// transposed (outer-product) kernel, whose transposed weight lives in `arena` for the
/// duration of the call (`out * inp` floats).
fn lin_t(
    y: &mut [f32],
    x: &[f32],
    l: &Lin<'_>,
    rows: usize,
    arena: &mut Arena<'_>,
) -> Result<(), RunError> {
    if int8(&l.w) {
        return lin_rows(y, x, l, rows);
    }
    let mut a = arena.scope();
    let wt = a.take(mul(l.out(), l.inp())?)?;
    kernels::transpose_w(wt, l.w, l.out(), l.inp(), l.inp())?;
    Ok(kernels::linear_t(y, x, wt, l.b, rows, l.inp(), l.out())?)
}

fn lin_rows(y: &mut [f32], x: &[f32], l: &Lin<'_>, rows: usize) -> Result<(), RunError> {
    Ok(linear_w(y, x, l.w, l.b, rows, l.inp(), l.out())?)
}

/// `y[r][o] = W[o][off..off+64] . x[r] (+ bias)` for a `[64][128]` gather conv half.
fn half_conv(
    y: &mut [f32],
    x: &[f32],
    l: &Lin<'_>,
    rows: usize,
    second_half: bool,
    bias: bool,
) -> Result<(), RunError> {
    let w = if second_half { l.w.skip_cols(64)? } else { l.w };
    let b = if bias { l.b } else { None };
    let l = Layout {
        rows,
        k: 64,
        out: 64,
        x_stride: 64,
        w_stride: 128,
        y_stride: 64,
    };
    Ok(linear_ex_w(y, x, w, b, l)?)
}

/// Computes `W2 f_c + b` for a block of centres into `[block][64]`.
type CentreFn<'f> = dyn FnMut(&[u32], &mut [f32]) -> Result<(), RunError> + 'f;

/// Centres whose `Q` rows are computed together.
const QBLOCK: usize = 32;

/// One grouping stage on precomputed `P = W1 f` (`pm [n][64]`): for each sampled centre,
/// `out[i] = relu(max_{nbr} P_nbr + (W2 f_c + b) - P_c)`.
#[allow(clippy::too_many_arguments)]
fn group(
    coords: &Soa<'_>,
    centres: &[u32],
    k: usize,
    pm: &[f32],
    fc: &mut CentreFn<'_>,
    q: &mut [f32],
    out: &mut [f32],
    scratch: &mut [f32],
    ordered: Option<&Ordered<'_>>,
) -> Result<(), RunError> {
    let mut nb = [0u32; MAX_NEIGHBOURS];
    for (bi, block) in centres.chunks(QBLOCK).enumerate() {
        let qb = q.get_mut(..block.len() * 64).ok_or(RunError::Internal)?;
        fc(block, qb)?; // q = W2 f_c + b
        for (ii, &ci) in block.iter().enumerate() {
            let i = bi * QBLOCK + ii;
            let ci = ci as usize;
            let q = row_mut(qb, ii, 64)?;
            let pc = row(pm, ci, 64)?;
            for (qv, pv) in q.iter_mut().zip(pc.iter()) {
                *qv -= *pv;
            }
            let q: &[f32] = q;
            let c = coords.get(ci)?;
            let cnt = match ordered {
                Some(o) => {
                    let start = o
                        .pos_of
                        .get(ci)
                        .map(|v| v.to_bits() as usize)
                        .ok_or(RunError::Internal)?;
                    knn_ordered(&o.pts, Some(o.orig), start, &c, k, &mut nb, scratch)
                }
                None => knn(coords, &c, k, &mut nb, scratch),
            };
            let o = row_mut(out, i, 64)?;
            o.fill(f32::NEG_INFINITY);
            for &j in nb.get(..cnt).ok_or(RunError::Internal)? {
                let pj = row(pm, j as usize, 64)?;
                for (ov, pv) in o.iter_mut().zip(pj.iter()) {
                    // branch-free select (vectorises); no NaN here
                    *ov = if *pv > *ov { *pv } else { *ov };
                }
            }
            for (ov, qv) in o.iter_mut().zip(q.iter()) {
                *ov += *qv;
            }
            relu(o);
        }
    }
    Ok(())
}

fn sa_layer(
    w: &SaW<'_>,
    x: &[f32],
    m: usize,
    out: &mut [f32],
    arena: &mut Arena<'_>,
) -> Result<(), RunError> {
    let mut a = arena.scope();
    let qk = a.take(mul(m, 16)?)?;
    let e = a.take(mul(m, m)?)?;
    let v = a.take(mul(m, 64)?)?;
    let r = a.take(mul(m, 64)?)?;
    let colsum = a.take(m)?;
    lin_t(qk, x, &w.qk, m, &mut a)?;
    for i in 0..m {
        let qi = row(qk, i, 16)?;
        let ei = row_mut(e, i, m)?;
        for (j, ev) in ei.iter_mut().enumerate() {
            *ev = dot(qi, row(qk, j, 16)?);
        }
        kernels::softmax(ei);
    }
    for i in 0..m {
        for (s, ev) in colsum.iter_mut().zip(row(e, i, m)?.iter()) {
            *s += *ev;
        }
    }
    for i in 0..m {
        for (ev, s) in row_mut(e, i, m)?.iter_mut().zip(colsum.iter()) {
            *ev /= 1e-9 + *s;
        }
    }
    lin_t(v, x, &w.v, m, &mut a)?;
    // r[j] = sum_i A[i][j] v[i]  (sequential in i)
    for j in 0..m {
        let rj = row_mut(r, j, 64)?;
        for i in 0..m {
            let aij = *e.get(i * m + j).ok_or(RunError::Internal)?;
            kernels::axpy(rj, aij, row(v, i, 64)?);
        }
        // d = x - r
        for (rv, xv) in rj.iter_mut().zip(row(x, j, 64)?.iter()) {
            *rv = *xv - *rv;
        }
    }
    lin_t(out, r, &w.trans, m, &mut a)?;
    relu(out);
    kernels::add_assign(out, x);
    Ok(())
}

/// Encodes one object. Inputs must have passed [`validate`].
pub fn encode(
    w: &PctW<'_>,
    d: &PctDims,
    xyz: &[[f32; 3]],
    rgb: Option<&[[f32; 3]]>,
    arena: &mut Arena<'_>,
) -> Result<Encoded, RunError> {
    if d.s1 > MAX_CENTRES
        || d.k1 > MAX_NEIGHBOURS
        || d.k2 > MAX_NEIGHBOURS
        || d.s2 > d.s1
        || xyz.len() != d.n
    {
        return Err(RunError::BadLayout);
    }
    let ctr = center(xyz);
    let mut a = arena.scope();
    let n = d.n;
    let pbuf = a.take(mul(n, 3)?)?;
    {
        let (px, rest) = pbuf.split_at_mut_checked(n).ok_or(RunError::Internal)?;
        let (py, pz) = rest.split_at_mut_checked(n).ok_or(RunError::Internal)?;
        for ((((x, y), z), q), _) in px
            .iter_mut()
            .zip(py.iter_mut())
            .zip(pz.iter_mut())
            .zip(xyz.iter())
            .zip(0..n)
        {
            *x = q[0] - ctr[0];
            *y = q[1] - ctr[1];
            *z = q[2] - ctr[2];
        }
    }
    let p = Soa::from_flat(pbuf, n)?;
    let cbuf = a.take(mul(d.s1, 3)?)?;
    let f0 = a.take(mul(d.s1, 64)?)?;
    let f1 = a.take(mul(d.s2, 64)?)?;
    let c = d.c;
    let input_row = |i: usize, dst: &mut [f32]| -> Result<(), RunError> {
        let q = p.get(i)?;
        let (a3, b3) = dst
            .split_at_mut_checked(3.min(dst.len()))
            .ok_or(RunError::Internal)?;
        a3.copy_checked(q.get(..a3.len()).ok_or(RunError::Internal)?)?;
        if c == 6 {
            let col = rgb.and_then(|r| r.get(i)).ok_or(RunError::Internal)?;
            b3.copy_checked(col.get(..b3.len()).ok_or(RunError::Internal)?)?;
        }
        Ok(())
    };

    let idx1 = a.take_u32(d.s1)?;
    // ---- stage 1: per-point features, FPS, kNN, gather_local_0 ----
    {
        let mut g = a.scope();
        let dist = g.take(n)?;
        // every row is written by the per-point loop below before the grouping reads any
        let pm = g.take_overwritten(mul(n, 64)?)?;
        let blk = BLOCK.min(n);
        let hb = g.take(mul(blk, 64)?)?;
        let xb = g.take(mul(blk, c)?)?;
        let hc = g.take(QBLOCK * 64)?;
        let q = g.take(QBLOCK * 64)?;
        let conv1_t = g.take(mul(c, 64)?)?;
        kernels::transpose_w(conv1_t, w.conv1.w, 64, c, c)?;
        let gl0_int8 = int8(&w.gl0.w);
        let gl0_t = g.take(if gl0_int8 { 0 } else { 64 * 64 })?;
        if !gl0_int8 {
            kernels::transpose_w(gl0_t, w.gl0.w, 64, 64, 128)?;
        }
        let mut start = 0usize;
        while start < n {
            let rows = blk.min(n - start);
            for r in 0..rows {
                input_row(start + r, row_mut(xb, r, c)?)?;
            }
            kernels::linear_t(hb, xb, conv1_t, w.conv1.b, rows, c, 64)?;
            relu(hb);
            let dst = pm
                .get_mut(start * 64..(start + rows) * 64)
                .ok_or(RunError::Internal)?;
            if gl0_int8 {
                half_conv(dst, hb, &w.gl0, rows, false, false)?;
            } else {
                kernels::linear_t(dst, hb, gl0_t, None, rows, 64, 64)?;
            }
            start += rows;
        }
        fps(&p, dist, idx1)?;
        {
            let s1 = d.s1;
            let (cxs, rest) = cbuf.split_at_mut_checked(s1).ok_or(RunError::Internal)?;
            let (cys, czs) = rest.split_at_mut_checked(s1).ok_or(RunError::Internal)?;
            for ((((x, y), z), &ci), _) in cxs
                .iter_mut()
                .zip(cys.iter_mut())
                .zip(czs.iter_mut())
                .zip(idx1.iter())
                .zip(0..s1)
            {
                let q3 = p.get(ci as usize)?;
                *x = q3[0];
                *y = q3[1];
                *z = q3[2];
            }
        }
        let mut xc = [0.0f32; QBLOCK * 6];
        let mut fc = |blk: &[u32], qout: &mut [f32]| -> Result<(), RunError> {
            let rows = blk.len();
            for (r, &ci) in blk.iter().enumerate() {
                input_row(
                    ci as usize,
                    xc.get_mut(r * c..r * c + c).ok_or(RunError::Internal)?,
                )?;
            }
            let hcb = hc.get_mut(..rows * 64).ok_or(RunError::Internal)?;
            kernels::linear_t(hcb, &xc, conv1_t, w.conv1.b, rows, c, 64)?;
            relu(hcb);
            half_conv(qout, hcb, &w.gl0, rows, true, true)
        };
        let ord = order_points(&p, &mut g)?;
        group(&p, idx1, d.k1, pm, &mut fc, q, f0, dist, Some(&ord))?;
    }
    let cx = Soa::from_flat(cbuf, d.s1)?;
    // ---- stage 2: on the S1 centres with features f0 ----
    {
        let mut g = a.scope();
        let dist = g.take(d.s1)?;
        let gath = g.take(QBLOCK * 64)?;
        // written in full (all `s1` rows) before the grouping reads it
        let pm = g.take_overwritten(mul(d.s1, 64)?)?;
        let q = g.take(QBLOCK * 64)?;
        if int8(&w.gl1.w) {
            half_conv(pm, f0, &w.gl1, d.s1, false, false)?;
        } else {
            let mut t = g.scope();
            let gl1_t = t.take(64 * 64)?;
            kernels::transpose_w(gl1_t, w.gl1.w, 64, 64, 128)?;
            kernels::linear_t(pm, f0, gl1_t, None, d.s1, 64, 64)?;
        }
        let idx2 = g.take_u32(d.s2)?;
        fps(&cx, dist, idx2)?;
        let f0r: &[f32] = f0;
        let mut fc = |blk: &[u32], qout: &mut [f32]| -> Result<(), RunError> {
            for (r, &ci) in blk.iter().enumerate() {
                row_mut(gath, r, 64)?.copy_checked(row(f0r, ci as usize, 64)?)?;
            }
            half_conv(qout, gath, &w.gl1, blk.len(), true, true)
        };
        group(&cx, idx2, d.k2, pm, &mut fc, q, f1, dist, None)?;
    }
    // ---- pt_last, conv_fuse, max pool, linear1/linear2 ----
    let m = d.s2;
    let mut g = a.scope();
    let tmp = g.take(mul(m, 64)?)?;
    let y = g.take(mul(m, 64)?)?;
    let y1 = g.take(mul(m, 64)?)?;
    let y2 = g.take(mul(m, 64)?)?;
    lin_t(tmp, f1, &w.pt_conv1, m, &mut g)?;
    relu(tmp);
    lin_t(y, tmp, &w.pt_conv2, m, &mut g)?;
    relu(y);
    sa_layer(&w.sa[0], y, m, y1, &mut g)?;
    sa_layer(&w.sa[1], y1, m, y2, &mut g)?;
    let mut h = g.scope();
    let z = h.take(mul(m, 192)?)?;
    let u = h.take(mul(m, 256)?)?;
    let gmax = h.take(256)?;
    let hid = h.take(256)?;
    for i in 0..m {
        let zr = row_mut(z, i, 192)?;
        let (za, rest) = zr.split_at_mut_checked(64).ok_or(RunError::Internal)?;
        let (zb, zc) = rest.split_at_mut_checked(64).ok_or(RunError::Internal)?;
        za.copy_checked(row(y1, i, 64)?)?;
        zb.copy_checked(row(y2, i, 64)?)?;
        zc.copy_checked(row(f1, i, 64)?)?;
    }
    lin_rows(u, z, &w.fuse, m)?;
    gmax.fill(f32::NEG_INFINITY);
    for ur in u.chunks_exact(256) {
        for (gv, uv) in gmax.iter_mut().zip(ur.iter()) {
            *gv = if *uv > *gv { *uv } else { *gv };
        }
    }
    for v in gmax.iter_mut() {
        *v = leaky(*v, 0.2);
    }
    lin_rows(hid, gmax, &w.linear1, 1)?;
    relu(hid);
    let mut feature = [0.0f32; 256];
    lin_rows(&mut feature, hid, &w.linear2, 1)?;
    Ok(Encoded {
        center: ctr,
        feature,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fps_ties_and_order() {
        // points on a line: 0, 1, 2, 3 ; FPS from 0 picks 3 (farthest), then 1 or 2 tie (d=1 each) -> 1
        let flat = [0.0, 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0];
        let pts = Soa::from_flat(&flat, 4).unwrap();
        let mut dist = [0.0f32; 4];
        let mut out = [0u32; 3];
        fps(&pts, &mut dist, &mut out).unwrap();
        assert_eq!(out, [0, 3, 1]);
    }

    #[test]
    fn fps_equals_scalar_reference_with_ties() {
        // coarse coordinates: many equal running minima, so the tie rule decides often
        const N: usize = 203;
        let mut st = 11u32;
        let mut flat = [0.0f32; 3 * N];
        for v in flat.iter_mut() {
            st = st.wrapping_mul(1664525).wrapping_add(1013904223);
            *v = ((st >> 24) % 7) as f32 * 0.5 - 1.0;
        }
        for n in [1usize, 7, 8, 9, 64, N] {
            let sub: [f32; 3 * N] = core::array::from_fn(|i| {
                let (a, j) = (i / N, i % N);
                if j < n {
                    flat[a * N + j]
                } else {
                    0.0
                }
            });
            let (x, y, z) = (&sub[..n], &sub[N..N + n], &sub[2 * N..2 * N + n]);
            let pts = Soa { x, y, z };
            let s = n.min(40);
            let mut dist = [0.0f32; N];
            let mut out = [0u32; 40];
            fps(&pts, &mut dist, &mut out[..s]).unwrap();
            // reference: scalar running minimum, first index of the largest
            let mut d = [f32::INFINITY; N];
            let mut far = 0usize;
            for (step, got) in out[..s].iter().enumerate() {
                assert_eq!(*got as usize, far, "n {n} step {step}");
                let c = pts.get(far).unwrap();
                for (j, dj) in d[..n].iter_mut().enumerate() {
                    *dj = dj.min(dist2(&pts.get(j).unwrap(), &c));
                }
                let mut best = 0;
                for j in 1..n {
                    if d[j] > d[best] {
                        best = j;
                    }
                }
                far = best;
            }
        }
    }

    #[test]
    fn knn_ties_lower_index() {
        // centre at 0; points at distances 1,1,0,2,1
        let flat = [
            1.0, -1.0, 0.0, 2.0, 0.0, 0.0, 0.0, 0.0, 0.0, 1.0, 0.0, 0.0, 0.0, 0.0, 0.0,
        ];
        let pts = Soa::from_flat(&flat, 5).unwrap();
        let mut out = [0u32; MAX_NEIGHBOURS];
        let mut s = [0.0f32; 5];
        let n = knn(&pts, &[0.0, 0.0, 0.0], 3, &mut out, &mut s);
        assert_eq!(n, 3);
        let mut got = [0u32; 3];
        got.copy_from_slice(&out[..3]);
        got.sort_unstable();
        assert_eq!(got, [0, 1, 2]);
        let n = knn(&pts, &[0.0, 0.0, 0.0], 4, &mut out, &mut s);
        let mut got = [0u32; 4];
        got.copy_from_slice(&out[..n]);
        got.sort_unstable();
        assert_eq!(got, [0, 1, 2, 4]);
    }

    #[test]
    fn center_is_f64_mean() {
        let xyz = [[1.0f32, 2.0, 3.0], [2.0, 4.0, 6.0], [0.1, 0.2, 0.3]];
        let c = center(&xyz);
        let e = ((1.0f64 + 2.0 + 0.1f32 as f64) / 3.0) as f32;
        assert_eq!(c[0].to_bits(), e.to_bits());
    }

    #[test]
    fn ordered_knn_equals_brute_force_with_duplicates() {
        use core::cell::Cell;
        const N: usize = 200;
        let mut st = 7u32;
        let mut rnd = || {
            st = st.wrapping_mul(1664525).wrapping_add(1013904223);
            // coarse values: many exact duplicates and distance ties
            ((st >> 24) % 5) as f32 * 0.25
        };
        let mut flat = [0.0f32; 3 * N];
        for v in flat.iter_mut() {
            *v = rnd();
        }
        let p = Soa::from_flat(&flat, N).unwrap();
        let mut storage = [0.0f32; 6 * N];
        let peak = Cell::new(0);
        let mut a = Arena::new(&mut storage, &peak);
        let ord = order_points(&p, &mut a).unwrap();
        let mut scratch = [0.0f32; N];
        for ci in 0..N {
            let c = p.get(ci).unwrap();
            for &k in &[1usize, 7, 16, 32] {
                let mut out = [0u32; MAX_NEIGHBOURS];
                let start = ord.pos_of[ci].to_bits() as usize;
                let n = knn_ordered(
                    &ord.pts,
                    Some(ord.orig),
                    start,
                    &c,
                    k,
                    &mut out,
                    &mut scratch,
                );
                assert_eq!(n, k);
                let got = &mut out[..k];
                got.sort_unstable();
                // brute force: sort all keys (distance bits, index)
                let mut keys = [0u64; N];
                for (j, kk) in keys.iter_mut().enumerate() {
                    *kk = ((dist2(&p.get(j).unwrap(), &c).to_bits() as u64) << 32) | j as u64;
                }
                keys.sort_unstable();
                let mut want = [0u32; 32];
                for (w, kk) in want.iter_mut().zip(keys.iter()).take(k) {
                    *w = *kk as u32;
                }
                want[..k].sort_unstable();
                assert_eq!(got, &want[..k], "centre {ci} k {k}");
                let mut out2 = [0u32; MAX_NEIGHBOURS];
                let n2 = knn(&p, &c, k, &mut out2, &mut scratch);
                out2[..n2].sort_unstable();
                assert_eq!(&out2[..n2], &want[..k]);
            }
        }
    }
}
