//! The CPU batch evaluator: rayon over candidates, in `f64` (reference) or `f32` (the mirror
//! of the GPU path). Every candidate's cost depends only on its own random numbers, so the
//! result is the same for any thread count.

use rayon::prelude::*;

use super::kinds::RolloutMode;
use super::problem::{SectorData, SectorProblem};
use super::rollout::{expected, sampled_with, RolloutCost, Scratch};
use super::sampled::Draws;
use super::{Evaluator, EvaluatorKind, Paths, Request};
use crate::error::{Error, Result};
use crate::model::params::Real;

/// Arithmetic of the CPU path.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Precision {
    /// `f64`: the reference path.
    F64,
    /// `f32`: the same operations in the order the shader performs them.
    F32,
}

crate::named::named!(Precision, "unknown precision", Precision::F64 => "f64", Precision::F32 => "f32");

/// Rayon-parallel evaluator on a pool of its own.
pub struct CpuEvaluator {
    precision: Precision,
    pool: rayon::ThreadPool,
}

impl CpuEvaluator {
    /// An evaluator on `threads` threads (0: one per core).
    pub fn new(precision: Precision, threads: usize) -> Result<Self> {
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|source| Error::ThreadPool { threads, source })?;
        Ok(CpuEvaluator { precision, pool })
    }

    /// Threads in the pool.
    pub fn threads(&self) -> usize {
        self.pool.current_num_threads()
    }
}

/// Scores one candidate of `problem` in precision `T`.
pub fn score<T: Real>(
    problem: &SectorProblem,
    d: &SectorData<T>,
    iteration: u32,
    candidate: u32,
    eta: &[f64],
    s: &mut Scratch<T>,
) -> RolloutCost<T> {
    let eta: Vec<T> = eta.iter().map(|&e| T::of(e)).collect();
    match problem.mode {
        RolloutMode::Expected => expected(d, problem.cost, &eta, s),
        RolloutMode::Sampled => sampled_with(
            d,
            problem.cost,
            &problem.risk,
            problem.feasibility,
            (problem.seed, problem.sector, iteration, candidate),
            problem.samples,
            &eta,
            s,
            Draws::Philox,
        ),
    }
}

fn batch<T: Real>(
    problem: &SectorProblem,
    d: &SectorData<T>,
    iteration: u32,
    paths: Paths,
    candidates: &[f64],
    costs: &mut [f64],
) {
    let m = problem.boxes;
    costs.par_iter_mut().enumerate().for_each_init(
        || Scratch::<T>::new(d.n),
        |s, (c, out)| {
            let eta = &candidates[c * m..(c + 1) * m];
            *out = score(problem, d, iteration, paths.word(c as u32), eta, s)
                .cost
                .f64();
        },
    );
}

impl Evaluator for CpuEvaluator {
    fn describe(&self) -> String {
        format!(
            "cpu ({}, {} threads)",
            if self.precision == Precision::F64 {
                "f64"
            } else {
                "f32"
            },
            self.threads()
        )
    }

    fn kind(&self) -> EvaluatorKind {
        EvaluatorKind::Cpu {
            precision: self.precision,
            threads: self.threads(),
        }
    }

    fn evaluate_many(&mut self, requests: &mut [Request<'_>]) -> Result<()> {
        let precision = self.precision;
        for r in requests.iter_mut() {
            let (problem, iteration, paths) = (r.problem, r.iteration, r.paths);
            assert_eq!(
                r.candidates.len(),
                r.costs.len() * problem.boxes,
                "one row of `boxes` entries per cost"
            );
            let (candidates, costs) = (r.candidates, &mut *r.costs);
            self.pool.install(|| match precision {
                Precision::F64 => batch(problem, &problem.f64, iteration, paths, candidates, costs),
                Precision::F32 => batch(problem, &problem.f32, iteration, paths, candidates, costs),
            });
        }
        Ok(())
    }
}
