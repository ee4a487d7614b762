//! Dotted configuration keys (`planner.candidates`, `filter.measurement_sigma[1]`) on a TOML
//! value: the one parser of the study specs' sweep keys and of `--set key=value`.

use std::path::{Path, PathBuf};

use super::Config;
use crate::error::{Error, Result};

/// The dotted key of `key` inside the table at `prefix` (`key` itself at the top, `prefix` empty).
pub fn dotted(prefix: &str, key: &str) -> String {
    if prefix.is_empty() {
        key.to_owned()
    } else {
        format!("{prefix}.{key}")
    }
}

/// Splits `a.b[2]` into (`["a", "b"]`, `Some(2)`).
fn split_key(key: &str) -> Option<(Vec<&str>, Option<usize>)> {
    let (path, index) = match key.strip_suffix(']') {
        Some(k) => {
            let (p, i) = k.rsplit_once('[')?;
            (p, Some(i.parse().ok()?))
        }
        None => (key, None),
    };
    Some((path.split('.').collect(), index))
}

/// The value at a dotted key, if there is one.
pub fn get_path<'a>(v: &'a toml::Value, key: &str) -> Option<&'a toml::Value> {
    let (parts, index) = split_key(key)?;
    let mut cur = v;
    for p in parts {
        cur = cur.as_table()?.get(p)?;
    }
    match index {
        Some(i) => cur.as_array()?.get(i),
        None => Some(cur),
    }
}

/// The value at a dotted key, mutable, if there is one.
pub fn get_path_mut<'a>(v: &'a mut toml::Value, key: &str) -> Option<&'a mut toml::Value> {
    let (parts, index) = split_key(key)?;
    let mut cur = v;
    for p in parts {
        cur = cur.as_table_mut()?.get_mut(p)?;
    }
    match index {
        Some(i) => cur.as_array_mut()?.get_mut(i),
        None => Some(cur),
    }
}

/// Every leaf's dotted key (tables walked, arrays kept whole), in the value's order.
pub fn leaf_keys(v: &toml::Value) -> Vec<String> {
    fn walk(prefix: &str, v: &toml::Value, out: &mut Vec<String>) {
        match v {
            toml::Value::Table(t) => {
                for (k, x) in t {
                    let key = dotted(prefix, k);
                    walk(&key, x, out);
                }
            }
            _ => out.push(prefix.to_string()),
        }
    }
    let mut out = Vec::new();
    walk("", v, &mut out);
    out
}

/// What ends every unknown-key error, in place of the list of keys.
pub const EVERY_KEY: &str = "`ceslam config` lists every key";

/// Most suggestions an unknown-key error makes.
const MAX_SUGGESTIONS: usize = 3;

/// The optimal-string-alignment (restricted Damerau-Levenshtein) distance of two strings, in
/// characters: insertions, deletions, substitutions and swaps of two neighbours count one each.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let (a, b): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
    // Three rows of the table: two back (for swaps), one back and the current one.
    let mut before: Vec<usize> = vec![0; b.len() + 1];
    let mut prev: Vec<usize> = (0..=b.len()).collect();
    let mut cur: Vec<usize> = vec![0; b.len() + 1];
    for i in 1..=a.len() {
        cur[0] = i;
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut d = (prev[j] + 1).min(cur[j - 1] + 1).min(prev[j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                d = d.min(before[j - 2] + 1);
            }
            cur[j] = d;
        }
        std::mem::swap(&mut before, &mut prev);
        std::mem::swap(&mut prev, &mut cur);
    }
    prev[b.len()]
}

/// How many edits a name of this many characters may be away from a key and still be
/// suggested: a third of its length, at least one (`risc` → `risk`, `candidate` → `candidates`).
fn edit_budget(name: &str) -> usize {
    name.chars().count().max(3) / 3
}

