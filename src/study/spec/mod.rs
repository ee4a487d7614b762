//! The study spec: a base configuration, named arms, sweep axes over configuration keys, a seed
//! count, a backend and the kind of run; its grid, run ids, shards and hash.
//!
//! The grid is the Cartesian product of the axes in the order the spec lists them, the first
//! axis varying slowest. Named arms (`[[arm]]` tables, each a name and the configuration keys
//! it sets) are the first, slowest axis, keyed [`ARM_KEY`] and valued by the arms' names; a
//! grid point's configuration is the base, then its arm's keys, then its sweep values. Grid
//! point `g` runs the seeds `first_seed .. first_seed + seeds` (the same seeds at every point,
//! so points are compared on common random numbers); run `id = g · seeds + s` has seed
//! `first_seed + s`. Shard `i/n` holds the runs with `id % n == i`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::config::keys::{
    config_of, get_path, get_path_mut, merge_tables, set_key, unknown_key_hint,
};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::eval::backend::Backend;
use crate::eval::cpu::Precision;

mod raw;
#[cfg(test)]
mod tests;

use raw::{axis_values, overlaps, raw_arms, RawSpec};

/// Version of the store layout written into `study.json`.
pub const FORMAT: u32 = 1;

/// Largest spec file read, in bytes.
pub const MAX_SPEC_BYTES: u64 = 4 << 20;

/// Largest number of values of one sweep axis.
pub const MAX_AXIS_VALUES: u64 = 100_000;

/// Largest number of grid points (each is validated before anything runs).
pub const MAX_GRID_POINTS: u64 = 100_000;

/// Largest `seeds`.
pub const MAX_SEEDS: u32 = 1_000_000;

/// Largest number of runs of a study (grid points × seeds; the store keeps a set of run ids).
pub const MAX_RUNS: u64 = 10_000_000;

/// The key of the arms' axis (the first axis of a spec with `[[arm]]` tables; its column in
/// `runs.csv` and `aggregate.csv`).
pub const ARM_KEY: &str = "arm";

/// What each run of a study is.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum StudyKind {
    /// A whole mission and its uncontrolled twin (`ceslam run`).
    Mission,
    /// One sector's CE plan after the recognition orbits, with its cost history.
    Sector,
}

impl std::fmt::Display for StudyKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            StudyKind::Mission => "mission",
            StudyKind::Sector => "sector",
        })
    }
}

/// One sweep axis: a configuration key and the values it takes.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Axis {
    /// Dotted key, e.g. `planner.candidates` or `filter.measurement_sigma[1]`.
    pub key: String,
    /// Its values, in grid order.
    pub values: Vec<toml::Value>,
}

/// One named arm: the configuration keys it sets over the base.
#[derive(Clone, Debug, PartialEq, Serialize)]
pub struct Arm {
    /// Its name (letters, digits and `_ . + -`): its value on the [`ARM_KEY`] axis.
    pub name: String,
    /// The dotted keys it sets (`key[i]` elements included) and their values, made the key's
    /// type as `--set` makes them (an integer where a number is wanted), in the order of the
    /// `set` table (by key; no two keys of an arm write the same value, so the order does not
    /// matter).
    #[serde(serialize_with = "set_as_table")]
    pub set: Vec<(String, toml::Value)>,
}

fn set_as_table<S: serde::Serializer>(
    set: &[(String, toml::Value)],
    s: S,
) -> std::result::Result<S::Ok, S::Error> {
    s.collect_map(set.iter().map(|(k, v)| (k, v)))
}

/// A parsed and validated study spec.
#[derive(Clone, Debug)]
pub struct StudySpec {
    /// The spec file (names it in errors).
    pub path: PathBuf,
    /// The spec's text as read.
    pub text: String,
    /// Whole missions or single sector plans.
    pub kind: StudyKind,
    /// Seeds per grid point.
    pub seeds: u32,
    /// The first seed.
    pub first_seed: u64,
    /// Evaluator backend.
    pub backend: Backend,
    /// Arithmetic of the CPU evaluator.
    pub precision: Precision,
    /// Sector kind: the sector planned, numbered from the mission's start as in `sectors.csv`
    /// (one of the first optimisation orbit's); `None`: the first planned sector.
    pub sector: Option<u32>,
    /// The base configuration (base file, then `[config]`), as TOML.
    pub base: toml::Value,
    /// The grid's axes: the arms' axis ([`ARM_KEY`], the arms' names) first when the spec
    /// has arms, then the sweep axes.
    pub axes: Vec<Axis>,
    /// The named arms, in the spec's order (empty without `[[arm]]` tables).
    pub arms: Vec<Arm>,
    /// Each arm's configuration: the base with the arm's keys set (parallel to `arms`).
    arm_bases: Vec<toml::Value>,
    /// Confidence level of the t intervals of `aggregate.csv` and the figures' bands
    /// (`0 < confidence < 1`, default [`super::stats::DEFAULT_CONFIDENCE`]).
    pub confidence: f64,
}

