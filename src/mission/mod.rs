//! The mission (MODEL.md §7): recognition orbits that build the map, then optimisation orbits
//! planned sector by sector from the filter's belief and executed on truth and filter.
//!
//! Every run carries its uncontrolled twin: the same seed and the same truth noise draws
//! (keyed by the global step), no control after recognition. The two share the recognition
//! orbits exactly, so controlled against uncontrolled is a paired comparison.

mod recovery;
mod twin;

pub use recovery::recovery_profile;
pub use twin::{nees, Measurement, Run, RunSummary, Scenario, StepRecord};

use crate::config::{Config, CostKind, ReplanMode, RiskForm};
use crate::error::Result;
use crate::eval::{Evaluator, SectorProblem};
use crate::model::filter::at;
use crate::planning::ce::{CeIteration, CeObserver, CeOutcome};
use crate::planning::sector::{plan_with, warm_start, PlanOptions, SectorPlan};

/// One planned sector, as written to `sectors.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct SectorRecord {
    /// Optimisation orbit, from 0.
    pub orbit: u32,
    /// Global sector index (recognition sectors counted).
    pub sector: u32,
    /// Cost of the null profile.
    pub null_cost: f64,
    /// Best CE cost.
    pub ce_best: f64,
    /// Whether the CE profile was applied (it beat the null cost).
    pub applied: bool,
    /// Whether the recovery profile was applied: the null profile and every CE candidate
    /// were infeasible ([`recovery_profile`]).
    pub recovery: bool,
    /// CE iterations run.
    pub ce_iterations: u32,
    /// Whether CE stopped on its tolerance.
    pub converged: bool,
    /// The executed box accelerations.
    pub profile: Vec<f64>,
    /// Landmark-steps observed in the sector, controlled.
    pub observed_controlled: u64,
    /// Landmark-steps observed in the sector, uncontrolled twin.
    pub observed_uncontrolled: u64,
    /// Rollouts the sector's planning ran.
    pub rollouts: u64,
    /// Sampled mode: the CE best's and the null profile's costs on the fresh paths the choice
    /// was made on (`NaN` in expected mode or when CE found nothing feasible).
    pub fresh_best: f64,
    /// The null profile's, likewise.
    pub fresh_null: f64,
    /// The cost the sector's (first) plan predicted for the profile it applied
    /// ([`SectorPlan::predicted`]: on fresh paths in sampled mode).
    pub predicted: f64,
    /// The same objective over the executed sector: TUO, minus the landmark-steps observed plus
    /// the actuation `½ R Σ_k η_k²` (the chance form also minus `w` when the sector reached τ:
    /// the executed path is one sample); TCM, the trace of the filter's covariance over the states
    /// the plan started with (the pose and the landmarks mapped then) at the sector's end plus
    /// the actuation.
    pub realised: f64,
}

/// One plan of a sector under `planner.replan = "box"`, as written to `replans.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct ReplanRecord {
    /// Global sector index.
    pub sector: u32,
    /// Replan index within the sector: boxes executed before it (0: the sector's first plan).
    pub replan: u32,
    /// Boxes the plan covers (the rest of the sector).
    pub boxes: u32,
    /// Cost of the null profile over those boxes.
    pub null_cost: f64,
    /// Best CE cost.
    pub ce_best: f64,
    /// Whether the CE profile was applied.
    pub applied: bool,
    /// Whether the recovery profile was applied.
    pub recovery: bool,
    /// CE iterations run.
    pub ce_iterations: u32,
    /// Whether CE stopped on its tolerance.
    pub converged: bool,
    /// Whether the plan was warm-started.
    pub warm: bool,
    /// Rollouts the plan ran.
    pub rollouts: u64,
    /// The acceleration executed in its first box.
    pub eta: f64,
}

/// One CE iteration of one sector, as written to `ce_history.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct CeRecord {
    /// Global sector index.
    pub sector: u32,
    /// The sector's null cost.
    pub null_cost: f64,
    /// The iteration.
    pub iteration: CeIteration,
}

/// Everything a mission produced.
#[derive(Clone, Debug)]
pub struct MissionReport {
    /// The configuration it ran.
    pub config: Config,
    /// Model constants and true landmarks.
    pub scenario: Scenario,
    /// The evaluator that scored the rollouts.
    pub evaluator: String,
    /// Planned sectors.
    pub sectors: Vec<SectorRecord>,
    /// CE history of every planned sector (its first plan, under `planner.replan = "box"`).
    pub ce: Vec<CeRecord>,
    /// Every plan of every sector under `planner.replan = "box"` (empty otherwise).
    pub replans: Vec<ReplanRecord>,
    /// The controlled run.
    pub controlled: Run,
    /// Its uncontrolled twin.
    pub uncontrolled: Run,
    /// Rollouts run in all.
    pub rollouts: u64,
    /// First global step of the optimisation orbits.
    pub first_optimisation_step: u32,
}

/// Progress of a mission; every hook defaults to nothing.
pub trait MissionObserver {
    /// A sector's planning starts (`index` of `total` planned sectors).
    fn sector_started(&mut self, _index: usize, _total: usize) {}
    /// A CE iteration ended.
    fn ce_iteration(&mut self, _record: &CeIteration) {}
    /// A sector was planned and executed.
    fn sector_done(&mut self, _record: &SectorRecord) {}
}

