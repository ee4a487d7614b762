//! `ceslam`: EKF-SLAM of a non-cooperative target's landmarks from a chaser in a closed
//! Clohessy-Wiltshire orbit, with the sensor's rotation planned sector by sector by the
//! cross-entropy method (Antonello & Tsiotras, IAC-16-A6). `docs/MODEL.md` fixes the reading of the
//! paper; `docs/MODEL-DECISIONS.md` lists what this project decided where it is silent.
//!
//! Layout: [`model`] (orbit, sensor, filter), [`planning`] (CE), [`eval`] (rollouts and the
//! batch evaluators), [`mission`] (recognition and optimisation orbits), [`output`] (run
//! folder files), [`fsio`] (atomic writes and lock files), [`config`], [`rng`], [`math`]
//! (elementary functions with the same bits on every CPU), [`simd`] (the CPU's vector level),
//! [`bench`](mod@bench) (benchmark workloads).
//!
//! # Quick start
//!
//! A mission and its uncontrolled twin from a configuration built in code, scored on the CPU
//! evaluator, and its summary (the numbers of a run folder's `summary.json`; nothing is
//! written). The configuration is tiny so that it runs in a moment; `Config::default()` alone
//! is the paper's scenario.
//!
//! ```
//! use ceslam::eval::cpu::{CpuEvaluator, Precision};
//! use ceslam::mission::run_mission;
//! use ceslam::output::Summary;
//! use ceslam::Config;
//!
//! let mut config = Config::default();
//! config.landmarks.count = 6;
//! config.planner.candidates = 20;
//! config.planner.iterations = 2;
//! // Any key also by its dotted name, as `ceslam run --set` writes it; checked like a file.
//! let config = config.with_sets(&["planner.elite_fraction=0.25".to_string()])?;
//!
//! let mut evaluator = CpuEvaluator::new(Precision::F64, 1)?;
//! let report = run_mission(&config, &mut evaluator, &mut ())?;
//! let summary = Summary::of(&report);
//! // One optimisation orbit of six sectors, each planned.
//! assert_eq!(summary.sectors_planned, 6);
//! println!(
//!     "landmark-steps in view: controlled {}, uncontrolled {}",
//!     summary.controlled.observed, summary.uncontrolled.observed
//! );
//! # Ok::<(), ceslam::Error>(())
//! ```
//!
//! `examples/` holds three programs to start from: `cargo run --release --example
//! embed_mission` (the above, with the per-sector table), `--example sweep_key` (a few
//! missions that differ in one dotted key, as a table) and `--example evaluate_candidates`
//! (a sector problem scored directly on the CPU evaluator, and on a GPU if there is one). The
//! study specs for `ceslam study` are in `examples/specs/`.

pub mod bench;
pub mod config;
pub mod diff;
pub mod error;
pub mod eval;
pub mod fsio;
pub mod interrupt;
pub mod math;
pub mod mission;
pub mod model;
mod named;
pub mod output;
pub mod planning;
pub mod plot;
pub mod rng;
pub mod simd;
pub mod study;

pub use config::Config;
pub use error::{Error, Result};