/// What the spec hash covers: everything that decides a run's results.
#[derive(Serialize)]
struct Identity<'a> {
    format: u32,
    kind: StudyKind,
    seeds: u32,
    first_seed: u64,
    backend: Backend,
    precision: &'a str,
    sector: u32,
    base: String,
    axes: &'a [Axis],
    /// Left out at the default, so stores made before the key existed keep their hash.
    #[serde(skip_serializing_if = "is_default_confidence")]
    confidence: f64,
    /// Left out without arms, so specs without arms keep their hash.
    #[serde(skip_serializing_if = "<[Arm]>::is_empty")]
    arms: &'a [Arm],
}

fn is_default_confidence(c: &f64) -> bool {
    *c == super::stats::DEFAULT_CONFIDENCE
}

impl StudySpec {
    /// Reads a spec file.
    pub fn from_file(path: &Path) -> Result<StudySpec> {
        let text = crate::fsio::read_text_limited(path, "study spec", MAX_SPEC_BYTES)?;
        StudySpec::parse(&text, path)
    }

    /// Reads a spec file and applies `--set key=value` assignments to its base configuration
    /// (after `base` and `[config]`; a swept key cannot be set).
    pub fn from_file_with_sets(path: &Path, sets: &[String]) -> Result<StudySpec> {
        let text = crate::fsio::read_text_limited(path, "study spec", MAX_SPEC_BYTES)?;
        StudySpec::parse_with_sets(&text, path, sets)
    }

    /// Parses spec text; `path` names it in errors and anchors a relative `base`.
    pub fn parse(text: &str, path: &Path) -> Result<StudySpec> {
        StudySpec::parse_with_sets(text, path, &[])
    }

