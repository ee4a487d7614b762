//! The results store: one folder per study (or shard).
//!
//! - `study.json`: format version, spec hash, the spec's text and identity, grid size, axes,
//!   metric names, shard, and the digest of each of these ([`integrity`]). Written once,
//!   atomically, when the store is made.
//! - `runs.csv`: one row per finished run, appended and `fsync`ed whole; its `digest` column
//!   covers the row (`wall_s` aside) and the run's per-iteration rows. A row is the commit of
//!   its run: a run whose row is not complete did not happen. On resume a torn last line (a
//!   kill in the middle of a write) is cut off, finished ids are skipped and earlier rows are
//!   left as they are, byte for byte. Once every run of the store is present the file is
//!   rewritten sorted by run id (atomically, by rename; the rows themselves do not change).
//! - `history.csv`, `costs.csv`, `distribution.csv` (sector studies, [`Detail`]): per CE
//!   iteration its summary, its sorted costs and its sampling distribution (μ, σ per box),
//!   keyed by `run_id`, written before the run's row in `runs.csv`; rows of uncommitted runs
//!   are dropped on resume.
//! - `aggregate.csv`: per grid point and metric, n, mean, std and the t interval at the spec's
//!   `confidence` (95% by default; the column names say the level), computed
//!   from `runs.csv` once the store is complete. `wall_s` is not aggregated.
//!
//! One job per file: [`info`] is `study.json` (and the spec check on resume), [`rows`] reads and
//! writes the CSV tables, [`append`] is the open store that runs are appended to, [`aggregate`]
//! computes `aggregate.csv`, [`merge`](mod@merge) joins shard stores, [`integrity`] computes
//! and checks the digests. The atomic writes, the empty-folder test and the lock are
//! [`crate::fsio`]'s, shared with the run folder.
//!
//! Every reader checks what it reads ([`StoreData::read`], [`Store::open`] on resume): a row or
//! a key of `study.json` that does not check out is refused, naming it. Stores written before
//! digests existed are read as [`Integrity::Unverified`] and the reader says so.

pub mod aggregate;
pub mod append;
pub mod info;
pub mod integrity;
pub mod merge;
pub mod rows;

use std::path::Path;

use crate::error::{Error, Result};
use crate::fsio::{self, Lock, Vacancy};

pub use aggregate::{aggregate_csv, aggregate_header};
pub use append::Store;
pub use info::{ArmInfo, AxisInfo, Shard, StoreInfo};
pub use integrity::Integrity;
pub use merge::{merge, MergeReport};
pub use rows::{csv_line, history_header, Detail, StoreData};

/// An [`Error::Store`] about the store `dir`.
fn store_err(dir: &Path, message: impl Into<String>) -> Error {
    Error::Store {
        path: dir.to_path_buf(),
        message: message.into(),
        source: None,
    }
}

/// An [`Error::Store`] about the store `dir` caused by the csv or serde_json error `source`.
fn store_err_from(
    dir: &Path,
    message: impl Into<String>,
    source: impl Into<crate::error::Source>,
) -> Error {
    Error::Store {
        path: dir.to_path_buf(),
        message: message.into(),
        source: Some(source.into()),
    }
}

/// Refuses `dir` as the folder of a new store unless [`fsio::vacancy`] finds it absent, empty or
/// holding only leftovers of an interrupted write; `taken` is the error's message otherwise.
fn require_vacant(dir: &Path, taken: &str) -> Result<()> {
    match fsio::vacancy(dir)? {
        Vacancy::Taken if dir.exists() && !dir.is_dir() => {
            Err(store_err(dir, "exists and is not a folder"))
        }
        Vacancy::Taken => Err(store_err(dir, taken)),
        Vacancy::Absent | Vacancy::Empty | Vacancy::Leftovers => Ok(()),
    }
}

/// The lock of the store folder `dir`, made if needed ([`fsio::create_locked`]).
fn lock_store(dir: &Path) -> Result<Lock> {
    fsio::create_locked(dir, &format!("the study store {}", dir.display()))
}

/// Reads and checks the study store `dir` ([`StoreData::read`]): an error naming what does not
/// check out, else whether its digests were verified.
pub fn verify_store(dir: &Path) -> Result<Integrity> {
    StoreData::read(dir).map(|d| d.integrity)
}
