//! The mission (MODEL.md §7): recognition orbits that build the map, then optimisation orbits
//! planned sector by sector from the filter's belief and executed on truth and filter.
//!
//! Every run carries its uncontrolled twin: the same seed and the same truth noise draws
//! (keyed by the global step), no control after recognition. The two share the recognition
//! orbits exactly, so controlled against uncontrolled is a paired comparison.

use crate::config::{Config, CostKind, ReplanMode, RiskForm};
use crate::error::{Error, Result};
use crate::eval::problem::Belief;
use crate::eval::{Evaluator, SectorProblem};
use crate::model::ekf::Ekf;
use crate::model::filter::at;
use crate::model::finite::first_non_finite;
use crate::model::orbit::{initial_pose, step_pose, POSE};
use crate::model::params::Params;
use crate::model::sensor::visible;
use crate::planning::ce::{CeIteration, CeObserver, CeOutcome};
use crate::planning::sector::{plan_with, warm_start, PlanOptions, SectorPlan};
use crate::rng::{NormalRun, Stream, Tuple};

/// The fixed part of a run: model constants and the true landmarks.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Model constants.
    pub params: Params<f64>,
    /// True landmark positions in {G}, by id.
    pub landmarks: Vec<[f64; 3]>,
}

impl Scenario {
    /// Validates the configuration and draws the landmarks: uniform in a cube of side
    /// `cube_fraction · d_min` centred on the target (MODEL.md §5). Landmark `i` takes the
    /// uniforms of block 0 of the tuple `(seed, 0, 0, i, 0, 0)` in [`Stream::Landmarks`].
    pub fn new(config: &Config) -> Result<Self> {
        config.validate()?;
        let params = Params::from_config(config)?;
        let side = config.landmarks.cube_fraction * config.orbit.d_min;
        let landmarks = (0..config.landmarks.count)
            .map(|i| {
                let u = Tuple::new(config.seed, 0, 0, i, 0, 0).uniforms(Stream::Landmarks, 0);
                [0, 1, 2].map(|k| side * (f64::from(u[k]) - 0.5))
            })
            .collect();
        Ok(Scenario { params, landmarks })
    }
}

/// One filter step of a run, as written to `trajectory.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    /// Global step, from 1.
    pub step: u32,
    /// Time `step · δt`.
    pub t: f64,
    /// True pose `[x, y, z, φ, θ]`.
    pub truth: [f64; POSE],
    /// Estimated pose.
    pub estimate: [f64; POSE],
    /// Marginal σ of the estimated pose.
    pub sigma: [f64; POSE],
    /// Landmarks measured at this step.
    pub visible: u32,
    /// Sensor rate `ω_θ` after this step's acceleration.
    pub omega: f64,
    /// This step's acceleration `η`.
    pub eta: f64,
}

/// One measurement, as written to `measurements.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct Measurement {
    /// Global step.
    pub step: u32,
    /// Landmark id.
    pub landmark: u32,
    /// `(r, a, e)` with noise.
    pub z: [f64; 3],
}

/// Truth, filter and log of one of the twins.
#[derive(Clone, Debug)]
pub struct Run {
    /// True pose.
    pub truth: [f64; POSE],
    /// Sensor rate.
    pub omega: f64,
    /// The filter.
    pub ekf: Ekf,
    /// Per-step log.
    pub steps: Vec<StepRecord>,
    /// Every measurement.
    pub measurements: Vec<Measurement>,
    /// Global step at which each landmark was first mapped.
    pub first_seen: Vec<Option<u32>>,
    /// NIS threshold of the innovation gate (`+∞`: no gate).
    pub gate: f64,
    /// Measurements of mapped landmarks the gate rejected.
    pub rejected: u64,
    /// Measurements of mapped landmarks used in updates.
    pub updates: u64,
}

impl Run {
    /// The start of a run: true initial pose, the filter's initial belief (MODEL.md §6).
    pub fn new(config: &Config, scenario: &Scenario) -> Self {
        let pose = initial_pose(&scenario.params);
        let n = scenario.landmarks.len();
        Run {
            truth: pose,
            omega: 0.0,
            ekf: Ekf::new(pose, config.filter.initial_sigma, n).with_variant(config.filter.variant),
            steps: Vec::new(),
            measurements: Vec::new(),
            first_seen: vec![None; n],
            gate: config.filter.gate_threshold(),
            rejected: 0,
            updates: 0,
        }
    }

