//! `ceslam`: EKF-SLAM of a non-cooperative target's landmarks from a chaser in a closed
//! Clohessy-Wiltshire orbit, with the sensor's rotation planned sector by sector by the
//! cross-entropy method (Antonello & Tsiotras, IAC-16-A6). `docs/MODEL.md` fixes the reading of the
//! paper; `docs/MODEL-DECISIONS.md` lists what this project decided where it is silent.
//!
//! Layout: [`model`] (orbit, sensor, filter), [`planning`] (CE), [`eval`] (rollouts and the
//! batch evaluators), [`mission`] (recognition and optimisation orbits), [`output`] (run
//! folder files), [`fsio`] (atomic writes and lock files), [`config`], [`rng`], [`bench`](mod@bench)
//! (benchmark workloads).

pub mod bench;
pub mod config;
pub mod error;
pub mod eval;
pub mod fsio;
pub mod math;
pub mod mission;
pub mod model;
pub mod output;
pub mod planning;
pub mod plot;
pub mod rng;
pub mod simd;
pub mod study;

pub use config::Config;
pub use error::{Error, Result};
