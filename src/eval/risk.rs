//! Risk-aware costs: how a candidate's K sampled terminal costs become one number
//! (`planner.risk`; docs/MODEL-DECISIONS.md, "Risk-aware costs over the samples").
//!
//! With `t_s` the terminal cost of sample `s` (trace of `P` for TCM, minus the landmark-steps
//! seen for TUO) and `n_s` its landmark-steps seen:
//! - mean: `Σ_s t_s / K`, summed in sample order;
//! - CVaR at level α: the mean of the worst `m = ⌈αK⌉` samples ([`cvar_count`]). "Worst" is
//!   the largest cost; ties are broken by sample index (the lower index counts as worse), which
//!   decides membership only and cannot change the value. The chosen samples are summed in
//!   sample order and divided by `m`, so at α = 1 the CVaR is the mean bit for bit;
//! - chance (TUO), lexicographic: `−(w · #{s : n_s ≥ τ} + Σ_s n_s / K)` with
//!   `τ = planner.chance_threshold` and `w = steps · Ñ + 1`, one more than the most landmark-steps
//!   a sample can see. The count of samples that see at least τ decides first (one more such
//!   sample lowers the cost by `w`, more than any change of the mean count can raise it); among
//!   profiles with the same count, the mean count `n̄` decides, as in the mean form. So the form
//!   is the mean form plus a constant wherever τ does not separate the candidates (every sample
//!   reaches it, or none does), and the actuation term weighs against landmark-steps as it does
//!   there. (The plain `−#{s : n_s ≥ τ} / K` was flat wherever τ was easy or out of reach, so the
//!   null profile, with no actuation, beat every profile that moved.) In `f32` the products and
//!   sums are exact below 2²⁴ (`w · K` at most 16,777,216 in any sector of the default mission's
//!   size); beyond, the CPU mirror and the shader round alike.
//!
//! The planner adds the actuation term `½ R Σ η²` to each form.

use super::kinds::RiskForm;
use crate::model::params::Real;

/// A fold of sampled terminal costs, with its integer parameters fixed per sector.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Risk {
    /// Which fold.
    pub form: RiskForm,
    /// CVaR: how many of the worst samples are averaged (`1..=K`).
    pub worst: u32,
    /// Chance: landmark-steps a sample must see.
    pub threshold: u32,
    /// Chance: the weight `w` of one sample that reaches the threshold, `steps · Ñ + 1`.
    pub per_hit: u32,
}

impl Risk {
    /// The mean (expected mode, and `planner.risk = "mean"`).
    pub const MEAN: Risk = Risk {
        form: RiskForm::Mean,
        worst: 1,
        threshold: 0,
        per_hit: 1,
    };

    /// The fold `form` (with its level `cvar_alpha` and the chance form's `chance_threshold`,
    /// `planner.*`) for `samples` samples per candidate, in a sector of `steps` filter steps
    /// with `landmarks` mapped landmarks.
    pub fn of(
        form: RiskForm,
        cvar_alpha: f64,
        chance_threshold: u32,
        samples: u32,
        steps: usize,
        landmarks: usize,
    ) -> Risk {
        Risk {
            form,
            worst: cvar_count(cvar_alpha, samples),
            threshold: chance_threshold,
            per_hit: u32::try_from(steps.saturating_mul(landmarks).saturating_add(1))
                .unwrap_or(u32::MAX),
        }
    }
}

/// `m = ⌈αK⌉` clamped to `1..=K`, computed in `f64` as `⌈αK − 10⁻⁹⌉`: a level written as a
/// decimal (α = 0.1, K = 30, where `0.1 · 30` is `3.0000000000000004` in `f64`) counts the
/// samples it names, 3 and not 4; a product more than 10⁻⁹ above an integer rounds up.
pub fn cvar_count(alpha: f64, samples: u32) -> u32 {
    let k = f64::from(samples.max(1));
    ((alpha * k - 1e-9).ceil().max(1.0).min(k)) as u32
}

