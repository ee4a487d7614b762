//! Paired comparison of one arm of a study with a reference arm, run by run with the same seed
//! (the statistics behind `ceslam study compare`). Pure statistics, no I/O.
//!
//! [`paired`] takes the two arms' values of one metric in seed order and forms the
//! differences `d_i = arm_i − ref_i`. A pair with an `inf` or `NaN` on either side is left out
//! (and counted in [`Paired::dropped`]). Of the differences it gives:
//!
//! - the mean with its Student-t interval, `mean ± t((1 + c)/2, n − 1) · s / √n`, as
//!   [`super::stats`] does for one arm;
//! - the sample median with the distribution-free sign-test interval `[d_(k), d_(n+1−k)]` of
//!   the order statistics, `k` the largest with `P(B ≤ k − 1) ≤ (1 − c)/2` for
//!   `B ~ Binomial(n, 1/2)` (exact), so the coverage `1 − 2 P(B ≤ k − 1)` is at least `c`;
//! - the Hodges–Lehmann estimate, the median of the `n(n + 1)/2` Walsh averages
//!   `(d_i + d_j)/2, i ≤ j`, with its Wilcoxon interval `[W_(k), W_(M+1−k)]` of the sorted
//!   Walsh averages (`M = n(n + 1)/2`), `k − 1` the largest `w` with `P(W+ ≤ w) ≤ (1 − c)/2`
//!   under the null distribution of the signed-rank statistic without ties: exact for
//!   `n ≤ EXACT_MAX` (coverage at least `c` for continuous data), from the normal
//!   approximation with continuity correction above (`k − 1 = ⌊n(n+1)/4 − 1/2 − z σ⌋`,
//!   `z = Φ⁻¹((1 + c)/2)`, `σ² = n(n+1)(2n+1)/24`; coverage about `c`). All `n` differences,
//!   zeros included, enter the Walsh averages; memory and time are `O(n²)`, so beyond
//!   [`HL_MAX`] pairs the three are `NaN`;
//! - the two-sided Wilcoxon signed-rank test of `d` symmetric about 0 ([`wilcoxon_signed_rank`]);
//! - wins, ties and losses of the arm, pair by pair, by the metric's [`Better`] direction;
//! - the reference's mean over the pairs used and the mean difference relative to it.
//!
//! An interval whose level cannot be reached with `n` pairs (`2^−n > (1 − c)/2` for the
//! median's and the exact Hodges–Lehmann interval), or asked at a level outside `0 < c < 1`,
//! is `NaN` at both ends.
//!
//! The signed-rank test's rules (zeros, ties, the exact and the approximate p-value) are in
//! [`super::signed_rank`], `Φ⁻¹` is [`super::stats::normal_quantile`], and [`holm`] adjusts
//! the p-values of several arms for multiplicity.

use super::signed_rank::null_counts;
pub use super::signed_rank::{wilcoxon_signed_rank, EXACT_MAX};
use super::stats::{normal_quantile, t_quantile};

/// Which direction of a metric is better.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Better {
    /// Smaller values are better (an error, a trace).
    Lower,
    /// Larger values are better (an observation count).
    Higher,
}

