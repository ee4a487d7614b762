//! The CSV tables of a store: reading them (a torn last line left out, headers and run ids
//! checked), writing lines and whole tables, and the sorted rewrite of a complete store.

use std::collections::{BTreeMap, BTreeSet};
use std::path::{Path, PathBuf};

use super::super::runs::{RunResult, COSTS_COLUMNS, DISTRIBUTION_COLUMNS, HISTORY_COLUMNS};
use super::super::spec::StudyKind;
use super::aggregate::aggregate_csv;
use super::info::{read_info, StoreInfo};
use super::integrity::{check_rows, Integrity};
use super::{store_err, store_err_from};
use crate::error::{Error, Result};
use crate::fsio::write_atomic;

/// The header of `history.csv`.
pub fn history_header() -> Vec<String> {
    Detail::History.header()
}

/// A per-iteration table of a sector store, keyed by `run_id`: a run's rows are written
/// before its row in `runs.csv` (its commit), and rows of uncommitted runs are dropped on
/// resume.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Detail {
    /// `history.csv`: the summary of each CE iteration ([`HISTORY_COLUMNS`]).
    History,
    /// `costs.csv`: the sorted costs of each CE iteration ([`COSTS_COLUMNS`]).
    Costs,
    /// `distribution.csv`: μ and σ of each CE iteration ([`DISTRIBUTION_COLUMNS`]).
    Distribution,
}

impl Detail {
    /// Every table, in the order they are written.
    pub const ALL: [Detail; 3] = [Detail::History, Detail::Costs, Detail::Distribution];

    /// The tables a store keeps: none for missions; `history.csv` alone in sector stores made
    /// before `costs.csv` and `distribution.csv` existed ([`StoreInfo::ce_detail`]).
    pub fn of(info: &StoreInfo) -> &'static [Detail] {
        match (info.kind, info.ce_detail) {
            (StudyKind::Mission, _) => &[],
            (StudyKind::Sector, false) => &[Detail::History],
            (StudyKind::Sector, true) => &Detail::ALL,
        }
    }

    /// The file name.
    pub fn file(self) -> &'static str {
        match self {
            Detail::History => "history.csv",
            Detail::Costs => "costs.csv",
            Detail::Distribution => "distribution.csv",
        }
    }

    /// The header: `run_id`, then the table's columns.
    pub fn header(self) -> Vec<String> {
        let columns: &[&str] = match self {
            Detail::History => &HISTORY_COLUMNS,
            Detail::Costs => &COSTS_COLUMNS,
            Detail::Distribution => &DISTRIBUTION_COLUMNS,
        };
        let mut h = vec!["run_id".to_string()];
        h.extend(columns.iter().map(|s| s.to_string()));
        h
    }

    /// A run's rows of this table (numbers, `run_id` left out).
    pub fn of_run(self, r: &RunResult) -> &[Vec<f64>] {
        match self {
            Detail::History => &r.history,
            Detail::Costs => &r.costs,
            Detail::Distribution => &r.distribution,
        }
    }
}

/// A store's contents as read from disk.
#[derive(Clone, Debug)]
pub struct StoreData {
    /// The folder.
    pub dir: PathBuf,
    /// `study.json`.
    pub info: StoreInfo,
    /// Rows of `runs.csv` (fields as written), in file order.
    pub runs: Vec<Vec<String>>,
    /// Rows of `history.csv` (sector studies).
    pub history: Vec<Vec<String>>,
    /// Rows of `costs.csv` (sector studies with [`StoreInfo::ce_detail`]).
    pub costs: Vec<Vec<String>>,
    /// Rows of `distribution.csv` (sector studies with [`StoreInfo::ce_detail`]).
    pub distribution: Vec<Vec<String>>,
    /// Whether the store's digests were checked ([`Integrity::Unverified`]: a store made
    /// before stores carried them).
    pub integrity: Integrity,
}

impl StoreData {
    /// A store's data with its runs and no per-iteration rows yet.
    pub(crate) fn without_detail(dir: &Path, info: StoreInfo, runs: Vec<Vec<String>>) -> Self {
        let info_has_digests = info.carries_digests();
        StoreData {
            dir: dir.to_path_buf(),
            info,
            runs,
            history: Vec::new(),
            costs: Vec::new(),
            distribution: Vec::new(),
            integrity: if info_has_digests {
                Integrity::Verified
            } else {
                Integrity::Unverified
            },
        }
    }

    /// Reads a store without changing it and checks it ([`super::integrity`]): a row or a key
    /// of `study.json` that does not check out is refused, naming it; a torn last line is left
    /// out.
    pub fn read(dir: &Path) -> Result<StoreData> {
        let info = read_info(dir)?;
        let runs = read_rows(dir, "runs.csv", &info.runs_header())?.1;
        check_ids(dir, &info, &runs)?;
        let mut data = StoreData::without_detail(dir, info, runs);
        for &d in Detail::of(&data.info) {
            *data.rows_mut(d) = read_rows(dir, d.file(), &d.header())?.1;
        }
        let tables: Vec<(Detail, &[Vec<String>])> = Detail::of(&data.info)
            .iter()
            .map(|&d| (d, data.rows(d)))
            .collect();
        data.integrity = check_rows(dir, &data.info, &data.runs, &tables)?;
        Ok(data)
    }