    /// One step with acceleration `eta`: truth with noise, predict, measure, update, map.
    /// Noise of global step `step` is the tuple `(seed, 0, 0, step, 0, 0)` in
    /// [`Stream::MissionNoise`]: normals 0-4 drive the pose, `5 + 3i + c` landmark `i`'s
    /// component `c`.
    pub fn advance(&mut self, config: &Config, scenario: &Scenario, step: u32, eta: f64) {
        let p = &scenario.params;
        self.omega += eta * p.dt;
        let mut noise = NormalRun::new(
            Tuple::new(config.seed, 0, 0, step, 0, 0),
            Stream::MissionNoise,
        );
        step_pose(p, &mut self.truth, self.omega);
        for j in 0..POSE {
            self.truth[j] += config.truth.process_sigma[j] * f64::from(noise.get(j as u32));
        }
        self.ekf.predict(p, self.omega);
        let mut seen = Vec::new();
        for (id, &lm) in scenario.landmarks.iter().enumerate() {
            if let Some(mut z) = visible(p, &self.truth, lm) {
                for (c, zc) in z.iter_mut().enumerate() {
                    *zc += config.truth.measurement_sigma[c]
                        * f64::from(noise.get((POSE + 3 * id + c) as u32));
                }
                seen.push((id, z));
                self.measurements.push(Measurement {
                    step,
                    landmark: id as u32,
                    z,
                });
            }
        }
        // Mapped landmarks in slot order, then new ones in id order.
        let mut by_slot: Vec<(usize, [f64; 3])> = seen
            .iter()
            .filter_map(|&(id, z)| self.ekf.slot_of[id].map(|s| (s, z)))
            .collect();
        by_slot.sort_by_key(|&(s, _)| s);
        let (applied, rejected) = self.ekf.update_step(p, &by_slot, self.gate);
        self.updates += applied;
        self.rejected += rejected;
        for &(id, z) in &seen {
            if self.ekf.slot_of[id].is_none() {
                self.ekf.augment(p, id, z);
                self.first_seen[id] = Some(step);
            }
        }
        let mut estimate = [0.0; POSE];
        estimate.copy_from_slice(&self.ekf.x[..POSE]);
        self.steps.push(StepRecord {
            step,
            t: f64::from(step) * p.dt,
            truth: self.truth,
            estimate,
            sigma: std::array::from_fn(|i| self.ekf.sigma(i)),
            visible: seen.len() as u32,
            omega: self.omega,
            eta,
        });
    }

    /// `steps` more steps without control (`η = 0`), numbered on from the last one run.
    pub fn coast(&mut self, config: &Config, scenario: &Scenario, steps: u32) {
        let last = self.steps.last().map_or(0, |s| s.step);
        for step in last + 1..=last + steps {
            self.advance(config, scenario, step, 0.0);
        }
    }

    /// [`Run::coast`], stopped with an error by a pending stop request
    /// ([`crate::interrupt::check`]) before any step, or by a non-finite number
    /// ([`Run::check_finite`]) after one.
    pub fn coast_checked(
        &mut self,
        config: &Config,
        scenario: &Scenario,
        steps: u32,
        twin: &str,
    ) -> Result<()> {
        let last = self.steps.last().map_or(0, |s| s.step);
        for step in last + 1..=last + steps {
            crate::interrupt::check()?;
            self.advance(config, scenario, step, 0.0);
            self.check_finite(twin, step, scenario.params.dt)?;
        }
        Ok(())
    }

    /// [`Error::Numerical`] naming `twin`, the step and the quantity when the true pose, the
    /// filter's mean or its covariance's diagonal holds a non-finite number after step `step`
    /// ([`first_non_finite`]): a run that left floating-point range stops there instead of
    /// writing inf and NaN for the rest of the mission.
    pub fn check_finite(&self, twin: &str, step: u32, dt: f64) -> Result<()> {
        match first_non_finite(&self.truth, &self.ekf) {
            None => Ok(()),
            Some(found) => Err(Error::Numerical(format!(
                "{twin} left floating-point range at step {step} (t = {} s): {found}",
                f64::from(step) * dt
            ))),
        }
    }

