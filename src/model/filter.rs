//! EKF predict and update on a packed symmetric covariance (MODEL.md §6).
//!
//! The covariance of an `n`-dimensional state is kept as its lower triangle, row-major:
//! entry `(i, j)`, `i ≥ j`, sits at `i(i+1)/2 + j`, `n(n+1)/2` numbers in all (4,560 for the
//! paper's 95-dimensional state). Appending a landmark appends three rows.
//!
//! **Update order** (the project's choice, used by every path): the visible, mapped landmarks
//! of a step are processed one at a time in slot order (the order in which they were first
//! mapped). Each landmark's `(r, a, e)` is one joint EKF update linearised at the current
//! estimate, computed as three sequential scalar updates `r`, `a`, `e` against that one
//! linearisation ([`joint_update`]):
//! `b_c = P_{c−1} h_cᵀ = P h_cᵀ − Σ_{l<c} b_l (h_c·b_l)/s_l`, `s_c = h_c·b_c + σ_c²`,
//! `ν'_c = ν_c − Σ_{l<c} (h_c·b_l) ν'_l / s_l`, then in one pass over the triangle
//! `P ← P − Σ_c b_c b_cᵀ / s_c` (three fused multiply-adds per entry, in the order `c = 0, 1, 2`)
//! and `x ← x + Σ_c b_c ν'_c / s_c`. In exact arithmetic this is the joint update with
//! `S = H P Hᵀ + R`; the fused pass reads and writes `P` once per landmark instead of three times.

use super::kernel::{Landmark, BLOCK_ROWS};
use super::orbit::{motion_jacobian, step_pose, POSE};
use super::params::{wrap, Params, Real};
use super::sensor::{jacobian_of, sight};

/// Offset of row `i` in the packed triangle.
#[inline]
pub fn row(i: usize) -> usize {
    i * (i + 1) / 2
}

/// Packed index of `(i, j)`, either order.
#[inline]
pub fn at(i: usize, j: usize) -> usize {
    if i >= j {
        row(i) + j
    } else {
        row(j) + i
    }
}

/// Numbers in a packed `n × n` triangle.
#[inline]
pub fn packed_len(n: usize) -> usize {
    n * (n + 1) / 2
}

/// Entries per vector chunk of the padded layout: a row of it is a whole number of chunks.
pub const PAD: usize = 8;

/// Where each row of a packed lower triangle starts. Row `i` holds entries `(i, 0..=i)` and is
/// `width(i) ≥ i + 1` entries long: exactly `i + 1` in the canonical layout (`i(i+1)/2 + j`,
/// the interchange form of every covariance), rounded up to a multiple of [`PAD`] in the padded
/// layout the CPU rollouts use, so that their vector loops have no scalar tails. Entries past
/// the diagonal of a padded row are scratch: updated along with the row, never read.
#[derive(Clone, Debug, PartialEq, Eq)]
pub struct Layout {
    start: Vec<usize>,
    max_width: usize,
    /// Every row's width is a multiple of [`PAD`] (set where the layout is built).
    padded: bool,
}

impl Layout {
    /// The canonical packed triangle of an `n × n` matrix.
    pub fn canonical(n: usize) -> Self {
        Layout {
            start: (0..=n).map(row).collect(),
            max_width: n,
            // Row 0 has width 1: padded only when there are no rows.
            padded: n == 0,
        }
    }

    /// The padded triangle: row widths rounded up to a multiple of [`PAD`].
    pub fn padded(n: usize) -> Self {
        let mut start = vec![0; n + 1];
        for i in 0..n {
            start[i + 1] = start[i] + (i + 1).div_ceil(PAD) * PAD;
        }
        Layout {
            start,
            max_width: n.div_ceil(PAD) * PAD,
            padded: true,
        }
    }

    /// Matrix dimension.
    pub fn n(&self) -> usize {
        self.start.len() - 1
    }

    /// Numbers stored.
    pub fn len(&self) -> usize {
        self.start[self.n()]
    }

    /// Whether the matrix is 0 × 0.
    pub fn is_empty(&self) -> bool {
        self.n() == 0
    }

    /// Offset of row `i`.
    #[inline]
    pub fn row(&self, i: usize) -> usize {
        self.start[i]
    }

