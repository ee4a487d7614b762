//! Sweeps one configuration key: runs a few missions that differ only in that key (by its
//! dotted name, as `ceslam run --set` and the study specs write it) and prints a table.
//!
//! ```sh
//! cargo run --release --example sweep_key                                  # planner.candidates 25 50 100
//! cargo run --release --example sweep_key -- planner.elite_fraction 0.05 0.1 0.2
//! ```
//!
//! The base configuration is small (10 landmarks, 3 CE iterations) so that the default sweep
//! runs in a few seconds. For sweeps over seeds, with confidence intervals, a results store
//! and resumption, use `ceslam study` (docs/STUDIES.md).

use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::mission::run_mission;
use ceslam::output::Summary;
use ceslam::Config;

fn main() -> ceslam::Result<()> {
    let args: Vec<String> = std::env::args().skip(1).collect();
    let (key, values) = match args.split_first() {
        Some((key, values)) if !values.is_empty() => (key.clone(), values.to_vec()),
        _ => (
            "planner.candidates".to_string(),
            ["25", "50", "100"].map(String::from).to_vec(),
        ),
    };
    let mut base = Config::default();
    base.landmarks.count = 10;
    base.planner.candidates = 50;
    base.planner.iterations = 3;

    let mut evaluator = CpuEvaluator::new(Precision::F64, 0)?;
    println!(
        "{key:>24}  {:>10}  {:>12}  {:>8}  {:>13}  {:>9}",
        "observed", "uncontrolled", "ratio", "landmark RMSE", "rollouts"
    );
    for value in &values {
        // A bad key or value is an error naming it and what is allowed.
        let config = base.with_sets(&[format!("{key}={value}")])?;
        let summary = Summary::of(&run_mission(&config, &mut evaluator, &mut ())?);
        println!(
            "{value:>24}  {:>10}  {:>12}  {:>8.3}  {:>13.4}  {:>9}",
            summary.controlled.observed,
            summary.uncontrolled.observed,
            summary.observation_ratio,
            summary.controlled.landmark_rmse,
            summary.rollouts
        );
    }
    Ok(())
}