    /// The filter's belief and the sensor rate: what a sector's plan starts from.
    pub fn belief(&self) -> Belief<'_> {
        Belief {
            x: &self.ekf.x,
            p: &self.ekf.p,
            omega: self.omega,
        }
    }

    /// Steps of the whole run (recognition orbits included) whose true `|θ|` exceeds
    /// `theta_max`, and the largest `|θ| − theta_max` over them (0 when there are none).
    pub fn theta_outside(&self, theta_max: f64) -> (u64, f64) {
        self.steps
            .iter()
            .map(|s| s.truth[4].abs() - theta_max)
            .filter(|&excess| excess > 0.0)
            .fold((0, 0.0), |(n, largest), excess| {
                (n + 1, excess.max(largest))
            })
    }

    /// Landmark-steps under observation over global steps `from..=to`.
    pub fn observed(&self, from: u32, to: u32) -> u64 {
        self.steps
            .iter()
            .filter(|s| s.step >= from && s.step <= to)
            .map(|s| u64::from(s.visible))
            .sum()
    }

    /// End-of-run statistics against the truth.
    pub fn summary(&self, scenario: &Scenario) -> RunSummary {
        let ekf = &self.ekf;
        let mapped = ekf.ids.len();
        let mut sq = 0.0;
        for (slot, &id) in ekf.ids.iter().enumerate() {
            let est = ekf.landmark(slot);
            sq += (0..3)
                .map(|k| (est[k] - scenario.landmarks[id][k]).powi(2))
                .sum::<f64>();
        }
        let rmse = if mapped > 0 {
            (sq / mapped as f64).sqrt()
        } else {
            f64::NAN
        };
        let (pose_nees, landmark_nees) = nees(ekf, &self.truth, scenario);
        RunSummary {
            mapped,
            landmark_trace: ekf.landmark_trace(),
            rmse,
            pose_nees,
            landmark_nees,
        }
    }
}

/// End-of-run statistics of one twin.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// Landmarks mapped.
    pub mapped: usize,
    /// Trace of the landmark block of the covariance.
    pub landmark_trace: f64,
    /// RMSE of the landmark estimates (per landmark, 3-D distance).
    pub rmse: f64,
    /// NEES of the pose (5 degrees of freedom).
    pub pose_nees: f64,
    /// Joint NEES of the mapped landmarks (`3 · mapped` degrees of freedom).
    pub landmark_nees: f64,
}

/// Pose and joint-landmark NEES, `eᵀ P⁻¹ e`, of the filter against the truth.
pub fn nees(ekf: &Ekf, truth: &[f64; POSE], scenario: &Scenario) -> (f64, f64) {
    let quad = |idx: &[usize], err: &[f64]| -> f64 {
        let k = idx.len();
        let m = nalgebra::DMatrix::from_fn(k, k, |a, b| ekf.p[at(idx[a], idx[b])]);
        let e = nalgebra::DVector::from_column_slice(err);
        match m.cholesky() {
            Some(c) => (e.transpose() * c.solve(&e))[(0, 0)],
            None => f64::NAN,
        }
    };
    let pose_idx: Vec<usize> = (0..POSE).collect();
    let pose_err: Vec<f64> = (0..POSE).map(|i| ekf.x[i] - truth[i]).collect();
    let lm_idx: Vec<usize> = (POSE..ekf.dim()).collect();
    let lm_err: Vec<f64> = lm_idx
        .iter()
        .map(|&i| ekf.x[i] - scenario.landmarks[ekf.ids[(i - POSE) / 3]][(i - POSE) % 3])
        .collect();
    let lm = if lm_idx.is_empty() {
        f64::NAN
    } else {
        quad(&lm_idx, &lm_err)
    };
    (quad(&pose_idx, &pose_err), lm)
}

/// Stopping point of the nominal θ under full braking, `θ + ω|ω| / (2 a_max)`: where θ comes
/// to rest if the largest acceleration opposes ω from now on (continuous time).
fn stopping_point(theta: f64, omega: f64, a_max: f64) -> f64 {
    theta + omega * omega.abs() / (2.0 * a_max)
}

