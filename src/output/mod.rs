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
//!
//! The JSON summaries and the warnings are here, the CSV tables in `output/tables.rs`, the
//! folder's claiming and writing in `output/folder.rs`.

mod folder;
mod tables;

pub use folder::{claim_folder, default_run_name, write_run, RunFolder};
pub use tables::{
    ce_costs_csv, ce_history_csv, ce_summary_row, landmarks_csv, measurements_csv, replans_csv,
    sectors_csv, trajectory_csv, CE_SUMMARY_COLUMNS,
};

use std::fmt::Write as _;

use serde::Serialize;

use crate::mission::{MissionReport, Run, RunSummary};
use crate::model::ekf::Variant;
use crate::model::orbit::POSE;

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
    /// Steps whose pose prior the filter widened because its gate rejected half their
    /// measurements or more (`filter.variant = "iekf-schmidt"`; 0 otherwise), whole run.
    pub relocalisations: u64,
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
    let stacked = matches!(
        report.config.filter.variant,
        Variant::IekfStacked | Variant::IekfNonlinear | Variant::IekfSchmidt
    );
    if any_over && !stacked {
        out.push(
            "for long sectors, filter.variant = \"iekf-schmidt\" keeps maps consistent far more \
             often than the paper's \"ekf\": 93 of 120 twins inside both NEES intervals, 0.004% of \
             measurements gated (\"iekf-nonlinear\" 75, \"ekf\" 26) at timing.steps_per_box = \
             100, seeds 1 to 60 (docs/MODEL-DECISIONS.md, \"Filter variants\")"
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
                relocalisations: run.ekf.relocalisations,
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
