//! `ceslam study merge`: shard stores joined into one.
//!
//! The inputs are read and checked first ([`StoreData::read`]: digests, run ids, seeds; an
//! input a live study still writes is refused). The merged store is then built beside the
//! target, in `.<NAME>.merging/store` under the lock `.<NAME>.merging/.lock`, and renamed to
//! `<NAME>` once whole: a merge killed or failed midway leaves the target as it was, and the
//! same merge run again takes the stale lock, clears what the first left and builds anew.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::info::refuse_foreign;
use super::integrity::Integrity;
use super::rows::{id_of, table, write_sorted, Detail, StoreData};
use super::{lock_store, store_err, store_err_from};
use crate::error::{Error, Result};
use crate::fsio::{self, io_err, write_atomic, Vacancy, LOCK_NAME};

/// What a merge produced.
#[derive(Clone, Debug, PartialEq)]
pub struct MergeReport {
    /// Runs in the merged store.
    pub runs: u64,
    /// Runs of the study still missing.
    pub missing: u64,
    /// Inputs written before stores carried digests, whose values could not be verified (the
    /// merged store then carries none either).
    pub unverified: Vec<PathBuf>,
}

/// Reads and checks the input `dir`, refusing it while a live process holds its lock.
fn read_input(dir: &Path) -> Result<StoreData> {
    let lock = dir.join(LOCK_NAME);
    if let Some(holder) = fsio::lock_holder(&lock)? {
        return Err(Error::Locked {
            what: format!(
                "the study store {} (a merge input whose runs are still being written; merge it \
                 once that study has stopped)",
                dir.display()
            ),
            holder,
            path: lock,
        });
    }
    StoreData::read(dir)
}

/// Refuses inputs of different specs, of different layouts, and runs present in more than one
/// input; returns every input's runs.
fn join_runs(stores: &[StoreData]) -> Result<Vec<Vec<String>>> {
    let base = &stores[0].info;
    for s in &stores[1..] {
        if s.info.spec_hash != base.spec_hash {
            let mut want = base.clone();
            want.shard = s.info.shard;
            refuse_foreign(&s.dir, &s.info, &want)?;
        }
        if s.info.ce_detail != base.ce_detail {
            return Err(store_err(
                &s.dir,
                format!(
                    "{} costs.csv and distribution.csv but {} does{}; merge stores made by one version of ceslam",
                    if s.info.ce_detail { "keeps" } else { "lacks" },
                    stores[0].dir.display(),
                    if base.ce_detail { "" } else { " not" }
                ),
            ));
        }
        if s.info.carries_digests() != base.carries_digests() {
            return Err(store_err(
                &s.dir,
                format!(
                    "{} digests but {} does{}; merge stores made by one version of ceslam (or \
                     resume the older shard's study with the current ceslam into a new store)",
                    if s.info.carries_digests() {
                        "carries"
                    } else {
                        "lacks"
                    },
                    stores[0].dir.display(),
                    if base.carries_digests() { "" } else { " not" }
                ),
            ));
        }
    }
    let mut owner: BTreeMap<u64, &Path> = BTreeMap::new();
    let mut runs = Vec::new();
    for s in stores {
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
    }
    Ok(runs)
}

/// The folder the merge into `out` is built in: `.<NAME>.merging` beside `out`.
fn staging_of(out: &Path) -> Result<PathBuf> {
    let name = out.file_name().filter(|n| !n.is_empty()).ok_or_else(|| {
        store_err(
            out,
            "the merge target must name a folder, e.g. studies/merged",
        )
    })?;
    Ok(fsio::parent_of(out).join(format!(".{}.merging", name.to_string_lossy())))
}

/// Refuses a target that holds anything but leftovers, saying how to go on.
fn refuse_taken(out: &Path) -> Result<()> {
    fsio::refuse_symlink(out)?;
    if fsio::vacancy(out)? != Vacancy::Taken {
        return Ok(());
    }
    if out.exists() && !out.is_dir() {
        return Err(store_err(
            out,
            "the merge target exists and is not a folder",
        ));
    }
    let shown = out.display();
    Err(store_err(
        out,
        if out.join("study.json").exists() {
            format!(
                "the merge target already holds a study store (an older ceslam killed in the \
                 middle of a merge leaves one); nothing is overwritten. To merge again, remove it \
                 (`rm -r {shown}`) and run the same merge; to keep its runs, finish it with \
                 `ceslam study SPEC --out {shown} --resume`; or choose another --out"
            )
        } else {
            "the merge target must not exist or be empty; nothing is overwritten, choose another \
             --out"
                .to_string()
        },
    ))
}