    /// Stored width of row `i`.
    #[inline]
    pub fn width(&self, i: usize) -> usize {
        self.start[i + 1] - self.start[i]
    }

    /// Rows from `i` on that share row `i`'s width, at most [`BLOCK_ROWS`]: the block the
    /// kernels take at once (a group of 8 in the padded layout, one row in the canonical).
    pub fn block(&self, i: usize) -> usize {
        let width = self.width(i);
        let mut m = 1;
        while m < BLOCK_ROWS && i + m < self.n() && self.width(i + m) == width {
            m += 1;
        }
        m
    }

    /// Where each row starts, and the end of the last (`n + 1` offsets).
    pub fn starts(&self) -> &[usize] {
        &self.start
    }

    /// Whether every row's width is a multiple of [`PAD`] (the padded layout, or a canonical
    /// one of no rows).
    pub fn is_padded(&self) -> bool {
        debug_assert_eq!(
            self.padded,
            (0..self.n()).all(|i| self.width(i).is_multiple_of(PAD))
        );
        self.padded
    }

    /// The widest row: the length the gain vectors need.
    pub fn max_width(&self) -> usize {
        self.max_width
    }

    /// Offset of `(i, j)`, either order.
    #[inline]
    pub fn at(&self, i: usize, j: usize) -> usize {
        if i >= j {
            self.start[i] + j
        } else {
            self.start[j] + i
        }
    }

    /// Copies a canonical triangle into `out` (this layout's [`Layout::len`] numbers),
    /// padding set to zero.
    pub fn load<T: Real>(&self, canonical: &[T], out: &mut [T]) {
        assert_eq!(
            out.len(),
            self.len(),
            "covariance buffer of the wrong length"
        );
        for i in 0..self.n() {
            let (r, w) = (self.start[i], self.width(i));
            out[r..=r + i].copy_from_slice(&canonical[row(i)..=row(i) + i]);
            out[r + i + 1..r + w].fill(T::zero());
        }
    }
}

/// State index of the first coordinate of landmark slot `slot`.
#[inline]
pub fn slot_base(slot: usize) -> usize {
    POSE + 3 * slot
}

/// `P ← F P Fᵀ + Q` with `F = I + g e_φᵀ` on the position rows (Eq. 30); only pose rows and
/// columns change. `g` is [`motion_jacobian`] at the heading before the step.
pub fn predict_cov<T: Real>(p: &mut [T], layout: &Layout, g: [T; 3], q: &[T; 5]) {
    let l = layout;
    let p33 = p[l.row(3) + 3];
    // The position block first: it reads row φ before row φ changes.
    for i in 0..3 {
        for j in 0..=i {
            let upd = g[i] * p[l.at(3, j)] + g[j] * p[l.at(i, 3)] + g[i] * g[j] * p33;
            p[l.row(i) + j] = p[l.row(i) + j] + upd;
        }
    }
    // Rows φ, θ and the landmarks against the position columns.
    for i in 3..l.n() {
        let r = l.row(i);
        let pi3 = p[r + 3];
        for j in 0..3 {
            p[r + j] = p[r + j] + g[j] * pi3;
        }
    }
    for (k, &qk) in q.iter().enumerate() {
        p[l.row(k) + k] = p[l.row(k) + k] + qk;
    }
}

/// The mean and covariance prediction of one step (MODEL.md §6).
pub fn predict<T: Real>(params: &Params<T>, x: &mut [T], p: &mut [T], layout: &Layout, omega: T) {
    let g = motion_jacobian(params, x[3]);
    step_pose(params, x, omega);
    predict_cov(p, layout, g, &params.q);
}

/// Scratch length [`joint_update`] needs for `layout`: 3 gain vectors, each as long as
/// the widest row (so that in an [`Aligned`](super::kernel::Aligned) scratch every one of
/// them starts on a cache line).
pub fn landmark_scratch(layout: &Layout) -> usize {
    3 * layout.max_width()
}

/// `Σ_k h_k v[idx_k]` over the 8 entries a landmark's `H` row touches.
#[inline(always)]
pub(super) fn dot8<T: Real>(h: &[T; 8], idx: &[usize; 8], v: &[T]) -> T {
    let mut acc = T::zero();
    for k in 0..8 {
        acc = h[k].mul_add(v[idx[k]], acc);
    }
    acc
}

