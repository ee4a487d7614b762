//! Claiming a run folder before the work and writing it at the end (see the module docs of
//! `output`).

use std::path::{Path, PathBuf};

use sha2::{Digest, Sha256};

use crate::config::keys::{get_path, leaf_keys};
use crate::config::Config;
use crate::error::{Error, Result};
use crate::fsio::{self, io_err, Lock};
use crate::mission::MissionReport;

use super::{run_files, Timing};

/// A run folder claimed before the work: its lock `<dir>.lock` (pid and host) is held and
/// `<dir>.partial` is made, so a target that cannot be written fails before any computing and
/// two runs never write the same folder. Dropped unfinished (a failed run or write), it removes
/// `<dir>.partial` and releases the lock, so the same `--out` works again.
#[derive(Debug)]
pub struct RunFolder {
    dir: PathBuf,
    partial: PathBuf,
    finished: bool,
    _lock: Lock,
}

impl RunFolder {
    /// The folder the run ends in.
    pub fn dir(&self) -> &Path {
        &self.dir
    }
}

impl Drop for RunFolder {
    fn drop(&mut self) {
        if !self.finished {
            let _ = std::fs::remove_dir_all(&self.partial);
        }
    }
}

fn bad_out(dir: &Path, allowed: &str) -> Error {
    Error::OutFolder {
        path: dir.to_path_buf(),
        allowed: allowed.to_string(),
    }
}

/// `<parent>/<name><suffix>` (`<name><suffix>` for a bare name, as the user wrote it).
fn sibling(dir: &Path, suffix: &str) -> PathBuf {
    let name = dir
        .file_name()
        .expect("checked by the caller")
        .to_string_lossy();
    dir.with_file_name(format!("{name}{suffix}"))
}

/// Whether `dir` is free for a run folder: absent, or (with `empty_ok`) an empty folder (a run
/// folder is renamed into place whole, so it holds no leftovers of its own: [`fsio::vacancy`]'s
/// leftovers count as taken here).
fn free(dir: &Path, empty_ok: bool) -> Result<bool> {
    Ok(match fsio::vacancy(dir)? {
        fsio::Vacancy::Absent => true,
        fsio::Vacancy::Empty => empty_ok,
        fsio::Vacancy::Leftovers | fsio::Vacancy::Taken => false,
    })
}

/// Takes the lock of `dir` and makes `<dir>.partial` (a `.partial` left by a killed run is
/// removed first: its lock was stale). `Ok(None)`: `dir` is taken (locked by a live run, or
/// present and not allowed). A symbolic link at `<dir>.lock` or `<dir>.partial` is refused
/// ([`fsio::symlink_err`]), never followed, removed or skipped.
fn try_claim(dir: &Path, empty_ok: bool) -> Result<Option<RunFolder>> {
    let parent = fsio::parent_of(dir);
    std::fs::create_dir_all(parent).map_err(|e| io_err("create the folder", parent, e))?;
    let lock = match Lock::acquire(
        &sibling(dir, ".lock"),
        &format!("the run folder {}", dir.display()),
    ) {
        Ok(l) => l,
        Err(e @ Error::Locked { .. }) => return if empty_ok { Err(e) } else { Ok(None) },
        Err(e) => return Err(e),
    };
    if !free(dir, empty_ok)? {
        return Ok(None);
    }
    let partial = sibling(dir, ".partial");
    // A symbolic link in its place is refused, not removed or followed: it is not a leftover
    // of this tool.
    fsio::refuse_symlink(&partial)?;
    if std::fs::symlink_metadata(&partial).is_ok() {
        std::fs::remove_dir_all(&partial).map_err(|e| io_err("clear", &partial, e))?;
    }
    std::fs::create_dir(&partial).map_err(|e| io_err("create", &partial, e))?;
    fsio::sync_dir(parent)?;
    Ok(Some(RunFolder {
        dir: dir.to_path_buf(),
        partial,
        finished: false,
        _lock: lock,
    }))
}

