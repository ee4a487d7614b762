//! Blocked landmark updates: the landmarks seen at one step applied `B` at a time with the
//! bits of one at a time (docs/MODEL-DECISIONS.md §"Filter (§6)", the bullet "Blocked
//! landmark updates: one order for every kernel"; the GPU's panel kernel follows the same
//! text).
//!
//! Per block `ℓ_1 … ℓ_B`:
//! 1. the *panel*: the `5 + 3B` columns the block's `H` rows touch (the pose's 5, each
//!    landmark's 3), copied aside for every row `i < n`;
//! 2. for `k = 1 … B` in order: the projection `b_c = P h_cᵀ` from the panel (the chain of
//!    [`joint_update`](super::filter::joint_update)), the scalar chain (corrections, `s_c`,
//!    `1/s_c`, in sampled mode the innovations and the mean), then ℓ_k's rank-3 step on the
//!    panel columns still to be read (pose and `ℓ_{k+1} … ℓ_B`), each computed for its
//!    *stored* entry `(q, j)`, `q ≥ j`, exactly as the pass computes it;
//! 3. the pass over the stored triangle: every entry gets the `B` rank-3 steps in order, three
//!    fused multiply-adds each, in one sweep with the gains of every landmark loaded once per
//!    chunk of the row (the traffic of `P` once per block), or, for `f64` with AVX2 and FMA or
//!    AVX-512, in the kernels of [`super::pairs`] (register tiles, or landmark pairs: many
//!    independent FMA chains, measured faster).
//!
//! For `f64` with AVX2 and FMA (or AVX-512) in the padded layout, steps 1 and 2 run *lazily*,
//! in the kernel of [`super::sweep`]: no panel is gathered, and landmark ℓ_k's one sweep over
//! the rows gives the pose's columns ℓ_{k−1}'s step (kept in the panel, which ℓ_1's sweep fills
//! from `P`), gives ℓ_k's three columns, read from `P`, the steps of `ℓ_1 … ℓ_{k−1}` in
//! order (and does not keep them: no later landmark reads them), and forms the projection from
//! the eight values. Each entry gets the same operations in the same order as in the panel,
//! only later: the same bits, with the panel's stores and loads of the landmark columns and
//! the separate gather gone.
//!
//! So every stored entry sees the fused multiply-adds of `B` single updates with the same
//! operands in the same order: any `B` gives the bits of `B = 1`, which is
//! [`joint_update`](super::filter::joint_update) (`tests::blocks_have_the_bits_of_single_updates`).
//! The block size is the caller's choice ([`block_for`] gives the measured best per SIMD
//! level), never part of the result.

use super::filter::{scalar_chain, Layout};
use super::orbit::POSE;
use super::params::Real;
use crate::simd::Simd;

/// The largest block [`joint_update_block`] takes (and `CESLAM_LANDMARK_BLOCK` may ask for).
pub const MAX_BLOCK: usize = 8;

/// The block size measured fastest at `simd` (docs/PERFORMANCE.md, "Blocked landmark
/// updates" and, for blocks of 6 with AVX2, "Register tiles for the AVX2 pass"): the bits are
/// the same for every size. AVX-512 keeps the 4 measured on Zen 5 (blocks above 4 were not
/// measured there).
pub fn block_for(simd: Simd) -> usize {
    match simd {
        Simd::Portable => 1,
        Simd::Avx2Fma => 6,
        Simd::Avx512 => 4,
    }
}

/// Scratch length [`joint_update_block`] needs for `layout` and blocks of up to `block`
/// landmarks: the panel's `5 + 3·block` columns, the `3·block` gain vectors and the `3·block`
/// coefficient vectors, each as long as the widest row (so that in an
/// [`Aligned`](super::kernel::Aligned) scratch each starts on a cache line in the padded
/// layout).
pub fn block_scratch(layout: &Layout, block: usize) -> usize {
    (POSE + 9 * block) * layout.max_width()
}

