//! The two inner loops of every TCM rollout, and the cache-line-aligned buffers they run on:
//! the projection `b_c = P h_cᵀ` of a landmark update (the 8 columns of `P` that `H` touches:
//! 5 pose columns, 3 of the landmark), and its rank-3 pass over the covariance, both a block
//! of rows of one width at a time (see [`super::filter::joint_update`]).
//!
//! Per entry the arithmetic is fixed:
//! - projection: `b_c[i] = fma(h_c7, P(i, idx_7), … fma(h_c0, P(i, idx_0), 0))`;
//! - rank-3 pass: every entry `p` of a row `q` gets `p ← c₂ u₂ + (c₁ u₁ + (c₀ u₀ + p))`, three
//!   fused multiply-adds in that order, with `c = c[q]` and `u_k` the gain vectors at the
//!   entry's column.
//!
//! The portable versions ([`project_block_portable`], [`rank3_block_portable`]) and the vector
//! versions (8 lanes: AVX-512 for `f64`, AVX2 with FMA for `f32`; on AVX2 machines without
//! AVX-512 the `f64` loops are the portable ones compiled with FMA) do the same correctly
//! rounded operations per entry, so they give identical bits
//! (`tests::vector_kernels_equal_portable_bit_for_bit`, every version the CPU has); only the
//! order in which entries are visited differs. The version is chosen at run time from the
//! CPU's features ([`Simd::detected`]), so a binary built for the baseline runs everywhere. The vector projection reads the pose entries of up to eight
//! rows (one masked load each) and transposes them in registers; the vector rank-3 pass loads
//! each chunk of the gain vectors once for up to eight rows of the same width (a group of the
//! padded layout), so a row chunk costs one load and one store of `P` beside its three FMAs.

use num_traits::Float;

use crate::simd::Simd;

mod aligned;
#[cfg(target_arch = "x86_64")]
mod columns;

pub use aligned::{Aligned, ALIGN};
#[cfg(target_arch = "x86_64")]
use columns::{columns_f32, columns_f64};

/// Rows handled together by one block: the rows of the padded layout that share a width.
pub const BLOCK_ROWS: usize = 8;

/// The inner loops, in every version this build has for the type; [`Kernels::project_block`]
/// and [`Kernels::rank3_block`] run the best one for this CPU ([`Simd::detected`]).
pub trait Kernels: Copy {
    /// `b[c][q] = Σ_k h[c][k] v_k[q]` for `c < 3` and the rows `q` of the block `(r0, width,
    /// rows)`: 1 to 8 rows of one width stored back to back from `p[r0]`. The chain of fused
    /// multiply-adds of the module docs, with `v_k[q]` entry `k` of row `q` for the five pose
    /// columns (`k < 5`; every row of the block holds them) and, for the landmark's three,
    /// what `lm` says. Lanes past `rows` are zero. Runs the version for `simd`, or for the
    /// best level this CPU has if that is lower (so any `simd` is safe).
    fn project_block_on(
        simd: Simd,
        p: &[Self],
        block: (usize, usize, usize),
        lm: Landmark<'_, Self>,
        h: &[[Self; 8]; 3],
    ) -> [[Self; 8]; 3];
    /// The rank-3 pass over `c.len()` (at most [`BLOCK_ROWS`]) consecutive rows of width
    /// `width` stored back to back in `rows`, against the gain vectors `u` (each at least
    /// `width` long), in the version for `simd` (capped at this CPU's level as above).
    fn rank3_block_on(
        simd: Simd,
        rows: &mut [Self],
        width: usize,
        c: &[[Self; 3]],
        u: [&[Self]; 3],
    );

    /// The pass of a blocked update ([`super::blocked`]) over the padded triangle with row
    /// starts `starts`, gain vectors `u` and coefficient vectors `coef` (`3·nb` each), in
    /// [`super::pairs`]'s kernel where this type has one at `simd` (capped at this CPU's
    /// level): returns whether it ran; when it returns false nothing was touched and the caller
    /// runs the generic pass.
    fn rank3_pairs_on(
        simd: Simd,
        p: &mut [Self],
        starts: &[usize],
        u: &[&[Self]],
        coef: &[&[Self]],
        nb: usize,
    ) -> bool {
        let _ = (simd, p, starts, u, coef, nb);
        false
    }

