//! `ln Γ` and the χ² distribution: survival function and quantiles, for the innovation gate
//! ([`super::ekf`]) and the NEES intervals of a run's summary.
//!
//! `P(χ²_k > x) = Q(k/2, x/2)`, the regularised upper incomplete gamma function, by its power
//! series below `a + 1` and its continued fraction (modified Lentz) above; `ln Γ` by Lanczos
//! (g = 7, 9 terms, relative error ~1e-15). Quantiles by bisection on the survival function.

use crate::math;

/// `ln Γ(a)`, `a > 0`.
pub fn ln_gamma(a: f64) -> f64 {
    const G: [f64; 9] = [
        0.999_999_999_999_809_9,
        676.520_368_121_885_1,
        -1_259.139_216_722_402_8,
        771.323_428_777_653_1,
        -176.615_029_162_140_6,
        12.507_343_278_686_905,
        -0.138_571_095_265_720_12,
        9.984_369_578_019_572e-6,
        1.505_632_735_149_311_6e-7,
    ];
    if a < 0.5 {
        // Reflection: Γ(a) Γ(1 − a) = π / sin(πa).
        let pi = std::f64::consts::PI;
        return math::ln(pi / math::sin(pi * a)) - ln_gamma(1.0 - a);
    }
    let a = a - 1.0;
    let t = a + 7.5;
    let mut s = G[0];
    for (i, g) in G.iter().enumerate().skip(1) {
        s += g / (a + i as f64);
    }
    0.5 * math::ln(2.0 * std::f64::consts::PI) + (a + 0.5) * math::ln(t) - t + math::ln(s)
}

/// Regularised upper incomplete gamma `Q(a, x)`, `a > 0`, `x ≥ 0`.
fn gamma_q(a: f64, x: f64) -> f64 {
    if x <= 0.0 {
        return 1.0;
    }
    let lead = math::exp(a * math::ln(x) - x - ln_gamma(a));
    if x < a + 1.0 {
        // P(a, x) = e^{−x} x^a / Γ(a+1) Σ x^n / ((a+1)…(a+n)).
        let (mut term, mut sum, mut n) = (1.0 / a, 1.0 / a, a);
        for _ in 0..10_000 {
            n += 1.0;
            term *= x / n;
            sum += term;
            if term.abs() < sum.abs() * 1e-17 {
                break;
            }
        }
        (1.0 - sum * lead).max(0.0)
    } else {
        // Q(a, x) = e^{−x} x^a / Γ(a) · 1/(x+1−a− 1·(1−a)/(x+3−a− …)).
        let tiny = 1e-300;
        let mut b = x + 1.0 - a;
        let mut c = 1.0 / tiny;
        let mut d = 1.0 / b;
        let mut h = d;
        for i in 1..10_000 {
            let an = -(i as f64) * (i as f64 - a);
            b += 2.0;
            d = an * d + b;
            if d.abs() < tiny {
                d = tiny;
            }
            c = b + an / c;
            if c.abs() < tiny {
                c = tiny;
            }
            d = 1.0 / d;
            let delta = d * c;
            h *= delta;
            if (delta - 1.0).abs() < 1e-16 {
                break;
            }
        }
        lead * h
    }
}

/// `P(χ²_k > x)`.
pub fn survival(x: f64, k: f64) -> f64 {
    gamma_q(0.5 * k, 0.5 * x)
}

/// The `p`-quantile of `χ²_k`: the `x` with `P(χ²_k ≤ x) = p`, `0 < p < 1`.
pub fn quantile(p: f64, k: f64) -> f64 {
    let tail = 1.0 - p;
    let (mut lo, mut hi) = (0.0, k.max(1.0));
    while survival(hi, k) > tail {
        hi *= 2.0;
    }
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if mid <= lo || mid >= hi {
            break;
        }
        if survival(mid, k) > tail {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

/// The two-sided 95% interval of `χ²_k`: its 2.5% and 97.5% quantiles.
pub fn interval95(k: f64) -> (f64, f64) {
    (quantile(0.025, k), quantile(0.975, k))
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Quantiles against published tables (Abramowitz & Stegun 26.8; NIST), and the closed form
    /// `P(χ²_2 > x) = e^{−x/2}`.
    #[test]
    fn quantiles_match_tables_and_closed_form() {
        let table = [
            (0.95, 3.0, 7.814_728),
            (0.999_999, 3.0, 30.664_3),
            (0.025, 5.0, 0.831_211_6),
            (0.975, 5.0, 12.832_50),
            (0.025, 90.0, 65.646_6),
            (0.975, 90.0, 118.135_9),
            (0.99, 1.0, 6.634_897),
            // The 99.9% intervals of the run's consistency warnings (SciPy's chi2.ppf).
            (0.0005, 5.0, 0.158_137_5),
            (0.9995, 5.0, 22.105_33),
            (0.0005, 90.0, 52.275_78),
            (0.9995, 90.0, 140.782_3),
        ];
        for (p, k, want) in table {
            let got = quantile(p, k);
            assert!(
                (got - want).abs() < 1e-4 * want,
                "χ²({k}) {p}: {got}, table {want}"
            );
        }
        for x in [0.1f64, 1.0, 5.0, 30.0, 100.0] {
            let want = math::exp(-0.5 * x);
            assert!((survival(x, 2.0) - want).abs() < 1e-13 * want.max(1e-300) + 1e-300);
        }
        // k = 3: erfc(√(x/2)) + √(2x/π) e^{−x/2}; at x = 7.814728 the tail is 0.05.
        assert!((survival(7.814_728, 3.0) - 0.05).abs() < 1e-7);
    }
}
