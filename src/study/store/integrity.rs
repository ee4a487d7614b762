//! The integrity of a store: the digests it carries and the checks of what it holds.
//!
//! - `study.json` carries `digests`: for each of its other keys, the SHA-256 of the key's value
//!   (compact JSON). A key whose value no longer hashes to its digest, a key removed or a key
//!   added is named.
//! - `runs.csv` carries a `digest` column (before `wall_s`): the SHA-256 of the store's spec
//!   hash, the row's fields before it (run id, grid point, seed, axis labels, metrics) and the
//!   run's rows in the per-iteration tables (in run id and iteration order). It leaves out
//!   `wall_s`, the one value that differs between repeats of a run, so the same spec and seed
//!   give the same bytes.
//! - In every store, digests or not: each row's grid point, seed and axis labels are those its
//!   run id gives, its run id is in the store's shard, and `study.json`'s counts agree with each
//!   other and with its identity.
//!
//! Stores written before digests existed (no `digests` in `study.json`) are read as
//! [`Integrity::Unverified`]: the checks that need no digest are made, and the reader says so.
//! The digests detect edits by hand and damage, not forgery: anyone can recompute them.

use std::collections::BTreeMap;
use std::path::Path;

use serde_json::Value;
use sha2::{Digest as _, Sha256};

use super::super::runs::metric_names;
use super::info::StoreInfo;
use super::rows::{csv_line, sorted_detail, Detail};
use super::{store_err, store_err_from};
use crate::error::Result;

/// The column of `runs.csv` that holds a row's digest (stores with digests).
pub const DIGEST_COLUMN: &str = "digest";

/// What the checks of a store could establish.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Integrity {
    /// Every digest matched.
    Verified,
    /// A store written before stores carried digests: its run ids, grid points, seeds, axis
    /// labels and the counts of `study.json` were checked, its values could not be.
    Unverified,
}

impl Integrity {
    /// The note a reader of the store `dir` prints: `None` where the store was verified.
    pub fn note(self, dir: &Path) -> Option<String> {
        match self {
            Integrity::Verified => None,
            Integrity::Unverified => Some(format!(
                "study store {} was written before stores carried digests: its values are \
                 unverified (only its run ids, grid points, seeds, axis labels and the counts \
                 of study.json were checked)",
                dir.display()
            )),
        }
    }
}

/// Lower-case hex SHA-256 of `bytes`.
fn sha256_hex(bytes: &[u8]) -> String {
    Sha256::digest(bytes)
        .iter()
        .map(|b| format!("{b:02x}"))
        .collect()
}

/// The digests of `study.json`'s keys: the SHA-256 of each value's compact JSON, `digests`
/// itself left out. `text` is the JSON text as written: both the writer and the reader hash
/// the values parsed from that text, so a number reads back to the same value on both sides.
pub(super) fn info_digests(text: &str) -> BTreeMap<String, String> {
    let value: Value = serde_json::from_str(text).expect("the text was written by serde_json");
    let Value::Object(map) = value else {
        unreachable!("a StoreInfo serialises to an object")
    };
    map.iter()
        .filter(|(k, _)| k.as_str() != "digests")
        .map(|(k, v)| (k.clone(), sha256_hex(v.to_string().as_bytes())))
        .collect()
}

/// What a store's file is told when it does not check out.
const RESTORE: &str = "restore the file from a copy, or run the study again into a new store";

