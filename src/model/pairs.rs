//! The blocked update's pass over the triangle ([`super::blocked`], step 3) for `f64` on CPUs
//! with AVX2 and FMA ([`pass_f64`]: register tiles of 6 rows by 8 columns) and with AVX-512
//! ([`pass_f64_avx512`]: the block's landmarks two at a time, two rows at a time in 8-wide
//! chunks).
//!
//! Why its own kernel: the pass gives every stored entry `3B` fused multiply-adds in one fixed
//! order, a dependent chain. The generic pass (compiled by LLVM from [`super::blocked`]) runs
//! one 4-wide chunk of a row at a time, a chain of `3B = 12` FMAs of 4-5 cycles' latency each,
//! with each gain vector a memory operand: it is bound by the chain's latency, not by the FMA
//! units (27-45 % of the FMA probe's rate in a micro-benchmark of the pass alone at 30 and 100
//! landmarks, AMD Zen 1). Both kernels here keep many independent chains in flight. The AVX2
//! one holds a tile of `P` in 12 registers through all the block's steps, so that per step
//! and per 12 FMAs it loads only two gain chunks and six coefficients; before it (until
//! 2026-12-25) it took the landmarks in pairs, one row at a time, each row read and written
//! once per pair, and a block of 4 landmarks at 100 landmarks ran 1.07 times slower (AMD Zen 3:
//! docs/PERFORMANCE.md, "Register tiles for the AVX2 pass").
//!
//! Per entry the operations and their order are those of the generic pass, `k = 0 … B−1`, each
//! `p ← fma(c₂, u₂, fma(c₁, u₁, fma(c₀, u₀, p)))`, so the bits are the same
//! (`blocked::tests::blocks_have_the_bits_of_single_updates` runs both). The padded layout only
//! ([`super::filter::Layout::padded`]): there every row is a whole number of chunks.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::blocked::MAX_BLOCK;

/// The checks both versions make (see [`pass_f64`]); returns `n`.
fn check(p: &[f64], starts: &[usize], u: &[&[f64]], coef: &[&[f64]], nb: usize) -> usize {
    let n = starts.len() - 1;
    assert!(
        (1..=MAX_BLOCK).contains(&nb) && u.len() == 3 * nb && coef.len() == 3 * nb,
        "1 to {MAX_BLOCK} landmarks"
    );
    assert!(
        coef.iter().all(|c| c.len() >= n),
        "coefficients of every row"
    );
    assert!(starts[n] <= p.len(), "rows inside the triangle");
    // One sweep over the rows: widths whole chunks, past the diagonal, never narrowing.
    let mut widest = 0;
    for q in 0..n {
        let width = starts[q + 1] - starts[q];
        assert!(
            width.is_multiple_of(8) && width > q && width >= widest,
            "the padded layout"
        );
        widest = width;
    }
    assert!(
        u.iter().all(|v| v.len() >= widest),
        "gain vectors as wide as a row"
    );
    n
}

/// Rows per register tile of [`pass_f64`] (12 accumulators of the 16 `ymm` registers; 4 and 5
/// rows measured slower on AMD Zen 3: docs/PERFORMANCE.md).
const TILE_ROWS: usize = 6;

