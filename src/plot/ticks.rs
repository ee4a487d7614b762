//! Tick positions and their labels, chosen here rather than by plotters: integer ticks on
//! integer axes (steps, sectors, iterations, seeds, counts), and labelled ticks on log axes
//! however narrow the range (plotters labels only powers of ten on a log axis, so a trace
//! between 0.03 and 0.04 got no label at all).

use std::ops::Range;

use crate::math;
use plotters::coord::combinators::{IntoLogRange, LogCoord};
use plotters::coord::ranged1d::{DefaultFormatting, KeyPointHint, Ranged};
use plotters::coord::types::RangedCoordf64;

/// A coordinate with the ticks given: `inner`'s mapping, `ticks` as its key points (bold mesh
/// lines and labels; no light lines).
pub struct Ticked<R> {
    inner: R,
    ticks: Vec<f64>,
}

impl Ticked<RangedCoordf64> {
    /// A linear axis over `range` with `ticks`.
    pub fn linear(range: Range<f64>, ticks: Vec<f64>) -> Self {
        Ticked {
            inner: range.into(),
            ticks,
        }
    }
}

impl Ticked<LogCoord<f64>> {
    /// A log axis over `range` (positive) with `ticks`.
    pub fn log(range: Range<f64>, ticks: Vec<f64>) -> Self {
        Ticked {
            inner: range.log_scale().into(),
            ticks,
        }
    }
}

impl<R: Ranged<ValueType = f64>> Ranged for Ticked<R> {
    type FormatOption = DefaultFormatting;
    type ValueType = f64;

    fn map(&self, value: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(value, limit)
    }
    fn key_points<Hint: KeyPointHint>(&self, hint: Hint) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            Vec::new()
        } else {
            self.ticks.clone()
        }
    }
    fn range(&self) -> Range<f64> {
        self.inner.range()
    }
    fn axis_pixel_range(&self, limit: (i32, i32)) -> Range<i32> {
        self.inner.axis_pixel_range(limit)
    }
}

/// A step of the form 1, 2 or 5 × 10^k at least `raw`.
fn nice_step(raw: f64) -> f64 {
    if !(raw.is_finite() && raw > 0.0) {
        return 1.0;
    }
    let p = math::powf(10f64, math::log10(raw).floor());
    [1.0, 2.0, 5.0, 10.0]
        .into_iter()
        .map(|m| m * p)
        .find(|&s| s >= raw * (1.0 - 1e-9))
        .unwrap_or(10.0 * p)
}

/// Evenly spaced ticks at multiples of a nice step inside `[lo, hi]`, at most about `max_n`.
pub fn linear(lo: f64, hi: f64, max_n: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite() && hi > lo) {
        return vec![lo];
    }
    let step = nice_step((hi - lo) / max_n.max(1) as f64);
    multiples(lo, hi, step)
}

/// Ticks at integers only (steps of 1, 2, 5, 10, …) inside `[lo, hi]`, at most about `max_n`.
pub fn integer(lo: f64, hi: f64, max_n: usize) -> Vec<f64> {
    if !(lo.is_finite() && hi.is_finite() && hi >= lo) {
        return vec![0.0];
    }
    let step = nice_step((hi - lo) / max_n.max(1) as f64).max(1.0);
    let t = multiples(lo, hi, step);
    if t.is_empty() {
        vec![lo.round()]
    } else {
        t
    }
}

fn multiples(lo: f64, hi: f64, step: f64) -> Vec<f64> {
    let first = (lo / step).ceil() as i64;
    let last = (hi / step).floor() as i64;
    (first..=last.min(first + 1000))
        .map(|k| k as f64 * step)
        // Exact decimals (0.1 · 3 is 0.30000000000000004 otherwise).
        .map(|v| format!("{v:.12e}").parse().unwrap_or(v))
        .collect()
}

