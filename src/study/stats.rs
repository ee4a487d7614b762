//! Statistics of a grid point: n, mean, sample standard deviation and the Student-t interval of
//! the mean at a confidence level `c` (the spec's `confidence`, default 0.95),
//! `mean ± t((1 + c)/2, n − 1) · std / √n`. The t quantile is `statrs`'s. Also the standard
//! normal distribution function and quantile of the paired comparisons ([`normal_cdf`],
//! [`normal_quantile`]): `Φ` from the `libm` crate's `erfc`, `Φ⁻¹` by Wichura's algorithm
//! AS 241 (PPND16), with the logarithm of [`crate::math`], so both have the same bits on every
//! CPU.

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
