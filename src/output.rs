//! The run folder: `summary.json`, `sectors.csv`, `ce_history.csv`, `ce_costs.csv`, `trajectory.csv`,
//! `landmarks.csv`, `measurements.csv`, `config.toml`, `replans.csv` (only under
//! `planner.replan = "box"`; all deterministic for a seed and
//! configuration, whatever the thread count) and `timing.json` (wall time: the one file that
//! differs between runs). Columns are documented in `README.md`.
//!
//! The folder is claimed before the work ([`claim_folder`]: the lock `<out>.lock` and
//! `<out>.partial`); files are written into `<out>.partial`, `fsync`ed, and the folder is
//! renamed to `<out>` at the end, so an interrupted run never leaves a folder that looks
//! complete, and two runs never write the same folder.

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use serde::Serialize;
use sha2::{Digest, Sha256};

use crate::config::keys::{get_path, leaf_keys};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::fsio::{self, io_err, Lock};
use crate::mission::{MissionReport, Run, RunSummary};
use crate::model::ekf::Variant;
use crate::model::orbit::POSE;
use crate::planning::ce::CeIteration;

/// This build's version (`Cargo.toml`), recorded in `summary.json`, `timing.json` and
/// `study.json`.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");

/// The git commit this build was made from (`build.rs`: `git rev-parse HEAD`), "unknown"
/// outside a git checkout.
pub const GIT_COMMIT: &str = env!("CESLAM_GIT_COMMIT");

/// A JSON object led by the build's version and commit, then `inner`'s fields.
#[derive(Serialize)]
struct Built<'a, T: Serialize> {
    ceslam_version: &'static str,
    git_commit: &'static str,
    #[serde(flatten)]
    inner: &'a T,
}

/// `inner` as pretty JSON with the build's version and commit first.
fn built_json<T: Serialize>(inner: &T) -> String {
    let built = Built {
        ceslam_version: VERSION,
        git_commit: GIT_COMMIT,
        inner,
    };
    serde_json::to_string_pretty(&built).expect("JSON serialises") + "\n"
}

/// Quantiles written per CE iteration (nearest rank on the sorted costs, `+∞` included).
pub const QUANTILES: [f64; 5] = [0.1, 0.25, 0.5, 0.75, 0.9];

/// Nearest-rank quantile `q` of an ascending slice: element `round(q (n − 1))`.
pub fn quantile(sorted: &[f64], q: f64) -> f64 {
    if sorted.is_empty() {
        return f64::NAN;
    }
    sorted[((q * (sorted.len() - 1) as f64).round() as usize).min(sorted.len() - 1)]
}

/// A number in `summary.json` and `timing.json`: finite numbers as JSON numbers, an undefined
/// value (NaN) as `null`, and `+∞`, `−∞`, which JSON cannot hold, as the strings `"inf"` and
/// `"-inf"` (the spellings of the CSV files). Use it on every `f64` field of these files.
pub fn json_number<S: serde::Serializer>(x: &f64, s: S) -> std::result::Result<S::Ok, S::Error> {
    if x.is_finite() {
        s.serialize_f64(*x)
    } else if x.is_nan() {
        s.serialize_none()
    } else {
        s.serialize_str(&format!("{x}"))
    }
}

/// [`json_number`] for a pair (an interval).
pub fn json_pair<S: serde::Serializer>(x: &[f64; 2], s: S) -> std::result::Result<S::Ok, S::Error> {
    use serde::ser::SerializeTuple;
    struct N(f64);
    impl Serialize for N {
        fn serialize<S: serde::Serializer>(&self, s: S) -> std::result::Result<S::Ok, S::Error> {
            json_number(&self.0, s)
        }
    }
    let mut t = s.serialize_tuple(2)?;
    t.serialize_element(&N(x[0]))?;
    t.serialize_element(&N(x[1]))?;
    t.end()
}

/// Totals of one twin over the optimisation orbits.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TwinTotals {
    /// Landmark-steps under observation in the optimisation orbits.
    pub observed: u64,
    /// The same times δt: time under observation, landmark·time units.
    #[serde(serialize_with = "json_number")]
    pub time_under_observation: f64,
    /// End-of-run statistics.
    pub landmarks_mapped: usize,
    /// Trace of the landmark covariance at the end.
    #[serde(serialize_with = "json_number")]
    pub landmark_trace: f64,
    /// RMSE of the landmark estimates at the end.
    #[serde(serialize_with = "json_number")]
    pub landmark_rmse: f64,
    /// Pose NEES at the end (5 dof).
    #[serde(serialize_with = "json_number")]
    pub pose_nees: f64,
    /// Joint landmark NEES at the end (3·mapped dof).
    #[serde(serialize_with = "json_number")]
    pub landmark_nees: f64,
    /// Measurements of mapped landmarks used in filter updates, whole run.
    pub updates: u64,
    /// Measurements of mapped landmarks the innovation gate rejected, whole run.
    pub gate_rejected: u64,
    /// The end-of-run NEES against their two-sided 95% χ² intervals.
    pub consistency: Consistency,
}