    /// [`super::sweep`]'s kernel over rows `0 … end` where this type has one at `simd`
    /// (capped at this CPU's level): returns whether it ran; when it returns false nothing was
    /// touched.
    fn sweep_rows_on<const K: usize>(
        simd: Simd,
        a: &super::sweep::Rows<'_, Self, K>,
        pc: &mut [&mut [Self]; 5],
        o: &mut [&mut [Self]; 3],
        end: usize,
    ) -> bool {
        let _ = (simd, a, pc, o, end);
        false
    }

    /// Whether [`Kernels::sweep_rows_on`] has a kernel at `simd` for this type.
    fn has_sweep_rows(simd: Simd) -> bool {
        let _ = simd;
        false
    }

    /// [`Kernels::project_block_on`] at this CPU's level.
    #[inline]
    fn project_block(
        p: &[Self],
        block: (usize, usize, usize),
        lm: Landmark<'_, Self>,
        h: &[[Self; 8]; 3],
    ) -> [[Self; 8]; 3] {
        Self::project_block_on(Simd::detected(), p, block, lm, h)
    }

    /// [`Kernels::rank3_block_on`] at this CPU's level.
    #[inline]
    fn rank3_block(rows: &mut [Self], width: usize, c: &[[Self; 3]], u: [&[Self]; 3]) {
        Self::rank3_block_on(Simd::detected(), rows, width, c, u);
    }
}

/// Where a block of [`Kernels::project_block`] finds the landmark's three columns.
#[derive(Clone, Copy, Debug)]
pub enum Landmark<'a, T> {
    /// Entries `base..base + 3` of each row of the block (a block below the landmark's rows).
    InRows(usize),
    /// Given, lane by lane (each slice at least as long as the block).
    Given([&'a [T]; 3]),
}

fn check_project<T>(p: &[T], (r0, width, rows): (usize, usize, usize), lm: &Landmark<T>) {
    assert!((1..=8).contains(&rows), "1 to 8 rows per block");
    let used = match lm {
        Landmark::InRows(base) => (base + 3).max(5),
        Landmark::Given(cols) => {
            let long = cols.iter().all(|v| v.len() >= rows);
            assert!(long, "landmark columns shorter than the block");
            5
        }
    };
    assert!(width >= used, "rows shorter than the columns read");
    let end = r0 + (rows - 1) * width + used;
    assert!(end <= p.len(), "block past the covariance");
}

fn check_block<T>(rows: &[T], width: usize, c: &[[T; 3]], u: &[&[T]; 3]) {
    assert!(c.len() <= BLOCK_ROWS, "at most {BLOCK_ROWS} rows per block");
    assert_eq!(
        rows.len(),
        c.len() * width,
        "block of {} rows of {width}",
        c.len()
    );
    assert!(
        u.iter().all(|v| v.len() >= width),
        "gain vectors shorter than the row"
    );
}

/// The portable projection of one block.
pub fn project_block_portable<T: Float>(
    p: &[T],
    block: (usize, usize, usize),
    lm: Landmark<'_, T>,
    h: &[[T; 8]; 3],
) -> [[T; 8]; 3] {
    check_project(p, block, &lm);
    project_cols(p, block, lm, h)
}

/// The portable projection's loop (checked by the caller), inlined into each version that
/// runs it (portable, and compiled with FMA for `f64` on AVX2 machines).
#[inline(always)]
fn project_cols<T: Float>(
    p: &[T],
    (r0, width, rows): (usize, usize, usize),
    lm: Landmark<'_, T>,
    h: &[[T; 8]; 3],
) -> [[T; 8]; 3] {
    let mut out = [[T::zero(); 8]; 3];
    for q in 0..rows {
        let row = &p[r0 + q * width..];
        let l = match lm {
            Landmark::InRows(base) => [row[base], row[base + 1], row[base + 2]],
            Landmark::Given(cols) => [cols[0][q], cols[1][q], cols[2][q]],
        };
        let v = [row[0], row[1], row[2], row[3], row[4], l[0], l[1], l[2]];
        for (o, hc) in out.iter_mut().zip(h) {
            let mut acc = T::zero();
            for (&hk, &vk) in hc.iter().zip(&v) {
                acc = hk.mul_add(vk, acc);
            }
            o[q] = acc;
        }
    }
    out
}

/// The portable pass over columns `from..width` of every row (the vector versions finish
/// with it).
#[inline(always)]
fn rank3_cols<T: Float>(rows: &mut [T], width: usize, from: usize, c: &[[T; 3]], u: [&[T]; 3]) {
    for (q, cq) in c.iter().enumerate() {
        for j in from..width {
            let p = &mut rows[q * width + j];
            *p = cq[2].mul_add(u[2][j], cq[1].mul_add(u[1][j], cq[0].mul_add(u[0][j], *p)));
        }
    }
}

/// The portable rank-3 pass, entry by entry, row by row.
pub fn rank3_block_portable<T: Float>(rows: &mut [T], width: usize, c: &[[T; 3]], u: [&[T]; 3]) {
    check_block(rows, width, c, &u);
    rank3_cols(rows, width, 0, c, u);
}

/// The portable loops compiled with AVX2 and FMA (`mul_add` one instruction, the loops
/// vectorised by the compiler): the `f64` version on AVX2 machines without AVX-512.
#[cfg(target_arch = "x86_64")]
mod fma_f64 {
    use super::Landmark;

    /// [`super::project_cols`]; the caller checked the block.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn project(
        p: &[f64],
        block: (usize, usize, usize),
        lm: Landmark<'_, f64>,
        h: &[[f64; 8]; 3],
    ) -> [[f64; 8]; 3] {
        super::project_cols(p, block, lm, h)
    }

    /// [`super::rank3_cols`] over whole rows; the caller checked the block.
    ///
    /// # Safety
    /// The CPU must have AVX2 and FMA.
    #[target_feature(enable = "avx2,fma")]
    pub(super) unsafe fn rank3(rows: &mut [f64], width: usize, c: &[[f64; 3]], u: [&[f64]; 3]) {
        super::rank3_cols(rows, width, 0, c, u);
    }
}

