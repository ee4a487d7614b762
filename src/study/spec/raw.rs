//! Reading a spec file's tables: the raw `[[arm]]` and `[[sweep]]` tables as written, and
//! their checks and expansion into arms and axis values for [`super::StudySpec`].

use serde::Deserialize;

use super::{Arm, StudyKind, MAX_AXIS_VALUES};
use crate::config::keys::{dotted, get_path, unknown_key_hint};
use crate::eval::backend::Backend;

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawSpec {
    pub(super) kind: StudyKind,
    pub(super) seeds: u32,
    #[serde(default = "one")]
    pub(super) first_seed: u64,
    #[serde(default)]
    pub(super) backend: Backend,
    #[serde(default = "f64_name")]
    pub(super) precision: String,
    pub(super) sector: Option<u32>,
    pub(super) base: Option<String>,
    #[serde(default)]
    pub(super) config: toml::Table,
    #[serde(default)]
    pub(super) arm: Vec<RawArm>,
    #[serde(default)]
    pub(super) sweep: Vec<RawAxis>,
    #[serde(default = "default_confidence")]
    pub(super) confidence: f64,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawArm {
    pub(super) name: Option<String>,
    #[serde(default)]
    pub(super) set: toml::Table,
}

pub(super) fn default_confidence() -> f64 {
    crate::study::stats::DEFAULT_CONFIDENCE
}

pub(super) fn one() -> u64 {
    1
}

pub(super) fn f64_name() -> String {
    "f64".into()
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawAxis {
    pub(super) key: String,
    pub(super) values: Option<Vec<toml::Value>>,
    pub(super) range: Option<RawRange>,
    pub(super) linspace: Option<(f64, f64, u32)>,
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
pub(super) struct RawRange {
    pub(super) from: toml::Value,
    pub(super) to: toml::Value,
    pub(super) step: toml::Value,
}

/// Whether two dotted keys write the same value: equal, or an array and one of its elements
/// (`a.b` and `a.b[1]`).
pub(super) fn overlaps(a: &str, b: &str) -> bool {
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
pub(super) fn plain_word(name: &str) -> bool {
    !name.is_empty()
        && name
            .chars()
            .all(|c| c.is_ascii_alphanumeric() || matches!(c, '_' | '.' | '+' | '-'))
}

/// The `[[arm]]` tables checked: names present, plain and distinct; keys configuration keys
/// (not `seed`), each once. Values are checked when they are set.
pub(super) fn raw_arms(
    raw: &[RawArm],
    full: &toml::Value,
) -> std::result::Result<Vec<Arm>, String> {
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
pub(super) fn flatten(prefix: &str, table: &toml::Table, out: &mut Vec<(String, toml::Value)>) {
    for (k, v) in table {
        let key = dotted(prefix, k);
        match v {
            toml::Value::Table(t) => flatten(&key, t, out),
            _ => out.push((key, v.clone())),
        }
    }
}

pub(super) fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Integer(i) => Some(*i as f64),
        toml::Value::Float(x) => Some(*x),
        _ => None,
    }
}

/// Rounds to 12 significant digits, so `0.1 + 2 · 0.05` reads `0.2`.
pub(super) fn tidy(x: f64) -> f64 {
    format!("{x:.11e}").parse().expect("formatted float parses")
}

pub(super) fn axis_values(a: &RawAxis) -> std::result::Result<Vec<toml::Value>, String> {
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