/// Checks the text of `study.json` of the store `dir` against the `digests` it records (if
/// any), naming each key that was changed, removed or added.
pub(super) fn check_info_text(dir: &Path, text: &str) -> Result<Integrity> {
    let value: Value = serde_json::from_str(text)
        .map_err(|e| store_err_from(dir, "study.json is not a store description", e))?;
    let Some(map) = value.as_object() else {
        return Err(store_err(dir, "study.json is not a JSON object"));
    };
    let Some(recorded) = map.get("digests") else {
        return Ok(Integrity::Unverified);
    };
    let recorded: BTreeMap<String, String> = serde_json::from_value(recorded.clone())
        .map_err(|e| store_err_from(dir, "study.json: `digests` is not a map of key to hex", e))?;
    let mut problems = Vec::new();
    for (k, v) in map.iter().filter(|(k, _)| k.as_str() != "digests") {
        match recorded.get(k) {
            None => problems.push(format!("`{k}` was added after the store was made")),
            Some(d) if *d != sha256_hex(v.to_string().as_bytes()) => {
                let shown = v.to_string();
                problems.push(if shown.len() <= 40 {
                    format!("`{k}` was changed after the store was made (it holds {shown}, which does not match its digest)")
                } else {
                    format!("`{k}` was changed after the store was made (it does not match its digest)")
                });
            }
            Some(_) => {}
        }
    }
    for k in recorded.keys().filter(|k| !map.contains_key(k.as_str())) {
        problems.push(format!("`{k}` is missing (its digest is recorded)"));
    }
    if problems.is_empty() {
        Ok(Integrity::Verified)
    } else {
        Err(store_err(
            dir,
            format!("study.json: {}; {RESTORE}", problems.join("; ")),
        ))
    }
}

/// Checks that `study.json`'s counts agree: runs = grid points × seeds, grid points = the
/// product of the axes' lengths, the metrics those of its kind, seeds and first seed those of
/// its identity, a shard within its count.
pub(super) fn check_info(dir: &Path, info: &StoreInfo) -> Result<()> {
    let bad = |what: String| store_err(dir, format!("study.json: {what}; {RESTORE}"));
    let points: u64 = info.axes.iter().map(|a| a.values.len() as u64).product();
    if info.grid_points != points {
        return Err(bad(format!(
            "`grid_points` is {} but its axes make {points} grid points",
            info.grid_points
        )));
    }
    if Some(info.runs) != info.grid_points.checked_mul(u64::from(info.seeds)) {
        return Err(bad(format!(
            "`runs` is {} but {} grid points × {} seeds make {}",
            info.runs,
            info.grid_points,
            info.seeds,
            info.grid_points.saturating_mul(u64::from(info.seeds))
        )));
    }
    let identity = |key: &str| info.identity.get(key).and_then(Value::as_u64);
    if let Some(s) = identity("seeds").filter(|&s| s != u64::from(info.seeds)) {
        return Err(bad(format!(
            "`seeds` is {} but its identity (what the spec hash covers) says {s}",
            info.seeds
        )));
    }
    if let Some(s) = identity("first_seed").filter(|&s| s != info.first_seed) {
        return Err(bad(format!(
            "`first_seed` is {} but its identity (what the spec hash covers) says {s}",
            info.first_seed
        )));
    }
    let want: Vec<&str> = metric_names(info.kind).to_vec();
    if info.metrics != want {
        return Err(bad(format!(
            "`metrics` is [{}] but a {} store has [{}]",
            info.metrics.join(", "),
            info.kind,
            want.join(", ")
        )));
    }
    if let Some(s) = info.shard.filter(|s| s.index >= s.count) {
        return Err(bad(format!(
            "`shard` is {}/{}; allowed: i/n with 0 <= i < n",
            s.index, s.count
        )));
    }
    Ok(())
}

/// The labels of grid point `g`'s values, one per axis (the last axis varies fastest).
fn labels(info: &StoreInfo, g: u64) -> Vec<&str> {
    let mut rest = g;
    let mut out = vec![""; info.axes.len()];
    for (k, a) in info.axes.iter().enumerate().rev() {
        let len = a.values.len() as u64;
        out[k] = &a.values[(rest % len) as usize];
        rest /= len;
    }
    out
}

/// The digest of a run: its `runs.csv` fields before the digest (run id to the last metric)
/// and its rows of each per-iteration table, under the store's spec hash.
pub(super) fn run_digest(
    spec_hash: &str,
    fields: &[String],
    detail: &[(Detail, Vec<Vec<String>>)],
) -> String {
    let mut bytes = format!("ceslam run digest 1\n{spec_hash}\n").into_bytes();
    bytes.extend(csv_line(fields));
    for (d, rows) in detail {
        bytes.extend(format!("{}\n", d.file()).as_bytes());
        for r in sorted_detail(rows) {
            bytes.extend(csv_line(&r));
        }
    }
    sha256_hex(&bytes)
}