/// `b_c[i] = Σ_k h_c[k] P(i, idx_k)` for the three rows of `h`, into `bs` (3 vectors at
/// stride `w`, zero past `n`), a block of up to 8 rows of one width at a time
/// ([`Kernels::project_block`](super::kernel::Kernels::project_block)); the pose rows, which
/// do not hold all five pose columns, one entry at a time. The landmark's columns are read
/// along its own rows above them, inside each row below them, and entry by entry in a block
/// that holds them.
#[inline(always)]
fn project<T: Real>(p: &[T], layout: &Layout, idx: &[usize; 8], h: &[[T; 8]; 3], bs: &mut [T]) {
    let (n, w) = (layout.n(), layout.max_width());
    for i in 0..POSE.min(n) {
        let v: [T; 8] = std::array::from_fn(|k| p[layout.at(i, idx[k])]);
        for (c, hc) in h.iter().enumerate() {
            let mut acc = T::zero();
            for k in 0..8 {
                acc = hc[k].mul_add(v[k], acc);
            }
            bs[c * w + i] = acc;
        }
    }
    let base = idx[POSE];
    let mut i = POSE;
    while i < n {
        let (width, m) = (layout.width(i), layout.block(i));
        let mut mixed = [[T::zero(); BLOCK_ROWS]; 3];
        let lm = if i >= base + 3 {
            Landmark::InRows(base)
        } else if i + m <= base {
            Landmark::Given([0, 1, 2].map(|c| &p[layout.row(base + c) + i..][..m]))
        } else {
            for (c, col) in mixed.iter_mut().enumerate() {
                for (q, v) in col[..m].iter_mut().enumerate() {
                    *v = p[layout.at(i + q, base + c)];
                }
            }
            Landmark::Given([&mixed[0][..], &mixed[1][..], &mixed[2][..]])
        };
        let b = T::project_block(p, (layout.row(i), width, m), lm, h);
        for (c, bc) in b.iter().enumerate() {
            bs[c * w + i..c * w + i + m].copy_from_slice(&bc[..m]);
        }
        i += m;
    }
    for c in 0..3 {
        bs[c * w + n..(c + 1) * w].fill(T::zero());
    }
}

/// The sequential-scalar corrections of one landmark's update, in place on the projections
/// `bs` (3 vectors of `n` at stride `w`): `b_c −= b_l (h_c·b_l)/s_l` for `l < c`, the
/// innovations `nu` alike; returns `s_c = h_c·b_c + var_c`. Shared by [`joint_update`] and the
/// blocked update (`super::blocked`), so both give the same bits.
#[inline(always)]
pub(super) fn scalar_chain<T: Real>(
    bs: &mut [T],
    w: usize,
    n: usize,
    h: &[[T; 8]; 3],
    idx: &[usize; 8],
    var: &[T; 3],
    nu: &mut [T; 3],
) -> [T; 3] {
    let mut s = [T::zero(); 3];
    for c in 0..3 {
        let (done, rest) = bs.split_at_mut(c * w);
        let bc = &mut rest[..n];
        for l in 0..c {
            let bl = &done[l * w..l * w + n];
            let coef = dot8(&h[c], idx, bl) / s[l];
            for (b, &v) in bc.iter_mut().zip(bl) {
                *b = (-coef).mul_add(v, *b);
            }
            nu[c] = (-coef).mul_add(nu[l], nu[c]);
        }
        s[c] = dot8(&h[c], idx, bc) + var[c];
    }
    s
}

crate::simd::multiversioned! {
    /// One landmark's joint update (see the module docs) with the `H` rows `h` of `(r, a, e)` over
    /// the pose and the landmark slot at `base`. `scratch` has [`landmark_scratch`] entries.
    /// With `mean = Some((x, ν))` the mean moves by the innovations `ν = z − ẑ`.
    ///
    /// Per entry the arithmetic is fixed (and mirrored by `shaders/filter.wgsl`):
    /// `b_c[i] = fma(h_c7, P(i, idx_7), … fma(h_c0, P(i, idx_0), 0))`, then for `l < c`
    /// `b_c[i] = fma(−coef_cl, b_l[i], b_c[i])`, then the rank-3 pass of
    /// [`Kernels`](super::kernel::Kernels). How the loops are blocked does not change a bit.
    ///
    /// The whole update is compiled also for AVX2 + FMA and for AVX-512 and the version for this
    /// CPU runs ([`Simd::detected`](crate::simd::Simd::detected)): in a build for the baseline the scalar `mul_add`s of the
    /// corrections and of the mean are then FMA instructions, not libm calls (same bits).
    pub fn joint_update<T: Real>(
        p: &mut [T],
        layout: &Layout,
        base: usize,
        h: &[[T; 8]; 3],
        var: &[T; 3],
        scratch: &mut [T],
        mean: Option<(&mut [T], [T; 3])>,
    ) => joint_update_body
}

