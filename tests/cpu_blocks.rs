//! The expected TCM rollout with its visible landmarks updated in blocks of 1 to `MAX_BLOCK` (8)
//! (`model::blocked`) gives the same bits, cost and terminal covariance, for every candidate,
//! in both precisions, at 10, 30, 60 and 100 landmarks; and the evaluator's costs do not
//! depend on its block size.

#![allow(
    clippy::field_reassign_with_default,
    reason = "tests change a few fields of the defaults"
)]

use ceslam::config::{Config, CostKind, RolloutMode};
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::eval::problem::{SectorData, SectorProblem};
use ceslam::eval::rollout::{expected, Scratch};
use ceslam::eval::Evaluator;
use ceslam::mission::SectorStart;
use ceslam::model::blocked::{block_for, MAX_BLOCK};
use ceslam::model::Real;
use ceslam::planning::sector::settings;
use ceslam::simd::Simd;

fn problem(landmarks: u32) -> (SectorProblem, Vec<f64>) {
    let mut config = Config::default();
    config.landmarks.count = landmarks;
    config.planner.cost = CostKind::Tcm;
    config.planner.rollout = RolloutMode::Expected;
    let start = SectorStart::new(&config, SectorStart::first_planned(&config)).unwrap();
    let problem = start.problem(&config).unwrap();
    let mut ce = settings(&config, start.global);
    ce.candidates = 12;
    let m = problem.boxes;
    let mut candidates = vec![0.0; 12 * m];
    ce.sample(0, &vec![0.0; m], &vec![0.0; m], &mut candidates);
    candidates.iter_mut().for_each(|e| *e *= 0.1);
    (problem, candidates)
}

fn bits<T: Real>(v: &[T]) -> Vec<u64> {
    v.iter().map(|x| x.f64().to_bits()).collect()
}

/// Per candidate: the cost's bits and the terminal covariance's, at block size `block`.
fn rollouts<T: Real>(
    d: &SectorData<T>,
    m: usize,
    candidates: &[f64],
    block: usize,
) -> Vec<(u64, Vec<u64>, u64)> {
    let mut s = Scratch::<T>::with_block(d.n, block);
    candidates
        .chunks(m)
        .map(|eta| {
            let eta: Vec<T> = eta.iter().map(|&e| T::of(e)).collect();
            let r = expected(d, CostKind::Tcm, &eta, &mut s);
            let observed = r.observed.f64() as u64;
            (r.cost.f64().to_bits(), bits(&s.covariance()), observed)
        })
        .collect()
}

fn same_for_every_block<T: Real>(d: &SectorData<T>, m: usize, candidates: &[f64], name: &str) {
    let one = rollouts(d, m, candidates, 1);
    let feasible = one
        .iter()
        .filter(|r| f64::from_bits(r.0).is_finite())
        .count();
    assert!(
        feasible >= 6,
        "{name}: too few feasible candidates ({feasible})"
    );
    // Blocks of two or more landmarks happen: more landmark-steps in view than steps.
    let most = one.iter().map(|r| r.2).max().unwrap();
    eprintln!("{name}: at most {most} landmark-steps in {} steps", d.steps);
    assert!(
        most > d.steps as u64,
        "{name}: {most} landmark-steps in {} steps",
        d.steps
    );
    for block in 2..=MAX_BLOCK {
        let got = rollouts(d, m, candidates, block);
        for (c, (a, b)) in one.iter().zip(&got).enumerate() {
            assert_eq!(a.0, b.0, "{name}: cost of candidate {c}, block {block}");
            assert!(
                a.1 == b.1,
                "{name}: covariance of candidate {c}, block {block}"
            );
        }
    }
}

#[test]
fn expected_tcm_has_the_same_bits_for_every_block_size() {
    for landmarks in [10, 30, 60, 100] {
        let (p, candidates) = problem(landmarks);
        let m = p.boxes;
        same_for_every_block(
            &p.f64,
            m,
            &candidates,
            &format!("f64, {landmarks} landmarks"),
        );
        same_for_every_block(
            &p.f32,
            m,
            &candidates,
            &format!("f32, {landmarks} landmarks"),
        );
    }
}

/// The evaluator's costs (its scratches kept across evaluations) for blocks of 1, of the size
/// chosen for this CPU and of the largest: the same bits, and the same again on a second
/// evaluation.
#[test]
fn evaluator_costs_do_not_depend_on_the_block_size() {
    let (p, candidates) = problem(30);
    let k = candidates.len() / p.boxes;
    for precision in [Precision::F64, Precision::F32] {
        let mut costs = Vec::new();
        for block in [1, block_for(Simd::detected()), MAX_BLOCK] {
            let mut cpu = CpuEvaluator::with_block(precision, 2, block).unwrap();
            for _ in 0..2 {
                let mut c = vec![0.0; k];
                cpu.evaluate(&p, 1, &candidates, &mut c).unwrap();
                costs.push(bits(&c));
            }
        }
        assert!(costs.windows(2).all(|w| w[0] == w[1]), "{precision:?}");
    }
}