    /// [`StudySpec::parse`], then `--set` assignments on the base configuration.
    pub fn parse_with_sets(text: &str, path: &Path, sets: &[String]) -> Result<StudySpec> {
        let err = |message: String| Error::Spec {
            path: path.to_path_buf(),
            message,
            source: None,
        };
        let raw: RawSpec = toml::from_str(text).map_err(|e| Error::Spec {
            path: path.to_path_buf(),
            message: crate::config::toml_key(text, &e)
                .map_or("not a study spec".into(), |k| format!("key `{k}`")),
            source: Some(Box::new(e)),
        })?;
        if !(1..=MAX_SEEDS).contains(&raw.seeds) {
            return Err(err(format!(
                "`seeds` = {}; allowed: an integer from 1 to {MAX_SEEDS}",
                raw.seeds
            )));
        }
        if !(raw.confidence > 0.0 && raw.confidence < 1.0) {
            return Err(err(format!(
                "`confidence` = {}; allowed: a level strictly between 0 and 1, e.g. 0.95 for 95% intervals",
                raw.confidence
            )));
        }
        let precision = match raw.precision.as_str() {
            "f64" => Precision::F64,
            "f32" => Precision::F32,
            other => {
                return Err(err(format!(
                    "`precision` = \"{other}\"; allowed: \"f64\" or \"f32\""
                )))
            }
        };
        let mut base = toml::Value::try_from(Config::default()).expect("configuration serialises");
        if let Some(file) = &raw.base {
            let file_path = path.parent().unwrap_or(Path::new(".")).join(file);
            let config = Config::from_file(&file_path)?;
            base = toml::Value::try_from(config).expect("configuration serialises");
        }
        merge_tables(&mut base, &toml::Value::Table(raw.config.clone()));
        let full = Config::default().to_value();
        let mut arms = raw_arms(&raw.arm, &full).map_err(&err)?;
        for a in &raw.sweep {
            if a.key == ARM_KEY {
                return Err(err(format!(
                    "sweep key `{ARM_KEY}` is the arms' axis; allowed: configuration keys (name arms with [[arm]] tables, `name` and `set`)"
                )));
            }
            for arm in &arms {
                if let Some((k, _)) = arm.set.iter().find(|(k, _)| overlaps(k, &a.key)) {
                    return Err(err(format!(
                        "`{k}` is set by arm `{}` and swept (sweep key `{}`); allowed: a key either set by arms or swept, not both",
                        arm.name, a.key
                    )));
                }
            }
        }
        for assignment in sets {
            let key = set_key(&mut base, &full, assignment)?;
            if raw.sweep.iter().any(|a| a.key == key) {
                return Err(err(format!(
                    "--set {assignment}: `{key}` is a sweep key of the spec; allowed: keys the spec does not sweep"
                )));
            }
            for arm in &arms {
                if let Some((k, _)) = arm.set.iter().find(|(k, _)| overlaps(k, &key)) {
                    return Err(err(format!(
                        "--set {assignment}: `{k}` is set by arm `{}`; allowed: keys the spec's arms do not set and the spec does not sweep",
                        arm.name
                    )));
                }
            }
        }
        // The base configuration must be valid on its own (each grid point is checked below).
        config_of(&base, &format!("{} [config]", path.display()))?;
        let last_seed = raw.first_seed.checked_add(u64::from(raw.seeds) - 1);
        if last_seed.is_none_or(|s| s > crate::config::MAX_SEED) {
            return Err(err(format!(
                "`first_seed` = {}; allowed: first_seed + seeds − 1 <= {} (2^63 − 1, the largest seed)",
                raw.first_seed,
                crate::config::MAX_SEED
            )));
        }
        let mut axes = Vec::new();
        if !arms.is_empty() {
            axes.push(Axis {
                key: ARM_KEY.to_string(),
                values: arms
                    .iter()
                    .map(|a| toml::Value::String(a.name.clone()))
                    .collect(),
            });
        }
        for a in &raw.sweep {
            let values = axis_values(a).map_err(&err)?;
            if a.key == "seed" {
                return Err(err(
                    "sweep key `seed`: seeds are set by `seeds` and `first_seed`".into(),
                ));
            }
            if axes.iter().any(|b: &Axis| b.key == a.key) {
                return Err(err(format!("sweep key `{}` appears twice", a.key)));
            }
            if get_path(&base, &a.key).is_none() {
                // A key left out of the written configuration at its default (the risk and
                // replanning keys) is still a key: its default comes from the template.
                let full: toml::Value =
                    toml::from_str(&crate::config::default_toml()).expect("the template parses");
                if let (Some(v), Some((section, key))) =
                    (get_path(&full, &a.key), a.key.split_once('.'))
                {
                    let mut inner = toml::Table::new();
                    inner.insert(key.to_string(), v.clone());
                    let mut outer = toml::Table::new();
                    outer.insert(section.to_string(), toml::Value::Table(inner));
                    merge_tables(&mut base, &toml::Value::Table(outer));
                }
            }
            if get_path(&base, &a.key).is_none() {
                return Err(err(format!(
                    "sweep key `{}` is not a configuration key{}",
                    a.key,
                    unknown_key_hint(&a.key, &full, &["seed"])
                )));
            }
            axes.push(Axis {
                key: a.key.clone(),
                values,
            });
        }
        // Each arm's configuration: the base (with the swept keys it lacked added above), then
        // the arm's keys, as `--set` writes them; each value is kept as the key's type.
        let mut arm_bases = Vec::with_capacity(arms.len());
        for arm in &mut arms {
            let mut v = base.clone();
            for (key, value) in &mut arm.set {
                set_key(&mut v, &full, &format!("{key}={value}"))
                    .map_err(|e| err(format!("arm `{}`: {}", arm.name, e.report())))?;
                *value = get_path(&v, key).expect("set above").clone();
            }
            arm_bases.push(v);
        }
        let grid = axes
            .iter()
            .try_fold(1u64, |g, a| g.checked_mul(a.values.len() as u64));
        let grid_text = axes
            .iter()
            .map(|a| a.values.len().to_string())
            .collect::<Vec<_>>()
            .join(" × ");
        if grid.is_none_or(|g| g > MAX_GRID_POINTS) {
            return Err(err(format!(
                "the sweep has {grid_text} = {} grid points; allowed: at most {MAX_GRID_POINTS}",
                grid.map_or("more than 2^64".into(), |g| g.to_string())
            )));
        }
        let runs = grid.unwrap_or(0) * u64::from(raw.seeds);
        if runs > MAX_RUNS {
            return Err(err(format!(
                "{} grid points × `seeds` = {} gives {runs} runs; allowed: at most {MAX_RUNS}",
                grid.unwrap_or(0),
                raw.seeds
            )));
        }
        let spec = StudySpec {
            path: path.to_path_buf(),
            text: text.to_string(),
            kind: raw.kind,
            seeds: raw.seeds,
            first_seed: raw.first_seed,
            backend: raw.backend,
            precision,
            sector: raw.sector,
            base,
            axes,
            arms,
            arm_bases,
            confidence: raw.confidence,
        };
        // Every grid point must be a valid configuration before anything runs.
        for g in 0..spec.grid_points() {
            // With arms, the error names the grid point (so its arm): an arm's value may be
            // refused only in combination with a swept one.
            let c = spec.config(g, 0).map_err(|e| match spec.arms.is_empty() {
                true => e,
                false => err(format!(
                    "grid point {g} ({}): {}",
                    spec.point_text(g),
                    e.report()
                )),
            })?;
            if spec.kind == StudyKind::Sector {
                let sector = spec.planned_sector(&c);
                crate::mission::SectorStart::check(&c, sector).map_err(|e| {
                    err(format!(
                        "grid point {g}: `sector` = {sector}: {}",
                        e.report()
                    ))
                })?;
            }
        }
        Ok(spec)
    }