/// The end-of-run NEES of one twin against their two-sided 95% χ² intervals (a consistent
/// filter falls outside one of them in about 1 run in 10 by chance).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Consistency {
    /// 2.5% and 97.5% quantiles of χ²(5).
    #[serde(serialize_with = "json_pair")]
    pub pose_nees_interval: [f64; 2],
    /// Whether the pose NEES lies inside its interval.
    pub pose_inside: bool,
    /// Degrees of freedom of the landmark NEES, `3 · mapped`.
    pub landmark_dof: usize,
    /// 2.5% and 97.5% quantiles of χ²(3·mapped) (`null` with nothing mapped).
    #[serde(serialize_with = "json_pair")]
    pub landmark_nees_interval: [f64; 2],
    /// Whether the landmark NEES lies inside its interval (false with nothing mapped).
    pub landmark_inside: bool,
}

impl Consistency {
    /// The intervals for `mapped` landmarks and where the two NEES fall.
    pub fn of(pose_nees: f64, landmark_nees: f64, mapped: usize) -> Consistency {
        use crate::model::chi2::interval95;
        let (plo, phi) = interval95(POSE as f64);
        let dof = 3 * mapped;
        let (llo, lhi) = if dof > 0 {
            interval95(dof as f64)
        } else {
            (f64::NAN, f64::NAN)
        };
        Consistency {
            pose_nees_interval: [plo, phi],
            pose_inside: pose_nees >= plo && pose_nees <= phi,
            landmark_dof: dof,
            landmark_nees_interval: [llo, lhi],
            landmark_inside: landmark_nees >= llo && landmark_nees <= lhi,
        }
    }
}

/// The two-sided probability of [`consistency_warnings`]' intervals: a consistent filter's NEES
/// falls outside one in 1,000 runs, so a warning is evidence, not the 1-in-20 chance of the
/// 95% test kept in `summary.json`.
pub const WARNING_LEVEL: f64 = 0.001;

/// One stderr line per twin and NEES outside its two-sided 99.9% interval ([`WARNING_LEVEL`]),
/// or per twin whose gate rejected measurements; empty for a consistent run. The 95% test of
/// `summary.json` is not repeated here: a consistent filter fails one of a run's four NEES
/// tests in about one run in five by chance.
pub fn consistency_warnings(report: &MissionReport) -> Vec<String> {
    use crate::model::chi2::quantile;
    let s = Summary::of(report);
    let interval = |k: f64| {
        (
            quantile(WARNING_LEVEL / 2.0, k),
            quantile(1.0 - WARNING_LEVEL / 2.0, k),
        )
    };
    let mut out = Vec::new();
    let mut any_over = false;
    for (name, tw) in [
        ("controlled", &s.controlled),
        ("uncontrolled", &s.uncontrolled),
    ] {
        let c = &tw.consistency;
        let mut outside = Vec::new();
        let mut over = false;
        let (plo, phi) = interval(POSE as f64);
        if !(plo..=phi).contains(&tw.pose_nees) {
            over |= tw.pose_nees > phi;
            outside.push(format!(
                "pose NEES {:.4} outside [{plo:.3}, {phi:.3}] (5 dof)",
                tw.pose_nees
            ));
        }
        if c.landmark_dof > 0 {
            let (llo, lhi) = interval(c.landmark_dof as f64);
            if !(llo..=lhi).contains(&tw.landmark_nees) {
                over |= tw.landmark_nees > lhi;
                outside.push(format!(
                    "landmark NEES {:.4} outside [{llo:.3}, {lhi:.3}] ({} dof)",
                    tw.landmark_nees, c.landmark_dof
                ));
            }
        }
        any_over |= over;
        if !outside.is_empty() {
            let why = if over {
                "the filter is overconfident (errors larger than its covariance says)"
            } else {
                "the filter is pessimistic (errors smaller than its covariance says)"
            };
            out.push(format!(
                "the {name} filter is not consistent at the end of the run: {} (the two-sided \
                 99.9% interval: a consistent filter lands outside it in 1 run of 1,000); {why}",
                outside.join(", ")
            ));
        }
        if tw.gate_rejected > 0 {
            out.push(format!(
                "the {name} filter's innovation gate rejected {} of {} measurements of mapped landmarks",
                tw.gate_rejected,
                tw.gate_rejected + tw.updates
            ));
        }
    }
    if any_over && report.config.filter.variant != Variant::IekfSchmidt {
        out.push(
            "for long sectors, filter.variant = \"iekf-schmidt\" keeps maps consistent far more \
             often than the paper's \"ekf\" (30 of 40 twins inside both NEES intervals against 7 \
             of 40 at timing.steps_per_box = 100, 20 seeds; docs/MODEL-DECISIONS.md, \"Filter \
             variants\")"
                .to_string(),
        );
    }
    out
}

/// One twin's true θ against its bound ±θ_max over the whole run (recognition orbits included,
/// which the twins share).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct TwinThetaBound {
    /// Filter steps whose true `|θ|` exceeds θ_max.
    pub steps_outside: u64,
    /// The largest `|θ| − θ_max` over those steps, radians (0 when θ never left the bound).
    #[serde(serialize_with = "json_number")]
    pub max_excursion_rad: f64,
}

/// Both twins' true θ against ±θ_max (`summary.json`'s `theta_bound`).
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct ThetaBound {
    /// The bound θ_max, radians.
    #[serde(serialize_with = "json_number")]
    pub theta_max_rad: f64,
    /// Filter steps of each twin's run, the steps counted.
    pub steps: u64,
    /// The controlled run.
    pub controlled: TwinThetaBound,
    /// The uncontrolled twin.
    pub uncontrolled: TwinThetaBound,
}