/// Ticks of a log axis over `[lo, hi]` (`0 < lo < hi`): the powers of ten when the range spans
/// several decades, else 1-2-5 or 1…9 multiples of the powers of ten, else (a range inside one
/// step of those) evenly spaced ticks; always at least two.
pub fn log(lo: f64, hi: f64) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo && hi.is_finite()) {
        return vec![lo];
    }
    let (d0, d1) = (
        math::log10(lo).floor() as i32,
        math::log10(hi).ceil() as i32,
    );
    let within = |ms: &[f64]| -> Vec<f64> {
        (d0..=d1)
            .flat_map(|d| ms.iter().map(move |m| m * 10f64.powi(d)))
            .map(|v| format!("{v:.12e}").parse().unwrap_or(v))
            .filter(|&v| v >= lo && v <= hi)
            .collect()
    };
    for ms in [
        &[1.0][..],
        &[1.0, 2.0, 5.0][..],
        &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0][..],
    ] {
        let t = within(ms);
        if t.len() >= 3 && t.len() <= 12 {
            return t;
        }
    }
    let t = within(&[1.0, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0]);
    if t.len() > 12 {
        return within(&[1.0, 2.0, 5.0]);
    }
    linear(lo, hi, 5)
}

/// A tick label: `v` with as many decimals as the spacing of `ticks` needs (at most 12
/// significant digits), in scientific notation below 10⁻³ or from 10⁶ on.
pub fn label(v: f64, ticks: &[f64]) -> String {
    if v == 0.0 {
        return "0".into();
    }
    let a = v.abs();
    if !(1e-3..1e6).contains(&a) {
        let s = format!("{v:.2e}");
        // 3.00e-4 → 3e-4, 2.50e-4 → 2.5e-4
        return match s.split_once('e') {
            Some((m, e)) => {
                let m = m.trim_end_matches('0').trim_end_matches('.');
                format!("{m}e{e}")
            }
            None => s,
        };
    }
    let spacing = ticks
        .windows(2)
        .map(|w| (w[1] - w[0]).abs())
        .filter(|&d| d > 0.0)
        .fold(f64::INFINITY, f64::min);
    let scale = if spacing.is_finite() {
        spacing.min(a)
    } else {
        a
    };
    let decimals = (-(math::log10(scale).floor()) as i32).clamp(0, 12) as usize;
    let s = format!("{v:.decimals$}");
    if s.contains('.') {
        s.trim_end_matches('0').trim_end_matches('.').to_string()
    } else {
        s
    }
}

/// Whether every value is a whole number (an integer axis).
pub fn all_integers(values: impl IntoIterator<Item = f64>) -> bool {
    values.into_iter().all(|v| v.is_finite() && v == v.round())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_narrow_log_range_below_a_tenth_gets_labelled_ticks() {
        // The landmark trace of a short run: 0.03 to 0.04.
        let t = log(0.029, 0.041);
        assert!(t.len() >= 2, "{t:?}");
        assert!(t.iter().all(|&v| (0.029..=0.041).contains(&v)));
        let labels: Vec<String> = t.iter().map(|&v| label(v, &t)).collect();
        assert!(labels.contains(&"0.03".to_string()), "{labels:?}");
        assert!(labels.contains(&"0.04".to_string()), "{labels:?}");
        // One decade and a bit: 1-2-5 multiples.
        let t = log(0.015, 0.3);
        let labels: Vec<String> = t.iter().map(|&v| label(v, &t)).collect();
        assert_eq!(labels, ["0.02", "0.05", "0.1", "0.2"]);
        // Many decades: powers of ten.
        assert_eq!(log(1e-5, 20.0), [1e-5, 1e-4, 1e-3, 1e-2, 1e-1, 1.0, 10.0]);
        assert_eq!(label(1e-4, &[1e-5, 1e-4]), "1e-4");
    }

    #[test]
    fn integer_ticks_are_whole_numbers() {
        assert_eq!(integer(-0.3, 3.3, 10), [0.0, 1.0, 2.0, 3.0]);
        assert_eq!(integer(0.0, 40.0, 5), [0.0, 10.0, 20.0, 30.0, 40.0]);
        let t = integer(0.0, 4.0, 10);
        assert!(t.iter().all(|v| v.fract() == 0.0));
        assert_eq!(integer(2.2, 2.8, 5), [2.0]);
        assert_eq!(linear(0.0, 1.0, 5), [0.0, 0.2, 0.4, 0.6, 0.8, 1.0]);
        let t = linear(0.0, 1.0, 5);
        assert_eq!(label(0.6, &t), "0.6");
        assert_eq!(label(40.0, &[0.0, 20.0, 40.0]), "40");
        assert_eq!(label(-3.5, &[-4.0, -3.5, -3.0]), "-3.5");
    }
}