/// A per-iteration table's rows, grouped by run id.
type ByRun<'a> = BTreeMap<u64, Vec<&'a Vec<String>>>;

/// The rows of each per-iteration table, grouped by run id (file order kept within a run); a
/// row whose run id is not an integer is refused.
pub(super) fn detail_by_run<'a>(
    dir: &Path,
    tables: &'a [(Detail, &'a [Vec<String>])],
) -> Result<Vec<(Detail, ByRun<'a>)>> {
    let mut out = Vec::new();
    for &(d, rows) in tables {
        let mut by: ByRun<'a> = BTreeMap::new();
        for r in rows {
            let id = r[0].parse().map_err(|_| {
                store_err(
                    dir,
                    format!("{}: run_id `{}` is not an integer", d.file(), r[0]),
                )
            })?;
            by.entry(id).or_default().push(r);
        }
        out.push((d, by));
    }
    Ok(out)
}

/// Checks the rows of `runs.csv` (ids already checked to be integers in the grid): each row's
/// grid point, seed and labels are those of its run id, its run id in the store's shard, and
/// (in a store with digests) its digest that of its fields and its rows in `tables`.
pub(super) fn check_rows(
    dir: &Path,
    info: &StoreInfo,
    runs: &[Vec<String>],
    tables: &[(Detail, &[Vec<String>])],
) -> Result<Integrity> {
    let by_run = detail_by_run(dir, tables)?;
    let axes = info.axes.len();
    let seeds = u64::from(info.seeds);
    for r in runs {
        let id: u64 = r[0].parse().expect("ids checked before");
        let at = |what: String| {
            store_err(
                dir,
                format!("runs.csv, run_id {id}: {what}; {}", fix_row(dir, id)),
            )
        };
        let (g, seed) = (id / seeds, info.first_seed + id % seeds);
        if r[1] != g.to_string() {
            return Err(at(format!(
                "grid is {} but run {id} is grid point {g} ({seeds} seeds per point)",
                r[1]
            )));
        }
        if r[2] != seed.to_string() {
            return Err(at(format!(
                "seed is {} but run {id} has seed {seed} (first seed {}, {seeds} seeds per point)",
                r[2], info.first_seed
            )));
        }
        for ((a, want), found) in info.axes.iter().zip(labels(info, g)).zip(&r[3..3 + axes]) {
            if found != want {
                return Err(at(format!(
                    "{} is {found} but grid point {g} has {want}",
                    a.key
                )));
            }
        }
        if let Some(s) = info.shard.filter(|s| id % s.count != s.index) {
            return Err(at(format!("the run is not in the store's shard {s}")));
        }
        if !info.carries_digests() {
            continue;
        }
        let end = r.len() - 2;
        let detail: Vec<(Detail, Vec<Vec<String>>)> = by_run
            .iter()
            .map(|(d, by)| {
                let rows = by.get(&id).map_or_else(Vec::new, |v| {
                    v.iter().map(|&row| row.clone()).collect::<Vec<_>>()
                });
                (*d, rows)
            })
            .collect();
        let want = run_digest(&info.spec_hash, &r[..end], &detail);
        if r[end] != want {
            let files: Vec<&str> = std::iter::once("runs.csv")
                .chain(tables.iter().map(|(d, _)| d.file()))
                .collect();
            return Err(at(format!(
                "its digest {} does not match its values ({} hash to {want}): a value in {} was \
                 changed after the run was written",
                short(&r[end]),
                if tables.is_empty() {
                    "they"
                } else {
                    "they and its per-iteration rows"
                },
                files.join(" or ")
            )));
        }
    }
    Ok(if info.carries_digests() {
        Integrity::Verified
    } else {
        Integrity::Unverified
    })
}

/// The first 16 characters of a digest (a hand-edited one may be anything: cut by characters).
fn short(d: &str) -> String {
    let s: String = d.chars().take(16).collect();
    if s.len() < d.len() {
        format!("{s}…")
    } else {
        s
    }
}

/// How a row that does not check out is repaired.
fn fix_row(dir: &Path, id: u64) -> String {
    format!(
        "restore runs.csv from a copy, or delete the row of run {id} and run it again with \
         `ceslam study SPEC --out {} --resume`",
        dir.display()
    )
}