    /// The sector a sector study plans under `config`: the spec's `sector`, else the mission's
    /// first planned sector.
    pub fn planned_sector(&self, config: &crate::Config) -> u32 {
        self.sector
            .unwrap_or_else(|| crate::mission::SectorStart::first_planned(config))
    }

    /// Number of grid points (1 without axes).
    pub fn grid_points(&self) -> u64 {
        self.axes.iter().map(|a| a.values.len() as u64).product()
    }

    /// Number of runs: grid points × seeds.
    pub fn runs(&self) -> u64 {
        self.grid_points() * u64::from(self.seeds)
    }

    /// The value index on each axis of grid point `g` (first axis slowest).
    pub fn point(&self, g: u64) -> Vec<usize> {
        let mut rest = g;
        let mut idx = vec![0; self.axes.len()];
        for (k, a) in self.axes.iter().enumerate().rev() {
            let len = a.values.len() as u64;
            idx[k] = (rest % len) as usize;
            rest /= len;
        }
        idx
    }

    /// The labels of grid point `g`'s values, one per axis (as written to the CSV files).
    pub fn labels(&self, g: u64) -> Vec<String> {
        self.point(g)
            .iter()
            .zip(&self.axes)
            .map(|(&i, a)| value_label(&a.values[i]))
            .collect()
    }

    /// Grid point `g`'s values, `key = label, …` (`arm = NAME` first with arms).
    pub fn point_text(&self, g: u64) -> String {
        self.axes
            .iter()
            .zip(self.labels(g))
            .map(|(a, l)| format!("{} = {l}", a.key))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Grid point and seed of run `id`.
    pub fn run_of(&self, id: u64) -> (u64, u64) {
        let s = u64::from(self.seeds);
        (id / s, self.first_seed + id % s)
    }

    /// The validated configuration of grid point `g` with seed `seed`: the base, then its
    /// arm's keys, then its sweep values.
    pub fn config(&self, g: u64, seed: u64) -> Result<Config> {
        let point = self.point(g);
        let arms = usize::from(!self.arms.is_empty());
        let mut v = match arms {
            0 => self.base.clone(),
            _ => self.arm_bases[point[0]].clone(),
        };
        for (&i, a) in point.iter().zip(&self.axes).skip(arms) {
            *get_path_mut(&mut v, &a.key).expect("key checked at parse") = a.values[i].clone();
        }
        let name = format!(
            "{} grid point {g} ({})",
            self.path.display(),
            self.point_text(g)
        );
        let mut c = config_of(&v, &name)?;
        c.seed = seed;
        Ok(c)
    }

    /// The precision's name as written in the spec.
    pub fn precision_name(&self) -> &'static str {
        match self.precision {
            Precision::F64 => "f64",
            Precision::F32 => "f32",
        }
    }

    /// The base configuration as TOML text (written into `study.json`).
    pub fn base_toml(&self) -> String {
        toml::to_string(&self.base).expect("configuration serialises")
    }

    /// The parts the hash covers, as JSON (compared field by field when a store is refused).
    pub fn identity(&self) -> serde_json::Value {
        serde_json::to_value(Identity {
            format: FORMAT,
            kind: self.kind,
            seeds: self.seeds,
            first_seed: self.first_seed,
            backend: self.backend,
            precision: self.precision_name(),
            // As written (0 when absent): the hash of a spec is what its text says.
            sector: self.sector.unwrap_or(0),
            base: self.base_toml(),
            axes: &self.axes,
            confidence: self.confidence,
            arms: &self.arms,
        })
        .expect("identity serialises")
    }

    /// SHA-256 (hex) of [`StudySpec::identity`]: equal for specs whose runs are equal, whatever
    /// their formatting.
    pub fn hash(&self) -> String {
        let text = serde_json::to_string(&self.identity()).expect("identity serialises");
        Sha256::digest(text.as_bytes())
            .iter()
            .map(|b| format!("{b:02x}"))
            .collect()
    }
}

/// A value as written in the CSV files: strings bare, numbers in Rust's shortest round-trip
/// form, arrays as `[a;b;c]` (no commas, so no CSV quoting).
pub fn value_label(v: &toml::Value) -> String {
    match v {
        toml::Value::String(s) => s.clone(),
        toml::Value::Integer(i) => i.to_string(),
        toml::Value::Float(x) => format!("{x}"),
        toml::Value::Boolean(b) => b.to_string(),
        toml::Value::Array(a) => format!(
            "[{}]",
            a.iter().map(value_label).collect::<Vec<_>>().join(";")
        ),
        other => other.to_string(),
    }
}