impl ThetaBound {
    /// The twins of `report` against their bound.
    pub fn of(report: &MissionReport) -> ThetaBound {
        let theta_max = report.scenario.params.theta_max;
        let twin = |run: &Run| {
            let (steps_outside, max_excursion_rad) = run.theta_outside(theta_max);
            TwinThetaBound {
                steps_outside,
                max_excursion_rad,
            }
        };
        ThetaBound {
            theta_max_rad: theta_max,
            steps: report.controlled.steps.len() as u64,
            controlled: twin(&report.controlled),
            uncontrolled: twin(&report.uncontrolled),
        }
    }
}

/// One stderr line per twin whose true θ spent steps outside ±θ_max (naming the twin, the
/// steps and the largest excursion), and one when sectors had nothing feasible and ran the
/// recovery profile; empty for a run that kept θ inside its bound.
pub fn bound_warnings(report: &MissionReport) -> Vec<String> {
    let s = Summary::of(report);
    let b = &s.theta_bound;
    let sigma = report.config.truth.process_sigma[4];
    // A bound the noise of one step can cross: no profile holds θ inside it.
    let hint = if b.theta_max_rad <= 3.0 * sigma {
        format!(
            "; θ_max is within 3σ of the truth's θ process noise per step (σ = {sigma} rad), \
             which no profile can hold"
        )
    } else {
        String::new()
    };
    let mut out = Vec::new();
    for (name, tw) in [
        ("controlled", &b.controlled),
        ("uncontrolled", &b.uncontrolled),
    ] {
        if tw.steps_outside > 0 {
            out.push(format!(
                "the {name} run's true θ was outside ±θ_max = ±{:.6} rad in {} of {} steps, by up \
                 to {:.6} rad (summary.json, theta_bound){hint}",
                b.theta_max_rad, tw.steps_outside, b.steps, tw.max_excursion_rad
            ));
        }
    }
    if s.sectors_recovery > 0 {
        out.push(format!(
            "{} of {} planned sectors found no feasible profile (the null profile and every CE \
             candidate leave ±θ_max or end unable to stop inside it); the recovery profile steered \
             θ back (sectors.csv, recovery)",
            s.sectors_recovery, s.sectors_planned
        ));
    }
    out
}

/// The run's summary, as written to `summary.json`.
#[derive(Clone, Debug, Serialize, PartialEq)]
pub struct Summary {
    /// Seed.
    pub seed: u64,
    /// Cost function.
    pub cost: String,
    /// Rollout mode.
    pub rollout: String,
    /// The mission filter's update (`filter.variant`).
    pub filter_variant: String,
    /// Landmark-steps observed in the recognition orbits (shared by both twins).
    pub observed_recognition: u64,
    /// Controlled twin.
    pub controlled: TwinTotals,
    /// Uncontrolled twin.
    pub uncontrolled: TwinTotals,
    /// Controlled over uncontrolled time under observation in the optimisation orbits.
    #[serde(serialize_with = "json_number")]
    pub observation_ratio: f64,
    /// Sectors where the CE profile beat the null cost.
    pub sectors_applied: usize,
    /// Sectors planned.
    pub sectors_planned: usize,
    /// Sectors where the null profile and every CE candidate were infeasible and the
    /// recovery profile was applied.
    pub sectors_recovery: usize,
    /// Both twins' true θ against ±θ_max: steps outside and the largest excursion.
    pub theta_bound: ThetaBound,
    /// Rollouts run.
    pub rollouts: u64,
    /// Planned against realised, summed over the planned sectors (`sectors.csv`): the cost
    /// each sector's plan predicted for the profile it applied.
    #[serde(serialize_with = "json_number")]
    pub predicted_cost: f64,
    /// The same objective realised over the executed sectors.
    #[serde(serialize_with = "json_number")]
    pub realised_cost: f64,
    /// `realised_cost − predicted_cost` (negative: better than planned).
    #[serde(serialize_with = "json_number")]
    pub realised_minus_predicted: f64,
}

impl Summary {
    /// The summary of a report.
    pub fn of(report: &MissionReport) -> Summary {
        let s0 = report.first_optimisation_step;
        let dt = report.scenario.params.dt;
        let totals = |run: &Run| {
            let RunSummary {
                mapped,
                landmark_trace,
                rmse,
                pose_nees,
                landmark_nees,
            } = run.summary(&report.scenario);
            let observed = run.observed(s0, u32::MAX);
            let consistency = Consistency::of(pose_nees, landmark_nees, mapped);
            TwinTotals {
                observed,
                time_under_observation: observed as f64 * dt,
                landmarks_mapped: mapped,
                landmark_trace,
                landmark_rmse: rmse,
                pose_nees,
                landmark_nees,
                updates: run.updates,
                gate_rejected: run.rejected,
                consistency,
            }
        };
        let controlled = totals(&report.controlled);
        let uncontrolled = totals(&report.uncontrolled);
        let predicted_cost = report.sectors.iter().map(|s| s.predicted).sum::<f64>();
        let realised_cost = report.sectors.iter().map(|s| s.realised).sum::<f64>();
        Summary {
            seed: report.config.seed,
            cost: report.config.planner.cost.to_string(),
            rollout: report.config.planner.rollout.to_string(),
            filter_variant: report.config.filter.variant.to_string(),
            observed_recognition: report.controlled.observed(1, s0.saturating_sub(1)),
            observation_ratio: controlled.observed as f64 / uncontrolled.observed as f64,
            controlled,
            uncontrolled,
            sectors_applied: report.sectors.iter().filter(|s| s.applied).count(),
            sectors_planned: report.sectors.len(),
            sectors_recovery: report.sectors.iter().filter(|s| s.recovery).count(),
            theta_bound: ThetaBound::of(report),
            rollouts: report.rollouts,
            predicted_cost,
            realised_cost,
            realised_minus_predicted: realised_cost - predicted_cost,
        }
    }
}