    /// Index of a column of `runs.csv`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.info.runs_header().iter().position(|h| h == name)
    }

    /// The rows of a per-iteration table.
    pub fn rows(&self, d: Detail) -> &[Vec<String>] {
        match d {
            Detail::History => &self.history,
            Detail::Costs => &self.costs,
            Detail::Distribution => &self.distribution,
        }
    }

    /// The rows of a per-iteration table, to change.
    pub fn rows_mut(&mut self, d: Detail) -> &mut Vec<Vec<String>> {
        match d {
            Detail::History => &mut self.history,
            Detail::Costs => &mut self.costs,
            Detail::Distribution => &mut self.distribution,
        }
    }
}

/// Reads a CSV file of the store: its header must be `header`; a torn last line is left out.
/// Returns the length of the complete part in bytes and the rows. A missing file is empty.
pub(super) fn read_rows(
    dir: &Path,
    name: &str,
    header: &[String],
) -> Result<(u64, Vec<Vec<String>>)> {
    let path = dir.join(name);
    let bytes = match std::fs::read(&path) {
        Ok(b) => b,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => Vec::new(),
        Err(e) => return Err(Error::io(format!("cannot read {}", path.display()), e)),
    };
    let complete = bytes.iter().rposition(|&b| b == b'\n').map_or(0, |i| i + 1);
    let body = &bytes[..complete];
    if body.is_empty() {
        return Ok((0, Vec::new()));
    }
    let mut reader = csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(body);
    let found: Vec<String> = reader
        .headers()
        .map_err(|e| store_err_from(dir, name, e))?
        .iter()
        .map(String::from)
        .collect();
    if found != header {
        return Err(store_err(
            dir,
            format!(
                "{name} has columns {} but the store needs {}",
                found.join(","),
                header.join(",")
            ),
        ));
    }
    let mut rows = Vec::new();
    for r in reader.records() {
        let r = r.map_err(|e| store_err_from(dir, name, e))?;
        rows.push(r.iter().map(String::from).collect());
    }
    Ok((complete as u64, rows))
}

/// Drops repeated rows of one run that agree in everything but `wall_s` (what two processes
/// running one store at once, before stores were locked, left); keeps the first. Rows of one
/// run that differ are refused.
pub(super) fn drop_repeats(dir: &Path, rows: &[Vec<String>]) -> Result<Vec<Vec<String>>> {
    let mut first: BTreeMap<&str, &[String]> = BTreeMap::new();
    let mut kept = Vec::with_capacity(rows.len());
    for r in rows {
        let body = &r[..r.len().saturating_sub(1)];
        match first.get(r[0].as_str()) {
            None => {
                first.insert(&r[0], body);
                kept.push(r.clone());
            }
            Some(b) if *b == body => {}
            Some(_) => {
                return Err(store_err(
                    dir,
                    format!(
                        "runs.csv: run_id {} appears twice with different results; remove one of its rows",
                        r[0]
                    ),
                ))
            }
        }
    }
    Ok(kept)
}

pub(super) fn check_ids(
    dir: &Path,
    info: &StoreInfo,
    rows: &[Vec<String>],
) -> Result<BTreeSet<u64>> {
    let mut seen = BTreeSet::new();
    for r in rows {
        let id: u64 = r[0].parse().map_err(|_| {
            store_err(
                dir,
                format!("runs.csv: run_id `{}` is not an integer", r[0]),
            )
        })?;
        if id >= info.runs {
            return Err(store_err(
                dir,
                format!("runs.csv: run_id {id} outside the grid"),
            ));
        }
        if !seen.insert(id) {
            return Err(store_err(
                dir,
                format!(
                    "runs.csv: run_id {id} appears twice (`ceslam study SPEC --out {} --resume` drops repeats that agree)",
                    dir.display()
                ),
            ));
        }
    }
    Ok(seen)
}

/// One CSV line, quoted where needed.
pub fn csv_line(fields: &[String]) -> Vec<u8> {
    let mut w = csv::WriterBuilder::new()
        .terminator(csv::Terminator::Any(b'\n'))
        .from_writer(Vec::new());
    w.write_record(fields).expect("writing to memory");
    w.into_inner().expect("writing to memory")
}

/// A whole CSV table: `header`, then `rows`.
pub(super) fn table(header: &[String], rows: &[Vec<String>]) -> Vec<u8> {
    let mut out = csv_line(header);
    for r in rows {
        out.extend(csv_line(r));
    }
    out
}

/// The run id of a row (checked when the rows were read).
pub(super) fn id_of(r: &[String]) -> u64 {
    r[0].parse().expect("ids checked on read")
}

/// Rows of a per-iteration table in run id and iteration order (a stable sort: a run's rows
/// keep their order within an iteration, by rank or box).
pub(super) fn sorted_detail(rows: &[Vec<String>]) -> Vec<Vec<String>> {
    let mut h = rows.to_vec();
    h.sort_by_key(|r| (id_of(r), r[1].parse::<u64>().unwrap_or(0)));
    h
}

/// Writes `runs.csv` and the per-iteration tables sorted by run id, and `aggregate.csv`.
pub(super) fn write_sorted(data: &StoreData) -> Result<()> {
    let mut runs = data.runs.clone();
    runs.sort_by_key(|r| id_of(r));
    let bytes = table(&data.info.runs_header(), &runs);
    write_atomic(&data.dir.join("runs.csv"), &bytes)?;
    for &d in Detail::of(&data.info) {
        let rows = sorted_detail(data.rows(d));
        write_atomic(&data.dir.join(d.file()), &table(&d.header(), &rows))?;
    }
    write_atomic(
        &data.dir.join("aggregate.csv"),
        &aggregate_csv(&data.info, &runs),
    )
}
