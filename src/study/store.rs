//! The results store: one folder per study (or shard).
//!
//! - `study.json`: format version, spec hash, the spec's text and identity, grid size, axes,
//!   metric names, shard. Written once, atomically, when the store is made.
//! - `runs.csv`: one row per finished run, appended and `fsync`ed whole. A row is the commit of
//!   its run: a run whose row is not complete did not happen. On resume a torn last line (a
//!   kill in the middle of a write) is cut off, finished ids are skipped and earlier rows are
//!   left as they are, byte for byte. Once every run of the store is present the file is
//!   rewritten sorted by run id (atomically, by rename; the rows themselves do not change).
//! - `history.csv` (sector studies): one row per CE iteration, keyed by `run_id`, written before
//!   the run's row in `runs.csv`; rows of uncommitted runs are dropped on resume.
//! - `aggregate.csv`: per grid point and metric, n, mean, std and the 95% t interval, computed
//!   from `runs.csv` once the store is complete. `wall_s` is not aggregated.

use std::collections::{BTreeMap, BTreeSet};
use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

use super::runs::{format_metric, metric_names, parse_metric, RunResult, HISTORY_COLUMNS};
use super::spec::{StudyKind, StudySpec, FORMAT};
use super::stats::Stats;
use crate::error::{Error, Result};
use crate::fsio::{self, write_atomic, Lock, LOCK_NAME};

/// `--shard i/n`: the runs with `id % n == i`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
pub struct Shard {
    /// This shard, `0 <= index < count`.
    pub index: u64,
    /// Number of shards.
    pub count: u64,
}

impl std::str::FromStr for Shard {
    type Err = String;
    fn from_str(s: &str) -> std::result::Result<Shard, String> {
        let bad = || format!("`{s}`; allowed: i/n with integers 0 <= i < n");
        let (i, n) = s.split_once('/').ok_or_else(bad)?;
        let (index, count) = (
            i.trim().parse().map_err(|_| bad())?,
            n.trim().parse().map_err(|_| bad())?,
        );
        if index >= count {
            return Err(bad());
        }
        Ok(Shard { index, count })
    }
}

impl std::fmt::Display for Shard {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}/{}", self.index, self.count)
    }
}

/// One sweep axis as recorded in `study.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AxisInfo {
    /// Dotted configuration key (the column name in the CSV files).
    pub key: String,
    /// Value labels, in grid order.
    pub values: Vec<String>,
}

/// `study.json`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StoreInfo {
    /// Store layout version ([`FORMAT`]).
    pub format: u32,
    /// The tool and version that made the store.
    pub tool: String,
    /// The version of ceslam that made the store (absent in stores of older versions).
    #[serde(default = "unknown")]
    pub ceslam_version: String,
    /// The git commit of the build that made the store ("unknown" outside a git checkout).
    #[serde(default = "unknown")]
    pub git_commit: String,
    /// SHA-256 of the spec's identity (see [`StudySpec::hash`]).
    pub spec_hash: String,
    /// Mission or sector runs.
    pub kind: StudyKind,
    /// Grid points.
    pub grid_points: u64,
    /// Seeds per grid point.
    pub seeds: u32,
    /// First seed.
    pub first_seed: u64,
    /// Runs of the whole study (all shards).
    pub runs: u64,
    /// The shard this store holds (`null`: the whole study).
    pub shard: Option<Shard>,
    /// The sweep axes.
    pub axes: Vec<AxisInfo>,
    /// Metric columns of `runs.csv`.
    pub metrics: Vec<String>,
    /// The spec file's path when the store was made.
    pub spec_path: String,
    /// The spec's text.
    pub spec_text: String,
    /// What the hash covers (the base configuration, axes, seeds, kind, backend, precision).
    pub identity: serde_json::Value,
}

fn unknown() -> String {
    "unknown".to_string()
}

impl StoreInfo {
    /// The info of a new store for `spec`.
    pub fn new(spec: &StudySpec, shard: Option<Shard>) -> StoreInfo {
        StoreInfo {
            format: FORMAT,
            tool: format!("ceslam {}", env!("CARGO_PKG_VERSION")),
            ceslam_version: crate::output::VERSION.to_string(),
            git_commit: crate::output::GIT_COMMIT.to_string(),
            spec_hash: spec.hash(),
            kind: spec.kind,
            grid_points: spec.grid_points(),
            seeds: spec.seeds,
            first_seed: spec.first_seed,
            runs: spec.runs(),
            shard,
            axes: spec
                .axes
                .iter()
                .map(|a| AxisInfo {
                    key: a.key.clone(),
                    values: a.values.iter().map(super::spec::value_label).collect(),
                })
                .collect(),
            metrics: metric_names(spec.kind)
                .iter()
                .map(|s| s.to_string())
                .collect(),
            spec_path: spec.path.display().to_string(),
            spec_text: spec.text.clone(),
            identity: spec.identity(),
        }
    }