/// The default run folder's name (under `runs/`, with `-2`, `-3`, … appended by
/// [`claim_folder`] when taken): `<cost>-seed<seed>`, then the keys away from their defaults
/// other than `seed` and `planner.cost`. At most three of them whose values are plain words or
/// numbers are written out, `-<key>-<value>` each under the key's last name, in key order
/// (`tuo-seed1`, `tcm-seed3-rollout-sampled-samples-8`); any other set of keys is a short hash
/// `-h<8 hex digits>` (the first 32 bits of SHA-256 of their `key = value` lines, in key
/// order). Equal configurations get equal names and configurations that differ in any key get
/// different ones (when both are hashed, up to a 1 in 2³² collision).
pub fn default_run_name(config: &Config) -> String {
    let base = format!("{}-seed{}", config.planner.cost, config.seed);
    let value = config.to_value();
    let defaults = Config::default().to_value();
    let mut keys = leaf_keys(&defaults);
    keys.sort();
    let changed: Vec<(&String, &toml::Value)> = keys
        .iter()
        .filter(|k| *k != "seed" && *k != "planner.cost")
        .filter_map(|k| {
            let v = get_path(&value, k)?;
            (get_path(&defaults, k) != Some(v)).then_some((k, v))
        })
        .collect();
    if changed.is_empty() {
        return base;
    }
    let last = |k: &str| k.rsplit('.').next().unwrap_or(k).to_string();
    let plain = |s: &str| !s.is_empty() && s.chars().all(|c| c.is_ascii_alphanumeric() || c == '.');
    let readable: Option<Vec<String>> = changed
        .iter()
        .map(|(k, v)| {
            let text = match v {
                toml::Value::String(s) => s.clone(),
                toml::Value::Integer(i) => i.to_string(),
                toml::Value::Float(x) => format!("{x}"),
                toml::Value::Boolean(b) => b.to_string(),
                _ => return None,
            };
            let unique = keys.iter().filter(|o| last(o) == last(k)).count() == 1;
            (unique && plain(&text)).then(|| format!("{}-{text}", last(k)))
        })
        .collect();
    match readable {
        Some(parts)
            if parts.len() <= 3 && parts.iter().map(|p| p.len() + 1).sum::<usize>() <= 48 =>
        {
            format!("{base}-{}", parts.join("-"))
        }
        _ => {
            let lines: String = changed
                .iter()
                .map(|(k, v)| format!("{k} = {v}\n"))
                .collect();
            let digest = Sha256::digest(lines.as_bytes());
            format!(
                "{base}-h{}",
                digest[..4]
                    .iter()
                    .map(|b| format!("{b:02x}"))
                    .collect::<String>()
            )
        }
    }
}

/// Claims a fresh run folder before the work: `out` itself if given (it must not exist or be
/// an empty folder; not a symbolic link; a trailing `/` is ignored), else
/// `runs/<report_name>` ([`default_run_name`]) with `-2`, `-3`, … appended until one is free. A
/// folder another live run is writing is never shared: `out` is refused naming its holder, a
/// default name is skipped.
pub fn claim_folder(out: Option<&Path>, report_name: &str) -> Result<RunFolder> {
    if let Some(given) = out {
        let Some(name) = given.file_name() else {
            return Err(bad_out(
                given,
                "a folder path ending in a name (not `.`, `..` or `/`)",
            ));
        };
        let dir = given.parent().map_or(PathBuf::from(name), |p| p.join(name));
        if std::fs::symlink_metadata(&dir).is_ok_and(|m| m.file_type().is_symlink()) {
            let state = if dir.exists() { "" } else { "dangling " };
            return Err(bad_out(
                &dir,
                &format!(
                    "a new folder, not a symbolic link (this is a {state}link to {})",
                    std::fs::read_link(&dir).map_or("?".into(), |t| t.display().to_string())
                ),
            ));
        }
        let busy = || {
            bad_out(
                &dir,
                "a folder that does not exist yet or is empty (nothing is overwritten)",
            )
        };
        if !free(&dir, true)? {
            return Err(busy());
        }
        return try_claim(&dir, true)?.ok_or_else(busy);
    }
    let base = PathBuf::from("runs").join(report_name);
    for k in 1..=100_000u32 {
        let candidate = if k == 1 {
            base.clone()
        } else {
            PathBuf::from(format!("{}-{k}", base.display()))
        };
        if !free(&candidate, false)? {
            continue;
        }
        if let Some(folder) = try_claim(&candidate, false)? {
            return Ok(folder);
        }
    }
    Err(bad_out(
        &base,
        "a free default name (100000 are taken; give --out)",
    ))
}

