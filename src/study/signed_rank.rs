//! The two-sided Wilcoxon signed-rank test of paired differences symmetric about 0 (for
//! `ceslam study compare`, through [`super::paired`]), and the exact null distribution of the
//! signed-rank statistic that the Hodges–Lehmann interval there also uses. Pure statistics, no
//! I/O.
//!
//! - Zeros: differences equal to 0 are dropped before ranking (Wilcoxon's original method, as
//!   R's `wilcox.test` does), so `n` below is the number of non-zero differences. If all are
//!   zero, `W+ = 0` and `p = 1`; with no (finite) difference at all, `W+` and `p` are `NaN`.
//! - Ties: the `|d_i|` are ranked with midranks; `W+` is the sum of the ranks of the positive
//!   differences.
//! - Exact (`n ≤ EXACT_MAX`): the permutation distribution of `W+` given the observed
//!   midranks, every one of the `2^n` sign assignments equally likely. Doubled midranks are
//!   integers; a dynamic programme over their sums counts the assignments (in `u128`, so the
//!   counts are exact) without enumerating them. `p = min(1, 2 · min(P(W+ ≤ w), P(W+ ≥ w)))`.
//! - Above `EXACT_MAX`: the normal approximation, mean `n(n+1)/4` and tie-corrected variance
//!   `n(n+1)(2n+1)/24 − Σ(t³ − t)/48` (`t` the size of each group of tied `|d|`), with a
//!   continuity correction of 0.5: `z = max(|W+ − n(n+1)/4| − 0.5, 0) / σ`,
//!   `p = min(1, 2 (1 − Φ(z)))`. (R's `wilcox.test` applies the 0.5 even when
//!   `|W+ − n(n+1)/4| < 0.5`, possible with ties; here such a statistic gives `p = 1`.)

/// The largest number of (non-zero) differences for which the signed-rank p-value and the
/// Hodges–Lehmann interval use the exact distribution; above it, the normal approximation.
pub const EXACT_MAX: usize = 50;

/// The two-sided Wilcoxon signed-rank test of the differences `d` (symmetric about 0):
/// `(W+, p, exact)`, by the rules of the module documentation (zeros dropped, midranks for
/// ties, exact for at most [`EXACT_MAX`] non-zero differences, else the tie-corrected normal
/// approximation with continuity correction). Non-finite entries are left out. With no
/// entry, `(NaN, NaN, false)`; with only zeros, `(0, 1, true)`.
pub fn wilcoxon_signed_rank(d: &[f64]) -> (f64, f64, bool) {
    signed_rank_with(d, EXACT_MAX)
}

/// [`wilcoxon_signed_rank`] with the exact distribution up to `exact_max` non-zero differences.
fn signed_rank_with(d: &[f64], exact_max: usize) -> (f64, f64, bool) {
    let finite: Vec<f64> = d.iter().copied().filter(|x| x.is_finite()).collect();
    if finite.is_empty() {
        return (f64::NAN, f64::NAN, false);
    }
    let nonzero: Vec<f64> = finite.into_iter().filter(|&x| x != 0.0).collect();
    if nonzero.is_empty() {
        return (0.0, 1.0, true);
    }
    let (doubled, tie_sum) = doubled_midranks(&nonzero);
    let w2: u64 = nonzero
        .iter()
        .zip(&doubled)
        .filter(|(x, _)| **x > 0.0)
        .map(|(_, r)| *r)
        .sum();
    let w = w2 as f64 / 2.0;
    if nonzero.len() <= exact_max {
        (w, exact_p(&doubled, w2), true)
    } else {
        (w, normal_p(nonzero.len(), tie_sum, w), false)
    }
}

