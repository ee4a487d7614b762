//! Planning one sector: the CE method over a sector's box accelerations, scored by an
//! [`Evaluator`], with the null profile as the fallback (MODEL.md §8).

use crate::config::{Config, RolloutMode};
use crate::error::Result;
use crate::eval::{Evaluator, Paths, Request, SectorProblem};
use crate::planning::ce::{
    cold_moments, minimise, BatchCost, CeObserver, CeOutcome, CeSettings, WarmStart,
};
use crate::rng::MAX_FIELD;

/// The iteration index that keys the null profile's random numbers (CE iterations stop below).
pub const NULL_ITERATION: u32 = MAX_FIELD;

/// The candidate word of the fresh paths on which a sampled plan's choice is made: at the null
/// profile's iteration, where CE scores nothing but the null profile under word 0, so these K
/// paths are new to both the CE best and the null profile.
pub const FRESH_WORD: u32 = 1;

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
    /// Sampled mode: the CE best and the null profile scored again, both on the same K fresh
    /// paths ([`FRESH_WORD`]), on which the choice was made (`None` in expected mode, where a
    /// cost has no noise, and when CE found nothing feasible).
    pub fresh: Option<Fresh>,
    /// The cost predicted for the applied profile: its fresh cost in sampled mode, else its
    /// CE or null cost.
    pub predicted: f64,
    /// Rollouts run (null profile and the fresh scores included).
    pub rollouts: u64,
}

/// The costs of a sampled plan's choice, on fresh paths.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Fresh {
    /// The CE best's cost.
    pub best: f64,
    /// The null profile's cost.
    pub null: f64,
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
    /// The iteration index that keys the null profile's random numbers.
    pub null_iteration: u32,
    /// The null profile's cost, once scored.
    pub null_cost: Option<f64>,
    /// The paths the candidates of a CE batch draw (`planner.common_noise`).
    pub paths: Paths,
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
            .evaluate(self.problem, self.null_iteration, &zeros, &mut null)?;
        self.null_cost = Some(null[0]);
        Ok(null[0])
    }
}

impl BatchCost for SectorCost<'_> {
    fn cost_batch(&mut self, iteration: u32, candidates: &[f64], costs: &mut [f64]) -> Result<()> {
        self.rollouts += costs.len() as u64 * self.problem.rollouts_per_candidate();
        let batch = Request {
            problem: self.problem,
            iteration,
            paths: self.paths,
            candidates,
            costs,
        };
        if self.null_cost.is_some() {
            return self.evaluator.evaluate_many(&mut [batch]);
        }
        let zeros = vec![0.0; self.problem.boxes];
        let mut null = [0.0];
        self.evaluator.evaluate_many(&mut [
            batch,
            Request {
                problem: self.problem,
                iteration: self.null_iteration,
                paths: Paths::Own,
                candidates: &zeros,
                costs: &mut null,
            },
        ])?;
        self.null_cost = Some(null[0]);
        Ok(())
    }
}

/// CE settings of a sector from the configuration (a sector's first plan, cold).
pub fn settings(config: &Config, sector: u32) -> CeSettings {
    settings_for(config, sector, config.timing.boxes as usize)
}

/// CE settings of a plan over `boxes` boxes (a replan covers the rest of its sector).
pub fn settings_for(config: &Config, sector: u32, boxes: usize) -> CeSettings {
    let a = config.sensor.a_max;
    let p = &config.planner;
    CeSettings {
        candidates: p.candidates as usize,
        iterations: p.iterations,
        elite_fraction: p.elite_fraction,
        tolerance: p.tolerance,
        lower: vec![-a; boxes],
        upper: vec![a; boxes],
        seed: config.seed,
        sector,
        key_offset: 0,
        noise_beta: p.noise_beta,
        warm: None,
    }
}

/// How one plan of a sector differs from the sector's cold first plan.
#[derive(Clone, Debug, Default)]
pub struct PlanOptions {
    /// Replan index within the sector (0: the first plan): keys its CE iterations from
    /// `replan × iterations` and its null profile at [`NULL_ITERATION`]` − replan`.
    pub replan: u32,
    /// Largest number of CE iterations (`None`: `planner.iterations`); from the rollout budget.
    pub iterations: Option<u32>,
    /// The warm start, if any.
    pub warm: Option<WarmStart>,
}