impl MissionObserver for () {}

struct Forward<'a>(&'a mut dyn MissionObserver);

impl CeObserver for Forward<'_> {
    fn observe_iter(&mut self, record: &CeIteration) {
        self.0.ce_iteration(record);
    }
}

/// The mission flown, uncontrolled, up to the start of a sector of the first optimisation orbit:
/// the recognition orbits, then that orbit's sectors before it. The state a sector study plans
/// from ([`SectorStart::first_planned`] is the mission's first planned sector exactly), and the
/// one the benchmark workload and the evaluator tests plan from.
#[derive(Clone, Debug)]
pub struct SectorStart {
    /// The scenario of the configuration.
    pub scenario: Scenario,
    /// The run at the sector's start (truth, filter, the steps flown).
    pub run: Run,
    /// The sector, numbered from the mission's start (as `SectorStart::new` takes it).
    pub global: u32,
}

impl SectorStart {
    /// The mission's first planned sector, `recognition_orbits · sectors`: sectors are numbered
    /// from the mission's start, recognition sectors counted, as in `sectors.csv` and the
    /// random-number keys.
    pub fn first_planned(config: &Config) -> u32 {
        config.mission.recognition_orbits * config.timing.sectors
    }

    /// Whether [`SectorStart::new`] takes `sector`: an error naming the allowed range if not.
    pub fn check(config: &Config, sector: u32) -> Result<()> {
        let first = Self::first_planned(config);
        let last = first + config.timing.sectors.saturating_sub(1);
        if (first..=last).contains(&sector) {
            return Ok(());
        }
        Err(crate::error::Error::invalid(
            "sector",
            sector,
            &format!(
                "{first} to {last}, a sector of the first optimisation orbit (sectors are \
                 numbered from the mission's start, the {first} recognition sectors counted, as \
                 in sectors.csv)"
            ),
        ))
    }

    /// Flies `config`'s mission up to the start of mission sector `sector`, one of the first
    /// optimisation orbit's (from [`SectorStart::first_planned`] to it + `timing.sectors` − 1).
    pub fn new(config: &Config, sector: u32) -> Result<SectorStart> {
        Self::check(config, sector)?;
        let t = &config.timing;
        let scenario = Scenario::new(config)?;
        let mut run = Run::new(config, &scenario);
        run.coast_checked(
            config,
            &scenario,
            sector * t.boxes * t.steps_per_box,
            "the run",
        )?;
        Ok(SectorStart {
            scenario,
            run,
            global: sector,
        })
    }

    /// The sector's planning problem under `config` (the one flown, or one that differs in
    /// planner keys only) from the filter's belief.
    pub fn problem(&self, config: &Config) -> Result<SectorProblem> {
        SectorProblem::new(
            config,
            &self.scenario.params,
            self.global,
            self.run.belief(),
        )
    }
}