/// The doubled midranks of `|x_i|` (integers), in the order of `x`, and `Σ(t³ − t)` over the
/// groups of `t` tied `|x|`.
fn doubled_midranks(x: &[f64]) -> (Vec<u64>, f64) {
    let abs: Vec<f64> = x.iter().map(|v| v.abs()).collect();
    let mut order: Vec<usize> = (0..x.len()).collect();
    order.sort_by(|&a, &b| abs[a].total_cmp(&abs[b]));
    let mut doubled = vec![0u64; x.len()];
    let mut tie_sum = 0.0;
    let mut i = 0;
    while i < order.len() {
        let mut j = i;
        while j + 1 < order.len() && abs[order[j + 1]] == abs[order[i]] {
            j += 1;
        }
        // Sorted positions i..=j (0-based) hold ranks i+1..=j+1, whose mean doubled is i+j+2.
        for &k in &order[i..=j] {
            doubled[k] = (i + j + 2) as u64;
        }
        let t = (j - i + 1) as f64;
        tie_sum += t * t * t - t;
        i = j + 1;
    }
    (doubled, tie_sum)
}

/// The number of sign assignments giving each sum of the doubled ranks `doubled`: entry `s`
/// counts the subsets of `doubled` (the ranks with a `+`) summing to `s`. Exact for up to 127
/// ranks (the counts sum to `2^n`).
pub(super) fn null_counts(doubled: &[u64]) -> Vec<u128> {
    debug_assert!(doubled.len() < 128, "null_counts: 2^n overflows u128");
    let total: u64 = doubled.iter().sum();
    let mut counts = vec![0u128; total as usize + 1];
    counts[0] = 1;
    let mut reach = 0;
    for &a in doubled {
        let a = a as usize;
        reach += a;
        for s in (a..=reach).rev() {
            counts[s] += counts[s - a];
        }
    }
    counts
}

/// `(P(W+ ≤ w), P(W+ ≥ w))` under the permutation distribution given the doubled ranks,
/// `w2 = 2w`.
fn exact_tails(doubled: &[u64], w2: u64) -> (f64, f64) {
    let counts = null_counts(doubled);
    let total: u128 = counts.iter().sum();
    let w2 = w2 as usize;
    let le: u128 = counts[..=w2.min(counts.len() - 1)].iter().sum();
    let ge: u128 = counts.get(w2..).map_or(0, |c| c.iter().sum());
    (le as f64 / total as f64, ge as f64 / total as f64)
}

/// The exact two-sided p-value `min(1, 2 · min(P(W+ ≤ w), P(W+ ≥ w)))`, `w2 = 2w`.
fn exact_p(doubled: &[u64], w2: u64) -> f64 {
    let (le, ge) = exact_tails(doubled, w2);
    (2.0 * le.min(ge)).min(1.0)
}