/// Result of comparing one arm with the reference, paired by seed. Differences are
/// arm − reference.
#[derive(Clone, Copy, Debug, PartialEq, serde::Serialize)]
pub struct Paired {
    /// Pairs used: both values finite (pairs with `inf` or `NaN` on either side are left out).
    pub n: usize,
    /// Pairs left out for a non-finite value.
    pub dropped: usize,
    /// Mean of the differences `d_i = arm_i − ref_i` (`NaN` when `n = 0`).
    pub mean_diff: f64,
    /// Lower end of the Student-t interval of the mean difference at the confidence level
    /// (`NaN` for `n < 2`).
    pub ci_lo: f64,
    /// Upper end of the Student-t interval.
    pub ci_hi: f64,
    /// Sample median of the differences (`NaN` when `n = 0`).
    pub median_diff: f64,
    /// Lower end of the sign-test interval of the median, `d_(k)` (`NaN` when `n` is too small
    /// to reach the level).
    pub median_lo: f64,
    /// Upper end of the sign-test interval, `d_(n+1−k)`.
    pub median_hi: f64,
    /// Hodges–Lehmann estimate: the median of the Walsh averages `(d_i + d_j)/2, i ≤ j`.
    pub hl_diff: f64,
    /// Lower end of the Wilcoxon interval of the Hodges–Lehmann estimate (`NaN` when
    /// unreachable).
    pub hl_lo: f64,
    /// Upper end of the Wilcoxon interval.
    pub hl_hi: f64,
    /// Two-sided Wilcoxon signed-rank p-value of the differences (`NaN` when `n = 0`).
    pub wilcoxon_p: f64,
    /// Whether [`Paired::wilcoxon_p`] is exact (at most [`EXACT_MAX`] non-zero differences)
    /// rather than the normal approximation.
    pub wilcoxon_exact: bool,
    /// Pairs where the arm is better than the reference.
    pub wins: usize,
    /// Pairs where the two are equal.
    pub ties: usize,
    /// Pairs where the arm is worse.
    pub losses: usize,
    /// Mean of the reference over the pairs used (`NaN` when `n = 0`).
    pub ref_mean: f64,
    /// `mean_diff / |ref_mean|` (`NaN` when `ref_mean` is 0 or `NaN`).
    pub rel_diff: f64,
}

/// The most pairs for which the Hodges–Lehmann estimate and interval are computed: their
/// `n(n + 1)/2` Walsh averages are formed and sorted (5,000 pairs: 12.5 million values, 100 MB);
/// beyond, those three fields are `NaN` (the median, its interval and the test still are).
pub const HL_MAX: usize = 5_000;

/// Compares `arm` with `reference`, paired by index (by seed), at the two-sided confidence
/// level `confidence` (`0 < confidence < 1`, else every interval is `NaN`); `better` decides
/// wins and losses.
///
/// The two slices must have the same length (checked in debug builds; in release builds the
/// longer one's tail is ignored). With no usable pair every statistic is `NaN` and every
/// count but [`Paired::dropped`] is 0.
pub fn paired(arm: &[f64], reference: &[f64], confidence: f64, better: Better) -> Paired {
    debug_assert_eq!(
        arm.len(),
        reference.len(),
        "paired: the arm and the reference differ in length"
    );
    let mut d = Vec::with_capacity(arm.len().min(reference.len()));
    let (mut dropped, mut wins, mut ties, mut losses) = (0, 0, 0, 0);
    let mut ref_sum = 0.0;
    for (&a, &r) in arm.iter().zip(reference) {
        if !(a.is_finite() && r.is_finite()) {
            dropped += 1;
            continue;
        }
        d.push(a - r);
        ref_sum += r;
        let arm_better = match better {
            Better::Lower => a < r,
            Better::Higher => a > r,
        };
        if a == r {
            ties += 1;
        } else if arm_better {
            wins += 1;
        } else {
            losses += 1;
        }
    }
    let n = d.len();
    let nf = n as f64;
    let valid = confidence > 0.0 && confidence < 1.0;
    let alpha_half = (1.0 - confidence) / 2.0;

    let (mean_diff, ref_mean) = if n == 0 {
        (f64::NAN, f64::NAN)
    } else {
        (d.iter().sum::<f64>() / nf, ref_sum / nf)
    };
    let (ci_lo, ci_hi) = if n >= 2 && valid {
        let var = d.iter().map(|x| (x - mean_diff).powi(2)).sum::<f64>() / (nf - 1.0);
        let half = t_quantile((1.0 + confidence) / 2.0, nf - 1.0) * (var / nf).sqrt();
        (mean_diff - half, mean_diff + half)
    } else {
        (f64::NAN, f64::NAN)
    };

    let mut sorted = d.clone();
    sorted.sort_by(f64::total_cmp);
    let median_diff = median_of_sorted(&sorted);
    let (median_lo, median_hi) = match valid.then(|| sign_rank(n, alpha_half)).flatten() {
        Some(k) => (sorted[k - 1], sorted[n - k]),
        None => (f64::NAN, f64::NAN),
    };

    // The Walsh averages take n(n + 1)/2 values: beyond HL_MAX pairs they are not formed.
    let walsh = if n <= HL_MAX {
        walsh_averages(&d)
    } else {
        Vec::new()
    };
    let hl_diff = median_of_sorted(&walsh);
    let (hl_lo, hl_hi) = match (valid && n <= HL_MAX)
        .then(|| hl_rank(n, confidence, EXACT_MAX))
        .flatten()
    {
        Some(k) => (walsh[k - 1], walsh[walsh.len() - k]),
        None => (f64::NAN, f64::NAN),
    };

    let (_, wilcoxon_p, wilcoxon_exact) = wilcoxon_signed_rank(&d);
    let rel_diff = if ref_mean == 0.0 || ref_mean.is_nan() {
        f64::NAN
    } else {
        mean_diff / ref_mean.abs()
    };
    Paired {
        n,
        dropped,
        mean_diff,
        ci_lo,
        ci_hi,
        median_diff,
        median_lo,
        median_hi,
        hl_diff,
        hl_lo,
        hl_hi,
        wilcoxon_p,
        wilcoxon_exact,
        wins,
        ties,
        losses,
        ref_mean,
        rel_diff,
    }
}