/// Wall-clock figures, as written to `timing.json`.
#[derive(Clone, Debug, Serialize)]
pub struct Timing {
    /// The evaluator.
    pub evaluator: String,
    /// The CPU kernels' instruction-set level ([`crate::simd::Simd::name`]); it changes the
    /// speed, never the bits.
    pub simd: &'static str,
    /// Whole run, seconds.
    #[serde(serialize_with = "json_number")]
    pub wall_s: f64,
    /// Rollouts run.
    pub rollouts: u64,
    /// Rollouts per second of wall time.
    #[serde(serialize_with = "json_number")]
    pub rollouts_per_s: f64,
}

impl Timing {
    /// The timing of `report`'s mission, which took `wall_s` seconds, on this CPU.
    pub fn of(report: &MissionReport, wall_s: f64) -> Timing {
        Timing {
            evaluator: report.evaluator.clone(),
            simd: crate::simd::Simd::detected().name(),
            wall_s,
            rollouts: report.rollouts,
            rollouts_per_s: report.rollouts as f64 / wall_s,
        }
    }
}

fn csv_row(out: &mut String, fields: &[String]) {
    out.push_str(&fields.join(","));
    out.push('\n');
}

fn f(x: f64) -> String {
    format!("{x}")
}

/// `sectors.csv`.
pub fn sectors_csv(report: &MissionReport) -> String {
    let m = report.config.timing.boxes as usize;
    let mut out = String::new();
    let mut head: Vec<String> = [
        "orbit",
        "sector",
        "null_cost",
        "ce_best",
        "applied",
        "recovery",
        "ce_iterations",
        "converged",
        "observed_controlled",
        "observed_uncontrolled",
        "rollouts",
        "fresh_best",
        "fresh_null",
        "predicted",
        "realised",
        "realised_minus_predicted",
    ]
    .map(String::from)
    .to_vec();
    head.extend((1..=m).map(|i| format!("eta_{i}")));
    csv_row(&mut out, &head);
    for s in &report.sectors {
        let mut row = vec![
            s.orbit.to_string(),
            s.sector.to_string(),
            f(s.null_cost),
            f(s.ce_best),
            s.applied.to_string(),
            s.recovery.to_string(),
            s.ce_iterations.to_string(),
            s.converged.to_string(),
            s.observed_controlled.to_string(),
            s.observed_uncontrolled.to_string(),
            s.rollouts.to_string(),
            f(s.fresh_best),
            f(s.fresh_null),
            f(s.predicted),
            f(s.realised),
            f(s.realised - s.predicted),
        ];
        row.extend(s.profile.iter().map(|&e| f(e)));
        csv_row(&mut out, &row);
    }
    out
}

/// `replans.csv` (`planner.replan = "box"`): one row per plan of a sector.
pub fn replans_csv(report: &MissionReport) -> String {
    let mut out = String::new();
    let head = [
        "sector",
        "replan",
        "boxes",
        "null_cost",
        "ce_best",
        "applied",
        "recovery",
        "ce_iterations",
        "converged",
        "warm",
        "rollouts",
        "eta",
    ]
    .map(String::from);
    csv_row(&mut out, &head);
    for r in &report.replans {
        csv_row(
            &mut out,
            &[
                r.sector.to_string(),
                r.replan.to_string(),
                r.boxes.to_string(),
                f(r.null_cost),
                f(r.ce_best),
                r.applied.to_string(),
                r.recovery.to_string(),
                r.ce_iterations.to_string(),
                r.converged.to_string(),
                r.warm.to_string(),
                r.rollouts.to_string(),
                f(r.eta),
            ],
        );
    }
    out
}

/// Columns of the summary of one CE iteration: `ce_history.csv` (after `sector`) and a sector
/// study's `history.csv` (after `run_id`). `min`, the quantiles and `max` are nearest-rank
/// order statistics of all costs, `inf` included.
pub const CE_SUMMARY_COLUMNS: [&str; 14] = [
    "iteration",
    "candidates",
    "feasible",
    "elites",
    "min",
    "q10",
    "q25",
    "q50",
    "q75",
    "q90",
    "max",
    "elite_threshold",
    "best_cost",
    "null_cost",
];

/// The summary of one CE iteration, in [`CE_SUMMARY_COLUMNS`] order (counts as exact floats).
pub fn ce_summary_row(it: &CeIteration, null_cost: f64) -> [f64; 14] {
    let sorted = &it.sorted_costs;
    let q = QUANTILES.map(|q| quantile(sorted, q));
    [
        f64::from(it.iteration),
        sorted.len() as f64,
        it.feasible as f64,
        it.elites as f64,
        sorted.first().copied().unwrap_or(f64::NAN),
        q[0],
        q[1],
        q[2],
        q[3],
        q[4],
        sorted.last().copied().unwrap_or(f64::NAN),
        it.threshold,
        it.best_cost,
        null_cost,
    ]
}