/// Moves the merged store `built` to `out`: leftovers there (`*.tmp`, a stale lock) are
/// cleared under `out`'s lock first; the rename fails, leaving `out` as it is, if anything
/// else appeared there meanwhile.
fn place(built: &Path, out: &Path) -> Result<()> {
    refuse_taken(out)?;
    if fsio::vacancy(out)? == Vacancy::Leftovers {
        let lock = lock_store(out)?;
        fsio::clear_leftovers(out)?;
        drop(lock);
    }
    std::fs::rename(built, out).map_err(|e| io_err("rename the merged store to", out, e))?;
    fsio::sync_dir(fsio::parent_of(out))
}

/// Writes the merged store of `stores` (their `runs`) into the empty folder `dir`.
fn build(dir: &Path, stores: &[StoreData], runs: Vec<Vec<String>>) -> Result<u64> {
    let mut info = stores[0].info.clone();
    info.shard = None;
    if info.carries_digests() {
        info = info.sealed();
    }
    let mut data = StoreData::without_detail(dir, info, runs);
    for &d in Detail::of(&data.info) {
        let rows = data.rows_mut(d);
        for s in stores {
            rows.extend(s.rows(d).iter().cloned());
        }
    }
    write_atomic(&dir.join("study.json"), data.info.json().as_bytes())?;
    let missing = data.info.runs - data.runs.len() as u64;
    if missing == 0 {
        write_sorted(&data)?;
    } else {
        let mut r = data.runs.clone();
        r.sort_by_key(|r| id_of(r));
        write_atomic(&dir.join("runs.csv"), &table(&data.info.runs_header(), &r))?;
        for &d in Detail::of(&data.info) {
            write_atomic(&dir.join(d.file()), &table(&d.header(), data.rows(d)))?;
        }
    }
    Ok(missing)
}

/// Joins shard stores into one store at `out` (which must not exist or be empty). Refuses
/// stores that do not check out, stores of different specs, an input a live study still
/// writes, and runs present in more than one store.
pub fn merge(out: &Path, inputs: &[PathBuf]) -> Result<MergeReport> {
    if inputs.is_empty() {
        return Err(store_err(out, "merge needs at least one store"));
    }
    let stores: Vec<StoreData> = inputs
        .iter()
        .map(|p| read_input(p))
        .collect::<Result<_>>()?;
    let runs = join_runs(&stores)?;
    let staging = staging_of(out)?;
    refuse_taken(out)?;
    let lock = fsio::create_locked(&staging, &format!("the merge into {}", out.display()))?;
    let built = staging.join("store");
    let n = runs.len() as u64;
    let result: Result<u64> = (|| {
        // What a merge killed midway left: this merge holds the lock now, so it is stale.
        if std::fs::symlink_metadata(&built).is_ok() {
            std::fs::remove_dir_all(&built).map_err(|e| io_err("remove", &built, e))?;
        }
        std::fs::create_dir(&built).map_err(|e| io_err("create", &built, e))?;
        fsio::sync_dir(&staging)?;
        let missing = build(&built, &stores, runs)?;
        place(&built, out)?;
        Ok(missing)
    })();
    let missing = result.map_err(|e| {
        store_err_from(
            out,
            format!(
                "the merge stopped before the merged store was complete; {} is as it was. Run \
                 the same merge again once the cause is fixed (it clears {} and starts over)",
                out.display(),
                staging.display()
            ),
            e,
        )
    })?;
    drop(lock);
    // Removed once empty; another merge into `out` may hold it by now, then it stays.
    let _ = std::fs::remove_dir(&staging);
    Ok(MergeReport {
        runs: n,
        missing,
        unverified: stores
            .iter()
            .filter(|s| s.integrity == Integrity::Unverified)
            .map(|s| s.dir.clone())
            .collect(),
    })
}