/// How the block's `H` rows are found.
pub enum Linearise<'a, T> {
    /// Known up front, one per landmark of the block (the expected rollout's: no mean moves).
    Given(&'a [[[T; 8]; 3]]),
    /// At the current mean `x`, which every landmark's update moves before the next one is
    /// linearised (the sampled rollout's): `at(k, x)` gives landmark `k`'s `H` rows and its
    /// innovation `ν = z − ẑ(x)`.
    AtMean(&'a mut [T], &'a mut AtMean<'a, T>),
}

/// The linearisation of [`Linearise::AtMean`]: landmark `k` of the block at mean `x` gives its
/// `H` rows and innovation.
pub type AtMean<'a, T> = dyn FnMut(usize, &[T]) -> ([[T; 8]; 3], [T; 3]) + 'a;

/// The joint updates of the landmarks at slot bases `bases` (1 to [`MAX_BLOCK`] of them, in
/// the order single updates would take them), with measurement variances `var`, as one block
/// (see the module docs). `scratch` has [`block_scratch`]`(layout, bases.len())` entries or
/// more. Runs the version compiled for this CPU's level ([`Simd::detected`]).
pub fn joint_update_block<T: Real>(
    p: &mut [T],
    layout: &Layout,
    bases: &[usize],
    var: &[T; 3],
    scratch: &mut [T],
    lin: Linearise<'_, T>,
) {
    joint_update_block_on(Simd::detected(), p, layout, bases, var, scratch, lin);
}

/// [`joint_update_block`] in the version for `simd`, capped at this CPU's level (any `simd`
/// is safe; tests run every level the CPU has).
pub fn joint_update_block_on<T: Real>(
    simd: Simd,
    p: &mut [T],
    layout: &Layout,
    bases: &[usize],
    var: &[T; 3],
    scratch: &mut [T],
    lin: Linearise<'_, T>,
) {
    /// The AVX-512 version.
    ///
    /// # Safety
    /// The CPU must have AVX-512F, AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx512f,avx2,fma")]
    unsafe fn avx512<T: Real>(
        p: &mut [T],
        l: &Layout,
        b: &[usize],
        v: &[T; 3],
        s: &mut [T],
        lin: Linearise<'_, T>,
    ) {
        body(Simd::Avx512, p, l, b, v, s, lin);
    }
    /// The AVX2 + FMA version.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn fma<T: Real>(
        p: &mut [T],
        l: &Layout,
        b: &[usize],
        v: &[T; 3],
        s: &mut [T],
        lin: Linearise<'_, T>,
    ) {
        body(Simd::Avx2Fma, p, l, b, v, s, lin);
    }
    match simd.min(Simd::detected()) {
        // SAFETY: the CPU has the level's instructions (capped at the detected level).
        #[cfg(target_arch = "x86_64")]
        Simd::Avx512 => unsafe { avx512(p, layout, bases, var, scratch, lin) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        Simd::Avx2Fma => unsafe { fma(p, layout, bases, var, scratch, lin) },
        _ => body(Simd::Portable, p, layout, bases, var, scratch, lin),
    }
}

/// The body of [`joint_update_block_on`], inlined into each version.
#[inline(always)]
fn body<T: Real>(
    simd: Simd,
    p: &mut [T],
    layout: &Layout,
    bases: &[usize],
    var: &[T; 3],
    scratch: &mut [T],
    mut lin: Linearise<'_, T>,
) {
    let (n, w, nb) = (layout.n(), layout.max_width(), bases.len());
    assert!(
        (1..=MAX_BLOCK).contains(&nb),
        "1 to {MAX_BLOCK} landmarks per block"
    );
    assert!(
        bases.iter().all(|&b| b >= POSE && b + 3 <= n),
        "landmark slots inside the state"
    );
    if let Linearise::Given(h) = &lin {
        assert_eq!(h.len(), nb, "one H per landmark of the block");
    }
    let cols = POSE + 3 * nb;
    let (panel, rest) = scratch.split_at_mut(cols * w);
    let (gains, rest) = rest.split_at_mut(3 * nb * w);
    let coef = &mut rest[..3 * nb * w];
    // The state column of panel column `m`.
    let column = |m: usize| {
        if m < POSE {
            m
        } else {
            bases[(m - POSE) / 3] + (m - POSE) % 3
        }
    };
    // 1. The panel: column `m` holds `P(i, column(m))` for `i < n`, read row by row (each row's
    // entries of the block's columns lie on one or a few cache lines).
    let state: [usize; POSE + 3 * MAX_BLOCK] =
        std::array::from_fn(|m| if m < cols { column(m) } else { 0 });
    let starts = layout.starts();
    // With the lazy sweep (the module docs) there is no gather: the sweeps read `P` itself,
    // and the first fills the pose's columns of the panel.
    let lazy = layout.is_padded() && T::has_sweep_rows(simd);
    if !lazy {
        for (m, &sc) in state[..cols].iter().enumerate() {
            // Rows above the column's own: their stored entries `(sc, i)` are row `sc`'s
            // first.
            panel[m * w..m * w + sc].copy_from_slice(&p[starts[sc]..starts[sc] + sc]);
        }
        // From the diagonal down: the stored entry `(i, sc)` of each row, row by row (a column
        // at a time touched a new cache line per entry: a quarter of this function's time at 30
        // landmarks). The columns in increasing state order, so that row `i`'s are a prefix
        // (those with `sc ≤ i`), found by one pointer moving down with `i`.
        let mut order: [(usize, usize); POSE + 3 * MAX_BLOCK] = [(0, 0); POSE + 3 * MAX_BLOCK];
        for (m, o) in order[..cols].iter_mut().enumerate() {
            *o = (state[m], m * w);
        }
        order[..cols].sort_unstable();
        let mut reach = 0;
        for i in 0..n {
            while reach < cols && order[reach].0 <= i {
                reach += 1;
            }
            let row = &p[starts[i]..starts[i + 1]];
            for &(sc, at) in &order[..reach] {
                panel[at + i] = row[sc];
            }
        }
    }
    let mut inv = [[T::zero(); 3]; MAX_BLOCK];
    for k in 0..nb {
        let (h, mut nu) = match &mut lin {
            Linearise::Given(h) => (h[k], [T::zero(); 3]),
            Linearise::AtMean(x, at) => at(k, x),
        };
        let base = bases[k];
        let idx = [0, 1, 2, 3, 4, base, base + 1, base + 2];
        if lazy {
            // The pose's steps of landmark `k − 1`, landmark `k`'s columns brought up to date,
            // and the projection, in one sweep (the module docs).
            lazy_sweep(simd, k, p, layout, panel, base, &h, gains, coef);
        }
        let bs = &mut gains[3 * k * w..3 * (k + 1) * w];
        // The projection from the panel: the pose columns, then the landmark's.
        if !lazy {
            let pc: [&[T]; 8] = std::array::from_fn(|t| {
                let m = if t < POSE { t } else { POSE + 3 * k + t - POSE };
                &panel[m * w..m * w + n]
            });
            // The three components' chains side by side, each panel entry read once.
            let (b0, rest) = bs.split_at_mut(w);
            let (b1, b2) = rest.split_at_mut(w);
            for i in 0..n {
                let mut acc = [T::zero(); 3];
                for t in 0..8 {
                    let v = pc[t][i];
                    for (a, hc) in acc.iter_mut().zip(h.iter()) {
                        *a = hc[t].mul_add(v, *a);
                    }
                }
                (b0[i], b1[i], b2[i]) = (acc[0], acc[1], acc[2]);
            }
            for bc in [b0, b1, b2] {
                bc[n..].fill(T::zero());
            }
        }
        // The scalar chain of `filter::joint_update`.
        let s = scalar_chain(bs, w, n, &h, &idx, var, &mut nu);
        inv[k] = s.map(|v| T::one() / v);
        let iv = inv[k];
        let b: [&[T]; 3] = std::array::from_fn(|c| &bs[c * w..c * w + n]);
        if let Linearise::AtMean(x, _) = &mut lin {
            for (c, bc) in b.iter().enumerate() {
                let gain = nu[c] * iv[c];
                for (xi, &bi) in x.iter_mut().zip(bc.iter()) {
                    *xi = bi.mul_add(gain, *xi);
                }
            }
        }
        // The rank-3 coefficient vectors `c_c[q] = −(b_c[q]·(1/s_c))`, for the panel below and
        // the pass.
        for (c, bc) in b.iter().enumerate() {
            for (cq, &bq) in coef[(3 * k + c) * w..][..n].iter_mut().zip(bc.iter()) {
                *cq = -(bq * iv[c]);
            }
        }
        // The panel columns still to be read get this landmark's step, entry by stored entry.
        if k + 1 < nb && !lazy {
            let cv: [&[T]; 3] = std::array::from_fn(|c| &coef[(3 * k + c) * w..][..n]);
            let coef = |q: usize| -> [T; 3] { std::array::from_fn(|c| cv[c][q]) };
            for m in (0..POSE).chain(POSE + 3 * (k + 1)..cols) {
                let sc = column(m);
                let col = &mut panel[m * w..m * w + n];
                // Rows above the column's own: the stored entry is `(sc, i)`.
                let cq = coef(sc);
                // (Zipped iterators, not indices: without bounds checks these loops vectorise.)
                let (above, below) = col.split_at_mut(sc);
                let bq = b[0][..sc].iter().zip(&b[1][..sc]).zip(&b[2][..sc]);
                for (e, ((&b0, &b1), &b2)) in above.iter_mut().zip(bq) {
                    *e = cq[2].mul_add(b2, cq[1].mul_add(b1, cq[0].mul_add(b0, *e)));
                }
                // From the diagonal down: the stored entry is `(i, sc)`.
                let u = [b[0][sc], b[1][sc], b[2][sc]];
                let cs = cv[0][sc..].iter().zip(&cv[1][sc..]).zip(&cv[2][sc..]);
                for (e, ((&c0, &c1), &c2)) in below.iter_mut().zip(cs) {
                    *e = c2.mul_add(u[2], c1.mul_add(u[1], c0.mul_add(u[0], *e)));
                }
            }
        }
    }
    // 3. The pass over the stored triangle, the block's steps in order per entry: in the
    // kernel of `super::pairs` where this type and level have one, else in one sweep.
    let (gains, coef) = (&*gains, &*coef);
    if layout.is_padded() {
        let u: [&[T]; 3 * MAX_BLOCK] =
            std::array::from_fn(|m| &gains[m.min(3 * nb - 1) * w..][..w]);
        let c: [&[T]; 3 * MAX_BLOCK] = std::array::from_fn(|m| &coef[m.min(3 * nb - 1) * w..][..w]);
        if T::rank3_pairs_on(simd, p, layout.starts(), &u[..3 * nb], &c[..3 * nb], nb) {
            return;
        }
    }
    match nb {
        1 => pass::<T, 1>(p, layout, gains, coef),
        2 => pass::<T, 2>(p, layout, gains, coef),
        3 => pass::<T, 3>(p, layout, gains, coef),
        4 => pass::<T, 4>(p, layout, gains, coef),
        5 => pass::<T, 5>(p, layout, gains, coef),
        6 => pass::<T, 6>(p, layout, gains, coef),
        7 => pass::<T, 7>(p, layout, gains, coef),
        _ => pass::<T, 8>(p, layout, gains, coef),
    }
}

/// Landmark `k`'s lazy sweep (step 2 in the module docs, in the kernel of [`super::sweep`]):
/// its gain vectors into `gains` (after those of landmarks `0 … k − 1`), their padding zeroed.
/// Only for a type and level with that kernel
/// ([`Kernels::has_sweep_rows`](super::kernel::Kernels::has_sweep_rows)) and the padded layout.
#[allow(
    clippy::too_many_arguments,
    reason = "the block's operands, split for the borrow checker"
)]
#[inline(always)]
fn lazy_sweep<T: Real>(
    simd: Simd,
    k: usize,
    p: &[T],
    layout: &Layout,
    panel: &mut [T],
    base: usize,
    h: &[[T; 8]; 3],
    gains: &mut [T],
    coef: &[T],
) {
    let (n, w) = (layout.n(), layout.max_width());
    let (done, rest) = gains.split_at_mut(3 * k * w);
    let out = &mut rest[..3 * w];
    let pose = &mut panel[..POSE * w];
    let ran = match k {
        0 => sweep_k::<T, 0>(simd, p, layout, pose, base, h, done, coef, out),
        1 => sweep_k::<T, 1>(simd, p, layout, pose, base, h, done, coef, out),
        2 => sweep_k::<T, 2>(simd, p, layout, pose, base, h, done, coef, out),
        3 => sweep_k::<T, 3>(simd, p, layout, pose, base, h, done, coef, out),
        4 => sweep_k::<T, 4>(simd, p, layout, pose, base, h, done, coef, out),
        5 => sweep_k::<T, 5>(simd, p, layout, pose, base, h, done, coef, out),
        6 => sweep_k::<T, 6>(simd, p, layout, pose, base, h, done, coef, out),
        _ => sweep_k::<T, 7>(simd, p, layout, pose, base, h, done, coef, out),
    };
    assert!(ran, "a sweep kernel for this type and level");
    for c in 0..3 {
        out[c * w + n..(c + 1) * w].fill(T::zero());
    }
}