/// `ce_history.csv`.
pub fn ce_history_csv(report: &MissionReport) -> String {
    let m = report.config.timing.boxes as usize;
    let mut out = String::new();
    let mut head = vec!["sector".to_string()];
    head.extend(CE_SUMMARY_COLUMNS.map(String::from));
    head.extend((1..=m).map(|i| format!("mu_{i}")));
    head.extend((1..=m).map(|i| format!("sigma_{i}")));
    csv_row(&mut out, &head);
    for r in &report.ce {
        let it = &r.iteration;
        let mut row = vec![r.sector.to_string()];
        row.extend(ce_summary_row(it, r.null_cost).map(f));
        row.extend(it.mu.iter().map(|&v| f(v)));
        row.extend(it.sigma.iter().map(|&v| f(v)));
        csv_row(&mut out, &row);
    }
    out
}

const POSE_NAMES: [&str; POSE] = ["x", "y", "z", "phi", "theta"];

/// `ce_costs.csv`: every CE iteration's sorted cost vector (paper Fig. 6), one row per cost.
pub fn ce_costs_csv(report: &MissionReport) -> String {
    let mut out = String::from("sector,iteration,rank,cost\n");
    for r in &report.ce {
        for (rank, &c) in r.iteration.sorted_costs.iter().enumerate() {
            let _ = writeln!(
                out,
                "{},{},{rank},{}",
                r.sector,
                r.iteration.iteration,
                f(c)
            );
        }
    }
    out
}

/// `trajectory.csv`, both twins, from step 0 (the initial state), with the {H}-frame position
/// and the boresight's azimuth.
pub fn trajectory_csv(report: &MissionReport) -> String {
    let mut out = String::new();
    let mut head: Vec<String> = ["run", "step", "t", "phase"].map(String::from).to_vec();
    head.extend(POSE_NAMES.iter().map(|n| format!("true_{n}")));
    head.extend(POSE_NAMES.iter().map(|n| format!("est_{n}")));
    head.extend(POSE_NAMES.iter().map(|n| format!("sigma_{n}")));
    head.extend(["visible", "omega", "eta", "h_x", "h_y", "h_z", "psi"].map(String::from));
    csv_row(&mut out, &head);
    let p = &report.scenario.params;
    // Step 0: the initial state, before the first step (truth and estimate at the initial
    // pose, the initial σ, nothing measured, at rest).
    let pose = crate::model::orbit::initial_pose(p);
    let start = crate::mission::StepRecord {
        step: 0,
        t: 0.0,
        truth: pose,
        estimate: pose,
        sigma: report.config.filter.initial_sigma,
        visible: 0,
        omega: 0.0,
        eta: 0.0,
    };
    for (name, run) in [
        ("controlled", &report.controlled),
        ("uncontrolled", &report.uncontrolled),
    ] {
        for s in std::iter::once(&start).chain(&run.steps) {
            let phase = if s.step < report.first_optimisation_step {
                "recognition"
            } else {
                "optimisation"
            };
            let mut row = vec![
                name.to_string(),
                s.step.to_string(),
                f(s.t),
                phase.to_string(),
            ];
            row.extend(
                s.truth
                    .iter()
                    .chain(&s.estimate)
                    .chain(&s.sigma)
                    .map(|&v| f(v)),
            );
            row.extend([s.visible.to_string(), f(s.omega), f(s.eta)]);
            // The true position in the orbit frame {H} and the boresight's azimuth in {H},
            // ψ = φ + θ + ψ0 (radians, unwrapped like φ): MODEL.md §1 and §4.
            let c = [s.truth[0], s.truth[1], s.truth[2]];
            row.extend([p.i_h, p.j_h, p.k_h].map(|axis| f(crate::model::params::dot(c, axis))));
            row.push(f(s.truth[3] + s.truth[4] + p.psi0));
            csv_row(&mut out, &row);
        }
    }
    out
}

/// `landmarks.csv`, both twins: truth, final estimate and σ (`NaN` while unmapped), the first
/// step seen (`-1`: never seen, so the column stays integer).
pub fn landmarks_csv(report: &MissionReport) -> String {
    let mut out = String::from(
        "run,id,true_x,true_y,true_z,est_x,est_y,est_z,sigma_x,sigma_y,sigma_z,first_seen_step\n",
    );
    for (name, run) in [
        ("controlled", &report.controlled),
        ("uncontrolled", &report.uncontrolled),
    ] {
        for (id, lm) in report.scenario.landmarks.iter().enumerate() {
            let mut row = vec![name.to_string(), id.to_string()];
            row.extend(lm.iter().map(|&v| f(v)));
            match run.ekf.slot_of[id] {
                Some(slot) => {
                    let est = run.ekf.landmark(slot);
                    let base = crate::model::filter::slot_base(slot);
                    row.extend(est.iter().map(|&v| f(v)));
                    row.extend((0..3).map(|k| f(run.ekf.sigma(base + k))));
                }
                None => row.extend(std::iter::repeat_n(f(f64::NAN), 6)),
            }
            // An integer column stays integer: -1 for a landmark never seen.
            row.push(run.first_seen[id].map_or("-1".to_string(), |s| s.to_string()));
            csv_row(&mut out, &row);
        }
    }
    out
}

/// `measurements.csv`, both twins.
pub fn measurements_csv(report: &MissionReport) -> String {
    let mut out = String::from("run,step,landmark,r,a,e\n");
    for (name, run) in [
        ("controlled", &report.controlled),
        ("uncontrolled", &report.uncontrolled),
    ] {
        for m in &run.measurements {
            let _ = writeln!(
                out,
                "{name},{},{},{},{},{}",
                m.step,
                m.landmark,
                f(m.z[0]),
                f(m.z[1]),
                f(m.z[2])
            );
        }
    }
    out
}