/// The warm start of a plan over `boxes` boxes from a previous plan whose first `shift` boxes
/// have been executed since (the iCEM recipe): μ and σ are the previous CE's last refit shifted
/// by `shift`, entries past its end padded with the cold start's moments (μ = 0, the null
/// profile, σ = 2 a_max/√12), σ floored at `planner.sigma_floor`; the kept elites are the
/// executed profile `executed` first, then the previous CE's elites, shifted and padded with 0,
/// without repeats, at most `planner.keep_elites` (and `planner.candidates`).
pub fn warm_start(
    config: &Config,
    previous: &CeOutcome,
    executed: &[f64],
    shift: usize,
    boxes: usize,
) -> WarmStart {
    let a = config.sensor.a_max;
    let (cold_mu, cold_sigma) = cold_moments(&vec![-a; boxes], &vec![a; boxes]);
    let last = previous.history.last();
    let entry = |v: Option<&Vec<f64>>, d: usize, pad: f64| {
        v.and_then(|v| v.get(shift + d)).copied().unwrap_or(pad)
    };
    let mu = (0..boxes)
        .map(|d| entry(last.map(|r| &r.mu), d, cold_mu[d]))
        .collect();
    let sigma = (0..boxes)
        .map(|d| entry(last.map(|r| &r.sigma), d, cold_sigma[d]).max(config.planner.sigma_floor))
        .collect();
    let shifted =
        |e: &Vec<f64>| -> Vec<f64> { (0..boxes).map(|d| entry(Some(e), d, 0.0)).collect() };
    let keep = config.planner.keep_elites.min(config.planner.candidates) as usize;
    let mut elites: Vec<Vec<f64>> = Vec::with_capacity(keep);
    for e in std::iter::once(&executed.to_vec()).chain(&previous.elites) {
        if elites.len() == keep {
            break;
        }
        let e = shifted(e);
        if !elites.contains(&e) {
            elites.push(e);
        }
    }
    WarmStart { mu, sigma, elites }
}

/// Plans a sector: the null cost, the CE run, and the choice between them.
pub fn plan_sector(
    config: &Config,
    problem: &SectorProblem,
    evaluator: &mut dyn Evaluator,
    observer: &mut dyn CeObserver,
) -> Result<SectorPlan> {
    plan_with(
        config,
        problem,
        evaluator,
        observer,
        &PlanOptions::default(),
    )
}

/// Plans (or replans) a sector with `options`; [`plan_sector`] with the defaults.
pub fn plan_with(
    config: &Config,
    problem: &SectorProblem,
    evaluator: &mut dyn Evaluator,
    observer: &mut dyn CeObserver,
    options: &PlanOptions,
) -> Result<SectorPlan> {
    let m = problem.boxes;
    let zeros = vec![0.0; m];
    let sampled = problem.mode == RolloutMode::Sampled;
    let mut cost = SectorCost {
        problem,
        evaluator,
        rollouts: problem.rollouts_per_candidate(),
        null_iteration: NULL_ITERATION - options.replan,
        null_cost: None,
        paths: if sampled && config.planner.common_noise {
            Paths::Common(0)
        } else {
            Paths::Own
        },
    };
    let mut ce_settings = settings_for(config, problem.sector, m);
    ce_settings.key_offset = options.replan * config.planner.iterations;
    if let Some(iterations) = options.iterations {
        ce_settings.iterations = iterations;
    }
    ce_settings.warm = options.warm.clone();
    let ce = minimise(&ce_settings, &mut cost, observer)?;
    let null = cost.null_cost()?;
    // Sampled mode: the best of all iterations was chosen for its low score on the paths it
    // was scored on (the winner's curse), and the null profile was scored on other paths; the
    // choice between them is made on K fresh paths that both draw.
    let fresh = match (&ce.best, sampled) {
        (Some(best), true) => {
            let mut pair = best.clone();
            pair.extend_from_slice(&zeros);
            let mut costs = [0.0; 2];
            cost.evaluator.evaluate_many(&mut [Request {
                problem,
                iteration: cost.null_iteration,
                paths: Paths::Common(FRESH_WORD),
                candidates: &pair,
                costs: &mut costs,
            }])?;
            cost.rollouts += 2 * problem.rollouts_per_candidate();
            Some(Fresh {
                best: costs[0],
                null: costs[1],
            })
        }
        _ => None,
    };
    let rollouts = cost.rollouts;
    let used_ce = match fresh {
        // Both infeasible on the fresh paths: the CE scores decide.
        Some(f) if f.best.is_finite() || f.null.is_finite() => f.best < f.null,
        _ => ce.best.is_some() && ce.best_cost < null,
    };
    let predicted = match (fresh, used_ce) {
        (Some(f), true) => f.best,
        (Some(f), false) => f.null,
        (None, true) => ce.best_cost,
        (None, false) => null,
    };
    let applied = if used_ce {
        ce.best.clone().expect("checked")
    } else {
        zeros
    };
    Ok(SectorPlan {
        null_cost: null,
        ce,
        applied,
        used_ce,
        fresh,
        predicted,
        rollouts,
    })
}