/// The keys of `full` closest to `key` (a dotted key that is not one, maybe with an `[i]`),
/// best first, at most three, none of `except`: the same last segment in another section
/// (`mission.candidates` → `planner.candidates`), or a last segment within a third of its length
/// in edits in the same or a nearby section (`planner.candidat` → `planner.candidates`,
/// `planer.cost` → `planner.cost`); letter case is ignored. An `[i]` is kept on a suggestion that
/// is an array with an element `i`. Empty when nothing is close.
pub fn suggest_keys(key: &str, full: &toml::Value, except: &[&str]) -> Vec<String> {
    let key = key.trim();
    let (whole, index) = match key.strip_suffix(']').and_then(|k| k.rsplit_once('[')) {
        Some((w, i)) => (w, i.trim().parse::<usize>().ok()),
        None => (key, None),
    };
    let lower = whole.to_lowercase();
    let (section, leaf) = lower.rsplit_once('.').unwrap_or(("", lower.as_str()));
    let mut scored: Vec<(usize, usize, String)> = Vec::new();
    for (order, k) in leaf_keys(full).into_iter().enumerate() {
        if except.contains(&k.as_str()) {
            continue;
        }
        let (k_section, k_leaf) = k.rsplit_once('.').unwrap_or(("", k.as_str()));
        let d_leaf = edit_distance(leaf, &k_leaf.to_lowercase());
        let d_section = edit_distance(section, &k_section.to_lowercase());
        let score = if d_leaf == 0 {
            // The same last segment: the right key in the wrong section (or without one).
            Some(d_section.min(1))
        } else if d_leaf > edit_budget(leaf) {
            None
        } else if section.is_empty() {
            Some(d_leaf + usize::from(!k_section.is_empty()))
        } else if d_section <= edit_budget(section) {
            Some(d_leaf + d_section)
        } else {
            None
        };
        if let Some(score) = score {
            let name = match index {
                Some(i)
                    if get_path(full, &k)
                        .and_then(|v| v.as_array())
                        .is_some_and(|a| i < a.len()) =>
                {
                    format!("{k}[{i}]")
                }
                _ => k.clone(),
            };
            scored.push((score, order, name));
        }
    }
    scored.sort();
    scored
        .into_iter()
        .map(|(_, _, k)| k)
        .take(MAX_SUGGESTIONS)
        .collect()
}

/// `` `a` ``, `` `a` or `b` ``, `` `a`, `b` or `c` ``.
fn or_list(keys: &[String]) -> String {
    let quoted: Vec<String> = keys.iter().map(|k| format!("`{k}`")).collect();
    match quoted.split_last() {
        None => String::new(),
        Some((last, [])) => last.clone(),
        Some((last, rest)) => format!("{} or {last}", rest.join(", ")),
    }
}

/// The end of the error of a `key` that names no value of `full` (every configuration key:
/// `Config::default().to_value()`), to follow "`key` is not a configuration key": why, where
/// that can be told (`: it is a section (e.g. `planner.cost`)`, `: `filter.measurement_sigma`
/// has 3 elements, [0] to [2]`), else `; did you mean `planner.candidates`?` with up to three
/// [`suggest_keys`] (none of `except`), then always [`EVERY_KEY`] instead of the list.
pub fn unknown_key_hint(key: &str, full: &toml::Value, except: &[&str]) -> String {
    let key = key.trim();
    if let Some(t) = get_path(full, key).and_then(|v| v.as_table()) {
        let example = t
            .keys()
            .next()
            .map_or(String::new(), |k| format!(" (e.g. `{key}.{k}`)"));
        return format!(": it is a section{example}; {EVERY_KEY}");
    }
    if let Some((parts, Some(i))) = split_key(key) {
        let whole = parts.join(".");
        match get_path(full, &whole) {
            Some(toml::Value::Array(a)) if !a.is_empty() => {
                return format!(
                    ": `{whole}` has {} elements, [0] to [{}], not [{i}]; {EVERY_KEY}",
                    a.len(),
                    a.len() - 1
                )
            }
            Some(v) if !v.is_table() => return format!(": `{whole}` is not an array; {EVERY_KEY}"),
            _ => {}
        }
    }
    let close = suggest_keys(key, full, except);
    if close.is_empty() {
        format!("; {EVERY_KEY}")
    } else {
        format!("; did you mean {}? {EVERY_KEY}", or_list(&close))
    }
}

/// The first leaf of `v` that is not a configuration key of `full`, with the error's hint
/// ([`unknown_key_hint`]).
fn first_unknown_key(v: &toml::Value, full: &toml::Value) -> Option<(String, String)> {
    leaf_keys(v)
        .into_iter()
        .find(|k| get_path(full, k).is_none_or(|s| s.is_table()))
        .map(|k| {
            let hint = unknown_key_hint(&k, full, &[]);
            (k, hint)
        })
}

/// `over`'s keys written over `base`'s, tables merged key by key.
pub fn merge_tables(base: &mut toml::Value, over: &toml::Value) {
    match (base, over) {
        (toml::Value::Table(b), toml::Value::Table(o)) => {
            for (k, v) in o {
                match b.get_mut(k) {
                    Some(slot @ toml::Value::Table(_)) if v.is_table() => merge_tables(slot, v),
                    _ => {
                        b.insert(k.clone(), v.clone());
                    }
                }
            }
        }
        (b, o) => *b = o.clone(),
    }
}