/// A run folder claimed before the work: its lock `<dir>.lock` (pid and host) is held and
/// `<dir>.partial` is made, so a target that cannot be written fails before any computing and
/// two runs never write the same folder. Dropped unfinished (a failed run or write), it removes
/// `<dir>.partial` and releases the lock, so the same `--out` works again.
#[derive(Debug)]
pub struct RunFolder {
    dir: PathBuf,
    partial: PathBuf,
    finished: bool,
    _lock: Lock,
}

impl RunFolder {
    /// The folder the run ends in.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl Drop for RunFolder {
    fn drop(&mut self) {
        if !self.finished {
            let _ = std::fs::remove_dir_all(&self.partial);
        }
    }
}

fn bad_out(dir: &Path, allowed: &str) -> Error {
    Error::OutFolder {
        path: dir.to_path_buf(),
        allowed: allowed.to_string(),
    }
}

/// `<parent>/<name><suffix>` (`<name><suffix>` for a bare name, as the user wrote it).
fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let name = dir
        .file_name()
        .expect("checked by the caller")
        .to_string_lossy();
    dir.with_file_name(format!("{name}{suffix}"))
}

/// Whether `dir` is free for a run folder: absent, or (with `empty_ok`) an empty folder (a run
/// folder is renamed into place whole, so it holds no leftovers of its own: [`fsio::vacancy`]'s
/// leftovers count as taken here).
fn free(dir: &Path, empty_ok: bool) -> Result<bool> {
    Ok(match fsio::vacancy(dir)? {
        fsio::Vacancy::Absent => true,
        fsio::Vacancy::Empty => empty_ok,
        fsio::Vacancy::Leftovers | fsio::Vacancy::Taken => false,
    })
}

/// Takes the lock of `dir` and makes `<dir>.partial` (a `.partial` left by a killed run is
/// removed first: its lock was stale). `Ok(None)`: `dir` is taken (locked by a live run, or
/// present and not allowed). A symbolic link at `<dir>.lock` or `<dir>.partial` is refused
/// ([`fsio::symlink_err`]), never followed, removed or skipped.
fn try_claim(dir: &Path, empty_ok: bool) -> Result<Option<RunFolder>> {
    let parent = fsio::parent_of(dir);
    std::fs::create_dir_all(parent).map_err(|e| io_err("create the folder", parent, e))?;
    let lock = match Lock::acquire(
        &sibling(dir, ".lock"),
        &format!("the run folder {}", dir.display()),
    ) {
        Ok(l) => l,
        Err(e @ Error::Locked { .. }) => return if empty_ok { Err(e) } else { Ok(None) },
        Err(e) => return Err(e),
    };
    if !free(dir, empty_ok)? {
        return Ok(None);
    }
    let partial = sibling(dir, ".partial");
    // A symbolic link in its place is refused, not removed or followed: it is not a leftover
    // of this tool.
    fsio::refuse_symlink(&partial)?;
    if std::fs::symlink_metadata(&partial).is_ok() {
        std::fs::remove_dir_all(&partial).map_err(|e| io_err("clear", &partial, e))?;
    }
    std::fs::create_dir(&partial).map_err(|e| io_err("create", &partial, e))?;
    fsio::sync_dir(parent)?;
    Ok(Some(RunFolder {
        dir: dir.to_path_buf(),
        partial,
        finished: false,
        _lock: lock,
    }))
}

/// The default run folder's name (under `runs/`, with `-2`, `-3`, … appended by
/// [`claim_folder`] when taken): `<cost>-seed<seed>`, then the keys away from their defaults
/// other than `seed` and `planner.cost`. At most three of them whose values are plain words or
/// numbers are written out, `-<key>-<value>` each under the key's last name, in key order
/// (`tuo-seed1`, `tcm-seed3-rollout-sampled-samples-8`); any other set of keys is a short hash
/// `-h<8 hex digits>` (the first 32 bits of SHA-256 of their `key = value` lines, in key
/// order). Equal configurations get equal names and configurations that differ in any key get
/// different ones (when both are hashed, up to a 1 in 2³² collision).
pub fn default_run_name(config: &Config) -> String {
    let base = format!("{}-seed{}", config.planner.cost, config.seed);
    let value = config.to_value();
    let defaults = Config::default().to_value();
    let mut keys = leaf_keys(&defaults);
    keys.sort();
    let changed: Vec<(&String, &toml::Value)> = keys
        .iter()
        .filter(|k| *k != "seed" && *k != "planner.cost")
        .filter_map(|k| {
            let v = get_path(&value, k)?;
            (get_path(&defaults, k) != Some(v)).then_some((k, v))
        })
        .collect();
    if changed.is_empty() {
        return base;
    }
    let last = |k: &str| k.rsplit('.').next().unwrap_or(k).to_string();
    let plain = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '.');
    let readable: Option<Vec<String>> = changed
        .iter()
        .map(|(k, v)| {
            let text = match v {
                toml::Value::String(s) => s.clone(),
                toml::Value::Integer(i) => i.to_string(),
                toml::Value::Float(x) => format!("{x}"),
                toml::Value::Boolean(b) => b.to_string(),
                _ => return None,
            };
            let unique = keys.iter().filter(|o| last(o) == last(k)).count() == 1;
            (unique && plain(&text)).then(|| format!("{}-{text}", last(k)))
        })
        .collect();
    match readable {
        Some(parts)
            if parts.len() <= 3 && parts.iter().map(|p| p.len() + 1).sum::<usize>() <= 48 =>
        {
            format!("{base}-{}", parts.join("-"))
        }
        _ => {
            let lines: String = changed
                .iter()
                .map(|(k, v)| format!("{k} = {v}\n"))
                .collect();
            let digest = Sha256::digest(lines.as_bytes());
            format!(
                "{base}-h{}",
                digest[..4]
                    .iter()
                    .map(|b| format!("{b:02x}"))
                    .collect::<String>()
            )
        }
    }
}