/// The 8-lane vector kernels for one precision, compiled with the instructions `$feat`
/// (`#[target_feature]`) and run only where [`Simd::detected`] says the CPU has them.
macro_rules! vector_kernels {
    (
        $t:ty, $feat:literal, $m:ident, $v:ident,
        $load:ident, $store:ident, $set1:ident, $zero:ident, $fma:ident, $columns:ident
    ) => {
        #[cfg(target_arch = "x86_64")]
        mod $m {
            use std::arch::x86_64::{$fma, $load, $set1, $store, $v, $zero};

            /// One block, checked by the caller: the 8 column vectors, then the three chains.
            ///
            /// # Safety
            /// The CPU must have the instructions `$feat`.
            #[target_feature(enable = $feat)]
            pub(super) unsafe fn project(
                p: &[$t],
                block: (usize, usize, usize),
                lm: super::Landmark<'_, $t>,
                h: &[[$t; 8]; 3],
            ) -> [[$t; 8]; 3] {
                let mut out = [[0.0; 8]; 3];
                // The caller's check bounds every read of `$columns`.
                let v = super::$columns(p, block, lm);
                for (hc, o) in h.iter().zip(out.iter_mut()) {
                    let mut acc = $zero();
                    for (&hk, &vk) in hc.iter().zip(&v) {
                        acc = $fma($set1(hk), vk, acc);
                    }
                    $store(o.as_mut_ptr(), acc);
                }
                out
            }

            /// The rank-3 pass of one block, checked by the caller: the vector chunks (the 8
            /// rows together when the block has 8), then the portable tail columns.
            ///
            /// # Safety
            /// The CPU must have the instructions `$feat`.
            #[target_feature(enable = $feat)]
            pub(super) unsafe fn rank3(
                rows: &mut [$t],
                width: usize,
                c: &[[$t; 3]],
                u: [&[$t]; 3],
            ) {
                let full = width / 8 * 8;
                if c.len() == super::BLOCK_ROWS {
                    block::<{ super::BLOCK_ROWS }>(rows, width, full, c, u);
                } else {
                    for (q, cq) in c.iter().enumerate() {
                        let row = &mut rows[q * width..(q + 1) * width];
                        block::<1>(row, width, full, &[*cq], u);
                    }
                }
                super::rank3_cols(rows, width, full, c, u);
            }

            /// `M` rows (`c.len() == M`), columns `0..full` (a multiple of 8 not past the
            /// width); `rows.len() == M·width` and `u[k].len() ≥ width`.
            ///
            /// # Safety
            /// The CPU must have the instructions `$feat`.
            #[target_feature(enable = $feat)]
            unsafe fn block<const M: usize>(
                rows: &mut [$t],
                width: usize,
                full: usize,
                c: &[[$t; 3]],
                u: [&[$t]; 3],
            ) {
                assert!(c.len() == M && rows.len() == M * width && full % 8 == 0);
                assert!(full <= width && u.iter().all(|v| v.len() >= width));
                let cv: [[$v; 3]; M] = std::array::from_fn(|q| c[q].map(|x| $set1(x)));
                let base = rows.as_mut_ptr();
                for j in (0..full).step_by(8) {
                    // SAFETY: j + 8 ≤ full ≤ width ≤ u[k].len(), and q·width + j + 8 ≤
                    // M·width = rows.len() (asserted), so every access is in bounds.
                    unsafe {
                        let a = $load(u[0].as_ptr().add(j));
                        let b = $load(u[1].as_ptr().add(j));
                        let d = $load(u[2].as_ptr().add(j));
                        for (q, cq) in cv.iter().enumerate() {
                            let at = base.add(q * width + j);
                            let mut p = $load(at);
                            p = $fma(cq[0], a, p);
                            p = $fma(cq[1], b, p);
                            p = $fma(cq[2], d, p);
                            $store(at, p);
                        }
                    }
                }
            }
        }
    };
}

