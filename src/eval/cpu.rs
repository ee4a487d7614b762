//! The CPU batch evaluator: rayon over candidates, in `f64` (reference) or `f32` (the mirror
//! of the GPU path). Every candidate's cost depends only on its own random numbers, so the
//! result is the same for any thread count.
//!
//! Each worker thread of the pool keeps one [`Scratch`] per precision across candidates and
//! evaluations (rebuilt only when a problem of another state dimension comes), so scoring a
//! batch allocates nothing per candidate (`tests/cpu_allocations.rs`).

use std::sync::Mutex;

use rayon::prelude::*;

use super::kinds::RolloutMode;
use super::problem::{SectorData, SectorProblem};
use super::rollout::{expected, sampled_with, RolloutCost, Scratch};
use super::sampled::Draws;
use super::{Evaluator, EvaluatorKind, Paths, Request};
use crate::error::{Error, Result};
use crate::model::blocked::{block_for, MAX_BLOCK};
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
    block: usize,
    f64: Scratches<f64>,
    f32: Scratches<f32>,
}

/// One scratch per worker thread of the pool (index [`rayon::current_thread_index`]); a
/// thread locks only its own, so the locks are never contended.
struct Scratches<T: Real>(Vec<Mutex<Option<Scratch<T>>>>);

impl<T: Real> Scratches<T> {
    fn new(threads: usize) -> Self {
        Scratches((0..threads).map(|_| Mutex::new(None)).collect())
    }

    /// Worker `worker`'s scratch, (re)built first if it does not fit state dimension `n` and
    /// block size `block`.
    fn get(
        &self,
        worker: usize,
        n: usize,
        block: usize,
    ) -> std::sync::MutexGuard<'_, Option<Scratch<T>>> {
        let mut slot = self.0[worker]
            .lock()
            .unwrap_or_else(std::sync::PoisonError::into_inner);
        if slot
            .as_ref()
            .is_none_or(|s| s.n() != n || s.block() != block)
        {
            *slot = Some(Scratch::with_block(n, block));
        }
        slot
    }

    /// Makes every worker's scratch fit `problem` (before a batch: so that no worker builds
    /// or grows one in it, whichever candidates the pool gives it).
    fn fit(&self, problem: &SectorProblem, d: &SectorData<T>, block: usize) {
        for worker in 0..self.0.len() {
            let mut slot = self.get(worker, d.n, block);
            let s = slot.as_mut().expect("filled by `get`");
            s.fit(d, problem.boxes, problem.samples as usize);
        }
    }
}

/// The environment variable that sets the landmarks per block of the expected TCM rollout
/// (1 to [`MAX_BLOCK`]) instead of the size measured best for this CPU ([`block_for`]): how
/// `ceslam bench` compares block sizes in one binary. Every size gives the same bits.
pub const BLOCK_ENV: &str = "CESLAM_LANDMARK_BLOCK";

/// The block size [`BLOCK_ENV`] asks for, or [`block_for`] this CPU.
fn block_size() -> Result<usize> {
    match std::env::var(BLOCK_ENV) {
        Err(_) => Ok(block_for(crate::simd::Simd::detected())),
        Ok(v) => match v.trim().parse::<usize>() {
            Ok(b) if (1..=MAX_BLOCK).contains(&b) => Ok(b),
            _ => Err(Error::InvalidConfig {
                field: format!("{BLOCK_ENV} (environment variable)"),
                value: v,
                allowed: format!("a block size from 1 to {MAX_BLOCK}"),
            }),
        },
    }
}

impl CpuEvaluator {
    /// An evaluator on `threads` threads (0: one per core), its expected TCM rollouts in
    /// blocks of the size [`BLOCK_ENV`] asks for or else the one measured best for this CPU.
    pub fn new(precision: Precision, threads: usize) -> Result<Self> {
        Self::with_block(precision, threads, block_size()?)
    }