/// Claims a fresh run folder before the work: `out` itself if given (it must not exist or be
/// an empty folder; not a symbolic link; a trailing `/` is ignored), else
/// `runs/<report_name>` ([`default_run_name`]) with `-2`, `-3`, … appended until one is free. A
/// folder another live run is writing is never shared: `out` is refused naming its holder, a
/// default name is skipped.
pub fn claim_folder(out: Option<&Path>, report_name: &str) -> Result<RunFolder> {
    if let Some(given) = out {
        let Some(name) = given.file_name() else {
            return Err(bad_out(
                given,
                "a folder path ending in a name (not `.`, `..` or `/`)",
            ));
        };
        let dir = given.parent().map_or(PathBuf::from(name), |p| p.join(name));
        if std::fs::symlink_metadata(&dir).is_ok_and(|m| m.file_type().is_symlink()) {
            let state = if dir.exists() { "" } else { "dangling " };
            return Err(bad_out(
                &dir,
                &format!(
                    "a new folder, not a symbolic link (this is a {state}link to {})",
                    std::fs::read_link(&dir).map_or("?".into(), |t| t.display().to_string())
                ),
            ));
        }
        let busy = || {
            bad_out(
                &dir,
                "a folder that does not exist yet or is empty (nothing is overwritten)",
            )
        };
        if !free(&dir, true)? {
            return Err(busy());
        }
        return try_claim(&dir, true)?.ok_or_else(busy);
    }
    let base = PathBuf::from("runs").join(report_name);
    for k in 1..=100_000u32 {
        let candidate = if k == 1 {
            base.clone()
        } else {
            PathBuf::from(format!("{}-{k}", base.display()))
        };
        if !free(&candidate, false)? {
            continue;
        }
        if let Some(folder) = try_claim(&candidate, false)? {
            return Ok(folder);
        }
    }
    Err(bad_out(
        &base,
        "a free default name (100000 are taken; give --out)",
    ))
}

/// Writes every file of the run folder (see the module docs) into `<dir>.partial`, `fsync`s
/// each file and the folder, then renames it to `<dir>` and `fsync`s the parent. On failure
/// `<dir>.partial` is removed. Returns the folder.
pub fn write_run(
    mut folder: RunFolder,
    report: &MissionReport,
    timing: &Timing,
) -> Result<PathBuf> {
    let files = run_files(report, timing);
    let (dir, partial) = (folder.dir.clone(), folder.partial.clone());
    for (name, text) in files {
        fsio::write_synced(&partial.join(name), text.as_bytes())?;
    }
    fsio::sync_dir(&partial)?;
    fsio::refuse_symlink(&dir)?;
    if dir.is_dir() {
        // An empty folder given with --out.
        std::fs::remove_dir(&dir).map_err(|e| io_err("replace", &dir, e))?;
    }
    std::fs::rename(&partial, &dir).map_err(|e| io_err("finish", &dir, e))?;
    folder.finished = true;
    fsio::sync_dir(fsio::parent_of(&dir))?;
    Ok(dir)
}

/// Every file of a run folder as `(name, text)`, in the order [`write_run`] writes them: what
/// the folder holds, for a program that wants the tables without writing them (the Python
/// binding).
pub fn run_files(report: &MissionReport, timing: &Timing) -> Vec<(&'static str, String)> {
    let summary = built_json(&Summary::of(report));
    let timing = built_json(timing);
    let mut files = vec![
        ("summary.json", summary),
        ("sectors.csv", sectors_csv(report)),
        ("ce_history.csv", ce_history_csv(report)),
        ("ce_costs.csv", ce_costs_csv(report)),
        ("trajectory.csv", trajectory_csv(report)),
        ("landmarks.csv", landmarks_csv(report)),
        ("measurements.csv", measurements_csv(report)),
        ("config.toml", report.config.to_toml()),
        ("timing.json", timing),
    ];
    if report.config.planner.replan == crate::config::ReplanMode::Box {
        files.push(("replans.csv", replans_csv(report)));
    }
    files
}

