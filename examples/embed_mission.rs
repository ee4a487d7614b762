//! Embeds a mission in a program: builds a configuration in code, runs the mission and its
//! uncontrolled twin on the CPU evaluator, and reads the summary (the numbers of
//! `summary.json`), without writing a run folder.
//!
//! ```sh
//! cargo run --release --example embed_mission
//! ```
//!
//! The configuration is small (10 landmarks, 100 candidates, 4 CE iterations) so that it runs
//! in about a second; `Config::default()` alone is the paper's scenario.

use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::mission::run_mission;
use ceslam::output::Summary;
use ceslam::Config;

fn main() -> ceslam::Result<()> {
    let mut config = Config {
        seed: 7,
        ..Config::default()
    };
    config.landmarks.count = 10;
    config.planner.candidates = 100;
    config.planner.iterations = 4;
    // The same key can also be set by its dotted name, as `--set` does on the command line.
    let config = config.with_sets(&["planner.elite_fraction=0.2".to_string()])?;

    // 0 threads: one per core.
    let mut evaluator = CpuEvaluator::new(Precision::F64, 0)?;
    // `()` observes nothing; a `MissionObserver` sees every sector and CE iteration.
    let report = run_mission(&config, &mut evaluator, &mut ())?;
    let summary = Summary::of(&report);

    println!("sector  applied  observed controlled  observed uncontrolled");
    for s in &report.sectors {
        println!(
            "{:>6}  {:>7}  {:>19}  {:>21}",
            s.sector, s.applied, s.observed_controlled, s.observed_uncontrolled
        );
    }
    println!(
        "time under observation: controlled {} / uncontrolled {} landmark-steps = {:.3}",
        summary.controlled.observed, summary.uncontrolled.observed, summary.observation_ratio
    );
    println!(
        "landmark RMSE: controlled {:.4}, uncontrolled {:.4}; {} rollouts on {}",
        summary.controlled.landmark_rmse,
        summary.uncontrolled.landmark_rmse,
        summary.rollouts,
        report.evaluator
    );
    Ok(())
}
