//! Statistics of a grid point: n, mean, sample standard deviation and the Student-t interval of
//! the mean at a confidence level `c` (the spec's `confidence`, default 0.95),
//! `mean ± t((1 + c)/2, n − 1) · std / √n`. The t quantile is `statrs`'s.

use statrs::distribution::{ContinuousCDF as _, StudentsT};

/// The confidence level of a study whose spec does not choose one.
pub const DEFAULT_CONFIDENCE: f64 = 0.95;

/// Summary of the finite values of one metric at one grid point.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Stats {
    /// Number of finite values.
    pub n: usize,
    /// Their mean (`NaN` when `n = 0`).
    pub mean: f64,
    /// Sample standard deviation, `n − 1` in the denominator (`NaN` when `n < 2`).
    pub std: f64,
    /// Lower end of the t interval of the mean (`NaN` when `n < 2`).
    pub lo: f64,
    /// Upper end.
    pub hi: f64,
}

impl Stats {
    /// The statistics of the finite entries of `values` (`inf` and `NaN` are left out), with
    /// the interval at [`DEFAULT_CONFIDENCE`].
    pub fn of(values: &[f64]) -> Stats {
        Stats::at(values, DEFAULT_CONFIDENCE)
    }

    /// The statistics of the finite entries of `values`, with the two-sided t interval of the
    /// mean at `confidence` (`0 < confidence < 1`; checked where a spec is read).
    pub fn at(values: &[f64], confidence: f64) -> Stats {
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
        let half = t_quantile((1.0 + confidence) / 2.0, (n - 1) as f64) * std / (n as f64).sqrt();
        Stats {
            n,
            mean,
            std,
            lo: mean - half,
            hi: mean + half,
        }
    }
}

/// The `p` quantile of Student's t with `df > 0` degrees of freedom (`NaN` outside
/// `0 < p < 1` or for a `df` that is not positive).
pub fn t_quantile(p: f64, df: f64) -> f64 {
    if !(p > 0.0 && p < 1.0) {
        return f64::NAN;
    }
    match StudentsT::new(0.0, 1.0, df) {
        Ok(t) => t.inverse_cdf(p),
        Err(_) => f64::NAN,
    }
}

/// A confidence level as a percentage for column names and labels: `0.95` is `95`, `0.9` is
/// `90`, `0.995` is `99.5` (rounded to 9 decimals, so binary fractions read as written).
pub fn percent(confidence: f64) -> String {
    format!("{}", (confidence * 100.0 * 1e9).round() / 1e9)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn t_quantiles_match_the_tables() {
        // Tabulated t(0.975, df) and t(0.95, df) to 3 decimals (any table of Student's t, e.g.
        // the NIST/SEMATECH e-Handbook's 1.3.6.7.2): the tolerance is the table's rounding.
        for (df, t975, t95) in [
            (1.0, 12.706, 6.314),
            (2.0, 4.303, 2.920),
            (4.0, 2.776, 2.132),
            (10.0, 2.228, 1.812),
            (30.0, 2.042, 1.697),
            (100.0, 1.984, 1.660),
            (1e6, 1.960, 1.645),
        ] {
            assert!((t_quantile(0.975, df) - t975).abs() < 6e-4, "df {df}");
            assert!((t_quantile(0.95, df) - t95).abs() < 6e-4, "df {df}");
            // Symmetric.
            assert!((t_quantile(0.025, df) + t975).abs() < 6e-4, "df {df}");
        }
        // df = 1 is the Cauchy distribution: t(p) = tan(π (p − 1/2)) in closed form.
        for p in [0.6f64, 0.9, 0.95, 0.975, 0.995] {
            let exact = crate::math::tan(std::f64::consts::PI * (p - 0.5));
            assert!(
                (t_quantile(p, 1.0) - exact).abs() < 1e-9 * exact.abs().max(1.0),
                "p {p}"
            );
        }
        // df = 2 in closed form: t(p) = (2p − 1) √(2 / (4p(1 − p))).
        for p in [0.6f64, 0.9, 0.95, 0.975, 0.995] {
            let exact: f64 = (2.0 * p - 1.0) * (2.0 / (4.0 * p * (1.0 - p))).sqrt();
            assert!((t_quantile(p, 2.0) - exact).abs() < 1e-9 * exact, "p {p}");
        }
        assert!(t_quantile(1.0, 3.0).is_nan() && t_quantile(0.5, 0.0).is_nan());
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

    #[test]
    fn levels_read_as_written() {
        assert_eq!(percent(0.95), "95");
        assert_eq!(percent(0.9), "90");
        assert_eq!(percent(0.995), "99.5");
        assert_eq!(percent(0.683), "68.3");
    }
}
