//! Planning one sector: the CE method over a sector's box accelerations, scored by an
//! [`Evaluator`], with the null profile as the fallback (MODEL.md §8).

use crate::config::Config;
use crate::error::Result;
use crate::eval::{Evaluator, Request, SectorProblem};
use crate::planning::ce::{minimise, BatchCost, CeObserver, CeOutcome, CeSettings};
use crate::rng::MAX_FIELD;

/// The iteration index that keys the null profile's random numbers (CE iterations stop below).
pub const NULL_ITERATION: u32 = MAX_FIELD;

/// A sector's plan.
#[derive(Clone, Debug)]
pub struct SectorPlan {
    /// Cost of `η = 0` for the sector.
    pub null_cost: f64,
    /// The CE run.
    pub ce: CeOutcome,
    /// The profile to execute: the CE best if it beats the null cost, else zeros.
    pub applied: Vec<f64>,
    /// Whether the CE best was applied.
    pub used_ce: bool,
    /// Rollouts run (null profile included).
    pub rollouts: u64,
}

/// Binds an evaluator to one sector as a [`BatchCost`]; the null profile is scored beside
/// the first batch, in the same call of [`Evaluator::evaluate_many`] (one dispatch on the GPU).
pub struct SectorCost<'a> {
    /// The sector.
    pub problem: &'a SectorProblem,
    /// The evaluator.
    pub evaluator: &'a mut dyn Evaluator,
    /// Rollouts run so far.
    pub rollouts: u64,
    /// The null profile's cost, once scored.
    pub null_cost: Option<f64>,
}

impl SectorCost<'_> {
    /// The null profile's cost, scoring it alone if no batch has been scored.
    pub fn null_cost(&mut self) -> Result<f64> {
        if let Some(c) = self.null_cost {
            return Ok(c);
        }
        let zeros = vec![0.0; self.problem.boxes];
        let mut null = [0.0];
        self.evaluator
            .evaluate(self.problem, NULL_ITERATION, &zeros, &mut null)?;
        self.null_cost = Some(null[0]);
        Ok(null[0])
    }
}

impl BatchCost for SectorCost<'_> {
    fn cost_batch(&mut self, iteration: u32, candidates: &[f64], costs: &mut [f64]) -> Result<()> {
        self.rollouts += costs.len() as u64 * self.problem.rollouts_per_candidate();
        if self.null_cost.is_some() {
            return self
                .evaluator
                .evaluate(self.problem, iteration, candidates, costs);
        }
        let zeros = vec![0.0; self.problem.boxes];
        let mut null = [0.0];
        self.evaluator.evaluate_many(&mut [
            Request {
                problem: self.problem,
                iteration,
                candidates,
                costs,
            },
            Request {
                problem: self.problem,
                iteration: NULL_ITERATION,
                candidates: &zeros,
                costs: &mut null,
            },
        ])?;
        self.null_cost = Some(null[0]);
        Ok(())
    }
}

/// CE settings of a sector from the configuration.
pub fn settings(config: &Config, sector: u32) -> CeSettings {
    let m = config.timing.boxes as usize;
    let a = config.sensor.a_max;
    let p = &config.planner;
    CeSettings {
        candidates: p.candidates as usize,
        iterations: p.iterations,
        elite_fraction: p.elite_fraction,
        tolerance: p.tolerance,
        lower: vec![-a; m],
        upper: vec![a; m],
        seed: config.seed,
        sector,
    }
}

/// Plans a sector: the null cost, the CE run, and the choice between them.
pub fn plan_sector(
    config: &Config,
    problem: &SectorProblem,
    evaluator: &mut dyn Evaluator,
    observer: &mut dyn CeObserver,
) -> Result<SectorPlan> {
    let zeros = vec![0.0; problem.boxes];
    let mut cost = SectorCost {
        problem,
        evaluator,
        rollouts: problem.rollouts_per_candidate(),
        null_cost: None,
    };
    let ce = minimise(&settings(config, problem.sector), &mut cost, observer)?;
    let null = [cost.null_cost()?];
    let rollouts = cost.rollouts;
    let used_ce = ce.best.is_some() && ce.best_cost < null[0];
    let applied = if used_ce {
        ce.best.clone().expect("checked")
    } else {
        zeros
    };
    Ok(SectorPlan {
        null_cost: null[0],
        ce,
        applied,
        used_ce,
        rollouts,
    })
}