/// The normal approximation of the two-sided p-value of `W+ = w` with `n` non-zero
/// differences and tie term `tie_sum = Σ(t³ − t)`, with continuity correction 0.5.
fn normal_p(n: usize, tie_sum: f64, w: f64) -> f64 {
    let nf = n as f64;
    let mean = nf * (nf + 1.0) / 4.0;
    let var = nf * (nf + 1.0) * (2.0 * nf + 1.0) / 24.0 - tie_sum / 48.0;
    let z = ((w - mean).abs() - 0.5).max(0.0) / var.sqrt();
    // 2 (1 − Φ(z)) = erfc(z / √2).
    libm::erfc(z / std::f64::consts::SQRT_2).min(1.0)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Doubled ranks 2, 4, …, 2n: no ties.
    fn untied(n: u64) -> Vec<u64> {
        (1..=n).map(|r| 2 * r).collect()
    }

    /// `P(W+ ≤ w)` without ties for `n` differences.
    fn cdf(n: u64, w: u64) -> f64 {
        exact_tails(&untied(n), 2 * w).0
    }

    /// The two-sided signed-rank p-value by brute force: ranks by their definition (count of
    /// smaller `|d|` plus the mean position among the equal ones), every one of the `2^n`
    /// sign vectors enumerated.
    fn brute_p(d: &[f64]) -> (f64, f64) {
        let x: Vec<f64> = d.iter().copied().filter(|&v| v != 0.0).collect();
        let n = x.len();
        if n == 0 {
            return (0.0, 1.0);
        }
        let a: Vec<f64> = x.iter().map(|v| v.abs()).collect();
        let ranks: Vec<f64> = (0..n)
            .map(|i| {
                let less = a.iter().filter(|&&y| y < a[i]).count() as f64;
                let equal = a.iter().filter(|&&y| y == a[i]).count() as f64;
                less + (equal + 1.0) / 2.0
            })
            .collect();
        let w: f64 = (0..n).filter(|&i| x[i] > 0.0).map(|i| ranks[i]).sum();
        let (mut le, mut ge) = (0u64, 0u64);
        for mask in 0u64..(1 << n) {
            let s: f64 = (0..n)
                .filter(|&i| (mask >> i) & 1 == 1)
                .map(|i| ranks[i])
                .sum();
            // Sums of halves are exact in f64.
            if s <= w {
                le += 1;
            }
            if s >= w {
                ge += 1;
            }
        }
        let total = (1u64 << n) as f64;
        (
            w,
            (2.0 * (le as f64 / total).min(ge as f64 / total)).min(1.0),
        )
    }

    /// A small deterministic generator for test inputs (64-bit LCG, Knuth's constants).
    struct Lcg(u64);
    impl Lcg {
        fn next(&mut self) -> u64 {
            self.0 = self
                .0
                .wrapping_mul(6_364_136_223_846_793_005)
                .wrapping_add(1_442_695_040_888_963_407);
            self.0 >> 33
        }
    }

    #[test]
    fn exact_tails_match_closed_forms_and_tables() {
        for n in 1..=30u64 {
            // Only the empty subset sums to 0; {1} is the only other sum ≤ 1.
            let two_n = 0.5f64.powi(n as i32);
            assert_eq!(cdf(n, 0), two_n, "n {n}");
            assert_eq!(cdf(n, 1), 2.0 * two_n, "n {n}");
            // Symmetry: P(W+ ≥ w) = P(W+ ≤ n(n+1)/2 − w), here w = 3.
            if n >= 3 {
                let m = n * (n + 1) / 2;
                assert_eq!(exact_tails(&untied(n), 6).1, cdf(n, m - 3), "n {n}");
            }
        }
        // R: psignrank(8, 10) = 25/1024, psignrank(10, 10) = 43/1024, psignrank(0, 5) = 1/32,
        // psignrank(3, 8) = 5/256.
        assert_eq!(cdf(10, 8), 25.0 / 1024.0);
        assert_eq!(cdf(10, 8), 0.024_414_062_5);
        assert_eq!(cdf(10, 10), 43.0 / 1024.0);
        assert_eq!(cdf(5, 0), 1.0 / 32.0);
        assert_eq!(cdf(8, 3), 5.0 / 256.0);
        // The whole distribution sums to 1 and is the last value of the cdf.
        assert_eq!(cdf(10, 55), 1.0);
    }

    #[test]
    fn dp_equals_brute_force_enumeration() {
        let mut rng = Lcg(20_261_217);
        for len in 1..=12usize {
            for trial in 0..40 {
                let d: Vec<f64> = (0..len)
                    .map(|_| match trial % 4 {
                        // Distinct magnitudes, mixed signs.
                        0 => (rng.next() % 2000) as f64 / 7.0 - 140.0,
                        // Heavy ties and zeros: integers −3..=3.
                        1 => (rng.next() % 7) as f64 - 3.0,
                        // Ties of ±equal magnitudes, some zeros, halves.
                        2 => ((rng.next() % 5) as f64 - 2.0) * 0.5,
                        // Ties without zeros.
                        _ => [-2.0, -1.0, 1.0, 2.0, 2.0, 3.0][(rng.next() % 6) as usize],
                    })
                    .collect();
                if d.iter().filter(|&&v| v != 0.0).count() > 10 {
                    continue;
                }
                let (w, p, exact) = wilcoxon_signed_rank(&d);
                let (bw, bp) = brute_p(&d);
                assert!(exact, "{d:?}");
                assert_eq!(w, bw, "{d:?}");
                assert!((p - bp).abs() < 1e-12, "{d:?}: dp {p}, brute {bp}");
            }
        }
    }

    #[test]
    fn zeros_all_zero_and_empty() {
        assert_eq!(wilcoxon_signed_rank(&[0.0, 0.0, -0.0]), (0.0, 1.0, true));
        let (w, p, exact) = wilcoxon_signed_rank(&[]);
        assert!(w.is_nan() && p.is_nan() && !exact);
        // Zeros are dropped before ranking: the same as without them.
        assert_eq!(
            wilcoxon_signed_rank(&[0.0, 1.0, -2.0, 3.0, 0.0, 4.0]),
            wilcoxon_signed_rank(&[1.0, -2.0, 3.0, 4.0])
        );
        // Non-finite entries are left out.
        assert_eq!(
            wilcoxon_signed_rank(&[f64::NAN, 1.0, -2.0, f64::INFINITY, 3.0, 4.0]),
            wilcoxon_signed_rank(&[1.0, -2.0, 3.0, 4.0])
        );
        // One positive difference: W+ = 1, P(W+ ≥ 1) = 1/2, p = 1.
        assert_eq!(wilcoxon_signed_rank(&[2.5]), (1.0, 1.0, true));
    }

    #[test]
    fn normal_approximation_is_close_to_the_exact_dp() {
        // n = 60 without ties: mean 915, variance 18452.5.
        let doubled = untied(60);
        for w in [500.0, 600.0, 700.0, 800.0, 880.0, 915.0, 1100.0, 1300.0] {
            let exact = exact_p(&doubled, (2.0 * w) as u64);
            let approx = normal_p(60, 0.0, w);
            assert!((exact - approx).abs() < 0.01, "w {w}: {exact} vs {approx}");
        }
        // With ties the tie-corrected variance: the public function above EXACT_MAX against
        // the exact DP on the same midranks.
        let mut rng = Lcg(7);
        for _ in 0..5 {
            let d: Vec<f64> = (0..60)
                .map(|_| (rng.next() % 13) as f64 - 5.0)
                .filter(|&v| v != 0.0)
                .collect();
            assert!(d.len() > EXACT_MAX);
            let (w, p, exact) = wilcoxon_signed_rank(&d);
            assert!(!exact);
            let (w_exact, p_exact, is_exact) = signed_rank_with(&d, 127);
            assert!(is_exact);
            assert_eq!(w, w_exact);
            assert!((p - p_exact).abs() < 0.01, "{p} vs {p_exact}");
        }
        // All |d| tied (one group, t = n): every midrank is (n + 1)/2, W+ is (n + 1)/2 times
        // a Binomial(n, ½), and the tie-corrected variance n(n+1)(2n+1)/24 − (n³ − n)/48
        // reduces to that binomial's n(n + 1)²/16. n = 60, 20 positive: W+ = 610.
        let d: Vec<f64> = (0..60).map(|i| if i < 20 { 1.0 } else { -1.0 }).collect();
        let (w, p, exact) = wilcoxon_signed_rank(&d);
        assert_eq!((w, exact), (610.0, false));
        let z = (915.0f64 - 610.0 - 0.5) / (60.0 * 61.0 * 61.0 / 16.0f64).sqrt();
        assert!((p - libm::erfc(z / std::f64::consts::SQRT_2)).abs() < 1e-12);
        let (_, p_exact, _) = signed_rank_with(&d, 127);
        assert!((p - p_exact).abs() < 0.01, "{p} vs {p_exact}");
        // The switch: EXACT_MAX non-zero differences are exact, one more is not.
        let d: Vec<f64> = (1..=EXACT_MAX + 1).map(|i| i as f64).collect();
        assert!(wilcoxon_signed_rank(&d[..EXACT_MAX]).2);
        assert!(!wilcoxon_signed_rank(&d).2);
    }
}
