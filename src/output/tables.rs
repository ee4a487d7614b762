//! The run folder's CSV tables, one function per file (columns in `README.md`).

use std::fmt::Write as _;

use crate::mission::MissionReport;
use crate::model::orbit::POSE;
use crate::planning::ce::CeIteration;

use super::{quantile, QUANTILES};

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
