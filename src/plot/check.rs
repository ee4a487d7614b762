//! Checks that a run folder's or a study store's files are whole and agree with each other
//! before anything is drawn from them, so that a truncated file is refused with a message
//! naming it instead of drawing half a figure.
//!
//! A run folder: every file ends with a complete line; `summary.json` and `config.toml` hold
//! every field the tool writes and agree on the seed, the cost and the rollout mode; the row
//! counts of the CSV files are the ones `summary.json` and `config.toml` imply (sectors,
//! steps, landmarks, measurements per step, CE iterations per sector, candidates per
//! iteration). A study store: `runs.csv` and `compare.csv` end with a complete line,
//! `runs.csv` holds every run of its grid (or shard) and `compare.csv` every row of
//! `compare.json`.

use std::collections::BTreeMap;
use std::path::Path;

use super::data::Table;
use crate::config::keys::leaf_keys;
use crate::config::Config;
use crate::error::{Error, Result};
use crate::study::StoreData;

/// What follows every refusal: the folder is not drawn from.
const NOT_DRAWN: &str = "the file is truncated or does not belong to this folder; nothing was drawn (rerun the mission or restore the file)";

fn refuse(path: &Path, what: String) -> Error {
    Error::Plot(format!("{}: {what}; {NOT_DRAWN}", path.display()))
}

/// Refuses a file whose last line has no line end (the tool ends every file with one, so a
/// file cut short almost always ends mid-line). A missing file is left to its reader.
pub fn complete_lines(path: &Path) -> Result<()> {
    let bytes = match std::fs::read(path) {
        Ok(b) => b,
        Err(_) => return Ok(()),
    };
    match bytes.last() {
        None => Err(refuse(path, "the file is empty".into())),
        Some(b'\n') => Ok(()),
        Some(_) => {
            let tail = bytes.len() - bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
            Err(refuse(
                path,
                format!("the file ends mid-line (its last {tail} bytes have no line end)"),
            ))
        }
    }
}

/// The fields of `summary.json` the checks compare against.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// `seed`.
    pub seed: u64,
    /// `cost`.
    pub cost: String,
    /// `rollout`.
    pub rollout: String,
    /// `sectors_planned`.
    pub sectors_planned: u64,
    /// `sectors_applied`.
    pub sectors_applied: u64,
    /// `sectors_recovery`.
    pub sectors_recovery: u64,
    /// `observed_recognition`.
    pub observed_recognition: u64,
    /// `controlled.observed` and `uncontrolled.observed`.
    pub observed: [u64; 2],
}

impl RunSummary {
    /// Reads `<dir>/summary.json`; a file that is not whole JSON or lacks a field is refused.
    pub fn read(dir: &Path) -> Result<RunSummary> {
        let path = dir.join("summary.json");
        complete_lines(&path)?;
        let text = std::fs::read_to_string(&path)
            .map_err(|e| Error::io(format!("cannot read {}", path.display()), e))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| refuse(&path, format!("not a whole JSON object ({e})")))?;
        let field = |key: &str| -> Result<&serde_json::Value> {
            key.split('.')
                .try_fold(&v, |v, k| v.get(k))
                .ok_or_else(|| refuse(&path, format!("no field `{key}`")))
        };
        let int = |key: &str| -> Result<u64> {
            field(key)?
                .as_u64()
                .ok_or_else(|| refuse(&path, format!("`{key}` is not a whole number")))
        };
        let text = |key: &str| -> Result<String> {
            field(key)?
                .as_str()
                .map(String::from)
                .ok_or_else(|| refuse(&path, format!("`{key}` is not a string")))
        };
        Ok(RunSummary {
            seed: int("seed")?,
            cost: text("cost")?,
            rollout: text("rollout")?,
            sectors_planned: int("sectors_planned")?,
            sectors_applied: int("sectors_applied")?,
            sectors_recovery: int("sectors_recovery")?,
            observed_recognition: int("observed_recognition")?,
            observed: [int("controlled.observed")?, int("uncontrolled.observed")?],
        })
    }
}