/// [`lazy_sweep`] for landmark `K` of the block: its operands (`done` and `coef` hold the
/// gains and coefficients of landmarks `0 … K − 1`, `pose` the panel's pose columns) gathered
/// for [`super::sweep::Rows`]; returns whether a kernel ran.
#[allow(
    clippy::too_many_arguments,
    reason = "the block's operands, split for the borrow checker"
)]
#[inline(always)]
fn sweep_k<T: Real, const K: usize>(
    simd: Simd,
    p: &[T],
    layout: &Layout,
    pose: &mut [T],
    base: usize,
    h: &[[T; 8]; 3],
    done: &[T],
    coef: &[T],
    out: &mut [T],
) -> bool {
    let w = layout.max_width();
    let bj: [[&[T]; 3]; K] =
        std::array::from_fn(|j| std::array::from_fn(|c| &done[(3 * j + c) * w..][..w]));
    let cj: [[&[T]; 3]; K] =
        std::array::from_fn(|j| std::array::from_fn(|c| &coef[(3 * j + c) * w..][..w]));
    // Per column: the pose's `b_{K−1}[c][m]` and `c_{K−1}[c][m]`, the landmark's `b_j[c][sc]`
    // and `c_j[c][sc]`.
    let last =
        |v: &[[&[T]; 3]; K], m: usize, c: usize| if K > 0 { v[K - 1][c][m] } else { T::zero() };
    let pu: [[T; 3]; POSE] = std::array::from_fn(|m| std::array::from_fn(|c| last(&bj, m, c)));
    let pq: [[T; 3]; POSE] = std::array::from_fn(|m| std::array::from_fn(|c| last(&cj, m, c)));
    let at = |v: &[[&[T]; 3]; K]| -> [[[T; 3]; 3]; K] {
        std::array::from_fn(|j| std::array::from_fn(|r| std::array::from_fn(|c| v[j][c][base + r])))
    };
    let (lu, lc) = (at(&bj), at(&cj));
    let mut it = pose.chunks_exact_mut(w);
    let mut pc: [&mut [T]; POSE] = std::array::from_fn(|_| it.next().expect("the pose's columns"));
    let (o0, rest) = out.split_at_mut(w);
    let (o1, o2) = rest.split_at_mut(w);
    let mut o = [o0, o1, o2];
    let rows = super::sweep::Rows {
        h,
        base,
        bj: &bj,
        cj: &cj,
        pu: &pu,
        pq: &pq,
        lu: &lu,
        lc: &lc,
        p,
        layout,
    };
    T::sweep_rows_on::<K>(simd, &rows, &mut pc, &mut o, w)
}