/// The rank `k` (1-based) of the sign-test interval `[d_(k), d_(n+1−k)]`: the largest `k ≥ 1`
/// with `P(B ≤ k − 1) ≤ alpha_half`, `B ~ Binomial(n, 1/2)`; `None` if even `k = 1` fails.
fn sign_rank(n: usize, alpha_half: f64) -> Option<usize> {
    if n == 0 {
        return None;
    }
    // P(B = j) = C(n, j) / 2^n, by the ratio P(B = j + 1) / P(B = j) = (n − j) / (j + 1):
    // from 2^−n itself while it is a normal number, in logarithms beyond.
    let small = n <= 1000;
    let nf = n as f64;
    let (mut pmf, mut log_pmf) = if small {
        (0.5f64.powi(n as i32), 0.0)
    } else {
        (0.0, -nf * crate::math::ln(2.0))
    };
    let mut cdf = 0.0;
    let mut k = 0;
    for j in 0..n {
        let p = if small {
            pmf
        } else {
            crate::math::exp(log_pmf)
        };
        cdf += p;
        if cdf > alpha_half {
            break;
        }
        k = j + 1;
        let ratio = (nf - j as f64) / (j as f64 + 1.0);
        if small {
            pmf *= ratio;
        } else {
            log_pmf += crate::math::ln(ratio);
        }
    }
    (k >= 1).then_some(k)
}

/// The rank `k` (1-based) of the Wilcoxon interval `[W_(k), W_(M+1−k)]` of the sorted Walsh
/// averages of `n` differences at level `confidence`: `k − 1` the largest `w` with
/// `P(W+ ≤ w) ≤ (1 − confidence)/2` under the no-ties null distribution, exact for
/// `n ≤ exact_max`, else from the normal approximation; `None` when unreachable.
fn hl_rank(n: usize, confidence: f64, exact_max: usize) -> Option<usize> {
    if n == 0 {
        return None;
    }
    let alpha_half = (1.0 - confidence) / 2.0;
    let m = n * (n + 1) / 2;
    if n <= exact_max {
        let doubled: Vec<u64> = (1..=n as u64).map(|r| 2 * r).collect();
        let counts = null_counts(&doubled);
        let total = counts.iter().sum::<u128>() as f64;
        let mut cum = 0u128;
        let mut k = 0;
        for w in 0..=m {
            cum += counts[2 * w];
            if cum as f64 / total > alpha_half {
                break;
            }
            k = w + 1;
        }
        (k >= 1).then_some(k)
    } else {
        let nf = n as f64;
        let mean = nf * (nf + 1.0) / 4.0;
        let sd = (nf * (nf + 1.0) * (2.0 * nf + 1.0) / 24.0).sqrt();
        let w = (mean - 0.5 - normal_quantile((1.0 + confidence) / 2.0) * sd).floor();
        (w >= 0.0).then(|| w as usize + 1)
    }
}

/// The Walsh averages `(d_i + d_j)/2, i ≤ j`, sorted.
fn walsh_averages(d: &[f64]) -> Vec<f64> {
    let mut w = Vec::with_capacity(d.len() * (d.len() + 1) / 2);
    for (i, &a) in d.iter().enumerate() {
        for &b in &d[i..] {
            w.push((a + b) / 2.0);
        }
    }
    w.sort_by(f64::total_cmp);
    w
}