/// The text after `=` of a `--set`: a TOML value (`3`, `0.5`, `"tcm"`, `[0, 0, 0]`), or a bare
/// word taken as a string (`tcm`).
fn parse_value(text: &str) -> toml::Value {
    let text = text.trim();
    toml::from_str::<toml::Table>(&format!("v = {text}"))
        .ok()
        .and_then(|mut t| t.remove("v"))
        .unwrap_or_else(|| toml::Value::String(text.to_string()))
}

fn type_name(v: &toml::Value) -> &'static str {
    match v {
        toml::Value::String(_) => "a string",
        toml::Value::Integer(_) => "an integer",
        toml::Value::Float(_) => "a number",
        toml::Value::Boolean(_) => "true or false",
        toml::Value::Array(_) => "an array",
        _ => "a table",
    }
}

/// `value` made the type of `slot` where the meaning is plain (an integer where a number is
/// wanted), or the rule it breaks.
fn coerce(
    key: &str,
    slot: &toml::Value,
    value: toml::Value,
) -> std::result::Result<toml::Value, String> {
    use toml::Value as V;
    match (slot, value) {
        (V::Float(_), V::Integer(i)) => Ok(V::Float(i as f64)),
        (V::Float(_), v @ V::Float(_)) => Ok(v),
        (V::Integer(_), V::Integer(i)) => {
            let hi = if key == "seed" {
                super::MAX_SEED
            } else {
                u64::from(u32::MAX)
            };
            if i < 0 || i as u64 > hi {
                Err(format!("an integer from 0 to {hi}"))
            } else {
                Ok(V::Integer(i))
            }
        }
        (V::Array(s), V::Array(a)) => {
            if a.len() != s.len() {
                return Err(format!("an array of exactly {} numbers", s.len()));
            }
            s.iter()
                .zip(a)
                .enumerate()
                .map(|(i, (s, x))| coerce(&format!("{key}[{i}]"), s, x))
                .collect::<std::result::Result<Vec<_>, _>>()
                .map(V::Array)
                .map_err(|_| format!("an array of exactly {} numbers", s.len()))
        }
        (V::String(_), v @ V::String(_)) => Ok(v),
        (V::Boolean(_), v @ V::Boolean(_)) => Ok(v),
        (s, _) => Err(type_name(s).to_string()),
    }
}

/// Writes one `key=value` (a [`Config`] key, dotted, or an array element `key[i]`) into `v`.
/// `full` is a configuration with every key (it gives each key's type), `v` may lack keys that
/// are left out at their defaults; they are added.
pub fn set_key(v: &mut toml::Value, full: &toml::Value, assignment: &str) -> Result<String> {
    let Some((key, text)) = assignment.split_once('=') else {
        return Err(Error::invalid(
            "--set",
            assignment,
            "key=value, e.g. planner.candidates=500 (a dotted configuration key)",
        ));
    };
    let key = key.trim();
    let Some(slot) = get_path(full, key).filter(|s| !s.is_table()) else {
        return Err(Error::invalid(
            key,
            text.trim(),
            &format!(
                "a configuration key (`{key}` is not one){}",
                unknown_key_hint(key, full, &[])
            ),
        ));
    };
    let value = coerce(key, slot, parse_value(text))
        .map_err(|rule| Error::invalid(key, text.trim(), &rule))?;
    // A key the value leaves out (written only away from its default) is added whole first.
    let (parts, _) = split_key(key).expect("key found above");
    let whole = parts.join(".");
    if get_path(v, &whole).is_none() {
        let mut cur = &mut *v;
        for p in &parts[..parts.len() - 1] {
            let table = cur
                .as_table_mut()
                .expect("configuration sections are tables");
            cur = table
                .entry(p.to_string())
                .or_insert_with(|| toml::Value::Table(toml::Table::new()));
        }
        let last = parts[parts.len() - 1].to_string();
        let default = get_path(full, &whole).expect("key found above").clone();
        cur.as_table_mut()
            .expect("configuration sections are tables")
            .insert(last, default);
    }
    *get_path_mut(v, key).expect("key added above") = value;
    Ok(key.to_string())
}