/// Folds the terminal costs `terminal` (one per sample, in sample order) and landmark-steps
/// `seen` by `risk`. `order` is working memory (no allocation once warm).
pub fn fold<T: Real>(risk: &Risk, terminal: &[T], seen: &[u32], order: &mut Vec<u32>) -> T {
    let k = terminal.len();
    assert!(
        k > 0 && seen.len() == k,
        "one terminal cost and count per sample"
    );
    let kt = T::of(k as f64);
    match risk.form {
        RiskForm::Mean => terminal.iter().fold(T::zero(), |a, &t| a + t) / kt,
        RiskForm::Cvar => {
            let m = (risk.worst as usize).clamp(1, k);
            order.clear();
            order.extend(0..k as u32);
            // Worst first: larger cost, then lower index. `total_cmp` puts NaN above +∞.
            order.sort_unstable_by(|&a, &b| {
                let (ta, tb) = (terminal[a as usize].f64(), terminal[b as usize].f64());
                tb.total_cmp(&ta).then(a.cmp(&b))
            });
            // Membership, then the sum in sample order.
            order.truncate(m);
            order.sort_unstable();
            order
                .iter()
                .fold(T::zero(), |a, &s| a + terminal[s as usize])
                / T::of(m as f64)
        }
        RiskForm::Chance => {
            let hits = seen.iter().filter(|&&n| n >= risk.threshold).count();
            let sum = seen.iter().fold(T::zero(), |a, &n| a + T::of(f64::from(n)));
            -(T::of(f64::from(risk.per_hit)) * T::of(hits as f64) + sum / kt)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn risk(form: RiskForm, worst: u32, threshold: u32) -> Risk {
        Risk {
            form,
            worst,
            threshold,
            per_hit: 21,
        }
    }

    #[test]
    fn cvar_count_rounds_up_and_names_decimal_levels_exactly() {
        assert_eq!(cvar_count(0.1, 30), 3);
        assert_eq!(cvar_count(0.2, 10), 2);
        assert_eq!(cvar_count(0.25, 10), 3);
        assert_eq!(cvar_count(0.01, 16), 1);
        assert_eq!(cvar_count(1.0, 16), 16);
        assert_eq!(cvar_count(0.5, 1), 1);
        for k in 1..200u32 {
            for tenths in 1..=10u32 {
                let alpha = f64::from(tenths) / 10.0;
                assert_eq!(
                    cvar_count(alpha, k),
                    (tenths * k).div_ceil(10),
                    "{alpha} {k}"
                );
            }
        }
    }

    /// Against a direct computation: every subset's mean, by brute force over the ranks.
    #[test]
    fn forms_match_a_direct_computation() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let mut order = Vec::new();
        for _ in 0..500 {
            let k = rng.random_range(1..40usize);
            // Few distinct values, so that ties are common.
            let terminal: Vec<f64> = (0..k)
                .map(|_| f64::from(rng.random_range(-5..5i32)) * 0.37)
                .collect();
            let seen: Vec<u32> = (0..k).map(|_| rng.random_range(0..20)).collect();
            let m = rng.random_range(1..=k);
            // Direct CVaR: sort a copy descending, average the first m.
            let mut sorted = terminal.clone();
            sorted.sort_by(|a, b| b.total_cmp(a));
            let direct = sorted[..m].iter().sum::<f64>() / m as f64;
            let got = fold(
                &risk(RiskForm::Cvar, m as u32, 0),
                &terminal,
                &seen,
                &mut order,
            );
            assert!(
                (got - direct).abs() <= 1e-12 * direct.abs().max(1.0),
                "{got} {direct}"
            );
            // α = 1 is the mean, bit for bit.
            let mean = fold(&Risk::MEAN, &terminal, &seen, &mut order);
            let all = fold(
                &risk(RiskForm::Cvar, k as u32, 0),
                &terminal,
                &seen,
                &mut order,
            );
            assert_eq!(mean.to_bits(), all.to_bits());
            // The CVaR never lies below the mean.
            assert!(got >= mean - 1e-12);
            // Chance: w per hit plus the mean count, counted directly (seen < 20 < w = 21).
            let tau = rng.random_range(0..20);
            let chance = fold(
                &risk(RiskForm::Chance, 1, tau),
                &terminal,
                &seen,
                &mut order,
            );
            let hits = seen.iter().filter(|&&n| n >= tau).count();
            let mean_seen = seen.iter().map(|&n| f64::from(n)).sum::<f64>() / k as f64;
            assert!((chance + 21.0 * hits as f64 + mean_seen).abs() < 1e-9);
            // The count decides first: `⌊−chance / w⌋` is the number of hits.
            assert_eq!((-chance / 21.0).floor() as usize, hits);
        }
    }

    /// The lexicographic order: more samples at τ always win; at equal counts the larger mean
    /// count wins; where every sample (or none) reaches τ, the form is the mean form plus a
    /// constant, so it ranks profiles as the mean form does.
    #[test]
    fn chance_is_lexicographic_and_the_mean_form_where_tau_is_slack() {
        let mut order = Vec::new();
        let c = |tau, seen: &[u32]| {
            let terminal: Vec<f64> = seen.iter().map(|&n| -f64::from(n)).collect();
            fold(
                &risk(RiskForm::Chance, 1, tau),
                &terminal,
                seen,
                &mut Vec::new(),
            )
        };
        // Two hits with little seen beat one hit with much seen.
        assert!(c(10, &[10, 10, 0]) < c(10, &[20, 0, 20 - 11]));
        // Same hits: the larger mean count wins.
        assert!(c(10, &[12, 3]) < c(10, &[11, 3]));
        // τ = 0 (every sample hits): the mean form minus w, bit for bit in f64 here.
        for seen in [[3u32, 9, 4], [0, 0, 0], [19, 19, 1]] {
            let terminal: Vec<f64> = seen.iter().map(|&n| -f64::from(n)).collect();
            let mean = fold(&Risk::MEAN, &terminal, &seen, &mut order);
            assert_eq!(c(0, &seen), -21.0 * 3.0 + mean);
        }
    }

    #[test]
    fn one_sample_is_every_form() {
        let mut order = Vec::new();
        for t in [-41.0f32, 0.0, 3.25] {
            for form in [RiskForm::Mean, RiskForm::Cvar] {
                assert_eq!(fold(&risk(form, 1, 0), &[t], &[7], &mut order), t);
            }
            assert_eq!(
                fold(&risk(RiskForm::Chance, 1, 7), &[t], &[7], &mut order),
                -28.0
            );
            assert_eq!(
                fold(&risk(RiskForm::Chance, 1, 8), &[t], &[7], &mut order),
                -7.0
            );
        }
    }
}
