//! The point cloud encoder's geometry (contract §2): object centre, farthest point sampling
//! and k nearest neighbours, apart from the layers that use them.
//!
//! Both searches run on points permuted into a spatially coherent order ([`order_points`]:
//! the Morton order of a 64-cell grid per axis, by radix sort) and cut into chunks of
//! [`CHUNK`] consecutive points, each with its bounding box. A chunk whose box is provably
//! too far is skipped without computing its distances: in kNN, when the box's lower bound
//! exceeds the current k-th distance (or equals it and the chunk's lowest original index is
//! above the k-th key's); in FPS, when it is at least the largest running minimum in the
//! chunk (then no point of it can come closer). The bound uses the distances' own f32
//! expression on the box's faces, and rounding is monotone, so it never exceeds a distance
//! computed for a point inside the box: a skipped chunk is one whose every point would have
//! left the result unchanged. Results are keyed by original index, so they are exactly those
//! of the plain searches in original order (`fps_plain`, `knn_plain` in the tests), whatever
//! the order.

use crate::arena::{mul, Arena, Floats};
use crate::error::RunError;

pub use crate::limits::MAX_NEIGHBOURS;
/// Points per chunk of the spatial order: one bounding box, one 8-lane distance step.
pub const CHUNK: usize = 8;
/// Initial running-minimum distance of FPS (as the reference: +inf).
const FPS_INIT: f32 = f32::INFINITY;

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

/// Squared distance `(dx*dx + dy*dy) + dz*dz` in f32, no FMA, `d = p - c` per axis (the
/// searches compute it in lanes, `Soa::chunk_dists`; this one is the tests' reference).
#[cfg(test)]
pub fn dist2(p: &[f32; 3], c: &[f32; 3]) -> f32 {
    let dx = p[0] - c[0];
    let dy = p[1] - c[1];
    let dz = p[2] - c[2];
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
    pub fn get(&self, i: usize) -> Result<[f32; 3], RunError> {
        match (self.x.get(i), self.y.get(i), self.z.get(i)) {
            (Some(a), Some(b), Some(c)) => Ok([*a, *b, *c]),
            _ => Err(RunError::BadLayout),
        }
    }
    /// `out[j] = dist2(p_{p0 + j}, c)` for the points `p0..p0 + CHUNK` (fewer at the end);
    /// returns how many. A full chunk is one fixed-width step (8 lanes on a vector unit).
    #[inline(always)]
    fn chunk_dists(&self, p0: usize, c: &[f32; 3], out: &mut [f32; CHUNK]) -> usize {
        let full = |v: &'a [f32]| {
            v.get(p0..p0 + CHUNK)
                .and_then(|s| <&[f32; CHUNK]>::try_from(s).ok())
        };
        if let (Some(x), Some(y), Some(z)) = (full(self.x), full(self.y), full(self.z)) {
            for j in 0..CHUNK {
                let dx = x[j] - c[0];
                let dy = y[j] - c[1];
                let dz = z[j] - c[2];
                out[j] = (dx * dx + dy * dy) + dz * dz;
            }
            return CHUNK;
        }
        let (Some(x), Some(y), Some(z)) = (self.x.get(p0..), self.y.get(p0..), self.z.get(p0..))
        else {
            return 0;
        };
        let mut len = 0;
        for (((o, a), b), cz) in out.iter_mut().zip(x).zip(y).zip(z) {
            let dx = *a - c[0];
            let dy = *b - c[1];
            let dz = *cz - c[2];
            *o = (dx * dx + dy * dy) + dz * dz;
            len += 1;
        }
        len
    }
}

/// Points permuted into a spatially coherent order, with the bounding box of every chunk of
/// [`CHUNK`] consecutive positions.
#[derive(Clone, Copy, Debug)]
pub struct Ordered<'a> {
    /// Permuted coordinates.
    pub pts: Soa<'a>,
    /// `orig[pos]`: original index (as `f32::from_bits`).
    pub orig: &'a [f32],
    /// `pos_of[i]`: position of original point `i` (as `f32::from_bits`).
    pub pos_of: &'a [f32],
    /// Chunk boxes, six arrays of [`Ordered::chunks`] values: lower x, y, z, then upper x, y, z.
    pub boxes: &'a [f32],
    /// `first[ch]`: the lowest original index in chunk `ch` (as `f32::from_bits`).
    pub first: &'a [f32],
}

impl Ordered<'_> {
    /// Number of chunks, `ceil(n / CHUNK)`.
    pub fn chunks(&self) -> usize {
        self.pts.len().div_ceil(CHUNK)
    }
}