/// The pass of a block of `nb` landmarks (1 to [`MAX_BLOCK`]) over the padded triangle `p`
/// with row starts `starts` (`n + 1` of them), gain vectors `u` and coefficient vectors `coef`
/// (`3·nb` each; `u[3k + c]` is landmark `k`'s `b_c`, `coef[3k + c][q] = −(b^k_c[q]·(1/s^k_c))`;
/// the gains at least as long as the widest row, the coefficients `n`). Panics unless every
/// row's width is a multiple of 8 (the padded layout), no row is narrower than the one above,
/// and the lengths fit.
///
/// Register tiles of 6 rows (`TILE_ROWS`) by 8 columns: the tile's 12 `ymm` accumulators are
/// loaded once, get all `3·nb` steps (per step two gain chunks loaded and one broadcast
/// coefficient per row: 12 independent FMAs), and are stored once, as in the micro-kernel of a
/// small-`k` matrix product. The rows of a tile have the width of its first row or 8 more (the
/// padded layout widens every 8 rows); the last 8 columns of the wider ones are a tile of fewer
/// rows.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn pass_f64(p: &mut [f64], starts: &[usize], u: &[&[f64]], coef: &[&[f64]], nb: usize) {
    let n = check(p, starts, u, coef, nb);
    let m = 3 * nb;
    let pp = p.as_mut_ptr();
    let gain: [*const f64; 3 * MAX_BLOCK] = std::array::from_fn(|t| u[t.min(m - 1)].as_ptr());
    let cf: [*const f64; 3 * MAX_BLOCK] = std::array::from_fn(|t| coef[t.min(m - 1)].as_ptr());
    let width = |q: usize| starts[q + 1] - starts[q];
    let mut q0 = 0;
    while q0 < n {
        let rows = (n - q0).min(TILE_ROWS);
        // The widest row of the group is its last (rows never narrow).
        let last = width(q0 + rows - 1);
        let mut first = 0;
        let mut j = 0;
        while j < last {
            // The rows of the group that reach past column `j`: from `q` on.
            while width(q0 + first) <= j {
                first += 1;
            }
            let q = q0 + first;
            // SAFETY (the pointers and every tile below): each of rows `q … q0 + rows − 1` is
            // at least `j + 8` wide (widths are multiples of 8, never narrowing, and row `q`'s
            // exceeds `j`) and inside `p`; the gain vectors are as wide as the widest row and
            // the coefficient vectors have `n` entries (checked by `check`).
            let row = |i: usize| pp.add(starts[q + i] + j);
            match rows - first {
                6 => tile::<6>(std::array::from_fn(&row), q, &gain, &cf, m, j),
                5 => tile::<5>(std::array::from_fn(&row), q, &gain, &cf, m, j),
                4 => tile::<4>(std::array::from_fn(&row), q, &gain, &cf, m, j),
                3 => tile::<3>(std::array::from_fn(&row), q, &gain, &cf, m, j),
                2 => tile::<2>(std::array::from_fn(&row), q, &gain, &cf, m, j),
                _ => tile::<1>([row(0)], q, &gain, &cf, m, j),
            }
            j += 8;
        }
        q0 += rows;
    }
}

/// One tile: 8 columns from `j` of the `R` rows at `rows` (rows `q … q + R − 1`), every step
/// `t < m` in order, `p ← fma(coef_t[q_i], u_t[j], p)`, the tile held in registers.
///
/// # Safety
/// As [`pass_f64`], whose checks it relies on.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn tile<const R: usize>(
    rows: [*mut f64; R],
    q: usize,
    gain: &[*const f64; 3 * MAX_BLOCK],
    cf: &[*const f64; 3 * MAX_BLOCK],
    m: usize,
    j: usize,
) {
    let mut a: [[__m256d; 2]; R] =
        std::array::from_fn(|i| [_mm256_loadu_pd(rows[i]), _mm256_loadu_pd(rows[i].add(4))]);
    for t in 0..m {
        let g0 = _mm256_loadu_pd(gain[t].add(j));
        let g1 = _mm256_loadu_pd(gain[t].add(j + 4));
        let c = cf[t].add(q);
        for (i, acc) in a.iter_mut().enumerate() {
            let b = _mm256_broadcast_sd(&*c.add(i));
            acc[0] = _mm256_fmadd_pd(b, g0, acc[0]);
            acc[1] = _mm256_fmadd_pd(b, g1, acc[1]);
        }
    }
    for (row, acc) in rows.iter().zip(&a) {
        _mm256_storeu_pd(*row, acc[0]);
        _mm256_storeu_pd(row.add(4), acc[1]);
    }
}

/// [`pass_f64`] for CPUs with AVX-512: the same entries and order, the block's landmarks taken
/// two at a time (one sweep of six FMAs per entry and pair), in 512-bit chunks of 8 columns, two
/// rows at a time. A 128-bit chain uses a quarter of a 512-bit FMA
/// unit (on AMD Zen 5, whose FMA units are 512 bits wide, the 128-bit pass ran at 16-18 % of
/// the FMA probe's rate); here each chunk of gains is loaded once for both rows, and up to 4
/// chunks of each row are in flight (8 independent chains of 6 FMAs, enough to cover a 4-cycle
/// FMA latency on two units). Both pairs of a block are applied to a pair of rows before the
/// next two rows, so the rows come from L2 once per block, not once per pair. The operations
/// per entry are those of [`pass_f64`], in the same order, so the bits are the same.
///
/// # Safety
/// The CPU must have AVX-512F, AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,avx2,fma")]
pub unsafe fn pass_f64_avx512(
    p: &mut [f64],
    starts: &[usize],
    u: &[&[f64]],
    coef: &[&[f64]],
    nb: usize,
) {
    let n = check(p, starts, u, coef, nb);
    let pp = p.as_mut_ptr();
    let mut q = 0;
    while q < n {
        let rows = if q + 1 < n { 2 } else { 1 };
        let mut k = 0;
        while k < nb {
            if k + 1 < nb {
                rows_512::<6>(pp, starts, q, rows, u, coef, k);
                k += 2;
            } else {
                rows_512::<3>(pp, starts, q, rows, u, coef, k);
                k += 1;
            }
        }
        q += rows;
    }
}