    /// The run ids this store holds.
    pub fn part(&self) -> impl Iterator<Item = u64> + '_ {
        (0..self.runs).filter(|id| self.shard.is_none_or(|s| id % s.count == s.index))
    }

    /// The header of `runs.csv`.
    pub fn runs_header(&self) -> Vec<String> {
        let mut h: Vec<String> = ["run_id", "grid", "seed"].map(String::from).to_vec();
        h.extend(self.axes.iter().map(|a| a.key.clone()));
        h.extend(self.metrics.iter().cloned());
        h.push("wall_s".into());
        h
    }
}

/// The header of `history.csv`.
pub fn history_header() -> Vec<String> {
    let mut h = vec!["run_id".to_string()];
    h.extend(HISTORY_COLUMNS.iter().map(|s| s.to_string()));
    h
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
}

impl StoreData {
    /// Reads a store without changing it; a torn last line is left out.
    pub fn read(dir: &Path) -> Result<StoreData> {
        let info = read_info(dir)?;
        let runs = read_rows(dir, "runs.csv", &info.runs_header())?.1;
        check_ids(dir, &info, &runs)?;
        let history = if info.kind == StudyKind::Sector {
            read_rows(dir, "history.csv", &history_header())?.1
        } else {
            Vec::new()
        };
        Ok(StoreData {
            dir: dir.to_path_buf(),
            info,
            runs,
            history,
        })
    }

    /// Index of a column of `runs.csv`.
    pub fn column(&self, name: &str) -> Option<usize> {
        self.info.runs_header().iter().position(|h| h == name)
    }
}

fn store_err(dir: &Path, message: impl Into<String>) -> Error {
    Error::Store {
        path: dir.to_path_buf(),
        message: message.into(),
    }
}

fn read_info(dir: &Path) -> Result<StoreInfo> {
    let path = dir.join("study.json");
    if !path.exists() {
        return Err(store_err(dir, "not a study store (no study.json)"));
    }
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::io(format!("cannot read {}", path.display()), e))?;
    let info: StoreInfo = serde_json::from_str(&text)
        .map_err(|e| store_err(dir, format!("study.json is not a store description: {e}")))?;
    if info.format != FORMAT {
        return Err(store_err(
            dir,
            format!(
                "store format {}; this tool reads format {FORMAT}",
                info.format
            ),
        ));
    }
    Ok(info)
}

/// Reads a CSV file of the store: its header must be `header`; a torn last line is left out.
/// Returns the length of the complete part in bytes and the rows. A missing file is empty.
fn read_rows(dir: &Path, name: &str, header: &[String]) -> Result<(u64, Vec<Vec<String>>)> {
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
        .map_err(|e| store_err(dir, format!("{name}: {e}")))?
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
        let r = r.map_err(|e| store_err(dir, format!("{name}: {e}")))?;
        rows.push(r.iter().map(String::from).collect());
    }
    Ok((complete as u64, rows))
}