/// Runs the mission and its uncontrolled twin.
pub fn run_mission(
    config: &Config,
    evaluator: &mut dyn Evaluator,
    observer: &mut dyn MissionObserver,
) -> Result<MissionReport> {
    let scenario = Scenario::new(config)?;
    let t = &config.timing;
    let steps_per_sector = t.boxes * t.steps_per_box;
    let mut run = Run::new(config, &scenario);
    let first_sector = config.mission.recognition_orbits * t.sectors;
    let mut step = first_sector * steps_per_sector;
    run.coast_checked(config, &scenario, step, "the run (recognition orbits)")?;
    let first_optimisation_step = step + 1;
    let mut twin = run.clone();
    let planned = (config.mission.optimisation_orbits * t.sectors) as usize;
    let mut sectors = Vec::with_capacity(planned);
    let mut ce = Vec::new();
    let mut rollouts = 0u64;
    let boxes = t.boxes as usize;
    let plans = match config.planner.replan {
        ReplanMode::Sector => 1,
        ReplanMode::Box => boxes,
    };
    let mut replans = Vec::new();
    // Per sector position: the first plan one orbit earlier and what it applied (warm_start).
    let mut last_orbit: Vec<Option<(CeOutcome, Vec<f64>)>> = vec![None; t.sectors as usize];
    for index in 0..planned {
        crate::interrupt::check()?;
        let sector = first_sector + index as u32;
        observer.sector_started(index, planned);
        let first = step + 1;
        let mut executed = Vec::with_capacity(boxes);
        let mut budget_left = config.planner.rollout_budget;
        let mut head: Option<SectorPlan> = None;
        let mut previous: Option<(CeOutcome, Vec<f64>)> = None;
        let (mut iterations, mut sector_rollouts, mut any_recovery) = (0u32, 0u64, false);
        let start_dim = run.ekf.dim();
        let mut head_risk = None;
        for j in 0..plans {
            let horizon = boxes - j;
            let seen = run.observed(first, step);
            let problem = SectorProblem::with_boxes(
                config,
                &scenario.params,
                sector,
                run.belief(),
                horizon,
                seen,
            )?;
            if j == 0 {
                head_risk = Some(problem.risk);
            }
            let source = if j > 0 {
                previous.as_ref().map(|p| (p, 1))
            } else if config.planner.warm_start {
                last_orbit[index % t.sectors as usize]
                    .as_ref()
                    .map(|p| (p, 0))
            } else {
                None
            };
            let warm = source
                .map(|((ce, applied), shift)| warm_start(config, ce, applied, shift, horizon));
            let cap = (budget_left > 0).then(|| {
                let share = budget_left / (plans - j) as u64;
                let k = problem.rollouts_per_candidate();
                let per_iteration = u64::from(config.planner.candidates) * k;
                (share.saturating_sub(k) / per_iteration)
                    .clamp(1, u64::from(config.planner.iterations)) as u32
            });
            let options = PlanOptions {
                replan: j as u32,
                iterations: cap,
                warm: warm.clone(),
            };
            let plan = plan_with(
                config,
                &problem,
                evaluator,
                &mut Forward(observer),
                &options,
            )?;
            budget_left = budget_left.saturating_sub(plan.rollouts);
            rollouts += plan.rollouts;
            sector_rollouts += plan.rollouts;
            iterations += plan.ce.history.len() as u32;
            // Nothing feasible: steer θ back inside ±θ_max instead of coasting on past the bound.
            let recovery = !plan.null_cost.is_finite() && !plan.ce.best_cost.is_finite();
            any_recovery |= recovery;
            let applied = if recovery {
                recovery_profile(
                    &scenario.params,
                    run.ekf.x[4],
                    run.omega,
                    horizon,
                    t.steps_per_box as usize,
                    config.sensor.a_max,
                )
            } else {
                plan.applied.clone()
            };
            // Replanning executes the plan's first box; otherwise the whole sector.
            let run_boxes = if plans > 1 { 1 } else { horizon };
            for k in 0..run_boxes as u32 * t.steps_per_box {
                step += 1;
                run.advance(
                    config,
                    &scenario,
                    step,
                    applied[(k / t.steps_per_box) as usize],
                );
                twin.advance(config, &scenario, step, 0.0);
                run.check_finite("the controlled run", step, scenario.params.dt)?;
                twin.check_finite("the uncontrolled run", step, scenario.params.dt)?;
            }
            executed.extend_from_slice(&applied[..run_boxes]);
            if plans > 1 {
                replans.push(ReplanRecord {
                    sector,
                    replan: j as u32,
                    boxes: horizon as u32,
                    null_cost: plan.null_cost,
                    ce_best: plan.ce.best_cost,
                    applied: plan.used_ce,
                    recovery,
                    ce_iterations: plan.ce.history.len() as u32,
                    converged: plan.ce.converged,
                    warm: warm.is_some(),
                    rollouts: plan.rollouts,
                    eta: applied[0],
                });
            }
            if j == 0 && config.planner.warm_start {
                last_orbit[index % t.sectors as usize] = Some((plan.ce.clone(), applied.clone()));
            }
            if j + 1 < plans {
                previous = Some((plan.ce.clone(), applied));
            }
            if j == 0 {
                head = Some(plan);
            }
        }
        let plan = head.expect("a sector has at least one plan");
        let observed_controlled = run.observed(first, step);
        let actuation = 0.5
            * config.planner.actuation_weight
            * executed.iter().map(|e| e * e).sum::<f64>()
            * f64::from(t.steps_per_box);
        // The chance form's realised value: one path, so its count of paths at τ is 0 or 1.
        let reached = match head_risk {
            Some(r)
                if r.form == RiskForm::Chance && observed_controlled >= u64::from(r.threshold) =>
            {
                f64::from(r.per_hit)
            }
            _ => 0.0,
        };
        let realised = actuation
            + match config.planner.cost {
                CostKind::Tuo => -(observed_controlled as f64) - reached,
                CostKind::Tcm => (0..start_dim).map(|i| run.ekf.p[at(i, i)]).sum(),
            };
        let record = SectorRecord {
            orbit: index as u32 / t.sectors,
            sector,
            null_cost: plan.null_cost,
            ce_best: plan.ce.best_cost,
            applied: plan.used_ce,
            recovery: any_recovery,
            ce_iterations: iterations,
            converged: plan.ce.converged,
            profile: executed,
            observed_controlled,
            observed_uncontrolled: twin.observed(first, step),
            rollouts: sector_rollouts,
            fresh_best: plan.fresh.map_or(f64::NAN, |f| f.best),
            fresh_null: plan.fresh.map_or(f64::NAN, |f| f.null),
            predicted: plan.predicted,
            realised,
        };
        observer.sector_done(&record);
        ce.extend(plan.ce.history.into_iter().map(|iteration| CeRecord {
            sector,
            null_cost: plan.null_cost,
            iteration,
        }));
        sectors.push(record);
    }
    Ok(MissionReport {
        config: config.clone(),
        scenario,
        evaluator: evaluator.describe(),
        sectors,
        ce,
        replans,
        controlled: run,
        uncontrolled: twin,
        rollouts,
        first_optimisation_step,
    })
}
