//! The risk forms on the GPU (`finish` in `shaders/finish.wgsl`) against the CPU `f32`
//! mirror, per candidate: the chance form (TUO) and the CVaR (TUO and TCM), and the refusal of
//! a CVaR whose ranking would break the loop budget. Ignored, or skipped at run time, without an
//! adapter (`tests/common`); `CESLAM_REQUIRE_GPU=1` makes a skip a failure.

use ceslam::config::{Config, CostKind, RiskForm, RolloutMode};
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::eval::problem::SectorProblem;
use ceslam::eval::rollout::{sample_terminal, Scratch};
use ceslam::eval::Evaluator;
use ceslam::mission::SectorStart;
use rand::{Rng, SeedableRng};

mod common;

use common::gpu_evaluator as gpu;

/// Sampled TUO with 12 landmarks, 10-step sectors, K = 4, after one recognition orbit.
fn problem(risk: RiskForm, threshold: u32) -> SectorProblem {
    problem_with(CostKind::Tuo, 4, risk, threshold, 0.5)
}

fn problem_with(
    cost: CostKind,
    samples: u32,
    risk: RiskForm,
    threshold: u32,
    alpha: f64,
) -> SectorProblem {
    let mut c = Config {
        seed: 77,
        ..Default::default()
    };
    c.landmarks.count = 12;
    c.timing.sectors = 30;
    c.timing.boxes = 5;
    c.timing.steps_per_box = 2;
    c.planner.cost = cost;
    c.planner.rollout = RolloutMode::Sampled;
    c.planner.samples = samples;
    c.planner.risk = risk;
    c.planner.cvar_alpha = alpha;
    c.planner.chance_threshold = threshold;
    c.validate().unwrap();
    SectorStart::new(&c, SectorStart::first_planned(&c))
        .unwrap()
        .problem(&c)
        .unwrap()
}

#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn chance_form_matches_the_cpu_mirror() {
    let Some(mut ev) = gpu("chance_form_matches_the_cpu_mirror") else {
        return;
    };
    eprintln!("gpu_risk: adapter {}", ev.describe());
    let count = 64;
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    let cands: Vec<f64> = (0..count * 5)
        .map(|i| {
            if i < 5 {
                0.0
            } else {
                rng.random_range(-0.3..0.3)
            }
        })
        .collect();
    // A threshold near the median count, so that both outcomes occur.
    let mean = problem(RiskForm::Mean, 0);
    let mut seen = Vec::new();
    let mut s = Scratch::<f32>::new(mean.f32.n);
    for c in 0..count {
        let eta: Vec<f32> = cands[c * 5..c * 5 + 5].iter().map(|&e| e as f32).collect();
        for k in 0..4 {
            let key = (mean.seed, mean.sector, 1, c as u32);
            let r = sample_terminal(&mean.f32, CostKind::Tuo, key, k, &eta, &mut s);
            seen.push(r.observed as u32);
        }
    }
    let mut sorted = seen.clone();
    sorted.sort();
    let threshold = sorted[sorted.len() / 2];
    let p = problem(RiskForm::Chance, threshold);
    let mut gpu_costs = vec![0.0; count];
    let details = ev.rollout_details(&p, 1, &cands, &mut gpu_costs).unwrap();
    let mut cpu_costs = vec![0.0; count];
    CpuEvaluator::new(Precision::F32, 0)
        .unwrap()
        .evaluate(&p, 1, &cands, &mut cpu_costs)
        .unwrap();
    let (mut compared, mut flipped, mut fractions) = (0, 0, Vec::new());
    for c in 0..count {
        assert_eq!(
            gpu_costs[c].is_finite(),
            cpu_costs[c].is_finite(),
            "candidate {c}"
        );
        if !cpu_costs[c].is_finite() {
            continue;
        }
        let gpu_seen: Vec<u32> = (0..4)
            .map(|k| details[c * 4 + k].as_ref().unwrap().seen)
            .collect();
        if gpu_seen[..] != seen[c * 4..c * 4 + 4] {
            flipped += 1;
            continue;
        }
        // Both are the lexicographic −(w · hits + Σ seen / K) + ½RΣη² in f32, with
        // w = steps · landmarks + 1; the GPU's hits and counts are its own.
        let hits = gpu_seen.iter().filter(|&&n| n >= threshold).count();
        let fraction = -(hits as f64 / 4.0);
        let w = (p.f32.steps * p.f32.landmarks + 1) as f64;
        let lexicographic =
            -(w * hits as f64 + gpu_seen.iter().map(|&n| f64::from(n)).sum::<f64>() / 4.0);
        assert!(
            (gpu_costs[c] - cpu_costs[c]).abs() <= 1e-6 * cpu_costs[c].abs(),
            "candidate {c}: gpu {} cpu {}",
            gpu_costs[c],
            cpu_costs[c]
        );
        assert!(
            (gpu_costs[c] - lexicographic).abs() < 0.05,
            "{} {lexicographic}",
            gpu_costs[c]
        );
        fractions.push(fraction);
        compared += 1;
    }
    eprintln!("gpu_risk: {compared} candidates compared, {flipped} with a visibility flip");
    assert!(compared * 10 >= count * 9, "{compared} of {count}");
    assert!(fractions.iter().any(|&f| f < 0.0) && fractions.iter().any(|&f| f > -1.0));
}

