//! The figure data of a run folder, read from its CSV files (and nothing else), so that what a
//! figure shows is what the files say.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::check;
use crate::config::Config;
use crate::error::{Error, Result};
use crate::model::ekf::Ekf;
use crate::model::orbit::initial_pose;
use crate::model::params::Params;

/// A CSV file with a header, fields as text.
#[derive(Clone, Debug)]
pub struct Table {
    /// The file (names it in errors).
    pub path: PathBuf,
    /// Column names.
    pub header: Vec<String>,
    /// Rows.
    pub rows: Vec<Vec<String>>,
}

impl Table {
    /// Reads a CSV file.
    pub fn read(path: &Path) -> Result<Table> {
        super::check::complete_lines(path)?;
        let mut r = csv::Reader::from_path(path).map_err(|e| Error::PlotCsv {
            context: format!("cannot read {}", path.display()),
            source: e,
        })?;
        let bad = |e: csv::Error| Error::PlotCsv {
            context: path.display().to_string(),
            source: e,
        };
        let header = r.headers().map_err(bad)?.iter().map(String::from).collect();
        let rows = r
            .records()
            .map(|rec| rec.map(|rec| rec.iter().map(String::from).collect()))
            .collect::<std::result::Result<_, _>>()
            .map_err(bad)?;
        Ok(Table {
            path: path.to_path_buf(),
            header,
            rows,
        })
    }

    /// Index of column `name`.
    pub fn col(&self, name: &str) -> Result<usize> {
        self.header
            .iter()
            .position(|h| h == name)
            .ok_or_else(|| Error::Plot(format!("{} has no column `{name}`", self.path.display())))
    }

    /// Column `name` of every row as numbers (`inf`, `NaN` as written; empty as `NaN`).
    pub fn numbers(&self, name: &str) -> Result<Vec<f64>> {
        let c = self.col(name)?;
        self.rows
            .iter()
            .map(|r| number(&r[c], &self.path, name))
            .collect()
    }

    /// Column `name` of every row as text.
    pub fn texts(&self, name: &str) -> Result<Vec<String>> {
        let c = self.col(name)?;
        Ok(self.rows.iter().map(|r| r[c].clone()).collect())
    }
}

/// Parses a CSV number: Rust's float syntax, `inf`, `NaN`; an empty field is `NaN`.
pub fn number(s: &str, path: &Path, column: &str) -> Result<f64> {
    if s.is_empty() {
        return Ok(f64::NAN);
    }
    s.parse().map_err(|_| {
        Error::Plot(format!(
            "{}: `{s}` in column `{column}` is not a number",
            path.display()
        ))
    })
}

/// One CE iteration of one sector, from `ce_history.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct CeRow {
    /// Global sector index.
    pub sector: u32,
    /// Iteration.
    pub iteration: u32,
    /// The sorted cost vector's order statistics at ranks 0, 10, 25, 50, 75, 90, 100 %
    /// (`min`, `q10` … `q90`, `max`).
    pub ranks: [f64; 7],
    /// The whole sorted cost vector, from `ce_costs.csv` (`+∞` for infeasible candidates).
    pub sorted: Vec<f64>,
    /// The sector's null cost.
    pub null_cost: f64,
}

/// Ranks (percent of the sorted cost vector) of [`CeRow::ranks`].
pub const RANKS: [f64; 7] = [0.0, 10.0, 25.0, 50.0, 75.0, 90.0, 100.0];

/// One step of one twin, from `trajectory.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct StepRow {
    /// Global step.
    pub step: u32,
    /// Time.
    pub t: f64,
    /// True pose `[x, y, z, φ, θ]`.
    pub truth: [f64; 5],
    /// Landmarks measured.
    pub visible: u32,
    /// `ω_θ` after the step.
    pub omega: f64,
}

/// One twin of a run.
#[derive(Clone, Debug, PartialEq)]
pub struct TwinData {
    /// Steps in order.
    pub steps: Vec<StepRow>,
    /// Per step (same order): the landmarks measured, `(id, [r, a, e])`, in id order.
    pub measurements: Vec<Vec<(usize, [f64; 3])>>,
}