/// Morton cells per axis (bits): 64 cells, so a chunk's box is a few point spacings wide.
const MORTON_BITS: u32 = 6;
/// Bits of one radix-sort digit: half a Morton code.
const DIGIT_BITS: u32 = 3 * MORTON_BITS / 2;
/// Buckets of one digit (the counting array, 2 KiB on the stack).
const DIGIT_BUCKETS: usize = 1 << DIGIT_BITS;

/// One stable counting-sort pass by the digit of `code` at `shift`: the original indices in
/// the order `from` (identity if `None`) written to `to` in digit order.
fn radix_pass(
    code: &[f32],
    from: Option<&[f32]>,
    to: &mut [f32],
    shift: u32,
) -> Result<(), RunError> {
    let n = code.len();
    let digit = |i: usize| -> Result<usize, RunError> {
        let c = code.get(i).ok_or(RunError::Internal)?.to_bits();
        Ok(((c >> shift) as usize) & (DIGIT_BUCKETS - 1))
    };
    let at = |k: usize| -> Result<usize, RunError> {
        match from {
            Some(f) => f
                .get(k)
                .map(|v| v.to_bits() as usize)
                .ok_or(RunError::Internal),
            None => Ok(k),
        }
    };
    let mut cnt = [0u32; DIGIT_BUCKETS + 1];
    for i in 0..n {
        if let Some(c) = cnt.get_mut(digit(i)? + 1) {
            *c += 1;
        }
    }
    for m in 0..DIGIT_BUCKETS {
        let prev = cnt[m];
        cnt[m + 1] += prev;
    }
    for k in 0..n {
        let i = at(k)?;
        let slot = cnt.get_mut(digit(i)?).ok_or(RunError::Internal)?;
        *to.get_mut(*slot as usize).ok_or(RunError::Internal)? = f32::from_bits(i as u32);
        *slot += 1;
    }
    Ok(())
}

/// f32 elements [`order_points`] takes from the arena for `n` points.
pub fn order_floats(n: usize) -> Result<usize, RunError> {
    Floats(0)
        .plus(mul(n, 3)?)?
        .plus(n)?
        .plus(n)?
        .plus(n)?
        .plus(mul(n.div_ceil(CHUNK), 7)?)
        .map(|f| f.0)
}