/// CVaR per candidate, GPU against the `f32` mirror, for both costs and levels that do and do
/// not round (K = 6: α = 0.5 averages 3 samples, α = 0.4 rounds 2.4 up to 3, α = 1 is the
/// mean); candidates where a sample's visibility flipped between the two are skipped (and
/// counted). Past the loop budget (K = 128) the GPU refuses with the key's name.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn cvar_matches_the_cpu_mirror() {
    let Some(mut ev) = gpu("cvar_matches_the_cpu_mirror") else {
        return;
    };
    let count = 48;
    let mut rng = rand::rngs::StdRng::seed_from_u64(6);
    let cands: Vec<f64> = (0..count * 5)
        .map(|i| {
            if i < 5 {
                0.0
            } else {
                rng.random_range(-0.3..0.3)
            }
        })
        .collect();
    for cost in [CostKind::Tuo, CostKind::Tcm] {
        for alpha in [0.5, 0.4, 1.0] {
            let p = problem_with(cost, 6, RiskForm::Cvar, 0, alpha);
            let mut gpu_costs = vec![0.0; count];
            let details = ev.rollout_details(&p, 2, &cands, &mut gpu_costs).unwrap();
            let mut cpu_costs = vec![0.0; count];
            CpuEvaluator::new(Precision::F32, 0)
                .unwrap()
                .evaluate(&p, 2, &cands, &mut cpu_costs)
                .unwrap();
            let mut s = Scratch::<f32>::new(p.f32.n);
            let (mut compared, mut flipped, mut worst) = (0, 0, 0.0f64);
            for c in 0..count {
                assert_eq!(gpu_costs[c].is_finite(), cpu_costs[c].is_finite());
                if !cpu_costs[c].is_finite() {
                    continue;
                }
                let eta: Vec<f32> = cands[c * 5..c * 5 + 5].iter().map(|&e| e as f32).collect();
                let same = (0..6).all(|k| {
                    let key = (p.seed, p.sector, 2, c as u32);
                    let r = sample_terminal(&p.f32, cost, key, k, &eta, &mut s);
                    details[c * 6 + k as usize].as_ref().unwrap().seen == r.observed as u32
                });
                if !same {
                    flipped += 1;
                    continue;
                }
                let rel = (gpu_costs[c] - cpu_costs[c]).abs() / cpu_costs[c].abs().max(1e-30);
                worst = worst.max(rel);
                compared += 1;
            }
            eprintln!(
                "gpu_risk: {cost} cvar α = {alpha}: {compared} compared, {flipped} flipped, worst relative difference {worst:.2e}"
            );
            assert!(compared * 10 >= count * 8, "{compared} of {count}");
            assert!(worst <= 1e-4, "{worst}");
        }
    }
    let big = problem_with(CostKind::Tuo, 128, RiskForm::Cvar, 0, 0.2);
    let mut costs = vec![0.0; 4];
    let e = ev.evaluate(&big, 0, &cands[..20], &mut costs).unwrap_err();
    assert!(e.to_string().contains("planner.samples = 128"), "{e}");
}