vector_kernels!(
    f64,
    "avx512f",
    avx512,
    __m512d,
    _mm512_loadu_pd,
    _mm512_storeu_pd,
    _mm512_set1_pd,
    _mm512_setzero_pd,
    _mm512_fmadd_pd,
    columns_f64
);

vector_kernels!(
    f32,
    "avx2,fma",
    avx2,
    __m256,
    _mm256_loadu_ps,
    _mm256_storeu_ps,
    _mm256_set1_ps,
    _mm256_setzero_ps,
    _mm256_fmadd_ps,
    columns_f32
);

impl Kernels for f64 {
    fn project_block_on(
        simd: Simd,
        p: &[f64],
        block: (usize, usize, usize),
        lm: Landmark<'_, f64>,
        h: &[[f64; 8]; 3],
    ) -> [[f64; 8]; 3] {
        check_project(p, block, &lm);
        match simd.min(Simd::detected()) {
            // SAFETY: the CPU has the level's instructions (capped at the detected level).
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => unsafe { avx512::project(p, block, lm, h) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2Fma => unsafe { fma_f64::project(p, block, lm, h) },
            _ => project_cols(p, block, lm, h),
        }
    }

    fn rank3_block_on(simd: Simd, rows: &mut [f64], width: usize, c: &[[f64; 3]], u: [&[f64]; 3]) {
        check_block(rows, width, c, &u);
        match simd.min(Simd::detected()) {
            // SAFETY: the CPU has the level's instructions (capped at the detected level).
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => unsafe { avx512::rank3(rows, width, c, u) },
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2Fma => unsafe { fma_f64::rank3(rows, width, c, u) },
            _ => rank3_cols(rows, width, 0, c, u),
        }
    }

    fn sweep_rows_on<const K: usize>(
        simd: Simd,
        a: &super::sweep::Rows<'_, f64, K>,
        pc: &mut [&mut [f64]; 5],
        o: &mut [&mut [f64]; 3],
        end: usize,
    ) -> bool {
        match simd.min(Simd::detected()) {
            // SAFETY: the CPU has the level's instructions (capped at the detected level).
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 | Simd::Avx2Fma => {
                unsafe { super::sweep::rows_f64::<K>(a, pc, o, end) };
                true
            }
            _ => false,
        }
    }

    fn has_sweep_rows(simd: Simd) -> bool {
        cfg!(target_arch = "x86_64") && simd.min(Simd::detected()) >= Simd::Avx2Fma
    }

    fn rank3_pairs_on(
        simd: Simd,
        p: &mut [f64],
        starts: &[usize],
        u: &[&[f64]],
        coef: &[&[f64]],
        nb: usize,
    ) -> bool {
        match simd.min(Simd::detected()) {
            // SAFETY: the CPU has the level's instructions (capped at the detected level); the
            // kernels check the layout and the lengths.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 => {
                unsafe { super::pairs::pass_f64_avx512(p, starts, u, coef, nb) };
                true
            }
            // SAFETY: as above.
            #[cfg(target_arch = "x86_64")]
            Simd::Avx2Fma => {
                unsafe { super::pairs::pass_f64(p, starts, u, coef, nb) };
                true
            }
            _ => false,
        }
    }
}

