//! One run of a study and its metrics: a whole mission, or one sector's CE plan.

use std::time::Instant;

use crate::config::Config;
use crate::error::Result;
use crate::eval::Evaluator;
use crate::mission::{run_mission, SectorStart};
use crate::output::{ce_summary_row, Summary, CE_SUMMARY_COLUMNS};
use crate::planning::sector::plan_sector;

use super::spec::StudyKind;

/// Metric columns of a mission study, in `runs.csv` order.
pub const MISSION_METRICS: [&str; 22] = [
    "tuo_controlled",
    "tuo_uncontrolled",
    "observation_ratio",
    "observed_controlled",
    "observed_uncontrolled",
    "trace_controlled",
    "trace_uncontrolled",
    "rmse_controlled",
    "rmse_uncontrolled",
    "pose_nees_controlled",
    "pose_nees_uncontrolled",
    "landmark_nees_controlled",
    "landmark_nees_uncontrolled",
    "mapped_controlled",
    "mapped_uncontrolled",
    "sectors_applied",
    "sectors_planned",
    "ce_iterations",
    "rollouts",
    "predicted_cost",
    "realised_cost",
    "realised_minus_predicted",
];

/// Metric columns of a sector study, in `runs.csv` order.
pub const SECTOR_METRICS: [&str; 9] = [
    "null_cost",
    "ce_best",
    "improvement",
    "applied",
    "ce_iterations",
    "converged",
    "mapped",
    "trace_start",
    "rollouts",
];

/// Metric columns that are yes-or-no: written `true`/`false` in `runs.csv` (as in
/// `sectors.csv`), read as 1/0 (their mean in `aggregate.csv` is the fraction of runs).
pub const BOOLEAN_METRICS: [&str; 2] = ["applied", "converged"];

/// A metric as written in `runs.csv`: `true`/`false` for [`BOOLEAN_METRICS`], else the
/// number in Rust's shortest round-trip form (`NaN` undefined, `inf` infeasible).
pub fn format_metric(name: &str, v: f64) -> String {
    if BOOLEAN_METRICS.contains(&name) && (v == 0.0 || v == 1.0) {
        (v == 1.0).to_string()
    } else {
        format!("{v}")
    }
}

/// A metric of `runs.csv` as a number: `true` 1, `false` 0 (and the `1`/`0` of stores written
/// before booleans were spelled out), anything unreadable `NaN`.
pub fn parse_metric(s: &str) -> f64 {
    match s {
        "true" => 1.0,
        "false" => 0.0,
        other => other.parse().unwrap_or(f64::NAN),
    }
}

/// Columns of `history.csv` after `run_id` (one row per CE iteration of a sector run): the
/// run folder's CE summary ([`crate::output::CE_SUMMARY_COLUMNS`]).
pub const HISTORY_COLUMNS: [&str; 14] = CE_SUMMARY_COLUMNS;

/// Columns of `costs.csv` after `run_id`: every CE iteration's sorted costs, one row per cost
/// (`rank` 0 the lowest), as in a run folder's `ce_costs.csv` (paper Fig. 6).
pub const COSTS_COLUMNS: [&str; 3] = ["iteration", "rank", "cost"];

/// Columns of `distribution.csv` after `run_id`: the sampling distribution CE fitted at each
/// iteration, one row per box (`box` 1 to `timing.boxes`, as the run folder's `mu_1` ...).
pub const DISTRIBUTION_COLUMNS: [&str; 4] = ["iteration", "box", "mu", "sigma"];

/// The metric columns of a kind of study.
pub fn metric_names(kind: StudyKind) -> &'static [&'static str] {
    match kind {
        StudyKind::Mission => &MISSION_METRICS,
        StudyKind::Sector => &SECTOR_METRICS,
    }
}