/// Columns per tile of [`pass`]: the block's `3B` gain vectors over one tile (12 KB for
/// `f64` at `B = 4`, 18 KB at `B = 6`) stay in L1 while the rows stream past them.
const TILE: usize = 128;

/// Every stored entry `p` of row `q`, column `j` (padding included) gets, for `k = 0 … B−1`,
/// `p ← fma(c₂, u₂[j], fma(c₁, u₁[j], fma(c₀, u₀[j], p)))` with `u_c = b^k_c` and
/// `c_c = −(b^k_c[q]·(1/s^k_c))` (read from the block's coefficient vectors `coef`, formed
/// once per landmark): the rank-3 pass of [`Kernels`](super::kernel::Kernels),
/// `B` at once, the `3B` coefficients of a row held in registers and each chunk of the row
/// loaded and stored once. Tiles of [`TILE`] columns (a multiple of 8, so that the rows
/// above a tile's first column end before it in both layouts) for wide covariances.
#[inline(always)]
fn pass<T: Real, const B: usize>(p: &mut [T], layout: &Layout, gains: &[T], coef: &[T]) {
    let (n, w) = (layout.n(), layout.max_width());
    let u: [[&[T]; 3]; B] =
        std::array::from_fn(|k| std::array::from_fn(|c| &gains[(3 * k + c) * w..][..w]));
    let cv: [[&[T]; 3]; B] =
        std::array::from_fn(|k| std::array::from_fn(|c| &coef[(3 * k + c) * w..][..n]));
    let mut j0 = 0;
    while j0 < n {
        let j1 = j0 + TILE;
        for q in j0..n {
            let (r, width) = (layout.row(q), layout.width(q));
            let end = width.min(j1);
            let c: [[T; 3]; B] = std::array::from_fn(|k| cv[k].map(|v| v[q]));
            let row = &mut p[r + j0..r + end];
            let uw: [[&[T]; 3]; B] = std::array::from_fn(|k| u[k].map(|v| &v[j0..end]));
            for (j, e) in row.iter_mut().enumerate() {
                let mut v = *e;
                for k in 0..B {
                    v = c[k][0].mul_add(uw[k][0][j], v);
                    v = c[k][1].mul_add(uw[k][1][j], v);
                    v = c[k][2].mul_add(uw[k][2][j], v);
                }
                *e = v;
            }
        }
        j0 = j1;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::filter::{joint_update, landmark_scratch, pack, slot_base};
    use crate::model::kernel::Aligned;
    use rand::{Rng, SeedableRng};

    /// A random SPD packed triangle `A Aᵀ + n I` (canonical layout).
    fn random_spd(n: usize, rng: &mut impl Rng) -> Vec<f64> {
        let a = nalgebra::DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
        pack(&(&a * a.transpose() + nalgebra::DMatrix::identity(n, n) * (n as f64)))
    }

    /// `H` rows and innovation of landmark `k` at mean `x`: random numbers moved by the mean,
    /// so that the next landmark's linearisation depends on the previous update's mean.
    fn at_mean<T: Real>(
        hs: &[[[T; 8]; 3]],
        k: usize,
        base: usize,
        x: &[T],
    ) -> ([[T; 8]; 3], [T; 3]) {
        let shift = T::of(0.01) * (x[0] + x[base]);
        let h = hs[k].map(|r| r.map(|v| v + shift));
        let nu = [
            T::of(0.3) - x[1] * T::of(0.1),
            T::of(-0.2) + shift,
            x[base + 1] * T::of(0.05),
        ];
        (h, nu)
    }

    fn case<T: Real>(simd: Simd, of: impl Fn(f64) -> T, rng: &mut impl Rng) {
        for landmarks in [10usize, 30, 31, 60, 100] {
            let n = POSE + 3 * landmarks;
            let canonical: Vec<T> = random_spd(n, rng).into_iter().map(&of).collect();
            let var = [of(0.3), of(0.2), of(0.5)];
            for nb in 1..=MAX_BLOCK {
                // Distinct slots in increasing order, the last one always among them.
                let mut slots: Vec<usize> = (0..landmarks).collect();
                for i in (1..landmarks).rev() {
                    slots.swap(i, rng.random_range(0..=i));
                }
                let mut slots = slots[..nb].to_vec();
                slots[0] = landmarks - 1;
                slots.sort_unstable();
                let bases: Vec<usize> = slots.iter().map(|&s| slot_base(s)).collect();
                let hs: Vec<[[T; 8]; 3]> = (0..nb)
                    .map(|_| {
                        std::array::from_fn(|_| {
                            std::array::from_fn(|_| of(rng.random_range(-1.0..1.0)))
                        })
                    })
                    .collect();
                for layout in [Layout::canonical(n), Layout::padded(n)] {
                    let mut start = Aligned::zeroed(layout.len());
                    layout.load(&canonical, &mut start);
                    let x0: Vec<T> = (0..n).map(|i| of(0.1 * i as f64)).collect();
                    for sampled in [false, true] {
                        let (mut one, mut x_one) = (start.clone(), x0.clone());
                        let mut sc = vec![T::zero(); landmark_scratch(&layout)];
                        for (k, &base) in bases.iter().enumerate() {
                            if sampled {
                                let (h, nu) = at_mean(&hs, k, base, &x_one);
                                let mean = Some((&mut x_one[..], nu));
                                joint_update(&mut one, &layout, base, &h, &var, &mut sc, mean);
                            } else {
                                joint_update(&mut one, &layout, base, &hs[k], &var, &mut sc, None);
                            }
                        }
                        let (mut blk, mut x_blk) = (start.clone(), x0.clone());
                        let mut sc = Aligned::zeroed(block_scratch(&layout, nb));
                        let mut at = |k: usize, x: &[T]| at_mean(&hs, k, bases[k], x);
                        let lin = if sampled {
                            Linearise::AtMean(&mut x_blk, &mut at)
                        } else {
                            Linearise::Given(&hs)
                        };
                        joint_update_block_on(simd, &mut blk, &layout, &bases, &var, &mut sc, lin);
                        for i in 0..n {
                            for j in 0..=i {
                                let (a, b) = (one[layout.at(i, j)], blk[layout.at(i, j)]);
                                assert!(
                                    a.f64().to_bits() == b.f64().to_bits(),
                                    "{simd:?} P({i},{j}): {a:?} vs {b:?}, {landmarks} landmarks, \
                                     block {nb} at {slots:?}, sampled {sampled}, {layout:?}"
                                );
                            }
                        }
                        let same = x_one
                            .iter()
                            .zip(&x_blk)
                            .all(|(a, b)| a.f64().to_bits() == b.f64().to_bits());
                        assert!(same, "{simd:?} mean, {landmarks} landmarks, block {nb}");
                        if !sampled {
                            assert_eq!(x_blk, x0, "no mean in the expected mode");
                        }
                    }
                }
            }
        }
    }

    /// At 10, 30, 31 (an even state dimension: every row of the AVX-512 pass paired), 60 and
    /// 100 landmarks, random SPD covariances and random `H`, a block of 1 to
    /// 4 landmarks gives the bits of as many single [`joint_update`]s, covariance and mean
    /// (the next `H` formed at the moved mean), in both precisions, both layouts, at every
    /// SIMD level this CPU has.
    #[test]
    fn blocks_have_the_bits_of_single_updates() {
        let levels = Simd::supported();
        eprintln!("blocked update versions tested on this CPU: {levels:?}");
        for simd in levels {
            let mut rng = rand::rngs::StdRng::seed_from_u64(20);
            case::<f64>(simd, |v| v, &mut rng);
            case::<f32>(simd, |v| v as f32, &mut rng);
        }
    }
}