/// The body of [`joint_update`], inlined into each version.
#[inline(always)]
fn joint_update_body<T: Real>(
    p: &mut [T],
    layout: &Layout,
    base: usize,
    h: &[[T; 8]; 3],
    var: &[T; 3],
    scratch: &mut [T],
    mean: Option<(&mut [T], [T; 3])>,
) {
    let n = layout.n();
    assert!(
        base >= POSE && base + 3 <= n,
        "landmark slot inside the state"
    );
    let w = layout.max_width();
    let idx = [0, 1, 2, 3, 4, base, base + 1, base + 2];
    let bs = &mut scratch[..3 * w];
    project(p, layout, &idx, h, bs);
    let mut nu = mean.as_ref().map_or([T::zero(); 3], |m| m.1);
    let s = scalar_chain(bs, w, n, h, &idx, var, &mut nu);
    let inv = s.map(|v| T::one() / v);
    let (b0, rest) = bs.split_at(w);
    let (b1, b2) = rest.split_at(w);
    let coef = |i: usize| [-(b0[i] * inv[0]), -(b1[i] * inv[1]), -(b2[i] * inv[2])];
    // The pass, a block of rows of one width at a time (groups of 8 in the padded layout).
    let mut i = 0;
    while i < n {
        let (width, m) = (layout.width(i), layout.block(i));
        let c: [[T; 3]; BLOCK_ROWS] =
            std::array::from_fn(|q| if q < m { coef(i + q) } else { [T::zero(); 3] });
        let r = layout.row(i);
        T::rank3_block(
            &mut p[r..r + m * width],
            width,
            &c[..m],
            [&b0[..width], &b1[..width], &b2[..width]],
        );
        i += m;
    }
    if let Some((x, _)) = mean {
        for (c, b) in [&b0[..n], &b1[..n], &b2[..n]].into_iter().enumerate() {
            let gain = nu[c] * inv[c];
            for (xi, &bi) in x.iter_mut().zip(b) {
                *xi = bi.mul_add(gain, *xi);
            }
        }
    }
}

/// Updates the filter with measurement `z = (r, a, e)` of the landmark in `slot`, linearised
/// at the current estimate, azimuth innovation wrapped to `(−π, π]` ([`joint_update`]).
pub fn measurement_update<T: Real>(
    params: &Params<T>,
    x: &mut [T],
    p: &mut [T],
    layout: &Layout,
    slot: usize,
    z: [T; 3],
    scratch: &mut [T],
) {
    let base = slot_base(slot);
    let s = sight(params, x, [x[base], x[base + 1], x[base + 2]]);
    let h = jacobian_of(params, &s);
    let zhat = s.z(x[4]);
    let nu = [z[0] - zhat[0], wrap(z[1] - zhat[1]), z[2] - zhat[2]];
    joint_update(p, layout, base, &h, &params.r, scratch, Some((x, nu)));
}

/// `trace(P)`, summed in index order.
pub fn trace<T: Real>(p: &[T], layout: &Layout) -> T {
    let mut t = T::zero();
    for i in 0..layout.n() {
        t = t + p[layout.row(i) + i];
    }
    t
}

/// Unpacks to a dense symmetric matrix (tests, NEES, Cholesky).
pub fn unpack(p: &[f64], n: usize) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_fn(n, n, |i, j| p[at(i, j)])
}

/// Packs the lower triangle of a dense square matrix (canonical layout), the inverse of
/// [`unpack`] for a symmetric one.
pub fn pack(m: &nalgebra::DMatrix<f64>) -> Vec<f64> {
    let n = m.nrows();
    (0..n)
        .flat_map(|i| (0..=i).map(move |j| m[(i, j)]))
        .collect()
}

#[cfg(test)]
mod tests;
