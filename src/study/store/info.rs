//! `study.json`: what a store holds ([`StoreInfo`]), read and checked against the spec.

use std::collections::BTreeMap;
use std::path::Path;

use serde::{Deserialize, Serialize};

use super::super::runs::metric_names;
use super::super::spec::{StudyKind, StudySpec, FORMAT};
use super::integrity::{check_info, check_info_text, info_digests, DIGEST_COLUMN};
use super::{store_err, store_err_from};
use crate::error::{Error, Result};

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

/// One named arm as recorded in `study.json`: its name (its value on the `arm` axis) and the
/// configuration keys it sets, with their values' labels (as the CSV files write values).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct ArmInfo {
    /// The arm's name.
    pub name: String,
    /// Dotted key → value label, e.g. `"planner.samples": "16"`.
    pub set: BTreeMap<String, String>,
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
    /// The grid's axes (with arms, the `arm` axis first, valued by the arms' names).
    pub axes: Vec<AxisInfo>,
    /// The named arms and the keys each sets (absent in stores of specs without arms, and in
    /// stores made before arms existed).
    #[serde(default, skip_serializing_if = "Vec::is_empty")]
    pub arms: Vec<ArmInfo>,
    /// Metric columns of `runs.csv`.
    pub metrics: Vec<String>,
    /// Sector stores: whether the store keeps `costs.csv` and `distribution.csv` (the sorted
    /// costs, μ and σ of every CE iteration). Absent (`false`) in stores made before those
    /// files existed, which go on without them when resumed.
    #[serde(default, skip_serializing_if = "is_false")]
    pub ce_detail: bool,
    /// Confidence level of the t intervals in `aggregate.csv` and the figures (the spec's
    /// `confidence`; 0.95 in stores made before the key existed).
    #[serde(default = "default_confidence")]
    pub confidence: f64,
    /// The spec file's path when the store was made.
    pub spec_path: String,
    /// The spec's text.
    pub spec_text: String,
    /// What the hash covers (the base configuration, axes, arms, seeds, kind, backend,
    /// precision).
    pub identity: serde_json::Value,
    /// Key → SHA-256 of the key's value, for every other key of `study.json`
    /// ([`super::integrity`]). Present in stores whose `runs.csv` rows carry a digest; absent in
    /// stores made before digests existed, which are read as unverified and go on without them.
    #[serde(default, skip_serializing_if = "BTreeMap::is_empty")]
    pub digests: BTreeMap<String, String>,
}

fn default_confidence() -> f64 {
    super::super::stats::DEFAULT_CONFIDENCE
}

fn is_false(b: &bool) -> bool {
    !*b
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
                    values: a
                        .values
                        .iter()
                        .map(super::super::spec::value_label)
                        .collect(),
                })
                .collect(),
            arms: spec
                .arms
                .iter()
                .map(|a| ArmInfo {
                    name: a.name.clone(),
                    set: a
                        .set
                        .iter()
                        .map(|(k, v)| (k.clone(), super::super::spec::value_label(v)))
                        .collect(),
                })
                .collect(),
            metrics: metric_names(spec.kind)
                .iter()
                .map(|s| s.to_string())
                .collect(),
            ce_detail: spec.kind == StudyKind::Sector,
            confidence: spec.confidence,
            spec_path: spec.path.display().to_string(),
            spec_text: spec.text.clone(),
            identity: spec.identity(),
            digests: BTreeMap::new(),
        }
        .sealed()
    }

    /// This description with its `digests` computed from its other fields.
    pub fn sealed(mut self) -> StoreInfo {
        self.digests.clear();
        let text = serde_json::to_string_pretty(&self).expect("info serialises");
        self.digests = info_digests(&text);
        self
    }

    /// Whether the store carries digests (in `study.json` and a `digest` column in `runs.csv`).
    pub fn carries_digests(&self) -> bool {
        !self.digests.is_empty()
    }

    /// `study.json`'s text.
    pub fn json(&self) -> String {
        serde_json::to_string_pretty(self).expect("info serialises") + "\n"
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
        if self.carries_digests() {
            h.push(DIGEST_COLUMN.into());
        }
        h.push("wall_s".into());
        h
    }
}

/// Reads and checks `study.json` of the store `dir`: its digests (where it has them) and the
/// agreement of its counts ([`super::integrity`]).
pub(super) fn read_info(dir: &Path) -> Result<StoreInfo> {
    let path = dir.join("study.json");
    if !path.exists() {
        return Err(store_err(dir, "not a study store (no study.json)"));
    }
    let text = std::fs::read_to_string(&path)
        .map_err(|e| Error::io(format!("cannot read {}", path.display()), e))?;
    check_info_text(dir, &text)?;
    let info: StoreInfo = serde_json::from_str(&text)
        .map_err(|e| store_err_from(dir, "study.json is not a store description", e))?;
    if info.format != FORMAT {
        return Err(store_err(
            dir,
            format!(
                "store format {}; this tool reads format {FORMAT}",
                info.format
            ),
        ));
    }
    check_info(dir, &info)?;
    Ok(info)
}

/// Refuses the store `dir` (described by `found`) unless it comes from the spec `want` describes,
/// naming the identity fields that changed.
pub(super) fn refuse_foreign(dir: &Path, found: &StoreInfo, want: &StoreInfo) -> Result<()> {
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
