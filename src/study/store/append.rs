//! The open store that a study's runs are appended to: made new or resumed, locked, each run
//! committed by its `runs.csv` row.

use std::collections::BTreeSet;
use std::fs::{File, OpenOptions};
use std::io::Write as _;
use std::path::{Path, PathBuf};

use super::super::runs::{format_metric, RunResult};
use super::super::spec::StudySpec;
use super::info::{read_info, refuse_foreign, Shard, StoreInfo};
use super::integrity::{check_rows, run_digest, Integrity};
use super::rows::{
    check_ids, csv_line, drop_repeats, read_rows, table, write_sorted, Detail, StoreData,
};
use super::{lock_store, require_vacant, store_err};
use crate::error::Result;
use crate::fsio::{self, io_err, write_atomic, Lock};

/// An open store that runs are appended to.
pub struct Store {
    dir: PathBuf,
    info: StoreInfo,
    done: BTreeSet<u64>,
    runs: File,
    /// The per-iteration tables of a sector store, open for appending.
    details: Vec<(Detail, File)>,
    /// Whether the store's digests were checked when it was opened.
    integrity: Integrity,
    /// Held while the store is open: a second process on the same store is refused.
    _lock: Lock,
}

/// What a folder with something else in it but no `study.json` is told.
const NOT_A_STORE: &str = "the folder is not empty and holds no study.json; nothing is overwritten";

/// What an existing store opened without `resume` is told.
const EXISTS: &str =
    "a store is already there; pass --resume to continue it, or choose another --out";

/// Refuses an existing store without `resume`, and (without a `study.json`) a folder that is
/// not vacant.
fn check_target(dir: &Path, resume: bool) -> Result<()> {
    if dir.join("study.json").exists() {
        return if resume {
            Ok(())
        } else {
            Err(store_err(dir, EXISTS))
        };
    }
    require_vacant(dir, NOT_A_STORE)
}

/// Opens `path` for appending after cutting it to `len` bytes; writes `header` if empty. A
/// symbolic link at `path` is refused ([`fsio::open_nofollow`]), never cut or appended to.
fn open_append(path: &Path, len: u64, header: &[String]) -> Result<File> {
    let f = fsio::open_nofollow(
        OpenOptions::new()
            .create(true)
            .truncate(false)
            .read(true)
            .write(true),
        path,
        "open",
    )?;
    f.set_len(len).map_err(|e| io_err("truncate", path, e))?;
    let mut f = fsio::open_nofollow(OpenOptions::new().append(true), path, "open")?;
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
        let mut info = StoreInfo::new(spec, shard);
        // Checked before anything is made (nothing is created in a folder that is refused),
        // and again under the lock (another process may have made the store meanwhile).
        check_target(dir, resume)?;
        let lock = lock_store(dir)?;
        if !dir.join("study.json").exists() {
            check_target(dir, resume)?;
            // A kill while the store was made leaves only `study.json.tmp`: a new store.
            fsio::clear_leftovers(dir)?;
            write_atomic(&dir.join("study.json"), info.json().as_bytes())?;
        } else {
            if !resume {
                return Err(store_err(dir, EXISTS));
            }
            let found = read_info(dir)?;
            refuse_foreign(dir, &found, &info)?;
            // A store made before `costs.csv` and `distribution.csv`, or before digests, goes
            // on without them.
            info.ce_detail = found.ce_detail;
            info.digests = found.digests;
            if found.shard != shard {
                let show =
                    |s: Option<Shard>| s.map_or("the whole study".into(), |s| format!("shard {s}"));
                return Err(store_err(
                    dir,
                    format!("the store holds {}, not {}", show(found.shard), show(shard)),
                ));
            }
        }
        let (mut len, rows) = read_rows(dir, "runs.csv", &info.runs_header())?;
        let repaired = drop_repeats(dir, &rows)?;
        let done = check_ids(dir, &info, &repaired)?;
        let mut tables = Vec::new();
        for &d in Detail::of(&info) {
            let (dlen, drows) = read_rows(dir, d.file(), &d.header())?;
            // Rows of committed runs, each once (a store written by two processes before the
            // lock existed may hold a run's rows twice).
            let mut seen = BTreeSet::new();
            let kept: Vec<Vec<String>> = drows
                .iter()
                .filter(|r| r[0].parse().is_ok_and(|id| done.contains(&id)))
                .filter(|r| seen.insert(r.to_vec()))
                .cloned()
                .collect();
            tables.push((d, dlen, kept.len() == drows.len(), kept));
        }
        // Checked before anything is repaired: a store that does not check out is left as it is.
        let view: Vec<(Detail, &[Vec<String>])> = tables
            .iter()
            .map(|(d, _, _, k)| (*d, k.as_slice()))
            .collect();
        let integrity = check_rows(dir, &info, &repaired, &view)?;
        if repaired.len() != rows.len() {
            let bytes = table(&info.runs_header(), &repaired);
            write_atomic(&dir.join("runs.csv"), &bytes)?;
            len = bytes.len() as u64;
        }
        let runs = open_append(&dir.join("runs.csv"), len, &info.runs_header())?;
        let mut details = Vec::new();
        for (d, dlen, unchanged, kept) in tables {
            let path = dir.join(d.file());
            let len = if unchanged {
                dlen
            } else {
                let bytes = table(&d.header(), &kept);
                write_atomic(&path, &bytes)?;
                bytes.len() as u64
            };
            details.push((d, open_append(&path, len, &d.header())?));
        }
        Ok(Store {
            dir: dir.to_path_buf(),
            info,
            done,
            runs,
            details,
            integrity,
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

    /// Whether the store's digests were checked when it was opened ([`Integrity::Unverified`]:
    /// a store made before stores carried them, continued without them).
    pub fn integrity(&self) -> Integrity {
        self.integrity
    }

    /// Runs finished.
    pub fn done(&self) -> usize {
        self.done.len()
    }

    /// Appends a finished run (its per-iteration tables first, then its row, each `fsync`ed).
    pub fn append(&mut self, spec: &StudySpec, r: &RunResult) -> Result<()> {
        let (g, seed) = spec.run_of(r.id);
        let mut written = Vec::new();
        for (d, file) in &mut self.details {
            let rows: Vec<Vec<String>> = d
                .of_run(r)
                .iter()
                .map(|row| {
                    let mut fields = vec![r.id.to_string()];
                    fields.extend(row.iter().map(|v| format!("{v}")));
                    fields
                })
                .collect();
            let bytes: Vec<u8> = rows.iter().flat_map(|f| csv_line(f)).collect();
            let path = self.dir.join(d.file());
            file.write_all(&bytes)
                .and_then(|()| file.sync_data())
                .map_err(|e| io_err("write", &path, e))?;
            written.push((*d, rows));
        }
        let mut fields = vec![r.id.to_string(), g.to_string(), seed.to_string()];
        fields.extend(spec.labels(g));
        fields.extend(
            r.metrics
                .iter()
                .zip(&self.info.metrics)
                .map(|(&v, name)| format_metric(name, v)),
        );
        if self.info.carries_digests() {
            fields.push(run_digest(&self.info.spec_hash, &fields, &written));
        }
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