/// Drops repeated rows of one run that agree in everything but `wall_s` (what two processes
/// running one store at once, before stores were locked, left); keeps the first. Rows of one
/// run that differ are refused.
fn drop_repeats(dir: &Path, rows: &[Vec<String>]) -> Result<Vec<Vec<String>>> {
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

fn check_ids(dir: &Path, info: &StoreInfo, rows: &[Vec<String>]) -> Result<BTreeSet<u64>> {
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

fn io_err(what: &str, p: &Path, e: std::io::Error) -> Error {
    Error::io(format!("cannot {what} {}", p.display()), e)
}

fn table(header: &[String], rows: &[Vec<String>]) -> Vec<u8> {
    let mut out = csv_line(header);
    for r in rows {
        out.extend(csv_line(r));
    }
    out
}

/// An open store that runs are appended to.
pub struct Store {
    dir: PathBuf,
    info: StoreInfo,
    done: BTreeSet<u64>,
    runs: File,
    history: Option<File>,
    /// Held while the store is open: a second process on the same store is refused.
    _lock: Lock,
}

/// Refuses a store folder that is not a folder, or (without a `study.json`) holds anything but
/// the leftovers of an interrupted creation; refuses an existing store without `resume`.
fn check_target(dir: &Path, resume: bool) -> Result<()> {
    if dir.join("study.json").exists() {
        return if resume {
            Ok(())
        } else {
            Err(store_err(
                dir,
                "a store is already there; pass --resume to continue it, or choose another --out",
            ))
        };
    }
    if std::fs::symlink_metadata(dir).is_ok_and(|m| !m.is_dir()) && !dir.is_dir() {
        return Err(store_err(dir, "exists and is not a folder"));
    }
    if !fsio::is_vacant(dir)? {
        return Err(store_err(
            dir,
            "the folder is not empty and holds no study.json; nothing is overwritten",
        ));
    }
    Ok(())
}

/// Makes the folder `dir` if needed and takes its lock.
fn lock_store(dir: &Path) -> Result<Lock> {
    if !dir.is_dir() {
        std::fs::create_dir_all(dir).map_err(|e| io_err("create", dir, e))?;
        fsio::sync_dir(fsio::parent_of(dir))?;
    }
    Lock::acquire(
        &dir.join(LOCK_NAME),
        &format!("the study store {}", dir.display()),
    )
}

/// Opens `path` for appending after cutting it to `len` bytes; writes `header` if empty.
fn open_append(path: &Path, len: u64, header: &[String]) -> Result<File> {
    let f = OpenOptions::new()
        .create(true)
        .truncate(false)
        .read(true)
        .write(true)
        .open(path)
        .map_err(|e| io_err("open", path, e))?;
    f.set_len(len).map_err(|e| io_err("truncate", path, e))?;
    let mut f = OpenOptions::new()
        .append(true)
        .open(path)
        .map_err(|e| io_err("open", path, e))?;
    if len == 0 {
        f.write_all(&csv_line(header))
            .and_then(|()| f.sync_data())
            .map_err(|e| io_err("write", path, e))?;
        // The new file's entry in its folder survives a power loss too.
        fsio::sync_dir(fsio::parent_of(path))?;
    }
    Ok(f)
}

impl Store {
    /// Makes a new store in `dir` (which must not exist or be empty), or with `resume` opens
    /// the one there: it must come from the same spec and shard, else it is refused.
    pub fn open(dir: &Path, spec: &StudySpec, shard: Option<Shard>, resume: bool) -> Result<Store> {
        let info = StoreInfo::new(spec, shard);
        let refuse_existing = || {
            store_err(
                dir,
                "a store is already there; pass --resume to continue it, or choose another --out",
            )
        };
        // Checked before anything is made (nothing is created in a folder that is refused),
        // and again under the lock.
        check_target(dir, resume)?;
        let lock = lock_store(dir)?;
        let exists = dir.join("study.json").exists();
        if !exists {
            check_target(dir, resume)?;
            // A kill while the store was made leaves only `study.json.tmp`: a new store.
            fsio::clear_leftovers(dir)?;
            let json = serde_json::to_string_pretty(&info).expect("info serialises") + "\n";
            write_atomic(&dir.join("study.json"), json.as_bytes())?;
        } else {
            if !resume {
                return Err(refuse_existing());
            }
            let found = read_info(dir)?;
            refuse_foreign(dir, &found, &info)?;
            if found.shard != shard {
                let show =
                    |s: Option<Shard>| s.map_or("the whole study".into(), |s| format!("shard {s}"));
                return Err(store_err(
                    dir,
                    format!("the store holds {}, not {}", show(found.shard), show(shard)),
                ));
            }
        }
        let (mut len, mut rows) = read_rows(dir, "runs.csv", &info.runs_header())?;
        let repaired = drop_repeats(dir, &rows)?;
        if repaired.len() != rows.len() {
            let bytes = table(&info.runs_header(), &repaired);
            write_atomic(&dir.join("runs.csv"), &bytes)?;
            (len, rows) = (bytes.len() as u64, repaired);
        }
        let done = check_ids(dir, &info, &rows)?;
        let runs = open_append(&dir.join("runs.csv"), len, &info.runs_header())?;
        let history = if info.kind == StudyKind::Sector {
            let path = dir.join("history.csv");
            let (hlen, hrows) = read_rows(dir, "history.csv", &history_header())?;
            // Rows of committed runs, each once (a store written by two processes before the
            // lock existed may hold a run's history twice).
            let mut seen = BTreeSet::new();
            let kept: Vec<Vec<String>> = hrows
                .iter()
                .filter(|r| r[0].parse().is_ok_and(|id| done.contains(&id)))
                .filter(|r| seen.insert(r.to_vec()))
                .cloned()
                .collect();
            let len = if kept.len() == hrows.len() {
                hlen
            } else {
                let bytes = table(&history_header(), &kept);
                write_atomic(&path, &bytes)?;
                bytes.len() as u64
            };
            Some(open_append(&path, len, &history_header())?)
        } else {
            None
        };
        Ok(Store {
            dir: dir.to_path_buf(),
            info,
            done,
            runs,
            history,
            _lock: lock,
        })
    }

    /// The store's description.
    pub fn info(&self) -> &StoreInfo {
        &self.info
    }

    /// Runs of this store not finished yet, ascending.
    pub fn pending(&self) -> Vec<u64> {
        self.info
            .part()
            .filter(|id| !self.done.contains(id))
            .collect()
    }

    /// Runs finished.
    pub fn done(&self) -> usize {
        self.done.len()
    }

    /// Appends a finished run (its history first, then its row, each `fsync`ed).
    pub fn append(&mut self, spec: &StudySpec, r: &RunResult) -> Result<()> {
        let (g, seed) = spec.run_of(r.id);
        if let Some(h) = &mut self.history {
            let mut bytes = Vec::new();
            for row in &r.history {
                let mut fields = vec![r.id.to_string()];
                fields.extend(row.iter().map(|v| format!("{v}")));
                bytes.extend(csv_line(&fields));
            }
            let path = self.dir.join("history.csv");
            h.write_all(&bytes)
                .and_then(|()| h.sync_data())
                .map_err(|e| io_err("write", &path, e))?;
        }
        let mut fields = vec![r.id.to_string(), g.to_string(), seed.to_string()];
        fields.extend(spec.labels(g));
        fields.extend(
            r.metrics
                .iter()
                .zip(&self.info.metrics)
                .map(|(&v, name)| format_metric(name, v)),
        );
        fields.push(format!("{}", r.wall_s));
        let path = self.dir.join("runs.csv");
        self.runs
            .write_all(&csv_line(&fields))
            .and_then(|()| self.runs.sync_data())
            .map_err(|e| io_err("write", &path, e))?;
        self.done.insert(r.id);
        Ok(())
    }

    /// Whether every run of the store is present.
    pub fn complete(&self) -> bool {
        self.pending().is_empty()
    }

    /// Once complete: sorts `runs.csv` (and `history.csv`) by run id and writes
    /// `aggregate.csv`. Does nothing while runs are missing.
    pub fn finish(&self) -> Result<bool> {
        if !self.complete() {
            return Ok(false);
        }
        let data = StoreData::read(&self.dir)?;
        write_sorted(&data)?;
        Ok(true)
    }
}

fn refuse_foreign(dir: &Path, found: &StoreInfo, want: &StoreInfo) -> Result<()> {
    if found.spec_hash == want.spec_hash {
        return Ok(());
    }
    let mut changed = Vec::new();
    if let (Some(a), Some(b)) = (found.identity.as_object(), want.identity.as_object()) {
        for (k, v) in b {
            if a.get(k) != Some(v) {
                changed.push(k.clone());
            }
        }
    }
    Err(store_err(
        dir,
        format!(
            "made from a different spec (store {}, spec hash {}; now {}): changed {}. \
             Restore the spec, or start a new store with another --out",
            found.spec_path,
            &found.spec_hash[..12.min(found.spec_hash.len())],
            &want.spec_hash[..12],
            if changed.is_empty() {
                "(unknown)".to_string()
            } else {
                changed.join(", ")
            }
        ),
    ))
}

fn id_of(r: &[String]) -> u64 {
    r[0].parse().expect("ids checked on read")
}

/// Writes `runs.csv` and `history.csv` sorted by run id, and `aggregate.csv`.
fn write_sorted(data: &StoreData) -> Result<()> {
    let mut runs = data.runs.clone();
    runs.sort_by_key(|r| id_of(r));
    let bytes = table(&data.info.runs_header(), &runs);
    write_atomic(&data.dir.join("runs.csv"), &bytes)?;
    if data.info.kind == StudyKind::Sector {
        let mut h = data.history.clone();
        h.sort_by(|a, b| {
            (id_of(a), a[1].parse::<u64>().unwrap_or(0))
                .cmp(&(id_of(b), b[1].parse::<u64>().unwrap_or(0)))
        });
        write_atomic(&data.dir.join("history.csv"), &table(&history_header(), &h))?;
    }
    write_atomic(
        &data.dir.join("aggregate.csv"),
        &aggregate_csv(&data.info, &runs),
    )
}

/// The header of `aggregate.csv`.
pub fn aggregate_header(info: &StoreInfo) -> Vec<String> {
    let mut h = vec!["grid".to_string()];
    h.extend(info.axes.iter().map(|a| a.key.clone()));
    h.extend(["metric", "n", "mean", "std", "ci95_lo", "ci95_hi"].map(String::from));
    h
}

/// `aggregate.csv` of `runs` (rows of `runs.csv`).
pub fn aggregate_csv(info: &StoreInfo, runs: &[Vec<String>]) -> Vec<u8> {
    let axes = info.axes.len();
    let mut groups: BTreeMap<u64, Vec<&Vec<String>>> = BTreeMap::new();
    for r in runs {
        groups
            .entry(r[1].parse().expect("grid index"))
            .or_default()
            .push(r);
    }
    let mut out = csv_line(&aggregate_header(info));
    for (g, rows) in groups {
        for (m, name) in info.metrics.iter().enumerate() {
            let values: Vec<f64> = rows
                .iter()
                .map(|r| parse_metric(&r[3 + axes + m]))
                .collect();
            let s = Stats::of(&values);
            let mut fields = vec![g.to_string()];
            fields.extend(rows[0][3..3 + axes].iter().cloned());
            fields.push(name.clone());
            fields.push(s.n.to_string());
            fields.extend([s.mean, s.std, s.lo, s.hi].map(|v| format!("{v}")));
            out.extend(csv_line(&fields));
        }
    }
    out
}

/// What a merge produced.
#[derive(Clone, Debug, PartialEq)]
pub struct MergeReport {
    /// Runs in the merged store.
    pub runs: u64,
    /// Runs of the study still missing.
    pub missing: u64,
}

/// Joins shard stores into one store at `out` (which must not exist or be empty). Refuses
/// stores of different specs and runs present in more than one store.
pub fn merge(out: &Path, inputs: &[PathBuf]) -> Result<MergeReport> {
    if inputs.is_empty() {
        return Err(store_err(out, "merge needs at least one store"));
    }
    let stores: Vec<StoreData> = inputs
        .iter()
        .map(|p| StoreData::read(p))
        .collect::<Result<_>>()?;
    let base = &stores[0].info;
    for s in &stores[1..] {
        if s.info.spec_hash != base.spec_hash {
            let mut want = base.clone();
            want.shard = s.info.shard;
            refuse_foreign(&s.dir, &s.info, &want)?;
        }
    }
    let mut owner: BTreeMap<u64, &Path> = BTreeMap::new();
    let mut runs = Vec::new();
    let mut history = Vec::new();
    for s in &stores {
        for r in &s.runs {
            let id = id_of(r);
            if let Some(other) = owner.insert(id, &s.dir) {
                return Err(store_err(
                    &s.dir,
                    format!(
                        "run {id} is also in {}; refusing to merge duplicates",
                        other.display()
                    ),
                ));
            }
            runs.push(r.clone());
        }
        history.extend(s.history.iter().cloned());
    }
    if !fsio::is_vacant(out)? || out.join("study.json").exists() {
        return Err(store_err(
            out,
            "the merge target must not exist or be empty",
        ));
    }
    let _lock = lock_store(out)?;
    if !fsio::is_vacant(out)? {
        return Err(store_err(
            out,
            "the merge target must not exist or be empty",
        ));
    }
    fsio::clear_leftovers(out)?;
    let mut info = base.clone();
    info.shard = None;
    let data = StoreData {
        dir: out.to_path_buf(),
        info,
        runs,
        history,
    };
    let json = serde_json::to_string_pretty(&data.info).expect("info serialises") + "\n";
    write_atomic(&out.join("study.json"), json.as_bytes())?;
    let missing = data.info.runs - data.runs.len() as u64;
    if missing == 0 {
        write_sorted(&data)?;
    } else {
        let mut r = data.runs.clone();
        r.sort_by_key(|r| id_of(r));
        write_atomic(&out.join("runs.csv"), &table(&data.info.runs_header(), &r))?;
        if data.info.kind == StudyKind::Sector {
            write_atomic(
                &out.join("history.csv"),
                &table(&history_header(), &data.history),
            )?;
        }
    }
    Ok(MergeReport {
        runs: data.runs.len() as u64,
        missing,
    })
}