/// Reads `<dir>/config.toml` and checks it against the summary: whole lines, every key the
/// tool writes for this configuration (a file cut at a line end parses, with the keys it lost
/// at their defaults), and the summary's seed, cost and rollout mode.
pub fn run_config(dir: &Path, summary: &RunSummary) -> Result<Config> {
    let path = dir.join("config.toml");
    complete_lines(&path)?;
    let config = Config::from_file(&path)?;
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::io(format!("cannot read {}", path.display()), e))?;
    let written: toml::Value = toml::from_str(&text)
        .map_err(|e| refuse(&path, format!("not whole TOML ({})", e.message())))?;
    let have = leaf_keys(&written);
    // The keys the tool writes for this configuration (`Config::to_toml` leaves some
    // defaults out, so the parsed configuration written again is the measure).
    let again: toml::Value = toml::from_str(&config.to_toml()).map_err(|e| {
        refuse(
            &path,
            format!("its configuration does not write back ({e})"),
        )
    })?;
    let missing: Vec<String> = leaf_keys(&again)
        .into_iter()
        .filter(|k| !have.contains(k))
        .collect();
    if !missing.is_empty() {
        return Err(refuse(
            &path,
            format!(
                "it lacks {} of the keys a run folder's config.toml holds ({})",
                missing.len(),
                missing.join(", ")
            ),
        ));
    }
    let pairs = [
        ("seed", config.seed.to_string(), summary.seed.to_string()),
        (
            "planner.cost",
            config.planner.cost.to_string(),
            summary.cost.clone(),
        ),
        (
            "planner.rollout",
            config.planner.rollout.to_string(),
            summary.rollout.clone(),
        ),
    ];
    for (key, have, want) in pairs {
        if have != want {
            return Err(refuse(
                &path,
                format!("`{key}` is {have} but summary.json says {want}"),
            ));
        }
    }
    Ok(config)
}

/// The tables of a run folder the figures are drawn from (and `sectors.csv`, `replans.csv`
/// that count what they should hold).
pub struct RunTables<'a> {
    /// `sectors.csv`.
    pub sectors: &'a Table,
    /// `replans.csv`, when the run replanned.
    pub replans: Option<&'a Table>,
    /// `ce_history.csv`.
    pub history: &'a Table,
    /// `ce_costs.csv`.
    pub costs: &'a Table,
    /// `trajectory.csv`.
    pub trajectory: &'a Table,
    /// `measurements.csv`.
    pub measurements: &'a Table,
    /// `landmarks.csv`.
    pub landmarks: &'a Table,
}

/// Refuses `table` unless it holds `want` rows; `why` says where `want` comes from.
fn rows(table: &Table, have: usize, want: usize, what: &str, why: &str) -> Result<()> {
    if have == want {
        return Ok(());
    }
    Err(refuse(
        &table.path,
        format!("it holds {have} {what}, but {why} says {want}"),
    ))
}

/// Counts of `key` over the rows of `table` (by the text of column `col`).
fn count_by(table: &Table, cols: &[&str]) -> Result<BTreeMap<Vec<String>, usize>> {
    let idx: Vec<usize> = cols.iter().map(|c| table.col(c)).collect::<Result<_>>()?;
    let mut m = BTreeMap::new();
    for r in &table.rows {
        *m.entry(idx.iter().map(|&i| r[i].clone()).collect())
            .or_insert(0) += 1;
    }
    Ok(m)
}