/// What one run produced.
#[derive(Clone, Debug, PartialEq)]
pub struct RunResult {
    /// The run id.
    pub id: u64,
    /// Metric values, in the order of [`metric_names`].
    pub metrics: Vec<f64>,
    /// Sector kind: one row per CE iteration, in the order of [`HISTORY_COLUMNS`].
    pub history: Vec<Vec<f64>>,
    /// Sector kind: one row per cost of each CE iteration, in the order of [`COSTS_COLUMNS`].
    pub costs: Vec<Vec<f64>>,
    /// Sector kind: one row per box of each CE iteration, in the order of
    /// [`DISTRIBUTION_COLUMNS`].
    pub distribution: Vec<Vec<f64>>,
    /// Wall time of the run, seconds (the one value that differs between repeats).
    pub wall_s: f64,
}

/// Runs `config` as a run of `kind` (`sector`: the sector planned, numbered from the mission's
/// start; the sectors before it run uncontrolled).
pub fn execute(
    kind: StudyKind,
    sector: u32,
    id: u64,
    config: &Config,
    evaluator: &mut dyn Evaluator,
) -> Result<RunResult> {
    let start = Instant::now();
    let (metrics, ce) = match kind {
        StudyKind::Mission => (mission_metrics(config, evaluator)?, CeTables::default()),
        StudyKind::Sector => sector_metrics(config, sector, evaluator)?,
    };
    Ok(RunResult {
        id,
        metrics,
        history: ce.history,
        costs: ce.costs,
        distribution: ce.distribution,
        wall_s: start.elapsed().as_secs_f64(),
    })
}

fn mission_metrics(config: &Config, evaluator: &mut dyn Evaluator) -> Result<Vec<f64>> {
    let report = run_mission(config, evaluator, &mut ())?;
    let s = Summary::of(&report);
    let (c, u) = (&s.controlled, &s.uncontrolled);
    let iterations: u32 = report.sectors.iter().map(|r| r.ce_iterations).sum();
    Ok(vec![
        c.time_under_observation,
        u.time_under_observation,
        s.observation_ratio,
        c.observed as f64,
        u.observed as f64,
        c.landmark_trace,
        u.landmark_trace,
        c.landmark_rmse,
        u.landmark_rmse,
        c.pose_nees,
        u.pose_nees,
        c.landmark_nees,
        u.landmark_nees,
        c.landmarks_mapped as f64,
        u.landmarks_mapped as f64,
        s.sectors_applied as f64,
        s.sectors_planned as f64,
        f64::from(iterations),
        s.rollouts as f64,
        s.predicted_cost,
        s.realised_cost,
        s.realised_minus_predicted,
    ])
}

/// The CE tables of a sector run (rows of `history.csv`, `costs.csv`, `distribution.csv`).
#[derive(Default)]
struct CeTables {
    history: Vec<Vec<f64>>,
    costs: Vec<Vec<f64>>,
    distribution: Vec<Vec<f64>>,
}

fn sector_metrics(
    config: &Config,
    sector: u32,
    evaluator: &mut dyn Evaluator,
) -> Result<(Vec<f64>, CeTables)> {
    let start = SectorStart::new(config, sector)?;
    let problem = start.problem(config)?;
    let run = &start.run;
    let plan = plan_sector(config, &problem, evaluator, &mut ())?;
    let mut ce = CeTables::default();
    for it in &plan.ce.history {
        let i = f64::from(it.iteration);
        ce.history.push(ce_summary_row(it, plan.null_cost).to_vec());
        ce.costs.extend(
            it.sorted_costs
                .iter()
                .enumerate()
                .map(|(rank, &c)| vec![i, rank as f64, c]),
        );
        ce.distribution.extend(
            it.mu
                .iter()
                .zip(&it.sigma)
                .enumerate()
                .map(|(k, (&mu, &sigma))| vec![i, (k + 1) as f64, mu, sigma]),
        );
    }
    let metrics = vec![
        plan.null_cost,
        plan.ce.best_cost,
        plan.null_cost - plan.ce.best_cost,
        f64::from(u8::from(plan.used_ce)),
        plan.ce.history.len() as f64,
        f64::from(u8::from(plan.ce.converged)),
        run.ekf.ids.len() as f64,
        run.ekf.landmark_trace(),
        plan.rollouts as f64,
    ];
    Ok((metrics, ce))
}
