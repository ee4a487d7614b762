//! The study spec: a base configuration, sweep axes over configuration keys, a seed count, a
//! backend and the kind of run; its grid, run ids, shards and hash.
//!
//! The grid is the Cartesian product of the axes in the order the spec lists them, the first
//! axis varying slowest. Grid point `g` runs the seeds `first_seed .. first_seed + seeds` (the
//! same seeds at every point, so points are compared on common random numbers); run `id =
//! g · seeds + s` has seed `first_seed + s`. Shard `i/n` holds the runs with `id % n == i`.

use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

use crate::config::keys::{config_of, get_path, get_path_mut, leaf_keys, merge_tables, set_key};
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
    #[serde(default)]
    sector: u32,
    base: Option<String>,
    #[serde(default)]
    config: toml::Table,
    #[serde(default)]
    sweep: Vec<RawAxis>,
    #[serde(default = "default_confidence")]
    confidence: f64,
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
    /// Sector kind: the sector of the first optimisation orbit that is planned.
    pub sector: u32,
    /// The base configuration (base file, then `[config]`), as TOML.
    pub base: toml::Value,
    /// The sweep axes.
    pub axes: Vec<Axis>,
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
        for assignment in sets {
            let key = set_key(&mut base, &full, assignment)?;
            if raw.sweep.iter().any(|a| a.key == key) {
                return Err(err(format!(
                    "--set {assignment}: `{key}` is a sweep key of the spec; allowed: keys the spec does not sweep"
                )));
            }
        }
        let base_config = config_of(&base, &format!("{} [config]", path.display()))?;
        let last_seed = raw.first_seed.checked_add(u64::from(raw.seeds) - 1);
        if last_seed.is_none_or(|s| s > crate::config::MAX_SEED) {
            return Err(err(format!(
                "`first_seed` = {}; allowed: first_seed + seeds − 1 <= {} (2^63 − 1, the largest seed)",
                raw.first_seed,
                crate::config::MAX_SEED
            )));
        }
        let mut axes = Vec::new();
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
                    "sweep key `{}` is not a configuration key; allowed: {}",
                    a.key,
                    leaf_keys(&base)
                        .into_iter()
                        .filter(|k| k != "seed")
                        .collect::<Vec<_>>()
                        .join(", ")
                )));
            }
            axes.push(Axis {
                key: a.key.clone(),
                values,
            });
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
            confidence: raw.confidence,
        };
        if spec.kind == StudyKind::Sector && raw.sector >= base_config.timing.sectors {
            return Err(err(format!(
                "`sector` = {}; allowed: 0 to timing.sectors − 1 = {}",
                raw.sector,
                base_config.timing.sectors - 1
            )));
        }
        // Every grid point must be a valid configuration before anything runs.
        for g in 0..spec.grid_points() {
            let c = spec.config(g, 0)?;
            if spec.kind == StudyKind::Sector && spec.sector >= c.timing.sectors {
                return Err(err(format!(
                    "grid point {g}: `sector` = {} but timing.sectors = {}",
                    spec.sector, c.timing.sectors
                )));
            }
        }
        Ok(spec)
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

    /// Grid point and seed of run `id`.
    pub fn run_of(&self, id: u64) -> (u64, u64) {
        let s = u64::from(self.seeds);
        (id / s, self.first_seed + id % s)
    }

    /// The validated configuration of grid point `g` with seed `seed`.
    pub fn config(&self, g: u64, seed: u64) -> Result<Config> {
        let mut v = self.base.clone();
        for (&i, a) in self.point(g).iter().zip(&self.axes) {
            *get_path_mut(&mut v, &a.key).expect("key checked at parse") = a.values[i].clone();
        }
        let name = format!(
            "{} grid point {g} ({})",
            self.path.display(),
            self.axes
                .iter()
                .zip(self.labels(g))
                .map(|(a, l)| format!("{} = {l}", a.key))
                .collect::<Vec<_>>()
                .join(", ")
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
            sector: self.sector,
            base: self.base_toml(),
            axes: &self.axes,
            confidence: self.confidence,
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
        let e = parse("kind = \"sector\"\nseeds = 1\nsector = 6\n")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`sector` = 6"), "{e}");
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
}