/// Checks the row counts of a run folder's tables against its summary and configuration.
pub fn run_tables(summary: &RunSummary, config: &Config, t: &RunTables<'_>) -> Result<()> {
    let time = &config.timing;
    let orbits = u64::from(config.mission.recognition_orbits + config.mission.optimisation_orbits);
    let steps = u64::from(time.sectors * time.boxes * time.steps_per_box) * orbits;
    rows(
        t.landmarks,
        t.landmarks.rows.len(),
        2 * config.landmarks.count as usize,
        "rows",
        "config.toml (landmarks.count, for each of the two twins)",
    )?;
    let twins = count_by(t.trajectory, &["run"])?;
    for twin in ["controlled", "uncontrolled"] {
        rows(
            t.trajectory,
            twins.get(&vec![twin.to_string()]).copied().unwrap_or(0),
            steps as usize + 1,
            &format!("rows of the {twin} twin"),
            "config.toml (step 0 and every step of the orbits of timing and mission)",
        )?;
    }
    // Measurements per step are the trajectory's `visible`; the summary's observed counts are
    // its sums over the phases.
    let (run, step, phase) = (
        t.trajectory.texts("run")?,
        t.trajectory.texts("step")?,
        t.trajectory.texts("phase")?,
    );
    let visible = t.trajectory.numbers("visible")?;
    let measured = count_by(t.measurements, &["run", "step"])?;
    let total: f64 = visible.iter().sum();
    rows(
        t.measurements,
        t.measurements.rows.len(),
        total as usize,
        "rows",
        "the sum of trajectory.csv's `visible`",
    )?;
    let mut observed = [0u64; 2];
    let mut recognition = 0u64;
    for i in 0..run.len() {
        let key = vec![run[i].clone(), step[i].clone()];
        let have = measured.get(&key).copied().unwrap_or(0);
        rows(
            t.measurements,
            have,
            visible[i] as usize,
            &format!("rows of step {} of the {} twin", step[i], run[i]),
            "trajectory.csv's `visible`",
        )?;
        let k = usize::from(run[i] != "controlled");
        match phase[i].as_str() {
            "optimisation" => observed[k] += visible[i] as u64,
            "recognition" if k == 0 => recognition += visible[i] as u64,
            _ => {}
        }
    }
    for (k, twin) in ["controlled", "uncontrolled"].iter().enumerate() {
        if observed[k] != summary.observed[k] {
            return Err(refuse(
                &t.trajectory.path,
                format!(
                    "the {twin} twin measured {} landmark-steps in the optimisation orbits, but summary.json says {}",
                    observed[k], summary.observed[k]
                ),
            ));
        }
    }
    if recognition != summary.observed_recognition {
        return Err(refuse(
            &t.trajectory.path,
            format!(
                "the recognition orbits measured {recognition} landmark-steps, but summary.json says {}",
                summary.observed_recognition
            ),
        ));
    }
    sector_tables(summary, config, t)
}