/// Everything the run figures draw.
#[derive(Clone, Debug)]
pub struct RunData {
    /// The run folder.
    pub dir: PathBuf,
    /// Its configuration.
    pub config: Config,
    /// Model constants.
    pub params: Params<f64>,
    /// True landmark positions by id.
    pub landmarks: Vec<[f64; 3]>,
    /// Controlled twin.
    pub controlled: TwinData,
    /// Uncontrolled twin.
    pub uncontrolled: TwinData,
    /// First step of the optimisation orbits.
    pub first_optimisation_step: u32,
    /// `ce_history.csv`.
    pub ce: Vec<CeRow>,
}

impl RunData {
    /// Reads a run folder, refusing one whose files are truncated or disagree (see
    /// [`check`]).
    pub fn read(dir: &Path) -> Result<RunData> {
        let summary = check::RunSummary::read(dir)?;
        let config = check::run_config(dir, &summary)?;
        let params = Params::from_config(&config)?;
        let lm = Table::read(&dir.join("landmarks.csv"))?;
        let (runs, ids) = (lm.texts("run")?, lm.numbers("id")?);
        let xyz = [
            lm.numbers("true_x")?,
            lm.numbers("true_y")?,
            lm.numbers("true_z")?,
        ];
        let mut landmarks = Vec::new();
        for (i, run) in runs.iter().enumerate() {
            if run == "controlled" {
                if ids[i] as usize != landmarks.len() {
                    return Err(Error::Plot("landmarks.csv: ids out of order".into()));
                }
                landmarks.push([xyz[0][i], xyz[1][i], xyz[2][i]]);
            }
        }
        let traj = Table::read(&dir.join("trajectory.csv"))?;
        let meas = Table::read(&dir.join("measurements.csv"))?;
        let controlled = twin(&traj, &meas, "controlled")?;
        let uncontrolled = twin(&traj, &meas, "uncontrolled")?;
        let phases = traj.texts("phase")?;
        let steps = traj.numbers("step")?;
        let first_optimisation_step = phases
            .iter()
            .zip(&steps)
            .find(|(p, _)| *p == "optimisation")
            .map_or(u32::MAX, |(_, &s)| s as u32);
        let h = Table::read(&dir.join("ce_history.csv"))?;
        let cols = ["min", "q10", "q25", "q50", "q75", "q90", "max"]
            .iter()
            .map(|c| h.numbers(c))
            .collect::<Result<Vec<_>>>()?;
        let (sector, iteration, null) = (
            h.numbers("sector")?,
            h.numbers("iteration")?,
            h.numbers("null_cost")?,
        );
        let costs = Table::read(&dir.join("ce_costs.csv"))?;
        let sectors = Table::read(&dir.join("sectors.csv"))?;
        let replans_path = dir.join("replans.csv");
        let replans = if replans_path.exists() {
            Some(Table::read(&replans_path)?)
        } else {
            None
        };
        check::run_tables(
            &summary,
            &config,
            &check::RunTables {
                sectors: &sectors,
                replans: replans.as_ref(),
                history: &h,
                costs: &costs,
                trajectory: &traj,
                measurements: &meas,
                landmarks: &lm,
            },
        )?;
        let mut sorted: std::collections::BTreeMap<(u32, u32), Vec<f64>> = Default::default();
        for ((s, it), c) in costs
            .numbers("sector")?
            .into_iter()
            .zip(costs.numbers("iteration")?)
            .zip(costs.numbers("cost")?)
        {
            sorted.entry((s as u32, it as u32)).or_default().push(c);
        }
        let ce = (0..h.rows.len())
            .map(|i| {
                let key = (sector[i] as u32, iteration[i] as u32);
                CeRow {
                    sector: key.0,
                    iteration: key.1,
                    ranks: std::array::from_fn(|k| cols[k][i]),
                    sorted: sorted.remove(&key).unwrap_or_default(),
                    null_cost: null[i],
                }
            })
            .collect();
        Ok(RunData {
            dir: dir.to_path_buf(),
            config,
            params,
            landmarks,
            controlled,
            uncontrolled,
            first_optimisation_step,
            ce,
        })
    }

