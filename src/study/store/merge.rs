//! `ceslam study merge`: shard stores joined into one.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use super::info::refuse_foreign;
use super::rows::{id_of, table, write_sorted, Detail, StoreData};
use super::{lock_new, store_err};
use crate::error::Result;
use crate::fsio::write_atomic;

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
    }
    let mut owner: BTreeMap<u64, &Path> = BTreeMap::new();
    let mut runs = Vec::new();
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
    }
    let _lock = lock_new(out, "the merge target must not exist or be empty")?;
    let mut info = base.clone();
    info.shard = None;
    let mut data = StoreData::without_detail(out, info, runs);
    for &d in Detail::of(&data.info) {
        let rows = data.rows_mut(d);
        for s in &stores {
            rows.extend(s.rows(d).iter().cloned());
        }
    }
    let json = serde_json::to_string_pretty(&data.info).expect("info serialises") + "\n";
    write_atomic(&out.join("study.json"), json.as_bytes())?;
    let missing = data.info.runs - data.runs.len() as u64;
    if missing == 0 {
        write_sorted(&data)?;
    } else {
        let mut r = data.runs.clone();
        r.sort_by_key(|r| id_of(r));
        write_atomic(&out.join("runs.csv"), &table(&data.info.runs_header(), &r))?;
        for &d in Detail::of(&data.info) {
            write_atomic(&out.join(d.file()), &table(&d.header(), data.rows(d)))?;
        }
    }
    Ok(MergeReport {
        runs: data.runs.len() as u64,
        missing,
    })
}
