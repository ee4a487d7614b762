//! Statistics of a grid point: n, mean, sample standard deviation and the Student-t 95%
//! interval of the mean, `mean ± t(0.975, n − 1) · std / √n`.

use crate::math;
use crate::model::chi2::ln_gamma;

/// Summary of the finite values of one metric at one grid point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    /// Number of finite values.
    pub n: usize,
    /// Their mean (`NaN` when `n = 0`).
    pub mean: f64,
    /// Sample standard deviation, `n − 1` in the denominator (`NaN` when `n < 2`).
    pub std: f64,
    /// Lower end of the 95% t interval of the mean (`NaN` when `n < 2`).
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl Stats {
    /// The statistics of the finite entries of `values` (`inf` and `NaN` are left out).
    pub fn of(values: &[f64]) -> Stats {
        let xs: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        let n = xs.len();
        let mean = if n == 0 {
            f64::NAN
        } else {
            xs.iter().sum::<f64>() / n as f64
        };
        if n < 2 {
            return Stats {
                n,
                mean,
                std: f64::NAN,
                lo: f64::NAN,
                hi: f64::NAN,
            };
        }
        let var = xs.iter().map(|x| (x - mean).powi(2)).sum::<f64>() / (n - 1) as f64;
        let std = var.sqrt();
        let half = t_quantile_975((n - 1) as f64) * std / (n as f64).sqrt();
        Stats {
            n,
            mean,
            std,
            lo: mean - half,
            hi: mean + half,
        }
    }
}

/// Regularised incomplete beta `I_x(a, b)` (continued fraction, modified Lentz).
fn incomplete_beta(x: f64, a: f64, b: f64) -> f64 {
    if x <= 0.0 {
        return 0.0;
    }
    if x >= 1.0 {
        return 1.0;
    }
    if x > (a + 1.0) / (a + b + 2.0) {
        return 1.0 - incomplete_beta(1.0 - x, b, a);
    }
    let front = math::exp(
        ln_gamma(a + b) - ln_gamma(a) - ln_gamma(b) + a * math::ln(x) + b * math::ln(1.0 - x),
    ) / a;
    let tiny = 1e-300;
    let (mut c, mut d) = (1.0, 1.0 - (a + b) * x / (a + 1.0));
    d = 1.0 / if d.abs() < tiny { tiny } else { d };
    let mut f = d;
    for m in 1..300 {
        let m = f64::from(m);
        for num in [
            m * (b - m) * x / ((a + 2.0 * m - 1.0) * (a + 2.0 * m)),
            -(a + m) * (a + b + m) * x / ((a + 2.0 * m) * (a + 2.0 * m + 1.0)),
        ] {
            d = 1.0 + num * d;
            d = 1.0 / if d.abs() < tiny { tiny } else { d };
            c = 1.0 + num / c;
            if c.abs() < tiny {
                c = tiny;
            }
            f *= c * d;
        }
        if (c * d - 1.0).abs() < 1e-15 {
            break;
        }
    }
    front * f
}

/// Student-t CDF with `df` degrees of freedom.
pub fn t_cdf(t: f64, df: f64) -> f64 {
    let tail = 0.5 * incomplete_beta(df / (df + t * t), df / 2.0, 0.5);
    if t >= 0.0 {
        1.0 - tail
    } else {
        tail
    }
}

/// The 97.5% quantile of Student's t with `df` degrees of freedom (bisection on [`t_cdf`]).
pub fn t_quantile_975(df: f64) -> f64 {
    let (mut lo, mut hi) = (0.0, 1000.0);
    for _ in 0..200 {
        let mid = 0.5 * (lo + hi);
        if t_cdf(mid, df) < 0.975 {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    0.5 * (lo + hi)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_the_tables() {
        // Tabulated t(0.975, df) to 3 decimals: the tolerance is the table's rounding.
        for (df, t) in [
            (1.0, 12.706),
            (2.0, 4.303),
            (4.0, 2.776),
            (10.0, 2.228),
            (30.0, 2.042),
            (1e6, 1.960),
        ] {
            assert!((t_quantile_975(df) - t).abs() < 6e-4, "df {df}");
        }
    }

    #[test]
    fn stats_of_a_small_sample() {
        let s = Stats::of(&[1.0, 2.0, 3.0, f64::INFINITY, f64::NAN]);
        assert_eq!(s.n, 3);
        assert_eq!(s.mean, 2.0);
        assert!((s.std - 1.0).abs() < 1e-15);
        let half = 4.302_652_729_911_275 / 3f64.sqrt();
        assert!((s.hi - 2.0 - half).abs() < 1e-9 && (2.0 - s.lo - half).abs() < 1e-9);
        let one = Stats::of(&[4.0]);
        assert_eq!(one.n, 1);
        assert_eq!(one.mean, 4.0);
        assert!(one.std.is_nan() && one.lo.is_nan());
    }
}
