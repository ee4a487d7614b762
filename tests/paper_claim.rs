//! The paper's claim (Section VI): with the TUO cost on the default scenario, the optimisation
//! orbit's time under observation is at least 1.5× the uncontrolled twin's, summed over the
//! orbit, for several seeds.

#![expect(
    clippy::field_reassign_with_default,
    reason = "tests change a few fields of the defaults"
)]

use ceslam::config::Config;
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::mission::run_mission;

#[test]
fn tuo_planning_raises_time_under_observation_at_least_one_and_a_half_times() {
    let mut ratios = Vec::new();
    for seed in 1..=4 {
        let mut config = Config::default();
        config.seed = seed;
        let mut evaluator = CpuEvaluator::new(Precision::F64, 0).unwrap();
        let report = run_mission(&config, &mut evaluator, &mut ()).unwrap();
        let s0 = report.first_optimisation_step;
        let controlled = report.controlled.observed(s0, u32::MAX);
        let uncontrolled = report.uncontrolled.observed(s0, u32::MAX);
        // The twins share the recognition orbit exactly.
        assert_eq!(
            report.controlled.steps[..(s0 - 1) as usize],
            report.uncontrolled.steps[..(s0 - 1) as usize]
        );
        let ratio = controlled as f64 / uncontrolled as f64;
        println!(
            "seed {seed}: controlled {controlled}, uncontrolled {uncontrolled}, ratio {ratio:.3}"
        );
        ratios.push(ratio);
    }
    assert!(ratios.iter().all(|&r| r >= 1.5), "ratios {ratios:?}");
}