/// Writes every file of the run folder (see the module docs) into `<dir>.partial`, `fsync`s
/// each file and the folder, then renames it to `<dir>` and `fsync`s the parent. On failure
/// `<dir>.partial` is removed. Returns the folder.
pub fn write_run(
    mut folder: RunFolder,
    report: &MissionReport,
    timing: &Timing,
) -> Result<PathBuf> {
    let files = run_files(report, timing);
    let (dir, partial) = (folder.dir.clone(), folder.partial.clone());
    for (name, text) in files {
        fsio::write_synced(&partial.join(name), text.as_bytes())?;
    }
    fsio::sync_dir(&partial)?;
    fsio::refuse_symlink(&dir)?;
    if dir.is_dir() {
        // An empty folder given with --out.
        std::fs::remove_dir(&dir).map_err(|e| io_err("replace", &dir, e))?;
    }
    std::fs::rename(&partial, &dir).map_err(|e| io_err("finish", &dir, e))?;
    folder.finished = true;
    fsio::sync_dir(fsio::parent_of(&dir))?;
    Ok(dir)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn named(sets: &[&str]) -> String {
        let sets: Vec<String> = sets.iter().map(|s| s.to_string()).collect();
        default_run_name(&Config::default().with_sets(&sets).unwrap())
    }

    /// The defaults give `<cost>-seed<seed>`; a few plain keys are written out under their
    /// last names, in key order; anything else is a hash.
    #[test]
    fn default_run_names_name_every_key_away_from_its_default() {
        assert_eq!(named(&[]), "tuo-seed1");
        assert_eq!(named(&["seed=42", "planner.cost=tcm"]), "tcm-seed42");
        assert_eq!(
            named(&["planner.rollout=sampled", "planner.candidates=200"]),
            "tuo-seed1-candidates-200-rollout-sampled"
        );
        assert_eq!(
            named(&["planner.warm_start=true"]),
            "tuo-seed1-warm_start-true"
        );
        assert_eq!(
            named(&["planner.elite_fraction=0.2"]),
            "tuo-seed1-elite_fraction-0.2"
        );
        // A key set to its default is not named.
        assert_eq!(named(&["planner.candidates=1000"]), "tuo-seed1");
        // Arrays, keys whose last name two sections share, more than three keys, and values
        // that are not plain words or numbers are hashed: `-h` and 8 hex digits.
        for sets in [
            &["truth.process_sigma=[0,0,0,0,0]"][..],
            &[
                "filter.gate_probability=0.99",
                "truth.measurement_sigma[0]=0.01",
            ],
            &[
                "planner.candidates=200",
                "planner.iterations=3",
                "planner.samples=8",
                "landmarks.count=10",
            ],
        ] {
            let name = named(sets);
            let hash = name
                .strip_prefix("tuo-seed1-h")
                .unwrap_or_else(|| panic!("{name}"));
            assert!(
                hash.len() == 8 && hash.chars().all(|c| c.is_ascii_hexdigit()),
                "{name}"
            );
        }
    }

    /// Equal configurations get equal names whatever the order their keys were set in;
    /// configurations differing in one key get different names, readable or hashed.
    #[test]
    fn default_run_names_are_deterministic_and_tell_configurations_apart() {
        assert_eq!(
            named(&["planner.candidates=200", "planner.iterations=3"]),
            named(&["planner.iterations=3", "planner.candidates=200"])
        );
        let many = [
            "planner.iterations=3",
            "planner.samples=8",
            "landmarks.count=10",
        ];
        let mut seen = std::collections::BTreeSet::new();
        for one in [
            "planner.candidates=200",
            "planner.candidates=201",
            "planner.tolerance=0.01",
            "truth.process_sigma[1]=0.001",
            "filter.process_sigma[1]=0.001",
            "orbit.d_min=16",
        ] {
            for base in [&[][..], &many[..]] {
                let mut sets = base.to_vec();
                sets.push(one);
                assert!(seen.insert(named(&sets)), "{sets:?} named like another");
            }
        }
        assert_eq!(seen.len(), 12);
    }
}