    /// [`CpuEvaluator::new`] with blocks of `block` landmarks (1 to [`MAX_BLOCK`]).
    pub fn with_block(precision: Precision, threads: usize, block: usize) -> Result<Self> {
        crate::simd::Simd::check_env()?;
        if !(1..=MAX_BLOCK).contains(&block) {
            return Err(Error::InvalidConfig {
                field: "landmark block".into(),
                value: block.to_string(),
                allowed: format!("1 to {MAX_BLOCK}"),
            });
        }
        let pool = rayon::ThreadPoolBuilder::new()
            .num_threads(threads)
            .build()
            .map_err(|source| Error::ThreadPool { threads, source })?;
        let workers = pool.current_num_threads();
        Ok(CpuEvaluator {
            precision,
            pool,
            block,
            f64: Scratches::new(workers),
            f32: Scratches::new(workers),
        })
    }

    /// Landmarks per block of the expected TCM rollout ([`BLOCK_ENV`]).
    pub fn block(&self) -> usize {
        self.block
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
    let mut buf = s.take_eta();
    buf.clear();
    buf.extend(eta.iter().map(|&e| T::of(e)));
    let eta = &buf[..];
    let cost = match problem.mode {
        RolloutMode::Expected => expected(d, problem.cost, eta, s),
        RolloutMode::Sampled => sampled_with(
            d,
            problem.cost,
            &problem.risk,
            problem.feasibility,
            (problem.seed, problem.sector, iteration, candidate),
            problem.samples,
            eta,
            s,
            Draws::Philox,
        ),
    };
    s.put_eta(buf);
    cost
}

#[expect(
    clippy::too_many_arguments,
    reason = "one request's inputs beside the evaluator's scratches"
)]
fn batch<T: Real>(
    problem: &SectorProblem,
    d: &SectorData<T>,
    iteration: u32,
    paths: Paths,
    candidates: &[f64],
    costs: &mut [f64],
    scratches: &Scratches<T>,
    block: usize,
) {
    let m = problem.boxes;
    costs.par_iter_mut().enumerate().for_each(|(c, out)| {
        let worker = rayon::current_thread_index().expect("run on the evaluator's pool");
        let mut slot = scratches.get(worker, d.n, block);
        let s = slot.as_mut().expect("filled by `get`");
        let eta = &candidates[c * m..(c + 1) * m];
        *out = score(problem, d, iteration, paths.word(c as u32), eta, s)
            .cost
            .f64();
    });
}

impl Evaluator for CpuEvaluator {
    fn describe(&self) -> String {
        format!(
            "cpu ({}, {} threads, {})",
            if self.precision == Precision::F64 {
                "f64"
            } else {
                "f32"
            },
            self.threads(),
            crate::simd::Simd::detected().name()
        )
    }

    fn kind(&self) -> EvaluatorKind {
        EvaluatorKind::Cpu {
            precision: self.precision,
            threads: self.threads(),
        }
    }

    fn evaluate_many(&mut self, requests: &mut [Request<'_>]) -> Result<()> {
        let (precision, block) = (self.precision, self.block);
        let (s64, s32) = (&self.f64, &self.f32);
        for r in requests.iter_mut() {
            let (problem, iteration, paths) = (r.problem, r.iteration, r.paths);
            assert_eq!(
                r.candidates.len(),
                r.costs.len() * problem.boxes,
                "one row of `boxes` entries per cost"
            );
            let (candidates, costs) = (r.candidates, &mut *r.costs);
            let (d64, d32) = (&problem.f64, &problem.f32);
            match precision {
                Precision::F64 => s64.fit(problem, d64, block),
                Precision::F32 => s32.fit(problem, d32, block),
            }
            self.pool.install(|| match precision {
                Precision::F64 => batch(
                    problem, d64, iteration, paths, candidates, costs, s64, block,
                ),
                Precision::F32 => batch(
                    problem, d32, iteration, paths, candidates, costs, s32, block,
                ),
            });
        }
        Ok(())
    }
}
