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

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawSpec {
    kind: StudyKind,
    seeds: u32,
    #[serde(default = "one")]
    first_seed: u64,
    #[serde(default)]
    backend: Backend,
    #[serde(default = "f64_name")]
    precision: String,
    sector: Option<u32>,
    base: Option<String>,
    #[serde(default)]
    config: toml::Table,
    #[serde(default)]
    arm: Vec<RawArm>,
    #[serde(default)]
    sweep: Vec<RawAxis>,
    #[serde(default = "default_confidence")]
    confidence: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawArm {
    name: Option<String>,
    #[serde(default)]
    set: toml::Table,
}

fn default_confidence() -> f64 {
    super::stats::DEFAULT_CONFIDENCE
}

fn one() -> u64 {
    1
}

fn f64_name() -> String {
    "f64".into()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawAxis {
    key: String,
    values: Option<Vec<toml::Value>>,
    range: Option<RawRange>,
    linspace: Option<(f64, f64, u32)>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct RawRange {
    from: toml::Value,
    to: toml::Value,
    step: toml::Value,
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

/// Whether two dotted keys write the same value: equal, or an array and one of its elements
/// (`a.b` and `a.b[1]`).
fn overlaps(a: &str, b: &str) -> bool {
    fn split(k: &str) -> (&str, Option<&str>) {
        let k = k.trim();
        match k.split_once('[') {
            Some((whole, index)) => (whole.trim(), Some(index.trim())),
            None => (k, None),
        }
    }
    let ((wa, ia), (wb, ib)) = (split(a), split(b));
    wa == wb && (ia.is_none() || ib.is_none() || ia == ib)
}

/// Whether an arm's name is a plain word: letters, digits and `_ . + -` (no CSV quoting, and
/// `arm=NAME` reads it back).
fn plain_word(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '+' | '-'))
}

/// The `[[arm]]` tables checked: names present, plain and distinct; keys configuration keys
/// (not `seed`), each once. Values are checked when they are set.
fn raw_arms(raw: &[RawArm], full: &toml::Value) -> std::result::Result<Vec<Arm>, String> {
    const NAMES: &str = "a name of letters, digits and `_`, `.`, `+`, `-`";
    let mut arms: Vec<Arm> = Vec::with_capacity(raw.len());
    for (i, a) in raw.iter().enumerate() {
        let n = i + 1;
        let name = match a.name.as_deref() {
            None => {
                return Err(format!(
                    "arm {n} ([[arm]] table {n}) has no `name`; allowed: {NAMES}"
                ))
            }
            Some("") => {
                return Err(format!(
                    "arm {n} ([[arm]] table {n}) has an empty `name`; allowed: {NAMES}"
                ))
            }
            Some(s) => s,
        };
        if !plain_word(name) {
            return Err(format!(
                "arm {n}: name {name:?} is not a plain word; allowed: {NAMES} (no spaces, commas or quotes)"
            ));
        }
        if let Some(j) = arms.iter().position(|b| b.name == name) {
            return Err(format!(
                "arm name `{name}` is used twice (arms {} and {n}); allowed: a different name per arm",
                j + 1
            ));
        }
        let mut set: Vec<(String, toml::Value)> = Vec::new();
        flatten("", &a.set, &mut set);
        for (k, (key, _)) in set.iter().enumerate() {
            if key == "seed" {
                return Err(format!(
                    "arm `{name}` sets `seed`; allowed: keys other than `seed` (seeds come from `seeds` and `first_seed`)"
                ));
            }
            if get_path(full, key).is_none_or(|v| v.is_table()) {
                return Err(format!(
                    "arm `{name}`: `set` key `{key}` is not a configuration key{}",
                    unknown_key_hint(key, full, &["seed"])
                ));
            }
            if let Some((other, _)) = set[..k].iter().find(|(o, _)| overlaps(o, key)) {
                return Err(format!(
                    "arm `{name}` sets `{key}` twice (as `{other}` and `{key}`); allowed: each key once"
                ));
            }
        }
        arms.push(Arm {
            name: name.to_string(),
            set,
        });
    }
    Ok(arms)
}

/// `table`'s leaves with their dotted keys (`{ planner = { samples = 8 } }` and
/// `{ "planner.samples" = 8 }` both give `planner.samples`; arrays are leaves).
fn flatten(prefix: &str, table: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in table {
        let key = if prefix.is_empty() {
            k.clone()
        } else {
            format!("{prefix}.{k}")
        };
        match v {
            toml::Value::Table(t) => flatten(&key, t, out),
            _ => out.push((key, v.clone())),
        }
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

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(x) => Some(*x),
        _ => None,
    }
}

/// Rounds to 12 significant digits, so `0.1 + 2 · 0.05` reads `0.2`.
fn tidy(x: f64) -> f64 {
    format!("{x:.11e}").parse().expect("formatted float parses")
}

fn axis_values(a: &RawAxis) -> std::result::Result<Vec<toml::Value>, String> {
    let key = &a.key;
    let given = [a.values.is_some(), a.range.is_some(), a.linspace.is_some()];
    if given.iter().filter(|&&g| g).count() != 1 {
        return Err(format!(
            "sweep `{key}`: give exactly one of `values = [...]`, `range = {{ from, to, step }}`, `linspace = [a, b, n]`"
        ));
    }
    let values = if let Some(v) = &a.values {
        v.clone()
    } else if let Some(r) = &a.range {
        let ints = [&r.from, &r.to, &r.step]
            .iter()
            .all(|v| matches!(v, toml::Value::Integer(_)));
        let (Some(from), Some(to), Some(step)) = (number(&r.from), number(&r.to), number(&r.step))
        else {
            return Err(format!(
                "sweep `{key}`: range from, to and step must be numbers"
            ));
        };
        if !(step > 0.0 && step.is_finite() && from.is_finite() && to >= from) {
            return Err(format!(
                "sweep `{key}`: range {{ from = {from}, to = {to}, step = {step} }}; allowed: step > 0, to >= from"
            ));
        }
        // Counted in floating point first: a tiny step must not overflow the count.
        let count = ((to - from) / step + 1e-9).floor() + 1.0;
        if count.is_nan() || count > MAX_AXIS_VALUES as f64 {
            return Err(format!(
                "sweep `{key}`: range {{ from = {from:?}, to = {to:?}, step = {step:?} }} has too many values ({count:e}); allowed: at most {MAX_AXIS_VALUES}"
            ));
        }
        let n = count as u64;
        (0..n)
            .map(|i| {
                if ints {
                    let (f, s) = (
                        r.from.as_integer().unwrap_or(0),
                        r.step.as_integer().unwrap_or(1),
                    );
                    toml::Value::Integer(f + s * i as i64)
                } else {
                    toml::Value::Float(tidy(from + step * i as f64))
                }
            })
            .collect()
    } else {
        let (lo, hi, n) = a.linspace.expect("one was given");
        if !(2..=MAX_AXIS_VALUES).contains(&u64::from(n)) || !lo.is_finite() || !hi.is_finite() {
            return Err(format!(
                "sweep `{key}`: linspace [{lo}, {hi}, {n}]; allowed: finite ends, 2 <= n <= {MAX_AXIS_VALUES}"
            ));
        }
        let xs: Vec<f64> = (0..n)
            .map(|i| tidy(lo + (hi - lo) * f64::from(i) / f64::from(n - 1)))
            .collect();
        let integral = xs.iter().all(|x| x.fract() == 0.0 && x.abs() < 1e15);
        let int_ends = lo.fract() == 0.0 && hi.fract() == 0.0;
        xs.into_iter()
            .map(|x| {
                if integral && int_ends {
                    toml::Value::Integer(x as i64)
                } else {
                    toml::Value::Float(x)
                }
            })
            .collect()
    };
    if values.is_empty() {
        return Err(format!("sweep `{key}`: no values"));
    }
    Ok(values)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn parse(text: &str) -> Result<StudySpec> {
        StudySpec::parse(text, Path::new("t.toml"))
    }

    #[test]
    fn grid_order_ids_and_values() {
        let s = parse(
            "kind = \"mission\"\nseeds = 2\nfirst_seed = 5\n\
             [[sweep]]\nkey = \"planner.cost\"\nvalues = [\"tuo\", \"tcm\"]\n\
             [[sweep]]\nkey = \"planner.elite_fraction\"\nrange = { from = 0.1, to = 0.3, step = 0.1 }\n\
             [[sweep]]\nkey = \"planner.candidates\"\nlinspace = [100, 400, 4]\n",
        )
        .unwrap();
        assert_eq!(s.grid_points(), 2 * 3 * 4);
        assert_eq!(s.runs(), 48);
        assert_eq!(s.labels(0), ["tuo", "0.1", "100"]);
        assert_eq!(s.labels(5), ["tuo", "0.2", "200"]);
        assert_eq!(s.labels(23), ["tcm", "0.3", "400"]);
        assert_eq!(s.run_of(11), (5, 6));
        let c = s.config(23, 6).unwrap();
        assert_eq!(c.planner.candidates, 400);
        assert_eq!(c.planner.elite_fraction, 0.3);
        assert_eq!(c.seed, 6);
    }

    #[test]
    fn arrays_whole_and_by_element() {
        let s = parse(
            "kind = \"mission\"\nseeds = 1\n[config]\nplanner.candidates = 50\n\
             [[sweep]]\nkey = \"truth.measurement_sigma\"\nvalues = [[0.01, 0.01, 0.01]]\n\
             [[sweep]]\nkey = \"filter.measurement_sigma[1]\"\nvalues = [0.02, 0.03]\n",
        )
        .unwrap();
        let c = s.config(1, 1).unwrap();
        assert_eq!(c.truth.measurement_sigma, [0.01; 3]);
        assert_eq!(c.filter.measurement_sigma, [0.005, 0.03, 0.005]);
        assert_eq!(c.planner.candidates, 50);
        assert_eq!(s.labels(0)[0], "[0.01;0.01;0.01]");
    }

    #[test]
    fn errors_name_the_key_value_and_rule() {
        let e = parse("kind = \"mission\"\nseeds = 1\n[[sweep]]\nkey = \"planner.candidatez\"\nvalues = [1]\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("planner.candidatez") && e.contains("planner.candidates"),
            "{e}"
        );
        let e = parse("kind = \"mission\"\nseeds = 1\n[[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.5, 1.5]\n")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("planner.elite_fraction") && e.contains("1.5") && e.contains("<= 1"),
            "{e}"
        );
        let e = parse("kind = \"orbit\"\nseeds = 1\n").unwrap_err().report();
        assert!(e.contains("mission") && e.contains("sector"), "{e}");
        let e = parse("kind = \"mission\"\nseeds = 1\n[[sweep]]\nkey = \"seed\"\nvalues = [1]\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("first_seed"), "{e}");
        // Sectors are numbered from the mission's start: 0 to 5 are the recognition orbit's, 12
        // the second optimisation orbit's.
        for bad in [0, 5, 12] {
            let e = parse(&format!("kind = \"sector\"\nseeds = 1\nsector = {bad}\n"))
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("`sector` = {bad}")) && e.contains("6 to 11"),
                "{e}"
            );
        }
        assert!(parse("kind = \"sector\"\nseeds = 1\nsector = 11\n").is_ok());
        for bad in ["0", "1", "1.5", "-0.2", "nan"] {
            let e = parse(&format!(
                "kind = \"mission\"\nseeds = 1\nconfidence = {bad}\n"
            ))
            .unwrap_err()
            .to_string();
            assert!(
                e.contains("`confidence`") && e.contains("strictly between 0 and 1"),
                "{e}"
            );
        }
    }

    #[test]
    fn hash_ignores_formatting_but_not_content() {
        let a = parse("kind = \"mission\"\nseeds = 2\n").unwrap();
        let b = parse("# comment\nkind   = \"mission\"\n\nseeds = 2\n").unwrap();
        let c = parse("kind = \"mission\"\nseeds = 3\n").unwrap();
        assert_eq!(a.hash(), b.hash());
        assert_ne!(a.hash(), c.hash());
        // The default level is left out of the identity (older stores keep their hash); any
        // other level is part of it.
        let d = parse("kind = \"mission\"\nseeds = 2\nconfidence = 0.95\n").unwrap();
        let e = parse("kind = \"mission\"\nseeds = 2\nconfidence = 0.9\n").unwrap();
        assert_eq!(a.hash(), d.hash());
        assert_ne!(a.hash(), e.hash());
        assert_eq!(e.identity()["confidence"], 0.9);
    }
    /// Two arms (expected; sampled with 4 samples) crossed with a sweep of the candidates.
    const ARMS: &str = "kind = \"mission\"\nseeds = 2\nfirst_seed = 3\n\
        [config]\nplanner.candidates = 50\n\
        [[arm]]\nname = \"expected\"\nset = { \"planner.rollout\" = \"expected\" }\n\
        [[arm]]\nname = \"sampled-crn\"\nset = { \"planner.rollout\" = \"sampled\", \"planner.samples\" = 4 }\n\
        [[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n";

    #[test]
    fn arms_are_the_first_slowest_axis_crossed_with_the_sweep() {
        let s = parse(ARMS).unwrap();
        assert_eq!(s.arms.len(), 2);
        assert_eq!(s.axes.len(), 2);
        assert_eq!(s.axes[0].key, ARM_KEY);
        assert_eq!(s.grid_points(), 4);
        assert_eq!(s.runs(), 8);
        assert_eq!(s.labels(0), ["expected", "0.1"]);
        assert_eq!(s.labels(1), ["expected", "0.2"]);
        assert_eq!(s.labels(2), ["sampled-crn", "0.1"]);
        assert_eq!(s.labels(3), ["sampled-crn", "0.2"]);
        assert_eq!(s.run_of(5), (2, 4));
        let default_samples = Config::default().planner.samples;
        assert_ne!(default_samples, 4);
        for g in 0..4 {
            let c = s.config(g, 9).unwrap();
            let sampled = g >= 2;
            assert_eq!(
                c.planner.rollout,
                if sampled {
                    crate::config::RolloutMode::Sampled
                } else {
                    crate::config::RolloutMode::Expected
                }
            );
            assert_eq!(c.planner.samples, if sampled { 4 } else { default_samples });
            assert_eq!(c.planner.elite_fraction, [0.1, 0.2][g as usize % 2]);
            assert_eq!(c.planner.candidates, 50, "the base is kept");
            assert_eq!(c.seed, 9);
        }
        // The identity records the arms; the values as the key's type.
        let id = s.identity();
        assert_eq!(id["arms"][1]["name"], "sampled-crn");
        assert_eq!(id["arms"][1]["set"]["planner.samples"], 4);
        assert_eq!(id["axes"][0]["key"], "arm");
        assert_eq!(id["axes"][0]["values"][1], "sampled-crn");
    }

    #[test]
    fn arms_alone_nested_tables_arrays_elements_and_left_out_keys() {
        let s = parse(
            "kind = \"mission\"\nseeds = 1\n\
             [[arm]]\nname = \"base\"\n\
             [[arm]]\nname = \"cvar_0.25\"\n[arm.set]\nplanner.rollout = \"sampled\"\nplanner.risk = \"cvar\"\nplanner.cvar_alpha = 0.25\n\
             \"planner.elite_fraction\" = 1\n\
             [[arm]]\nname = \"noisy+\"\nset = { \"truth.measurement_sigma\" = [0.01, 0.01, 0.01], \"filter.measurement_sigma[1]\" = 0.03 }\n",
        )
        .unwrap();
        assert_eq!(s.grid_points(), 3);
        assert_eq!(s.labels(1), ["cvar_0.25"]);
        let d = Config::default();
        let c = s.config(0, 1).unwrap();
        assert_eq!(c.planner.risk, d.planner.risk);
        assert_eq!(c.truth.measurement_sigma, d.truth.measurement_sigma);
        let c = s.config(1, 1).unwrap();
        assert_eq!(c.planner.risk, crate::config::RiskForm::Cvar);
        assert_eq!(c.planner.cvar_alpha, 0.25);
        assert_eq!(c.planner.elite_fraction, 1.0);
        // An integer where a number is wanted is a number, as with --set.
        let set = &s.arms[1].set;
        let keys: Vec<&str> = set.iter().map(|(k, _)| k.as_str()).collect();
        assert_eq!(
            keys,
            [
                "planner.cvar_alpha",
                "planner.risk",
                "planner.rollout",
                "planner.elite_fraction"
            ]
        );
        assert_eq!(set[3].1, toml::Value::Float(1.0));
        let c = s.config(2, 1).unwrap();
        assert_eq!(c.truth.measurement_sigma, [0.01; 3]);
        let mut sigma = d.filter.measurement_sigma;
        sigma[1] = 0.03;
        assert_eq!(c.filter.measurement_sigma, sigma);
        assert!(s.arms[0].set.is_empty());
    }

    #[test]
    fn arm_errors_name_the_arm_and_what_is_allowed() {
        let arm = |body: &str| format!("kind = \"mission\"\nseeds = 1\n{body}");
        let cases: &[(&str, &[&str])] = &[
            (
                "[[arm]]\nset = { \"planner.samples\" = 4 }\n",
                &["arm 1", "has no `name`", "letters, digits"],
            ),
            (
                "[[arm]]\nname = \"a\"\n[[arm]]\nname = \"\"\n",
                &["arm 2", "empty `name`", "letters, digits"],
            ),
            (
                "[[arm]]\nname = \"a\"\n[[arm]]\nname = \"b\"\n[[arm]]\nname = \"a\"\n",
                &["arm name `a` is used twice (arms 1 and 3)", "a different name per arm"],
            ),
            (
                "[[arm]]\nname = \"two words\"\n",
                &["\"two words\" is not a plain word", "`_`, `.`, `+`, `-`"],
            ),
            (
                "[[arm]]\nname = \"a,b\"\n",
                &["\"a,b\" is not a plain word"],
            ),
            (
                "[[arm]]\nname = \"x\"\nset = { \"planner.candidatez\" = 4 }\n",
                &[
                    "arm `x`",
                    "`planner.candidatez` is not a configuration key",
                    "did you mean `planner.candidates`?",
                    "`ceslam config` lists every key",
                ],
            ),
            (
                "[[arm]]\nname = \"x\"\nset = { planner = 4 }\n",
                &["arm `x`", "`planner` is not a configuration key"],
            ),
            (
                "[[arm]]\nname = \"x\"\nset = { seed = 4 }\n",
                &["arm `x` sets `seed`", "`seeds` and `first_seed`"],
            ),
            (
                "[[arm]]\nname = \"x\"\nset = { \"planner.samples\" = 4, planner = { samples = 5 } }\n",
                &["arm `x` sets `planner.samples` twice", "each key once"],
            ),
            (
                "[[arm]]\nname = \"x\"\nset = { \"filter.measurement_sigma\" = [0.1, 0.1, 0.1], \"filter.measurement_sigma[0]\" = 0.2 }\n",
                &["arm `x` sets `filter.measurement_sigma[0]` twice"],
            ),
            (
                "[[arm]]\nname = \"x\"\nset = { \"planner.candidates\" = 4 }\n\
                 [[sweep]]\nkey = \"planner.candidates\"\nvalues = [10, 20]\n",
                &["`planner.candidates` is set by arm `x` and swept", "not both"],
            ),
            (
                "[[arm]]\nname = \"x\"\nset = { \"filter.measurement_sigma[1]\" = 0.02 }\n\
                 [[sweep]]\nkey = \"filter.measurement_sigma\"\nvalues = [[0.1, 0.1, 0.1]]\n",
                &["`filter.measurement_sigma[1]` is set by arm `x` and swept"],
            ),
            (
                "[[arm]]\nname = \"x\"\n[[sweep]]\nkey = \"arm\"\nvalues = [\"x\"]\n",
                &["sweep key `arm` is the arms' axis", "allowed: configuration keys"],
            ),
            (
                "[[sweep]]\nkey = \"arm\"\nvalues = [\"x\"]\n",
                &["sweep key `arm` is the arms' axis"],
            ),
            (
                "[[arm]]\nname = \"x\"\nset = { \"planner.candidates\" = \"many\" }\n",
                &["arm `x`", "planner.candidates", "many", "allowed: an integer"],
            ),
            (
                "[[arm]]\nname = \"x\"\nset = { \"planner.elite_fraction\" = 1.5 }\n",
                &["arm = x", "planner.elite_fraction", "1.5", "<= 1"],
            ),
            (
                "[[arm]]\nname = \"x\"\nsets = { \"planner.samples\" = 4 }\n",
                &["sets"],
            ),
        ];
        for (body, needles) in cases {
            let e = parse(&arm(body)).unwrap_err().report();
            for n in *needles {
                assert!(e.contains(n), "`{n}` not in: {e}\n(spec: {body})");
            }
        }
    }

    #[test]
    fn a_set_of_a_key_an_arm_sets_is_refused() {
        let sets = |s: &[&str]| -> Vec<String> { s.iter().map(|x| x.to_string()).collect() };
        let e =
            StudySpec::parse_with_sets(ARMS, Path::new("t.toml"), &sets(&["planner.samples=4"]))
                .unwrap_err()
                .to_string();
        assert!(
            e.contains("--set planner.samples=4")
                && e.contains("`planner.samples` is set by arm `sampled-crn`"),
            "{e}"
        );
        let e = StudySpec::parse_with_sets(
            ARMS,
            Path::new("t.toml"),
            &sets(&["planner.elite_fraction=0.3"]),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("sweep key"), "{e}");
        // A key no arm sets goes into the base of every arm.
        let s =
            StudySpec::parse_with_sets(ARMS, Path::new("t.toml"), &sets(&["planner.iterations=3"]))
                .unwrap();
        assert!((0..4).all(|g| s.config(g, 1).unwrap().planner.iterations == 3));
    }

    #[test]
    fn specs_without_arms_keep_their_hash_and_arms_are_part_of_it() {
        // Computed before arms existed: a spec without arms hashes as it did.
        let a = parse("kind = \"mission\"\nseeds = 2\n").unwrap();
        assert_eq!(
            a.hash(),
            "0e3b9b0bf64fc72ee73f4035c71478286dc2b423832c071f3540bc4d87d8f312"
        );
        let b = parse(
            "kind = \"mission\"\nseeds = 3\nfirst_seed = 5\n[config]\nplanner.candidates = 50\n\
             [[sweep]]\nkey = \"planner.rollout\"\nvalues = [\"expected\", \"sampled\"]\n\
             [[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n",
        )
        .unwrap();
        assert_eq!(
            b.hash(),
            "4baf6dd3d752b530aff8860a5fa4fc6a87ea7c72ddb0a24ffa0006d37748cb7f"
        );
        assert!(a.identity().get("arms").is_none());
        // Arms: their names, their order and their values count; the formatting does not.
        let arms = parse(ARMS).unwrap();
        let same = parse(&ARMS.replace(
            "set = { \"planner.rollout\" = \"sampled\", \"planner.samples\" = 4 }",
            "set.planner.rollout = \"sampled\"\nset.planner.samples = 4",
        ))
        .unwrap();
        assert_eq!(arms.hash(), same.hash());
        for changed in [
            ARMS.replace("\"expected\" }", "\"sampled\" }"),
            ARMS.replace("= 4", "= 8"),
            ARMS.replace("sampled-crn", "sampled"),
            ARMS.replace("name = \"expected\"", "name = \"expected2\""),
        ] {
            assert_ne!(arms.hash(), parse(&changed).unwrap().hash(), "{changed}");
        }
        // The arms in the other order.
        let swapped = "kind = \"mission\"\nseeds = 2\nfirst_seed = 3\n\
            [config]\nplanner.candidates = 50\n\
            [[arm]]\nname = \"sampled-crn\"\nset = { \"planner.rollout\" = \"sampled\", \"planner.samples\" = 4 }\n\
            [[arm]]\nname = \"expected\"\nset = { \"planner.rollout\" = \"expected\" }\n\
            [[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n";
        assert_ne!(arms.hash(), parse(swapped).unwrap().hash());
    }
}