/// `sectors.csv`, `ce_history.csv` and `ce_costs.csv` against the summary and each other.
fn sector_tables(summary: &RunSummary, config: &Config, t: &RunTables<'_>) -> Result<()> {
    let s = t.sectors;
    rows(
        s,
        s.rows.len(),
        summary.sectors_planned as usize,
        "sectors",
        "summary.json (sectors_planned)",
    )?;
    let planned = u64::from(config.timing.sectors * config.mission.optimisation_orbits);
    rows(
        s,
        s.rows.len(),
        planned as usize,
        "sectors",
        "config.toml (timing.sectors × mission.optimisation_orbits)",
    )?;
    for (col, want, field) in [
        ("applied", summary.sectors_applied, "sectors_applied"),
        ("recovery", summary.sectors_recovery, "sectors_recovery"),
    ] {
        let have = s.texts(col)?.iter().filter(|v| *v == "true").count();
        rows(
            s,
            have,
            want as usize,
            &format!("sectors with `{col}` true"),
            &format!("summary.json ({field})"),
        )?;
    }
    // The CE iterations of each sector's first plan: `replans.csv`'s plan 0 where the sector
    // was replanned (`sectors.csv` then counts every plan's), else `sectors.csv`'s.
    let mut head: BTreeMap<String, usize> = BTreeMap::new();
    for (sector, n) in s
        .texts("sector")?
        .into_iter()
        .zip(s.numbers("ce_iterations")?)
    {
        head.insert(sector, n as usize);
    }
    if let Some(r) = t.replans {
        for ((sector, replan), n) in r
            .texts("sector")?
            .into_iter()
            .zip(r.texts("replan")?)
            .zip(r.numbers("ce_iterations")?)
        {
            if replan == "0" {
                head.insert(sector, n as usize);
            }
        }
    }
    let why = if t.replans.is_some() {
        "sectors.csv's and replans.csv's `ce_iterations`"
    } else {
        "sectors.csv's `ce_iterations`"
    };
    let h = t.history;
    rows(h, h.rows.len(), head.values().sum(), "CE iterations", why)?;
    let by_sector = count_by(h, &["sector"])?;
    for (sector, &want) in &head {
        let have = by_sector.get(&vec![sector.clone()]).copied().unwrap_or(0);
        rows(
            h,
            have,
            want,
            &format!("CE iterations of sector {sector}"),
            why,
        )?;
    }
    let candidates = h.numbers("candidates")?;
    let c = t.costs;
    let total: f64 = candidates.iter().sum();
    rows(
        c,
        c.rows.len(),
        total as usize,
        "costs",
        "the sum of ce_history.csv's `candidates`",
    )?;
    let by_iteration = count_by(c, &["sector", "iteration"])?;
    for ((sector, iteration), want) in h
        .texts("sector")?
        .into_iter()
        .zip(h.texts("iteration")?)
        .zip(candidates)
    {
        let have = by_iteration
            .get(&vec![sector.clone(), iteration.clone()])
            .copied()
            .unwrap_or(0);
        rows(
            c,
            have,
            want as usize,
            &format!("costs of iteration {iteration} of sector {sector}"),
            "ce_history.csv's `candidates`",
        )?;
    }
    Ok(())
}

/// Checks a store before its figures are drawn: `runs.csv` (and `compare.csv`, when there is
/// one) ends with a complete line, `runs.csv` holds every run of the grid or shard that
/// `study.json` lists, and `compare.csv` every row of `compare.json`.
pub fn store(data: &StoreData) -> Result<()> {
    let dir = &data.dir;
    let store_refuse = |path: &Path, what: String| {
        let hint = if path.ends_with("runs.csv") {
            format!(
                "finish the study with `ceslam study SPEC --out {} --resume`",
                dir.display()
            )
        } else {
            "write the comparison anew with `ceslam study compare`".into()
        };
        Error::Plot(format!(
            "{}: {what}; nothing was drawn ({hint}, or restore the file)",
            path.display()
        ))
    };
    let runs = dir.join("runs.csv");
    complete_lines(&runs)?;
    let want = data.info.part().count();
    if data.runs.len() != want {
        let shard = data.info.shard.map_or(String::new(), |s| {
            format!(", shard {}/{}", s.index, s.count)
        });
        return Err(store_refuse(
            &runs,
            format!(
                "it holds {} runs, but study.json lists {want} ({} grid points × {} seeds{shard})",
                data.runs.len(),
                data.info.grid_points,
                data.info.seeds
            ),
        ));
    }
    let compare = dir.join("compare.csv");
    if compare.exists() {
        complete_lines(&compare)?;
        let json = dir.join("compare.json");
        let text = std::fs::read_to_string(&json)
            .map_err(|e| Error::io(format!("cannot read {}", json.display()), e))?;
        let v: serde_json::Value = serde_json::from_str(&text)
            .map_err(|e| store_refuse(&json, format!("not a whole JSON object ({e})")))?;
        let want = v["rows"]
            .as_array()
            .ok_or_else(|| store_refuse(&json, "no array `rows`".into()))?
            .len();
        let have = Table::read(&compare)?.rows.len();
        if have != want {
            return Err(store_refuse(
                &compare,
                format!("it holds {have} rows, but compare.json holds {want}"),
            ));
        }
    }
    Ok(())
}