impl Kernels for f32 {
    fn project_block_on(
        simd: Simd,
        p: &[f32],
        block: (usize, usize, usize),
        lm: Landmark<'_, f32>,
        h: &[[f32; 8]; 3],
    ) -> [[f32; 8]; 3] {
        check_project(p, block, &lm);
        match simd.min(Simd::detected()) {
            // SAFETY: the CPU has AVX2 and FMA (both levels above portable include them).
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 | Simd::Avx2Fma => unsafe { avx2::project(p, block, lm, h) },
            _ => project_cols(p, block, lm, h),
        }
    }

    fn rank3_block_on(simd: Simd, rows: &mut [f32], width: usize, c: &[[f32; 3]], u: [&[f32]; 3]) {
        check_block(rows, width, c, &u);
        match simd.min(Simd::detected()) {
            // SAFETY: the CPU has AVX2 and FMA (both levels above portable include them).
            #[cfg(target_arch = "x86_64")]
            Simd::Avx512 | Simd::Avx2Fma => unsafe { avx2::rank3(rows, width, c, u) },
            _ => rank3_cols(rows, width, 0, c, u),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn case<T: Kernels + Float + std::fmt::Debug>(
        simd: Simd,
        rng: &mut impl Rng,
        of: impl Fn(f64) -> T,
    ) {
        let mut draw =
            |len: usize| -> Vec<T> { (0..len).map(|_| of(rng.random_range(-2.0..2.0))).collect() };
        for width in [1usize, 7, 8, 16, 21, 96] {
            for m in 1..=BLOCK_ROWS {
                let rows = draw(m * width);
                let u = [draw(width + 3), draw(width), draw(width + 8)];
                let flat = draw(3 * m);
                let c: Vec<[T; 3]> = flat.chunks(3).map(|v| [v[0], v[1], v[2]]).collect();
                let mut fast = rows.clone();
                let mut slow = rows;
                T::rank3_block_on(simd, &mut fast, width, &c, [&u[0], &u[1], &u[2]]);
                rank3_block_portable(&mut slow, width, &c, [&u[0], &u[1], &u[2]]);
                assert_eq!(fast, slow, "{simd:?} rank-3 pass, width {width}, {m} rows");
            }
        }
        let p = draw(400);
        for rows in 1..=8 {
            for (r0, width, base) in [
                (0usize, 5usize, 2usize),
                (3, 8, 5),
                (40, 24, 17),
                (7, 40, 36),
            ] {
                let lm = [draw(rows), draw(8), draw(rows + 2)];
                let flat = draw(24);
                let h: [[T; 8]; 3] =
                    std::array::from_fn(|c| std::array::from_fn(|k| flat[8 * c + k]));
                let block = (r0, width, rows);
                for l in [
                    Landmark::Given([&lm[0], &lm[1], &lm[2]]),
                    Landmark::InRows(base),
                ] {
                    let fast = T::project_block_on(simd, &p, block, l, &h);
                    let slow = project_block_portable(&p, block, l, &h);
                    assert_eq!(
                        fast, slow,
                        "{simd:?} projection, {rows} rows of {width} from {r0}, {l:?}"
                    );
                }
            }
        }
    }

    /// Every version this CPU can run (portable, AVX2 + FMA, AVX-512) gives the portable
    /// kernels' bits, in both precisions, and the default entry points run the detected one.
    #[test]
    fn vector_kernels_equal_portable_bit_for_bit() {
        let levels = Simd::supported();
        eprintln!("kernel versions tested on this CPU: {levels:?}");
        for simd in levels {
            let mut rng = rand::rngs::StdRng::seed_from_u64(11);
            case::<f64>(simd, &mut rng, |x| x);
            case::<f32>(simd, &mut rng, |x| x as f32);
        }
    }

    /// A level above this CPU's is capped at the CPU's (never an illegal instruction).
    #[test]
    fn levels_above_the_cpu_fall_back() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(12);
        case::<f64>(Simd::Avx512, &mut rng, |x| x);
        case::<f32>(Simd::Avx512, &mut rng, |x| x as f32);
    }

    #[test]
    fn aligned_buffers_start_on_a_cache_line() {
        for len in [0usize, 1, 95, 4896] {
            let a = Aligned::<f64>::zeroed(len);
            let b = a.clone();
            let c = Aligned::<f32>::zeroed(len);
            assert_eq!((a.len(), b.len(), c.len()), (len, len, len));
            assert_eq!(a.as_ptr() as usize % ALIGN, 0);
            assert_eq!(b.as_ptr() as usize % ALIGN, 0);
            assert_eq!(c.as_ptr() as usize % ALIGN, 0);
            assert!(a.iter().chain(b.iter()).all(|&v| v == 0.0));
        }
    }
}