/// The median of sorted values (`NaN` for none).
fn median_of_sorted(x: &[f64]) -> f64 {
    match x.len() {
        0 => f64::NAN,
        n if n % 2 == 1 => x[n / 2],
        n => (x[n / 2 - 1] + x[n / 2]) / 2.0,
    }
}

/// Holm's step-down adjusted p-values, in the order of `p`: with the `m` non-`NaN` values
/// sorted, `p_(1) ≤ … ≤ p_(m)`, the `i`-th is `max_{j ≤ i} min(1, (m − j + 1) p_(j))`
/// (monotone in `p`, capped at 1). `NaN` entries are passed through and not counted in `m`.
pub fn holm(p: &[f64]) -> Vec<f64> {
    let mut order: Vec<usize> = (0..p.len()).filter(|&i| !p[i].is_nan()).collect();
    order.sort_by(|&a, &b| p[a].total_cmp(&p[b]));
    let m = order.len();
    let mut adjusted = p.to_vec();
    let mut running = f64::NEG_INFINITY;
    for (j, &i) in order.iter().enumerate() {
        running = running.max(((m - j) as f64 * p[i]).min(1.0));
        adjusted[i] = running;
    }
    adjusted
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    #[allow(
        clippy::approx_constant,
        reason = "3.14 is a score of the example, not π"
    )]
    fn hollander_wolfe_depression_example() {
        // Hollander & Wolfe (1973), p. 29, Hamilton depression scale before (x) and after (y)
        // tranquilliser: the example of R's ?wilcox.test, which gives V = 40 and the one-sided
        // p-value 0.01953 (= 10/512); the two-sided one is 20/512.
        let x = [1.83, 0.50, 1.62, 2.48, 1.68, 1.88, 1.55, 3.06, 1.30];
        let y = [0.878, 0.647, 0.598, 2.05, 1.06, 1.29, 1.06, 3.14, 1.29];
        let d: Vec<f64> = x.iter().zip(&y).map(|(a, b)| a - b).collect();
        let (w, p, exact) = wilcoxon_signed_rank(&d);
        assert_eq!(w, 40.0);
        assert!(exact);
        assert!((p - 20.0 / 512.0).abs() < 1e-15);
        assert!((p / 2.0 - 0.01953).abs() < 5e-6);
        let r = paired(&x, &y, 0.95, Better::Higher);
        assert_eq!(r.wilcoxon_p, p);
        assert_eq!((r.wins, r.ties, r.losses), (7, 0, 2));
    }

    #[test]
    fn holm_by_hand() {
        // Sorted: 0.005·4 = 0.02, 0.01·3 = 0.03, 0.03·2 = 0.06, 0.04·1 = 0.04 → max 0.06.
        let adj = holm(&[0.01, 0.04, 0.03, 0.005]);
        for (a, e) in adj.iter().zip([0.03, 0.06, 0.06, 0.02]) {
            assert!((a - e).abs() < 1e-15, "{adj:?}");
        }
        // NaN passes through and does not count in m (m = 2 here).
        let adj = holm(&[0.01, f64::NAN, 0.04]);
        assert!((adj[0] - 0.02).abs() < 1e-15 && adj[1].is_nan() && (adj[2] - 0.04).abs() < 1e-15);
        // Capped at 1.
        assert_eq!(holm(&[0.6, 0.5]), vec![1.0, 1.0]);
        assert_eq!(holm(&[0.2]), vec![0.2]);
        assert!(holm(&[]).is_empty());
    }

    #[test]
    fn t_interval_by_hand() {
        // d = 1, 2, 6: mean 3, s² = (4 + 1 + 9)/2 = 7; df = 2 has t(p) = (2p − 1)√(2/(4p(1 − p))).
        let r = paired(&[1.0, 2.0, 6.0], &[0.0; 3], 0.95, Better::Lower);
        let t = 0.95 * (2.0f64 / (4.0 * 0.975 * 0.025)).sqrt();
        let half = t * (7.0f64 / 3.0).sqrt();
        assert_eq!(r.mean_diff, 3.0);
        assert!((r.ci_lo - (3.0 - half)).abs() < 1e-9 && (r.ci_hi - (3.0 + half)).abs() < 1e-9);
        // The same differences from a non-zero reference.
        let s = paired(&[11.0, 12.0, 16.0], &[10.0; 3], 0.95, Better::Lower);
        assert!((s.ci_lo - r.ci_lo).abs() < 1e-12 && (s.ci_hi - r.ci_hi).abs() < 1e-12);
        assert_eq!(s.ref_mean, 10.0);
        assert!((s.rel_diff - 0.3).abs() < 1e-15);
        // n = 1: no interval.
        let one = paired(&[1.0], &[0.5], 0.95, Better::Lower);
        assert_eq!(
            (one.n, one.mean_diff, one.median_diff, one.hl_diff),
            (1, 0.5, 0.5, 0.5)
        );
        assert!(one.ci_lo.is_nan() && one.median_lo.is_nan() && one.hl_lo.is_nan());
    }

    #[test]
    fn sign_test_median_interval() {
        // n = 10 at 95 %: P(Bin(10, ½) ≤ 1) = 11/1024 ≤ 0.025 < P(≤ 2) = 56/1024: k = 2.
        assert_eq!(sign_rank(10, 0.025), Some(2));
        // At 80 %: P(≤ 2) = 56/1024 ≤ 0.1 < P(≤ 3) = 176/1024: k = 3.
        assert_eq!(sign_rank(10, 0.1), Some(3));
        let arm = [3.0, -1.0, 4.0, 1.5, 9.0, 2.6, 5.0, -3.5, 8.0, 7.9];
        let r = paired(&arm, &[0.0; 10], 0.95, Better::Lower);
        // Sorted: −3.5, −1, 1.5, 2.6, 3, 4, 5, 7.9, 8, 9.
        assert_eq!(r.median_diff, 3.5);
        assert_eq!((r.median_lo, r.median_hi), (-1.0, 8.0));
        // n = 5: 2^−5 = 0.03125 > 0.025, unreachable at 95 %, [min, max] at 90 %.
        let five = [2.0, -1.0, 4.0, 3.0, 0.5];
        let r = paired(&five, &[0.0; 5], 0.95, Better::Lower);
        assert!(r.median_lo.is_nan() && r.median_hi.is_nan());
        assert_eq!(r.median_diff, 2.0);
        let r = paired(&five, &[0.0; 5], 0.90, Better::Lower);
        assert_eq!((r.median_lo, r.median_hi), (-1.0, 4.0));
        // Large n (the logarithmic path above 1000) against the normal approximation of the
        // binomial, k − 1 ≈ n/2 − 1/2 − 1.96 √n / 2.
        for n in [400usize, 1000, 1001, 5000] {
            let k = sign_rank(n, 0.025).unwrap() as f64;
            let approx = n as f64 / 2.0 - 0.5 - 1.959_964 * (n as f64).sqrt() / 2.0 + 1.0;
            assert!((k - approx).abs() <= 1.5, "n {n}: {k} vs {approx}");
        }
    }

    #[test]
    fn hodges_lehmann_is_left_out_beyond_its_bound() {
        let n = HL_MAX + 1;
        let arm: Vec<f64> = (0..n).map(|i| (i % 7) as f64).collect();
        let reference = vec![3.0; n];
        let p = paired(&arm, &reference, 0.95, Better::Lower);
        assert_eq!(p.n, n);
        assert!(p.hl_diff.is_nan() && p.hl_lo.is_nan() && p.hl_hi.is_nan());
        assert!(p.median_lo.is_finite() && p.wilcoxon_p.is_finite() && p.ci_lo.is_finite());
        let small = paired(&arm[..HL_MAX], &reference[..HL_MAX], 0.95, Better::Lower);
        assert!(small.hl_diff.is_finite() && small.hl_lo.is_finite());
    }

    #[test]
    fn hodges_lehmann_estimate_and_interval() {
        // d = 0, 1, 5: Walsh averages 0, 0.5, 2.5, 1, 3, 5 → sorted 0, 0.5, 1, 2.5, 3, 5 →
        // median (1 + 2.5)/2.
        let r = paired(&[0.0, 1.0, 5.0], &[0.0; 3], 0.95, Better::Lower);
        assert_eq!(r.hl_diff, 1.75);
        // A sample symmetric about 2: the estimate is 2.
        let r = paired(&[-1.0, 1.0, 2.0, 3.0, 5.0], &[0.0; 5], 0.95, Better::Lower);
        assert_eq!(r.hl_diff, 2.0);
        // n = 5 at 95 %: P(W+ ≤ 0) = 1/32 > 0.025, unreachable.
        assert!(r.hl_lo.is_nan() && r.hl_hi.is_nan());
        // n = 10 at 95 %: P(W+ ≤ 8) = 0.0244 ≤ 0.025 < P(W+ ≤ 9) = 33/1024, so k = 9 and the
        // interval is [W_(9), W_(47)] of the 55 sorted Walsh averages.
        assert_eq!(hl_rank(10, 0.95, EXACT_MAX), Some(9));
        let arm = [3.0, -1.0, 4.0, 1.5, 9.0, 2.6, 5.0, -3.5, 8.0, 7.9];
        let r = paired(&arm, &[0.0; 10], 0.95, Better::Lower);
        let mut w = Vec::new();
        for i in 0..10 {
            for j in i..10 {
                w.push((arm[i] + arm[j]) / 2.0);
            }
        }
        w.sort_by(|a, b| a.partial_cmp(b).unwrap());
        assert_eq!(w.len(), 55);
        assert_eq!((r.hl_lo, r.hl_hi), (w[8], w[46]));
        assert_eq!(r.hl_diff, w[27]);
        // n = 6 at 95 %: 2^−6 ≤ 0.025 < 2·2^−6: k = 1, the extreme Walsh averages.
        assert_eq!(hl_rank(6, 0.95, EXACT_MAX), Some(1));
        // The normal approximation above EXACT_MAX lands within one rank of the exact value.
        for n in [51usize, 60, 100] {
            let exact = hl_rank(n, 0.95, 127).unwrap() as i64;
            let approx = hl_rank(n, 0.95, 0).unwrap() as i64;
            assert!((exact - approx).abs() <= 1, "n {n}: {exact} vs {approx}");
        }
    }

    #[test]
    fn wins_ties_losses_and_dropped_pairs() {
        let arm = [1.0, 2.0, 3.0, f64::NAN, 5.0, 6.0, 0.0];
        let reference = [2.0, 2.0, 1.0, 0.0, f64::INFINITY, 6.0, 5.0];
        // Used: (1, 2), (2, 2), (3, 1), (6, 6), (0, 5); d = −1, 0, 2, 0, −5.
        let lower = paired(&arm, &reference, 0.95, Better::Lower);
        assert_eq!((lower.n, lower.dropped), (5, 2));
        assert_eq!((lower.wins, lower.ties, lower.losses), (2, 2, 1));
        let higher = paired(&arm, &reference, 0.95, Better::Higher);
        assert_eq!((higher.wins, higher.ties, higher.losses), (1, 2, 2));
        assert!((lower.mean_diff + 0.8).abs() < 1e-15);
        assert!((lower.ref_mean - 3.2).abs() < 1e-15);
        assert!((lower.rel_diff + 0.25).abs() < 1e-15);
        assert_eq!(lower.median_diff, 0.0);
        // The p-value is the signed-rank test of the used differences.
        assert_eq!(
            lower.wilcoxon_p,
            wilcoxon_signed_rank(&[-1.0, 0.0, 2.0, 0.0, -5.0]).1
        );
        // No usable pair.
        let none = paired(
            &[f64::NAN, 1.0],
            &[1.0, f64::NEG_INFINITY],
            0.95,
            Better::Lower,
        );
        assert_eq!(
            (none.n, none.dropped, none.wins, none.ties, none.losses),
            (0, 2, 0, 0, 0)
        );
        for v in [
            none.mean_diff,
            none.ci_lo,
            none.median_diff,
            none.median_lo,
            none.hl_diff,
            none.hl_lo,
            none.wilcoxon_p,
            none.ref_mean,
            none.rel_diff,
        ] {
            assert!(v.is_nan());
        }
        // A zero reference mean gives no relative difference.
        assert!(paired(&[1.0, 2.0], &[-1.0, 1.0], 0.95, Better::Lower)
            .rel_diff
            .is_nan());
        // A level outside (0, 1) gives no intervals.
        let bad = paired(
            &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0],
            &[0.0; 7],
            1.5,
            Better::Lower,
        );
        assert!(bad.ci_lo.is_nan() && bad.median_lo.is_nan() && bad.hl_lo.is_nan());
    }
}
