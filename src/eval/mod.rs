//! Scoring candidates: the rollouts of one sector and the batch evaluators that run them.
//!
//! The CE planner reaches costs only through [`Evaluator`]; the CPU evaluator ([`cpu`]) and
//! the GPU evaluator serve it alike. [`problem::SectorProblem`] is everything a rollout needs,
//! built once per sector; [`rollout`] is the rollout itself, generic over precision, whose
//! `f32` instance mirrors the shader's operation order.

pub mod backend;
pub mod cpu;
pub mod flops;
pub mod gather;
#[cfg(feature = "gpu")]
pub mod gpu;
pub mod kinds;

pub mod problem;
pub mod risk;
pub mod rollout;
pub mod sampled;
pub mod stopping;

pub use problem::SectorProblem;

use crate::error::Result;

/// A batch evaluator: the costs of many candidate profiles of one sector.
pub trait Evaluator {
    /// One line naming the backend, device and precision (for logs and the summary).
    fn describe(&self) -> String;

    /// Which path scores the rollouts, for programs that act on it (the benchmark's floor,
    /// for instance) instead of reading [`Evaluator::describe`].
    fn kind(&self) -> EvaluatorKind;

    /// Writes into `costs[c]` the cost of candidate `c`, whose `m` box accelerations are
    /// `candidates[c·m .. (c+1)·m]`. `iteration` keys the random numbers (MODEL.md §9), and
    /// each candidate draws its own paths ([`Paths::Own`]). Infeasible candidates (θ leaves
    /// ±θ_max, or ends the sector unable to stop inside it) get `+∞`. [`Evaluator::evaluate_many`] with one request.
    fn evaluate(
        &mut self,
        problem: &SectorProblem,
        iteration: u32,
        candidates: &[f64],
        costs: &mut [f64],
    ) -> Result<()> {
        self.evaluate_many(&mut [Request {
            problem,
            iteration,
            paths: Paths::Own,
            candidates,
            costs,
        }])
    }

    /// Scores several independent requests (sector problems, iterations and batches) at once;
    /// each request's costs are those it would get alone, bit for bit. The GPU evaluator runs
    /// requests that share a kernel layout in one dispatch, so many small batches (a study's
    /// seeds, a null profile beside a CE batch) fill the device together.
    fn evaluate_many(&mut self, requests: &mut [Request<'_>]) -> Result<()>;
}

/// Which sample paths the candidates of one request draw (MODEL.md §9, "Common random
/// numbers"). A sampled rollout's noise is keyed by `(seed, sector, iteration, word, sample,
/// step)`; this decides the candidate `word`.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub enum Paths {
    /// Candidate `c` of the request draws under word `c`: every candidate its own K paths.
    #[default]
    Own,
    /// Every candidate of the request draws under this word: all see the same K paths
    /// (common random numbers), so their costs differ by their profiles alone. At most
    /// [`MAX_COMMON_WORD`].
    Common(u32),
}

/// The largest word of [`Paths::Common`] (the GPU marks [`Paths::Own`] with `u32::MAX`).
pub const MAX_COMMON_WORD: u32 = u32::MAX - 1;

impl Paths {
    /// The candidate word of candidate `c` of a request.
    #[inline]
    pub fn word(self, c: u32) -> u32 {
        match self {
            Paths::Own => c,
            Paths::Common(w) => w,
        }
    }
}

/// The path behind an [`Evaluator`].
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum EvaluatorKind {
    /// The CPU path.
    Cpu {
        /// Its arithmetic.
        precision: cpu::Precision,
        /// Its worker threads.
        threads: usize,
    },
    /// The GPU path (f32).
    Gpu {
        /// The adapter's name, as the driver reports it.
        adapter: String,
        /// Whether the adapter is a software one (lavapipe, WARP).
        software: bool,
    },
}

/// One batch to score: the arguments of [`Evaluator::evaluate`].
pub struct Request<'a> {
    /// The sector problem.
    pub problem: &'a SectorProblem,
    /// The CE iteration (keys the random numbers).
    pub iteration: u32,
    /// Whether the candidates draw their own paths or common ones.
    pub paths: Paths,
    /// The candidates, `problem.boxes` entries each.
    pub candidates: &'a [f64],
    /// One cost per candidate, written by the evaluator.
    pub costs: &'a mut [f64],
}