    /// The CE history grouped by sector, in sector order.
    pub fn sectors(&self) -> BTreeMap<u32, Vec<&CeRow>> {
        let mut m: BTreeMap<u32, Vec<&CeRow>> = BTreeMap::new();
        for r in &self.ce {
            m.entry(r.sector).or_default().push(r);
        }
        m
    }

    /// Landmarks a twin measured at steps `>= from`.
    pub fn seen(twin: &TwinData, from: u32) -> Vec<bool> {
        let n = twin
            .measurements
            .iter()
            .flatten()
            .map(|m| m.0 + 1)
            .max()
            .unwrap_or(0);
        let mut seen = vec![false; n];
        for (s, ms) in twin.steps.iter().zip(&twin.measurements) {
            if s.step >= from {
                for m in ms {
                    seen[m.0] = true;
                }
            }
        }
        seen
    }

    /// The trace of the landmark covariance after every step, by replaying the filter on the
    /// run's measurements and rates exactly as the mission ran it (`src/mission/twin.rs`,
    /// `Run::advance`): predict with the step's `ω_θ`, update with the measured mapped
    /// landmarks in slot order (the run's `filter.variant`, behind its gate), then map the new
    /// ones in id order.
    pub fn landmark_trace(&self, twin: &TwinData) -> Vec<f64> {
        let p = &self.params;
        let mut ekf = Ekf::new(
            initial_pose(p),
            self.config.filter.initial_sigma,
            self.landmarks.len(),
        )
        .with_variant(self.config.filter.variant);
        let gate = self.config.filter.gate_threshold();
        let mut out = Vec::with_capacity(twin.steps.len());
        for (s, ms) in twin.steps.iter().zip(&twin.measurements) {
            ekf.predict(p, s.omega);
            let mut by_slot: Vec<(usize, [f64; 3])> = ms
                .iter()
                .filter_map(|&(id, z)| ekf.slot_of[id].map(|slot| (slot, z)))
                .collect();
            by_slot.sort_by_key(|&(slot, _)| slot);
            ekf.update_step(p, &by_slot, gate);
            for &(id, z) in ms {
                if ekf.slot_of[id].is_none() {
                    ekf.augment(p, id, z);
                }
            }
            out.push(ekf.landmark_trace());
        }
        out
    }
}

fn twin(traj: &Table, meas: &Table, name: &str) -> Result<TwinData> {
    let run = traj.texts("run")?;
    let cols: Vec<Vec<f64>> = [
        "step",
        "t",
        "true_x",
        "true_y",
        "true_z",
        "true_phi",
        "true_theta",
        "visible",
        "omega",
    ]
    .iter()
    .map(|c| traj.numbers(c))
    .collect::<Result<_>>()?;
    let mut steps = Vec::new();
    let mut index = BTreeMap::new();
    // Step 0 is the initial state (written since the row was added): the figures and the
    // filter replay start from the first step, as the mission does.
    for i in (0..run.len()).filter(|&i| run[i] == name && cols[0][i] != 0.0) {
        index.insert(cols[0][i] as u32, steps.len());
        steps.push(StepRow {
            step: cols[0][i] as u32,
            t: cols[1][i],
            truth: std::array::from_fn(|k| cols[2 + k][i]),
            visible: cols[7][i] as u32,
            omega: cols[8][i],
        });
    }
    let mut measurements = vec![Vec::new(); steps.len()];
    let mrun = meas.texts("run")?;
    let mcols: Vec<Vec<f64>> = ["step", "landmark", "r", "a", "e"]
        .iter()
        .map(|c| meas.numbers(c))
        .collect::<Result<_>>()?;
    for i in (0..mrun.len()).filter(|&i| mrun[i] == name) {
        let step = mcols[0][i] as u32;
        let Some(&k) = index.get(&step) else {
            return Err(Error::Plot(format!(
                "measurements.csv: step {step} of {name} is not in trajectory.csv"
            )));
        };
        measurements[k].push((
            mcols[1][i] as usize,
            [mcols[2][i], mcols[3][i], mcols[4][i]],
        ));
    }
    Ok(TwinData {
        steps,
        measurements,
    })
}