/// A validated configuration from a TOML value; `name` names it in errors.
pub fn config_of(v: &toml::Value, name: &str) -> Result<Config> {
    // Fast path (no text round trip: a spec may have 100000 grid points to check); a value it
    // refuses goes through the text path below, whose errors name the key and its line.
    if let Ok(c) = v.clone().try_into::<Config>() {
        if c.validate().is_ok() {
            return Ok(c);
        }
    }
    // An unknown key is named with the keys close to it (serde would list its section's).
    if let Some((key, hint)) = first_unknown_key(v, &Config::default().to_value()) {
        return Err(Error::ConfigParse {
            path: PathBuf::from(name),
            source: format!("`{key}` is not a configuration key{hint}").into(),
            key: Some(key),
        });
    }
    let text = toml::to_string(v).map_err(|e| Error::ConfigParse {
        path: PathBuf::from(name),
        key: None,
        source: Box::new(e),
    })?;
    Config::from_toml(&text, Path::new(name))
}

impl Config {
    /// Every key as a TOML value, the ones `to_toml` leaves out at their defaults included.
    pub fn to_value(&self) -> toml::Value {
        let mut v = toml::Value::try_from(self).expect("configuration serialises");
        v.get_mut("filter")
            .and_then(|t| t.as_table_mut())
            .expect("filter is a table")
            .entry("variant")
            .or_insert(toml::Value::String(self.filter.variant.to_string()));
        let p = &self.planner;
        let planner = v
            .get_mut("planner")
            .and_then(|t| t.as_table_mut())
            .expect("planner is a table");
        let risk = toml::Value::String(p.risk.to_string());
        planner.entry("risk").or_insert(risk);
        planner
            .entry("cvar_alpha")
            .or_insert(toml::Value::Float(p.cvar_alpha));
        planner
            .entry("chance_threshold")
            .or_insert(toml::Value::Integer(i64::from(p.chance_threshold)));
        planner
            .entry("common_noise")
            .or_insert(toml::Value::Boolean(p.common_noise));
        planner
            .entry("feasibility")
            .or_insert(toml::Value::String(p.feasibility.to_string()));
        planner
            .entry("replan")
            .or_insert(toml::Value::String(p.replan.to_string()));
        let budget = i64::try_from(p.rollout_budget).unwrap_or(i64::MAX);
        planner
            .entry("rollout_budget")
            .or_insert(toml::Value::Integer(budget));
        planner
            .entry("warm_start")
            .or_insert(toml::Value::Boolean(p.warm_start));
        planner
            .entry("sigma_floor")
            .or_insert(toml::Value::Float(p.sigma_floor));
        planner
            .entry("keep_elites")
            .or_insert(toml::Value::Integer(i64::from(p.keep_elites)));
        planner
            .entry("noise_beta")
            .or_insert(toml::Value::Float(p.noise_beta));
        v
    }

