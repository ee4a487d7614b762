//! The `f32` CPU path (the GPU's mirror) against the `f64` reference, per candidate, for both
//! costs and both modes after a recognition orbit (paper scale: 95-dimensional state).

#![expect(
    clippy::field_reassign_with_default,
    reason = "tests change a few fields of the defaults"
)]

use ceslam::config::{Config, CostKind, RolloutMode};
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::eval::problem::SectorProblem;
use ceslam::eval::Evaluator;
use ceslam::mission::SectorStart;
use ceslam::planning::sector::settings;

fn problem(seed: u64, cost: CostKind, mode: RolloutMode) -> (SectorProblem, Vec<f64>) {
    let mut config = Config::default();
    config.seed = seed;
    config.planner.cost = cost;
    config.planner.rollout = mode;
    config.planner.samples = 4;
    let start = SectorStart::new(&config, SectorStart::first_planned(&config)).unwrap();
    let problem = start.problem(&config).unwrap();
    let mut ce = settings(&config, start.global);
    ce.candidates = 64;
    let mut candidates = vec![0.0; 64 * 5];
    ce.sample(0, &[0.0; 5], &[0.0; 5], &mut candidates);
    candidates.iter_mut().for_each(|e| *e *= 0.3);
    (problem, candidates)
}

/// Relative differences, f32 against f64, of the feasible candidates; infeasibility agrees.
fn differences(cost: CostKind, mode: RolloutMode) -> Vec<f64> {
    let mut out = Vec::new();
    for seed in [3, 4] {
        let (p, cands) = problem(seed, cost, mode);
        let (mut a, mut b) = (vec![0.0; 64], vec![0.0; 64]);
        CpuEvaluator::new(Precision::F64, 0)
            .unwrap()
            .evaluate(&p, 1, &cands, &mut a)
            .unwrap();
        CpuEvaluator::new(Precision::F32, 0)
            .unwrap()
            .evaluate(&p, 1, &cands, &mut b)
            .unwrap();
        for (x, y) in a.iter().zip(&b) {
            assert_eq!(
                x.is_finite(),
                y.is_finite(),
                "feasibility differs: {x} vs {y}"
            );
            if x.is_finite() {
                out.push((x - y).abs() / x.abs().max(1e-12));
            }
        }
    }
    assert!(out.len() > 32, "too few feasible candidates");
    out
}

fn report(name: &str, d: &[f64]) -> f64 {
    let worst = d.iter().copied().fold(0.0, f64::max);
    let mean = d.iter().sum::<f64>() / d.len() as f64;
    println!(
        "{name}: {} candidates, worst relative difference {worst:.2e}, mean {mean:.2e}",
        d.len()
    );
    worst
}

/// TCM: f32 rounding of a 4,560-entry covariance over 50 steps of updates (and of `P0` and the
/// tables, rounded from f64). Measured worst relative difference 1.5e-4 (expected) and 1.6e-4
/// (sampled), mean 5e-5; asserted below 1e-3, the bound the GPU path must meet against f64.
#[test]
fn tcm_f32_matches_f64() {
    assert!(
        report(
            "tcm expected",
            &differences(CostKind::Tcm, RolloutMode::Expected)
        ) < 1e-3
    );
    assert!(
        report(
            "tcm sampled",
            &differences(CostKind::Tcm, RolloutMode::Sampled)
        ) < 1e-3
    );
}

/// TUO counts landmarks: equal unless a landmark sits within f32 rounding of the field-of-view
/// edge, which moves the cost by one landmark-step. Measured: expected 5e-8 (the actuation term
/// only), sampled 9e-4 (one such flip among 128 candidates × 4 samples); asserted below 1e-3.
#[test]
fn tuo_f32_matches_f64() {
    assert!(
        report(
            "tuo expected",
            &differences(CostKind::Tuo, RolloutMode::Expected)
        ) < 1e-3
    );
    assert!(
        report(
            "tuo sampled",
            &differences(CostKind::Tuo, RolloutMode::Sampled)
        ) < 1e-3
    );
}
