//! Sampled (Monte Carlo) rollouts against the expected rollout (MODEL.md §9): the mean TCM
//! cost over K samples approaches the expected rollout's cost as K grows.

use ceslam::config::{Config, CostKind, RolloutMode};
use ceslam::eval::rollout::{expected, sampled, Scratch};
use ceslam::eval::sector::{Belief, SectorProblem};
use ceslam::mission::{Run, Scenario};

/// The belief after one recognition orbit, as a sector problem in sampled TCM mode.
fn problem(seed: u64) -> SectorProblem {
    let mut config = Config::default();
    config.seed = seed;
    config.planner.cost = CostKind::Tcm;
    config.planner.rollout = RolloutMode::Sampled;
    let scenario = Scenario::new(&config).unwrap();
    let mut run = Run::new(&config, &scenario);
    for step in 1..=300 {
        run.advance(&config, &scenario, step, 0.0);
    }
    SectorProblem::new(&config, &scenario.params, 6, Belief { x: &run.ekf.x, p: &run.ekf.p, omega: 0.0 }).unwrap()
}

#[test]
fn mean_sampled_tcm_cost_approaches_the_expected_cost() {
    let p = problem(5);
    let d = &p.f64;
    let mut s = Scratch::new(d.n);
    for eta in [[0.0; 5], [0.3, -0.2, -0.1, 0.0, 0.0], [-0.4, 0.2, 0.1, 0.1, 0.0]] {
        let exp = expected(d, CostKind::Tcm, &eta, &mut s).cost;
        let mut errs = Vec::new();
        for k in [4u32, 16, 64, 256] {
            let mean = sampled(d, CostKind::Tcm, (p.seed, p.sector, 0, 0), k, &eta, &mut s).cost;
            errs.push((mean - exp).abs() / exp);
        }
        println!("eta {eta:?}: expected {exp:.6}, relative gap at K = 4, 16, 64, 256: {errs:?}");
        assert!(errs[3] < 0.01, "gap at K = 256: {}", errs[3]);
        assert!(errs[3] < errs[0] || errs[0] < 1e-3, "no convergence: {errs:?}");
    }
}