    /// This configuration with `key=value` assignments applied in order (`--set`), validated.
    /// A bad key or value is an error naming the key, the value and what is allowed.
    pub fn with_sets(&self, sets: &[String]) -> Result<Config> {
        if sets.is_empty() {
            self.validate()?;
            return Ok(self.clone());
        }
        let full = Config::default().to_value();
        let mut v = self.to_value();
        let mut config = self.clone();
        for s in sets {
            let key = set_key(&mut v, &full, s)?;
            // Read back after each assignment, so a refused value is named by its own key.
            config = v.clone().try_into::<Config>().map_err(|e| {
                let value = s.split_once('=').map_or("", |(_, x)| x.trim());
                let message = e.to_string();
                Error::invalid(&key, value, message.lines().next().unwrap_or("").trim())
            })?;
        }
        config.validate()?;
        Ok(config)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn set(sets: &[&str]) -> Result<Config> {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        Config::default().with_sets(&sets)
    }

    #[test]
    fn sets_write_dotted_keys_of_every_type() {
        let c = set(&[
            "planner.candidates=500",
            "planner.cost=tcm",
            "planner.rollout=\"sampled\"",
            "planner.risk=cvar",
            "orbit.d_max=30",
            "filter.measurement_sigma[1]=0.01",
            "truth.process_sigma=[0, 0, 0, 0, 0]",
            "seed=7",
        ])
        .unwrap();
        assert_eq!(c.planner.candidates, 500);
        assert_eq!(c.planner.cost, super::super::CostKind::Tcm);
        assert_eq!(c.planner.rollout, super::super::RolloutMode::Sampled);
        assert_eq!(c.planner.risk, super::super::RiskForm::Cvar);
        assert_eq!(c.orbit.d_max, 30.0);
        assert_eq!(c.filter.measurement_sigma, [0.005, 0.01, 0.005]);
        assert_eq!(c.truth.process_sigma, [0.0; 5]);
        assert_eq!(c.seed, 7);
        // later assignments win
        assert_eq!(set(&["seed=2", "seed=3"]).unwrap().seed, 3);
    }

    #[test]
    fn bad_sets_name_key_value_and_rule() {
        let e = |sets: &[&str]| set(sets).unwrap_err().to_string();
        let m = e(&["planner.candidatez=3"]);
        assert!(
            m.contains("planner.candidatez") && m.contains("planner.candidates"),
            "{m}"
        );
        let m = e(&["planner.candidates"]);
        assert!(m.contains("key=value"), "{m}");
        let m = e(&["planner.candidates=abc"]);
        assert!(
            m.contains("planner.candidates") && m.contains("an integer"),
            "{m}"
        );
        let m = e(&["planner.candidates=-1"]);
        assert!(m.contains("an integer from 0 to 4294967295"), "{m}");
        let m = e(&["planner.elite_fraction=1.5"]);
        assert!(m.contains("0 < elite_fraction <= 1"), "{m}");
        let m = e(&["planner.cost=tcx"]);
        assert!(
            m.contains("tcx") && m.contains("tuo") && m.contains("tcm"),
            "{m}"
        );
        let m = e(&["truth.process_sigma=[0, 0]"]);
        assert!(m.contains("exactly 5"), "{m}");
        let m = e(&["planner=3"]);
        assert!(m.contains("not one") && m.contains("a section"), "{m}");
        let m = e(&["filter.measurement_sigma[3]=0.1"]);
        assert!(m.contains("has 3 elements, [0] to [2]"), "{m}");
    }

    #[test]
    fn edit_distance_counts_insertions_deletions_substitutions_and_swaps() {
        assert_eq!(edit_distance("", ""), 0);
        assert_eq!(edit_distance("risk", "risk"), 0);
        assert_eq!(edit_distance("risc", "risk"), 1);
        assert_eq!(edit_distance("candidate", "candidates"), 1);
        assert_eq!(edit_distance("candidatess", "candidates"), 1);
        assert_eq!(edit_distance("cnadidates", "candidates"), 1);
        assert_eq!(edit_distance("", "abc"), 3);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(edit_distance("ca", "abc"), 3);
    }

    #[test]
    fn unknown_keys_get_the_closest_keys_and_never_the_list() {
        let full = Config::default().to_value();
        let s = |k: &str| suggest_keys(k, &full, &[]);
        assert_eq!(s("planner.candidate"), ["planner.candidates"]);
        assert_eq!(s("planner.risc"), ["planner.risk"]);
        assert_eq!(s("Planner.Candidates"), ["planner.candidates"]);
        assert_eq!(s("planer.cost"), ["planner.cost"]);
        assert_eq!(s("mission.candidates"), ["planner.candidates"]);
        assert_eq!(s("candidates"), ["planner.candidates"]);
        let mut both = s("planner.process_sigma");
        both.sort();
        assert_eq!(both, ["filter.process_sigma", "truth.process_sigma"]);
        assert_eq!(
            s("filter.measurment_sigma[1]"),
            ["filter.measurement_sigma[1]"]
        );
        assert!(s("zzz.qqqqqq").is_empty());
        assert!(s("planner.xyzzy").is_empty());
        assert!(s("sed").contains(&"seed".to_string()));
        assert!(suggest_keys("sed", &full, &["seed"]).is_empty());
        assert!(s("planner.candidat").len() <= MAX_SUGGESTIONS);
        for key in ["planner.candidate", "zzz.qqqqqq", "planner"] {
            let m = set(&[&format!("{key}=5")]).unwrap_err().to_string();
            assert!(m.ends_with(EVERY_KEY), "{m}");
            assert!(m.contains(&format!("`{key}`")), "{m}");
            assert!(m.len() < 300, "{} characters: {m}", m.len());
            assert!(!m.contains("orbit.mean_motion"), "{m}");
        }
        let m = set(&["planner.candidate=5"]).unwrap_err().to_string();
        assert!(m.contains("did you mean `planner.candidates`?"), "{m}");
    }

    #[test]
    fn config_values_with_unknown_keys_name_the_closest() {
        let mut v = Config::default().to_value();
        let planner = v.get_mut("planner").unwrap().as_table_mut().unwrap();
        planner.insert("candidate".into(), toml::Value::Integer(5));
        let e = config_of(&v, "spec.toml [config]").unwrap_err().report();
        assert!(
            e.contains("key `planner.candidate`")
                && e.contains("did you mean `planner.candidates`?")
                && e.ends_with(EVERY_KEY),
            "{e}"
        );
    }
}