/// f32 elements of scratch [`fps`] needs besides its one f32 per point: two per chunk.
pub fn fps_scratch_floats(n: usize) -> Result<usize, RunError> {
    mul(n.div_ceil(CHUNK), 2)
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

/// Builds the spatial order of `p` and its chunk boxes.
pub fn order_points<'a>(p: &Soa<'_>, arena: &mut Arena<'a>) -> Result<Ordered<'a>, RunError> {
    let n = p.len();
    let chunks = n.div_ceil(CHUNK);
    let buf = arena.take(mul(n, 3)?)?;
    let orig = arena.take(n)?;
    let pos_of = arena.take(n)?;
    let cell = arena.take(n)?;
    let boxes = arena.take(mul(chunks, 6)?)?;
    let first = arena.take(chunks)?;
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
    for (i, cl) in cell.iter_mut().enumerate() {
        *cl = f32::from_bits(morton_cell(p.get(i)?, &lo, &inv) as u32);
    }
    // Stable LSD radix sort of the codes, two digits of DIGIT_BITS: first by the low digit
    // from original order into `pos_of` (used as a list of original indices), then by the
    // high digit from that into `orig`; ties keep ascending original index.
    radix_pass(cell, None, pos_of, 0)?;
    radix_pass(cell, Some(&*pos_of), orig, DIGIT_BITS)?;
    for (pos, o) in orig.iter().enumerate() {
        *pos_of
            .get_mut(o.to_bits() as usize)
            .ok_or(RunError::Internal)? = f32::from_bits(pos as u32);
    }
    for (f, part) in first.iter_mut().zip(orig.chunks(CHUNK)) {
        *f = f32::from_bits(part.iter().map(|v| v.to_bits()).min().unwrap_or(u32::MAX));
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
    for (a, coord) in [&*xs, &*ys, &*zs].into_iter().enumerate() {
        for (ch, part) in coord.chunks(CHUNK).enumerate() {
            let (l, h) = part
                .iter()
                .fold((f32::INFINITY, f32::NEG_INFINITY), |(l, h), &v| {
                    (l.min(v), h.max(v))
                });
            *boxes.get_mut(a * chunks + ch).ok_or(RunError::Internal)? = l;
            *boxes
                .get_mut((3 + a) * chunks + ch)
                .ok_or(RunError::Internal)? = h;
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
        boxes,
        first,
    })
}

/// `lb[ch]` = a lower bound of `dist2(p, c)` over the points `p` of chunk `ch`:
/// `(dx*dx + dy*dy) + dz*dz` with `dx = max(lo_x - c_x, c_x - hi_x, 0)`. Each term is the
/// rounded difference of `c` and the box face nearest to it, at most the rounded difference
/// for any point inside, so the bound never exceeds a point's computed distance.
/// Branch-free selects, so it vectorises across chunks.
fn box_lower_bounds(o: &Ordered<'_>, c: &[f32; 3], lb: &mut [f32]) -> Result<(), RunError> {
    let m = o.chunks();
    let lb = lb.get_mut(..m).ok_or(RunError::Internal)?;
    let side = |a: usize| o.boxes.get(a * m..(a + 1) * m).ok_or(RunError::Internal);
    let (lx, ly, lz, hx, hy, hz) = (side(0)?, side(1)?, side(2)?, side(3)?, side(4)?, side(5)?);
    // one pass over the chunks, the three axes' terms summed in the order x, y, z
    let term = |lo: f32, hi: f32, ca: f32| {
        let below = lo - ca;
        let above = ca - hi;
        let d = if below > above { below } else { above };
        let d = if d > 0.0 { d } else { 0.0 };
        d * d
    };
    let lows = lx.iter().zip(ly).zip(lz);
    let highs = hx.iter().zip(hy).zip(hz);
    for (l, (((x0, y0), z0), ((x1, y1), z1))) in lb.iter_mut().zip(lows.zip(highs)) {
        *l = (term(*x0, *x1, c[0]) + term(*y0, *y1, c[1])) + term(*z0, *z1, c[2]);
    }
    Ok(())
}

/// Farthest point sampling (contract §2) on ordered points: first the original index 0, then
/// the point with the largest running-minimum squared distance to those taken, ties to the
/// lowest original index. Writes original indices to `out`. `dist`: one f32 per point;
/// `scratch`: [`fps_scratch_floats`].
///
/// Per sample, a chunk is updated only when its box's lower bound is below its largest
/// running minimum; the largest value is then found among the chunk maxima, and the lowest
/// original index holding it among the chunks that reach it.
pub fn fps(
    o: &Ordered<'_>,
    dist: &mut [f32],
    scratch: &mut [f32],
    out: &mut [u32],
) -> Result<(), RunError> {
    let pts = &o.pts;
    let n = pts.len();
    let m = o.chunks();
    if n == 0 {
        return Err(RunError::BadLayout);
    }
    let dist = dist.get_mut(..n).ok_or(RunError::BadLayout)?;
    let (cmax, rest) = scratch.split_at_mut_checked(m).ok_or(RunError::BadLayout)?;
    let lb = rest.get_mut(..m).ok_or(RunError::BadLayout)?;
    dist.fill(FPS_INIT);
    cmax.fill(FPS_INIT);
    let pos = |i: u32| -> Result<usize, RunError> {
        o.pos_of
            .get(i as usize)
            .map(|v| v.to_bits() as usize)
            .ok_or(RunError::Internal)
    };
    let mut far = pos(0)?;
    for slot in out.iter_mut() {
        *slot = o
            .orig
            .get(far)
            .map(|v| v.to_bits())
            .ok_or(RunError::Internal)?;
        let c = pts.get(far)?;
        box_lower_bounds(o, &c, lb)?;
        // chunks to update: lb < cmax, 8 at a time as a bit mask (a vector compare), then
        // only the set bits visited; a chunk not set has every point's distance >= lb >= its
        // running minimum
        for (g, lg) in lb.chunks(8).enumerate() {
            let cg = cmax.get(g * 8..).ok_or(RunError::Internal)?;
            let mut bits = mask8(lg, cg, |l, cm| l < cm);
            while bits != 0 {
                let ch = g * 8 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                let p0 = ch * CHUNK;
                let mut t = [0.0f32; CHUNK];
                let len = pts.chunk_dists(p0, &c, &mut t);
                let d = dist.get_mut(p0..p0 + len).ok_or(RunError::Internal)?;
                let mx = match <&mut [f32; CHUNK]>::try_from(&mut *d) {
                    Ok(d8) => min_update(d8, &t),
                    Err(_) => min_update_tail(d, &t),
                };
                *cmax.get_mut(ch).ok_or(RunError::Internal)? = mx;
            }
        }
        // the largest running minimum: lane maxima over the chunk maxima, then the lanes
        let mut lanes = [f32::NEG_INFINITY; 8];
        for cg in cmax.chunks(8) {
            for (a, &v) in lanes.iter_mut().zip(cg) {
                *a = if v > *a { v } else { *a };
            }
        }
        let best = max8(&lanes);
        // the lowest original index holding it, among the chunks that reach it
        let mut pick = (u32::MAX, usize::MAX);
        for (g, cg) in cmax.chunks(8).enumerate() {
            let mut bits = mask8(cg, cg, |cm, _| cm == best);
            while bits != 0 {
                let ch = g * 8 + bits.trailing_zeros() as usize;
                bits &= bits - 1;
                // a chunk whose lowest original index is above the pick cannot win the tie
                // (all points equal: every chunk ties, and this skips all but the first)
                if o.first.get(ch).is_none_or(|f| f.to_bits() > pick.0) {
                    continue;
                }
                let p0 = ch * CHUNK;
                let d8 = dist
                    .get(p0..(p0 + CHUNK).min(n))
                    .ok_or(RunError::Internal)?;
                let ix = o.orig.get(p0..).ok_or(RunError::Internal)?;
                for (j, (&d, &i)) in d8.iter().zip(ix).enumerate() {
                    if d == best && i.to_bits() < pick.0 {
                        pick = (i.to_bits(), p0 + j);
                    }
                }
            }
        }
        far = pick.1;
    }
    Ok(())
}

/// The `k` nearest points of the ordered points `o` to `c` (squared distance, ties to the
/// lower original index). The scan starts at the chunk of position `start` (the query's own,
/// so near points come first and the k-th distance tightens early) and its neighbours, then
/// the rest; a chunk whose box is farther than the current k-th distance is skipped.
/// `scratch`: one f32 per chunk. Writes original indices (in no particular order) to
/// `out[..k]` and returns `k` (or fewer if there are fewer points).
pub fn knn(
    o: &Ordered<'_>,
    start: usize,
    c: &[f32; 3],
    k: usize,
    out: &mut [u32; MAX_NEIGHBOURS],
    scratch: &mut [f32],
) -> Result<usize, RunError> {
    let pts = &o.pts;
    let n = pts.len();
    let m = o.chunks();
    let k = k.min(MAX_NEIGHBOURS).min(n);
    if k == 0 {
        return Ok(0);
    }
    let lb = scratch.get_mut(..m).ok_or(RunError::BadLayout)?;
    box_lower_bounds(o, c, lb)?;
    let mut best = Nearest {
        heap: [u64::MAX; MAX_NEIGHBOURS],
        k,
        filled: 0,
        worst: f32::INFINITY,
    };
    // the window of chunks around the query's own first, so the k-th distance tightens early
    let sc = start.min(n - 1) / CHUNK;
    let w = k.div_ceil(CHUNK);
    let (a, b) = (sc.saturating_sub(w), (sc + w + 1).min(m));
    for ch in a..b {
        best.offer(o, ch, c)?;
    }
    // then every other chunk that may hold a key below the k-th: its box not beyond the k-th
    // distance, and at equality only if its lowest original index is below the k-th key's
    // (all points equal: every distance ties, and this reads only the chunks of low index);
    // 8 boxes at a time as a bit mask
    for (g, lg) in lb.chunks(8).enumerate() {
        let fg = o.first.get(g * 8..).ok_or(RunError::Internal)?;
        let (worst, root) = best.bound();
        let mut bits = mask8(lg, fg, |l, f| {
            l < worst || (l == worst && f.to_bits() <= root)
        });
        // less the window's chunks, read already
        let (g0, g1) = (g * 8, g * 8 + 8);
        let (lo, hi) = (a.max(g0), b.min(g1));
        if lo < hi {
            let span = ((1u32 << (hi - g0)) - 1) & !((1u32 << (lo - g0)) - 1);
            bits &= !span;
        }
        while bits != 0 {
            let j = bits.trailing_zeros() as usize;
            bits &= bits - 1;
            // the k-th key may have come down since the mask was made
            let (worst, root) = best.bound();
            let (l, f) = (lg.get(j).copied(), fg.get(j).map(|v| v.to_bits()));
            if let (Some(l), Some(f)) = (l, f) {
                if l < worst || (l == worst && f <= root) {
                    best.offer(o, g * 8 + j, c)?;
                }
            }
        }
    }
    for (o, key) in out.iter_mut().zip(best.heap.iter().take(k)) {
        *o = *key as u32;
    }
    Ok(k)
}

/// The k smallest keys `(distance bits << 32) | original index` seen so far, in a max-heap.
/// Squared distances are >= +0, so their bit patterns order like their values and the key
/// order is exactly "by distance, ties to the lower index": the k smallest keys are exactly
/// that set, whatever the visiting order.
struct Nearest {
    heap: [u64; MAX_NEIGHBOURS],
    k: usize,
    filled: usize,
    /// The k-th distance once `k` keys are in (`+inf` before).
    worst: f32,
}

impl Nearest {
    /// The k-th distance and the k-th key's original index (`+inf` and `u32::MAX` until `k`
    /// keys are in): a point can enter only below that distance, or at it with a lower index.
    #[inline(always)]
    fn bound(&self) -> (f32, u32) {
        if self.filled < self.k {
            return (f32::INFINITY, u32::MAX);
        }
        (
            self.worst,
            self.heap.first().map_or(u32::MAX, |&r| r as u32),
        )
    }

    /// Offers the points of chunk `ch`.
    #[inline(always)]
    fn offer(&mut self, o: &Ordered<'_>, ch: usize, c: &[f32; 3]) -> Result<(), RunError> {
        let p0 = ch * CHUNK;
        let mut d = [0.0f32; CHUNK];
        let len = o.pts.chunk_dists(p0, c, &mut d);
        let d = d.get(..len).ok_or(RunError::Internal)?;
        if self.filled == self.k && min8(d) > self.worst {
            return Ok(());
        }
        let ix = o.orig.get(p0..p0 + len).ok_or(RunError::Internal)?;
        let heap = self.heap.get_mut(..self.k).ok_or(RunError::Internal)?;
        for (&dj, &ij) in d.iter().zip(ix) {
            let key = ((dj.to_bits() as u64) << 32) | u64::from(ij.to_bits());
            if self.filled < self.k {
                if let Some(h) = heap.get_mut(self.filled) {
                    *h = key;
                }
                self.filled += 1;
                if self.filled == self.k {
                    for i in (0..self.k / 2).rev() {
                        sift_down(heap, i);
                    }
                    self.worst = f32::from_bits((heap.first().copied().unwrap_or(0) >> 32) as u32);
                }
            } else if key < heap.first().copied().unwrap_or(0) {
                if let Some(root) = heap.first_mut() {
                    *root = key;
                }
                sift_down(heap, 0);
                self.worst = f32::from_bits((heap.first().copied().unwrap_or(0) >> 32) as u32);
            }
        }
        Ok(())
    }
}

/// FPS's step on one chunk: `d = min(d, t)` per point; returns the chunk's largest `d`.
/// Branch-free selects (vectorise); min and max are exact, no NaN: inputs are finite.
#[inline(always)]
fn min_update(d: &mut [f32; CHUNK], t: &[f32; CHUNK]) -> f32 {
    let mut mx = [f32::NEG_INFINITY; CHUNK];
    for j in 0..CHUNK {
        let v = if t[j] < d[j] { t[j] } else { d[j] };
        d[j] = v;
        mx[j] = v;
    }
    max8(&mx)
}

/// [`min_update`] on the last, shorter chunk.
fn min_update_tail(d: &mut [f32], t: &[f32; CHUNK]) -> f32 {
    let mut mx = f32::NEG_INFINITY;
    for (d, &t) in d.iter_mut().zip(t.iter()) {
        let v = if t < *d { t } else { *d };
        *d = v;
        mx = if v > mx { v } else { mx };
    }
    mx
}

/// Bit `j` set where `f(a[j], b[j])`, over the common length (at most 8): a full group is
/// one fixed-width compare (a vector compare and a move of its sign bits).
#[inline(always)]
fn mask8(a: &[f32], b: &[f32], f: impl Fn(f32, f32) -> bool) -> u32 {
    if let (Some(a8), Some(b8)) = (a.first_chunk::<8>(), b.first_chunk::<8>()) {
        if a.len() == 8 {
            let mut bits = 0u32;
            for j in 0..8 {
                bits |= u32::from(f(a8[j], b8[j])) << j;
            }
            return bits;
        }
    }
    let mut bits = 0u32;
    for (j, (&x, &y)) in a.iter().zip(b).take(8).enumerate() {
        bits |= u32::from(f(x, y)) << j;
    }
    bits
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

#[cfg(test)]
mod tests;