/// The summary table printed after a run.
pub fn summary_table(report: &MissionReport, timing: &Timing) -> String {
    let s = Summary::of(report);
    let mut t = String::new();
    let _ = writeln!(
        t,
        "ceslam run: seed {}, cost {}, rollout {}, evaluator {}",
        s.seed, s.cost, s.rollout, report.evaluator
    );
    let _ = writeln!(t);
    let _ = writeln!(
        t,
        "{:>6} {:>12} {:>12} {:>8} {:>6} {:>9} {:>9}",
        "sector", "null cost", "CE best", "applied", "iters", "TUO ctrl", "TUO unc"
    );
    for r in &report.sectors {
        let _ = writeln!(
            t,
            "{:>6} {:>12.4} {:>12.4} {:>8} {:>6} {:>9} {:>9}",
            r.sector,
            r.null_cost,
            r.ce_best,
            match (r.applied, r.recovery) {
                (true, _) => "yes",
                (false, true) => "recover",
                (false, false) => "no",
            },
            r.ce_iterations,
            r.observed_controlled,
            r.observed_uncontrolled
        );
    }
    let _ = writeln!(
        t,
        "{:>6} {:>12} {:>12} {:>8} {:>6} {:>9} {:>9}",
        "total",
        "",
        "",
        format!("{}/{}", s.sectors_applied, s.sectors_planned),
        report.sectors.iter().map(|r| r.ce_iterations).sum::<u32>(),
        s.controlled.observed,
        s.uncontrolled.observed
    );
    if s.sectors_recovery > 0 {
        let _ = writeln!(
            t,
            "recovery: {} of {} sectors had no feasible profile (null and every CE candidate leave ±θ_max or end unable to stop inside it); the recovery profile steered θ back",
            s.sectors_recovery, s.sectors_planned
        );
    }
    let _ = writeln!(
        t,
        "planned against realised ({} cost, summed over the sectors): predicted {:.4}, realised {:.4}, realised − predicted {:.4}",
        s.cost, s.predicted_cost, s.realised_cost, s.realised_minus_predicted
    );
    let _ = writeln!(t);
    let _ = writeln!(t, "time under observation (optimisation orbits, landmark-steps): controlled {} / uncontrolled {} = {:.3}", s.controlled.observed, s.uncontrolled.observed, s.observation_ratio);
    let _ = writeln!(
        t,
        "{:<14} {:>8} {:>14} {:>14} {:>10} {:>14}",
        "", "mapped", "landmark trace", "landmark RMSE", "pose NEES", "landmark NEES"
    );
    for (name, tw) in [
        ("controlled", &s.controlled),
        ("uncontrolled", &s.uncontrolled),
    ] {
        let _ = writeln!(
            t,
            "{:<14} {:>8} {:>14.6} {:>14.6} {:>10.3} {:>14.3}",
            name,
            tw.landmarks_mapped,
            tw.landmark_trace,
            tw.landmark_rmse,
            tw.pose_nees,
            tw.landmark_nees
        );
    }
    let _ = writeln!(t);
    let _ = writeln!(
        t,
        "wall time {:.2} s, {} rollouts, {:.0} rollouts/s",
        timing.wall_s, timing.rollouts, timing.rollouts_per_s
    );
    t
}

#[cfg(test)]
mod tests {
    use super::*;

    fn named(sets: &[&str]) -> String {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        default_run_name(&Config::default().with_sets(&sets).unwrap())
    }

    /// The defaults give `<cost>-seed<seed>`; a few plain keys are written out under their
    /// last names, in key order; anything else is a hash.
    #[test]
    fn default_run_names_name_every_key_away_from_its_default() {
        assert_eq!(named(&[]), "tuo-seed1");
        assert_eq!(named(&["seed=42", "planner.cost=tcm"]), "tcm-seed42");
        assert_eq!(
            named(&["planner.rollout=sampled", "planner.candidates=200"]),
            "tuo-seed1-candidates-200-rollout-sampled"
        );
        assert_eq!(
            named(&["planner.warm_start=true"]),
            "tuo-seed1-warm_start-true"
        );
        assert_eq!(
            named(&["planner.elite_fraction=0.2"]),
            "tuo-seed1-elite_fraction-0.2"
        );
        // A key set to its default is not named.
        assert_eq!(named(&["planner.candidates=1000"]), "tuo-seed1");
        // Arrays, keys whose last name two sections share, more than three keys, and values
        // that are not plain words or numbers are hashed: `-h` and 8 hex digits.
        for sets in [
            &["truth.process_sigma=[0,0,0,0,0]"][..],
            &[
                "filter.gate_probability=0.99",
                "truth.measurement_sigma[0]=0.01",
            ],
            &[
                "planner.candidates=200",
                "planner.iterations=3",
                "planner.samples=8",
                "landmarks.count=10",
            ],
        ] {
            let name = named(sets);
            let hash = name
                .strip_prefix("tuo-seed1-h")
                .unwrap_or_else(|| panic!("{name}"));
            assert!(
                hash.len() == 8 && hash.chars().all(|c| c.is_ascii_hexdigit()),
                "{name}"
            );
        }
    }

    /// Equal configurations get equal names whatever the order their keys were set in;
    /// configurations differing in one key get different names, readable or hashed.
    #[test]
    fn default_run_names_are_deterministic_and_tell_configurations_apart() {
        assert_eq!(
            named(&["planner.candidates=200", "planner.iterations=3"]),
            named(&["planner.iterations=3", "planner.candidates=200"])
        );
        let many = [
            "planner.iterations=3",
            "planner.samples=8",
            "landmarks.count=10",
        ];
        let mut seen = std::collections::BTreeSet::new();
        for one in [
            "planner.candidates=200",
            "planner.candidates=201",
            "planner.tolerance=0.01",
            "truth.process_sigma[1]=0.001",
            "filter.process_sigma[1]=0.001",
            "orbit.d_min=16",
        ] {
            for base in [&[][..], &many[..]] {
                let mut sets = base.to_vec();
                sets.push(one);
                assert!(seen.insert(named(&sets)), "{sets:?} named like another");
            }
        }
        assert_eq!(seen.len(), 12);
    }
}