/// Rows `q` and `q + 1` (or `q` alone, `rows = 1`) of [`pass_f64_avx512`] get the steps of the
/// `M / 3` landmarks from `k` on (a pair, `M = 6`, or the last landmark of an odd block,
/// `M = 3`).
///
/// # Safety
/// As [`pass_f64_avx512`], whose checks it relies on.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn rows_512<const M: usize>(
    pp: *mut f64,
    starts: &[usize],
    q: usize,
    rows: usize,
    u: &[&[f64]],
    coef: &[&[f64]],
    k: usize,
) {
    let gain: [*const f64; M] = std::array::from_fn(|t| u[3 * k + t].as_ptr());
    let last = q + rows - 1;
    let r: [*mut f64; 2] = std::array::from_fn(|i| pp.add(starts[(q + i).min(last)]));
    // No closures around the intrinsics here and below: a closure does not inherit the
    // caller's target features, so they would not be inlined into it (measured: 16 % of a run
    // in `from_fn`'s closures).
    let mut c = [[_mm512_setzero_pd(); M]; 2];
    for (i, ci) in c.iter_mut().enumerate() {
        for (t, ct) in ci.iter_mut().enumerate() {
            *ct = _mm512_set1_pd(coef[3 * k + t][(q + i).min(last)]);
        }
    }
    let width = |q: usize| starts[q + 1] - starts[q];
    let (w0, w1) = (width(q), if rows == 2 { width(q + 1) } else { 0 });
    let both = if rows == 2 { w0.min(w1) } else { 0 };
    // SAFETY (every chunk below): j + 8·chunks ≤ the row's width, a multiple of 8, and the gain
    // vectors are at least as long as the widest row (checked by `check`).
    row_chunks::<M, 2>(&r, &c, &gain, 0, both);
    // What one row has beyond the other (or the whole last row when `n` is odd).
    for (i, &wi) in [w0, w1].iter().enumerate().take(rows) {
        row_chunks::<M, 1>(&[r[i]], &[c[i]], &gain, both, wi);
    }
}

/// Columns `from..to` (multiples of 8) of `R` rows: 4 chunks at a time, then the 1 to 3 left
/// in one go (so that even a short row has several chains in flight).
///
/// # Safety
/// Every row must have `to` entries and every gain vector as many.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn row_chunks<const M: usize, const R: usize>(
    rows: &[*mut f64; R],
    c: &[[__m512d; M]; R],
    gain: &[*const f64; M],
    from: usize,
    to: usize,
) {
    let mut j = from;
    while j + 32 <= to {
        chunks_512::<M, R, 4>(rows, c, gain, j);
        j += 32;
    }
    match (to - j) / 8 {
        3 => chunks_512::<M, R, 3>(rows, c, gain, j),
        2 => chunks_512::<M, R, 2>(rows, c, gain, j),
        1 => chunks_512::<M, R, 1>(rows, c, gain, j),
        _ => {}
    }
}

/// `C` chunks of 8 columns from column `j` of `R` rows: each entry
/// `p ← fma(c_{M−1}, u_{M−1}[j], … fma(c_0, u_0[j], p))`, each chunk of gains loaded once.
///
/// # Safety
/// Every row must have `j + 8·C` entries and every gain vector as many.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn chunks_512<const M: usize, const R: usize, const C: usize>(
    rows: &[*mut f64; R],
    c: &[[__m512d; M]; R],
    gain: &[*const f64; M],
    j: usize,
) {
    let mut a = [[_mm512_setzero_pd(); C]; R];
    for (i, ai) in a.iter_mut().enumerate() {
        for (h, v) in ai.iter_mut().enumerate() {
            *v = _mm512_loadu_pd(rows[i].add(j + 8 * h));
        }
    }
    #[allow(
        clippy::needless_range_loop,
        reason = "`h` picks the gain chunk and the accumulator of every row"
    )]
    for t in 0..M {
        for h in 0..C {
            let g = _mm512_loadu_pd(gain[t].add(j + 8 * h));
            for i in 0..R {
                a[i][h] = _mm512_fmadd_pd(c[i][t], g, a[i][h]);
            }
        }
    }
    for (i, ai) in a.iter().enumerate() {
        for (h, &v) in ai.iter().enumerate() {
            _mm512_storeu_pd(rows[i].add(j + 8 * h), v);
        }
    }
}
