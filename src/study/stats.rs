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

/// The tails of a metric across seeds: percentiles and the mean of the worst tenth.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Tails {
    /// 10th percentile of the finite values (linear interpolation between order statistics,
    /// Hyndman and Fan's type 7, as numpy's and pandas' default; `NaN` when none).
    pub p10: f64,
    /// The median, likewise.
    pub p50: f64,
    /// 90th percentile.
    pub p90: f64,
    /// Mean of the worst `⌈n/10⌉` finite values: the largest where lower is better, the
    /// smallest where higher is better (`NaN` for a metric without a direction, or none).
    pub worst10_mean: f64,
}

impl Tails {
    /// The tails of the finite entries of `values`; `lower_is_better` gives the direction of
    /// "worst" (`None`: no direction).
    pub fn of(values: &[f64], lower_is_better: Option<bool>) -> Tails {
        let mut xs: Vec<f64> = values.iter().copied().filter(|x| x.is_finite()).collect();
        xs.sort_by(f64::total_cmp);
        let n = xs.len();
        let worst10_mean = match (lower_is_better, n) {
            (None, _) | (_, 0) => f64::NAN,
            (Some(lower), _) => {
                let m = n.div_ceil(10);
                let worst = if lower { &xs[n - m..] } else { &xs[..m] };
                worst.iter().sum::<f64>() / m as f64
            }
        };
        Tails {
            p10: percentile(&xs, 0.1),
            p50: percentile(&xs, 0.5),
            p90: percentile(&xs, 0.9),
            worst10_mean,
        }
    }
}

/// The `q` quantile of an ascending slice by linear interpolation between order statistics
/// (type 7): at `h = q (n − 1)`, `x_⌊h⌋ + (h − ⌊h⌋)(x_⌊h⌋+1 − x_⌊h⌋)`; `NaN` when empty.
pub fn percentile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    let h = q * (sorted.len() - 1) as f64;
    let lo = h.floor() as usize;
    let hi = (lo + 1).min(sorted.len() - 1);
    sorted[lo] + (h - lo as f64) * (sorted[hi] - sorted[lo])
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

    /// Against numpy's `percentile` (default, linear) on 1..=11 and on an even count, and the
    /// worst tenth by hand.
    #[test]
    fn tails_match_numpy_and_direction() {
        let xs: Vec<f64> = (1..=11).map(f64::from).collect();
        let t = Tails::of(&xs, Some(true));
        assert_eq!((t.p10, t.p50, t.p90), (2.0, 6.0, 10.0));
        // ⌈11/10⌉ = 2 worst: the two largest where lower is better, the two smallest else.
        assert_eq!(t.worst10_mean, 10.5);
        assert_eq!(Tails::of(&xs, Some(false)).worst10_mean, 1.5);
        assert!(Tails::of(&xs, None).worst10_mean.is_nan());
        // numpy.percentile([3, 1, 4, 1, 5, 9], [10, 50, 90]) = [1.0, 3.5, 7.0]
        let t = Tails::of(
            &[3.0, 1.0, 4.0, 1.0, 5.0, 9.0, f64::NAN, f64::INFINITY],
            None,
        );
        assert_eq!((t.p10, t.p50, t.p90), (1.0, 3.5, 7.0));
        let t = Tails::of(&[], Some(true));
        assert!(t.p10.is_nan() && t.worst10_mean.is_nan());
    }

    #[test]
    fn levels_read_as_written() {
        assert_eq!(percent(0.95), "95");
        assert_eq!(percent(0.9), "90");
        assert_eq!(percent(0.995), "99.5");
        assert_eq!(percent(0.683), "68.3");
    }
}
