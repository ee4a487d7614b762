//! Scoring candidates: the rollouts of one sector and the batch evaluators that run them.
//!
//! The CE planner reaches costs only through [`Evaluator`]; the CPU evaluator ([`cpu`]) and
//! the GPU evaluator serve it alike. [`sector::SectorProblem`] is everything a rollout needs,
//! built once per sector; [`rollout`] is the rollout itself, generic over precision, whose
//! `f32` instance mirrors the shader's operation order.

pub mod backend;
pub mod cpu;
pub mod flops;
#[cfg(feature = "gpu")]
pub mod gpu;

pub mod risk;
pub mod rollout;
pub mod sampled;
pub mod sector;
#[cfg(feature = "gpu")]
pub mod shader_report;

pub use sector::SectorProblem;

use crate::error::Result;

/// A batch evaluator: the costs of many candidate profiles of one sector.
pub trait Evaluator {
    /// One line naming the backend, device and precision (for logs and the summary).
    fn describe(&self) -> String;

    /// Writes into `costs[c]` the cost of candidate `c`, whose `m` box accelerations are
    /// `candidates[c·m .. (c+1)·m]`. `iteration` keys the random numbers (MODEL.md §9).
    /// Infeasible candidates (θ leaves ±θ_max) get `+∞`.
    fn evaluate(
        &mut self,
        problem: &SectorProblem,
        iteration: u32,
        candidates: &[f64],
        costs: &mut [f64],
    ) -> Result<()>;
}