/// The profile applied when the null profile and every CE candidate leave ±θ_max
/// (MODEL-DECISIONS.md, "Recovery"): the minimum-time bang-bang law of the double integrator
/// `θ̈ = η`, `|η| ≤ a_max`, to rest at θ = 0, sampled box by box on the rollout's integration
/// (`ω ← ω + η δt`, then `θ ← θ + ω δt`, from the belief's θ and the known ω).
///
/// Each box takes the `η ∈ [−a_max, a_max]` that brings the `stopping_point` at the box's
/// end closest to 0. That point grows with η (so does θ and ω at the end), so it is `−a_max`
/// while it stays positive (accelerate towards the bound, or brake an outward rate), `+a_max`
/// while negative, and in the box where the switching curve is crossed the root, found by
/// bisection: full acceleration inwards, one switch, full braking onto θ = 0, ω = 0.
pub fn recovery_profile(
    params: &Params<f64>,
    theta0: f64,
    omega0: f64,
    boxes: usize,
    steps_per_box: usize,
    a_max: f64,
) -> Vec<f64> {
    let dt = params.dt;
    let through = |theta: f64, omega: f64, eta: f64| {
        let (mut th, mut om) = (theta, omega);
        for _ in 0..steps_per_box {
            om = eta.mul_add(dt, om);
            th = om.mul_add(dt, th);
        }
        (th, om)
    };
    let end = |theta: f64, omega: f64, eta: f64| {
        let (th, om) = through(theta, omega, eta);
        stopping_point(th, om, a_max)
    };
    let (mut theta, mut omega) = (theta0, omega0);
    let mut profile = Vec::with_capacity(boxes);
    for _ in 0..boxes {
        let eta = if end(theta, omega, -a_max) >= 0.0 {
            -a_max
        } else if end(theta, omega, a_max) <= 0.0 {
            a_max
        } else {
            let (mut lo, mut hi) = (-a_max, a_max);
            for _ in 0..100 {
                let mid = 0.5 * (lo + hi);
                if mid <= lo || mid >= hi {
                    break;
                }
                if end(theta, omega, mid) < 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            0.5 * (lo + hi)
        };
        (theta, omega) = through(theta, omega, eta);
        profile.push(eta);
    }
    profile
}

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

#[cfg(test)]
mod tests {
    use super::*;

    /// Far outside the bound at rest, the recovery law re-enters ±θ_max no later than the
    /// continuous minimum-time law to rest at 0 (`2√(θ0/a) − √(2θ_max/a)`) plus one box, and
    /// stays inside from then on, sector after sector.
    #[test]
    fn recovery_reenters_in_minimum_time_and_stays() {
        let config = Config::default();
        let p = Params::from_config(&config).unwrap();
        let (boxes, k) = (5, 10);
        let a = config.sensor.a_max;
        for theta0 in [3.0, -10.0, 135.0] {
            let (mut theta, mut omega) = (theta0, 0.0f64);
            let mut entered: Option<usize> = None;
            let mut step = 0usize;
            for _ in 0..40 {
                for eta in recovery_profile(&p, theta, omega, boxes, k, a) {
                    assert!(eta.abs() <= a);
                    for _ in 0..k {
                        omega = eta.mul_add(p.dt, omega);
                        theta = omega.mul_add(p.dt, theta);
                        step += 1;
                        let inside = theta.abs() <= p.theta_max;
                        match entered {
                            None if inside => entered = Some(step),
                            Some(_) => assert!(inside, "left again at step {step}: θ {theta}"),
                            None => {}
                        }
                    }
                }
            }
            let t_enter = entered.expect("re-entered") as f64 * p.dt;
            let bound = 2.0 * (theta0.abs() / a).sqrt() - (2.0 * p.theta_max / a).sqrt();
            assert!(
                t_enter <= bound + k as f64 * p.dt,
                "θ0 {theta0}: entered at {t_enter}, minimum time {bound}"
            );
            assert!(theta.abs() < 1e-2 && omega.abs() < 1e-2, "{theta} {omega}");
        }
    }

    /// Inside the bound with an outward rate too large to stop in time, the law brakes at full
    /// acceleration from the first box (the smallest excursion).
    #[test]
    fn recovery_brakes_an_outward_rate_at_once() {
        let config = Config::default();
        let p = Params::from_config(&config).unwrap();
        let prof = recovery_profile(&p, 0.9, 2.0, 5, 10, 0.8);
        assert_eq!(prof[0], -0.8);
        let prof = recovery_profile(&p, -0.9, -2.0, 5, 10, 0.8);
        assert_eq!(prof[0], 0.8);
    }
}
