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
//! # The signed-rank test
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
//!
//! [`holm`] adjusts the p-values of several arms for multiplicity. [`normal_cdf`] and
//! [`normal_quantile`] are computed here: `Φ` from the `libm` crate's `erfc`, `Φ⁻¹` by
//! Wichura's algorithm AS 241 (PPND16), with the logarithm of [`crate::math`], so both have
//! the same bits on every CPU.

use super::stats::t_quantile;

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

/// The largest number of (non-zero) differences for which the signed-rank p-value and the
/// Hodges–Lehmann interval use the exact distribution; above it, the normal approximation.
pub const EXACT_MAX: usize = 50;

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
fn null_counts(doubled: &[u64]) -> Vec<u128> {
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

/// The standard normal distribution function `Φ(x) = erfc(−x/√2)/2` (`NaN` for `NaN`).
pub fn normal_cdf(x: f64) -> f64 {
    0.5 * libm::erfc(-x / std::f64::consts::SQRT_2)
}

/// The standard normal quantile `Φ⁻¹(p)` by Wichura's AS 241 (PPND16, relative error about
/// 1e−16): `−inf` at 0, `inf` at 1, `NaN` outside `[0, 1]` or for `NaN`.
#[allow(
    clippy::excessive_precision,
    reason = "AS 241's coefficients as published, to check the transcription"
)]
pub fn normal_quantile(p: f64) -> f64 {
    const A: [f64; 8] = [
        3.387_132_872_796_366_608,
        1.331_416_678_917_843_774_5e2,
        1.971_590_950_306_551_442_7e3,
        1.373_169_376_550_946_112_5e4,
        4.592_195_393_154_987_145_7e4,
        6.726_577_092_700_870_085_3e4,
        3.343_057_558_358_812_810_5e4,
        2.509_080_928_730_122_672_7e3,
    ];
    const B: [f64; 8] = [
        1.0,
        4.231_333_070_160_091_125_2e1,
        6.871_870_074_920_579_083e2,
        5.394_196_021_424_751_107_7e3,
        2.121_379_430_158_659_586_7e4,
        3.930_789_580_009_271_061e4,
        2.872_908_573_572_194_267_4e4,
        5.226_495_278_852_854_561e3,
    ];
    const C: [f64; 8] = [
        1.423_437_110_749_683_577_34,
        4.630_337_846_156_545_295_9,
        5.769_497_221_460_691_405_5,
        3.647_848_324_763_204_605_04,
        1.270_458_252_452_368_382_58,
        2.417_807_251_774_506_117_7e-1,
        2.272_384_498_926_918_458_33e-2,
        7.745_450_142_783_414_076_4e-4,
    ];
    const D: [f64; 8] = [
        1.0,
        2.053_191_626_637_758_821_87,
        1.676_384_830_183_803_849_4,
        6.897_673_349_851_000_045_5e-1,
        1.481_039_764_274_800_745_9e-1,
        1.519_866_656_361_645_719_66e-2,
        5.475_938_084_995_344_946e-4,
        1.050_750_071_644_416_843_24e-9,
    ];
    const E: [f64; 8] = [
        6.657_904_643_501_103_777_2,
        5.463_784_911_164_114_369_9,
        1.784_826_539_917_291_335_8,
        2.965_605_718_285_048_912_3e-1,
        2.653_218_952_657_612_309_3e-2,
        1.242_660_947_388_078_438_6e-3,
        2.711_555_568_743_487_578_15e-5,
        2.010_334_399_292_288_132_65e-7,
    ];
    const F: [f64; 8] = [
        1.0,
        5.998_322_065_558_879_376_9e-1,
        1.369_298_809_227_358_053_1e-1,
        1.487_536_129_085_061_485_25e-2,
        7.868_691_311_456_132_591e-4,
        1.846_318_317_510_054_681_8e-5,
        1.421_511_758_316_445_888_7e-7,
        2.044_263_103_389_939_785_64e-15,
    ];
    fn poly(c: &[f64; 8], x: f64) -> f64 {
        c.iter().rev().fold(0.0, |acc, &k| acc * x + k)
    }
    if p.is_nan() || !(0.0..=1.0).contains(&p) {
        return f64::NAN;
    }
    if p == 0.0 {
        return f64::NEG_INFINITY;
    }
    if p == 1.0 {
        return f64::INFINITY;
    }
    let q = p - 0.5;
    if q.abs() <= 0.425 {
        let r = 0.180_625 - q * q;
        return q * poly(&A, r) / poly(&B, r);
    }
    let tail = if q < 0.0 { p } else { 1.0 - p };
    let r = (-crate::math::ln(tail)).sqrt();
    let x = if r <= 5.0 {
        poly(&C, r - 1.6) / poly(&D, r - 1.6)
    } else {
        poly(&E, r - 5.0) / poly(&F, r - 5.0)
    };
    if q < 0.0 {
        -x
    } else {
        x
    }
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
    fn normal_functions() {
        assert!((normal_quantile(0.975) - 1.959_963_984_540_054).abs() < 1e-9);
        assert!((normal_quantile(0.025) + 1.959_963_984_540_054).abs() < 1e-9);
        assert_eq!(normal_quantile(0.5), 0.0);
        assert!((normal_cdf(1.96) - 0.975_002_104_851_780).abs() < 1e-12);
        assert_eq!(normal_cdf(0.0), 0.5);
        // Φ(1) − Φ(−1) = erf(1/√2) = 0.682689492137086 (the "68 %" of one standard deviation).
        assert!((normal_cdf(1.0) - normal_cdf(-1.0) - 0.682_689_492_137_086).abs() < 1e-14);
        assert!((normal_cdf(-1.0) - 0.158_655_253_931_457).abs() < 1e-14);
        // Round trips through all three regions of AS 241, the tails to relative 1e-12.
        for p in [
            1e-300, 1e-100, 1e-30, 1e-12, 1e-6, 0.01, 0.07, 0.3, 0.5, 0.74, 0.93, 0.999,
        ] {
            let x = normal_quantile(p);
            assert!((normal_cdf(x) - p).abs() <= 1e-12 * p, "p {p}");
            // Symmetric, where 1 − p is close enough to exact.
            if p >= 1e-6 {
                assert!(
                    (normal_quantile(1.0 - p) + x).abs() <= 1e-8 * x.abs().max(1.0),
                    "p {p}"
                );
            }
        }
        assert_eq!(normal_quantile(0.0), f64::NEG_INFINITY);
        assert_eq!(normal_quantile(1.0), f64::INFINITY);
        assert!(normal_quantile(1.5).is_nan() && normal_quantile(f64::NAN).is_nan());
        assert!(normal_cdf(f64::NAN).is_nan());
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
