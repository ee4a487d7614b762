//! The blocked update's pass over the triangle ([`super::blocked`], step 3) for `f64` on CPUs
//! with AVX2 and FMA: the block's landmarks taken two at a time, each row in chunks of 8
//! columns as four independent 2-wide chains.
//!
//! Why its own kernel: the pass gives every stored entry `3B` fused multiply-adds in one fixed
//! order, a dependent chain. The generic pass (compiled by LLVM from [`super::blocked`]) runs
//! one 4-wide chunk of a row at a time, a chain of `3B = 12` FMAs of 5 cycles' latency each on
//! AMD Zen 1, with each gain vector a memory operand: it is bound by the chain's latency, not by
//! the FMA units (27-45 % of the FMA probe's rate in a micro-benchmark of the pass alone at 30 and
//! 100 landmarks). Here each landmark pair is one sweep over the triangle: per row its six
//! coefficients in registers, per chunk of 8 columns four 128-bit chains of 6 FMAs (on Zen 1 a
//! 256-bit operation is two 128-bit ones anyway), so the chains are short and four of them are
//! in flight at once. The same micro-benchmark gave 52-64 % (docs/PERFORMANCE.md, "Blocked
//! landmark updates"). The price is one more read and write of `P` per pair.
//!
//! Per entry the operations and their order are those of the generic pass, `k = 0 … B−1`, each
//! `p ← fma(c₂, u₂, fma(c₁, u₁, fma(c₀, u₀, p)))` (a pair is two consecutive `k`), so the bits
//! are the same (`blocked::tests::blocks_have_the_bits_of_single_updates` runs both). The padded
//! layout only ([`super::filter::Layout::padded`]): there every row is a whole number of chunks.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

/// The pass of a block of `nb` landmarks (1 to 4) over the padded triangle `p` with row starts
/// `starts` (`n + 1` of them), gain vectors `u` and coefficient vectors `coef` (`3·nb` each;
/// `u[3k + c]` is landmark `k`'s `b_c`, `coef[3k + c][q] = −(b^k_c[q]·(1/s^k_c))`; the gains at
/// least as long as the widest row, the coefficients `n`). Panics unless every row's width is a
/// multiple of 8 (the padded layout) and the lengths fit.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn pass_f64(p: &mut [f64], starts: &[usize], u: &[&[f64]], coef: &[&[f64]], nb: usize) {
    let n = starts.len() - 1;
    assert!(
        (1..=4).contains(&nb) && u.len() == 3 * nb && coef.len() == 3 * nb,
        "1 to 4 landmarks"
    );
    assert!(
        coef.iter().all(|c| c.len() >= n),
        "coefficients of every row"
    );
    assert!(starts[n] <= p.len(), "rows inside the triangle");
    let width = |q: usize| starts[q + 1] - starts[q];
    assert!(
        (0..n).all(|q| width(q).is_multiple_of(8) && width(q) > q),
        "the padded layout"
    );
    let widest = (0..n).map(width).max().unwrap_or(0);
    assert!(
        u.iter().all(|v| v.len() >= widest),
        "gain vectors as wide as a row"
    );
    let pp = p.as_mut_ptr();
    let mut k = 0;
    while k < nb {
        let m = if k + 1 < nb { 6 } else { 3 };
        let gain: [*const f64; 6] = std::array::from_fn(|t| u[3 * k + t.min(m - 1)].as_ptr());
        for q in 0..n {
            let (row, width) = (pp.add(starts[q]), starts[q + 1] - starts[q]);
            let c: [__m128d; 6] =
                std::array::from_fn(|t| _mm_set1_pd(coef[3 * k + t.min(m - 1)][q]));
            let mut j = 0;
            // SAFETY: j + 8 ≤ width (a multiple of 8, checked above) and the gain vectors are at
            // least `widest` long.
            while j < width {
                let e = row.add(j);
                let mut a: [__m128d; 4] = std::array::from_fn(|r| _mm_loadu_pd(e.add(2 * r)));
                for t in 0..m {
                    for (r, a) in a.iter_mut().enumerate() {
                        *a = _mm_fmadd_pd(c[t], _mm_loadu_pd(gain[t].add(j + 2 * r)), *a);
                    }
                }
                for (r, a) in a.iter().enumerate() {
                    _mm_storeu_pd(e.add(2 * r), *a);
                }
                j += 8;
            }
        }
        k += m / 3;
    }
}
