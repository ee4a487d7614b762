//! Reading the two run folders of `ceslam diff` ([`diff_runs`]): each file of [`RUN_FILES`] as
//! leaves (`summary.json`'s dotted keys, every key of `config.toml`) or CSV columns, fed into the
//! comparison of [`super`].

use std::io::ErrorKind;
use std::path::Path;

use super::{Accumulator, Diff, Shape, Tolerance, BUILD_KEYS, MAX_TEXT_BYTES, RUN_FILES};
use crate::config::keys::dotted;
use crate::config::Config;
use crate::error::{Error, Result};

/// An [`Error::Io`] of `ceslam diff` about `path`.
fn bad(path: &Path, kind: ErrorKind, message: String) -> Error {
    Error::io(
        format!("cannot compare {}", path.display()),
        std::io::Error::new(kind, message),
    )
}

/// Checks that `dir` is a run folder (a folder with a `summary.json`).
fn check_run_folder(dir: &Path) -> Result<()> {
    const WHAT: &str =
        "a run folder is what `ceslam run` writes: summary.json, config.toml and its CSV files";
    let meta = std::fs::metadata(dir).map_err(|e| bad(dir, e.kind(), format!("{e} ({WHAT})")))?;
    if !meta.is_dir() {
        return Err(bad(
            dir,
            ErrorKind::InvalidInput,
            format!("not a folder ({WHAT})"),
        ));
    }
    if !dir.join("summary.json").is_file() {
        let what = if dir.join("study.json").is_file() {
            format!(
                "a study store, not a run folder ({WHAT}; `ceslam study compare` compares stores)"
            )
        } else {
            format!("not a run folder: it has no summary.json ({WHAT})")
        };
        return Err(bad(dir, ErrorKind::InvalidInput, what));
    }
    Ok(())
}

/// Compares the run folders `a` and `b` (as `ceslam run` writes them), numbers within
/// `tolerance`. An error (exit status 2 of `ceslam diff`) for a path that is not a run folder
/// (no `summary.json`) or a file that cannot be read or parsed.
pub fn diff_runs(a: &Path, b: &Path, tolerance: Tolerance) -> Result<Diff> {
    check_run_folder(a)?;
    check_run_folder(b)?;
    let mut diff = Diff {
        a: a.to_path_buf(),
        b: b.to_path_buf(),
        tolerance,
        files: 0,
        columns: Vec::new(),
        shapes: Vec::new(),
        notes: Vec::new(),
    };
    for file in RUN_FILES {
        let (pa, pb) = (a.join(file), b.join(file));
        match (pa.exists(), pb.exists()) {
            (false, false) => continue,
            (true, false) | (false, true) => {
                diff.shapes.push(Shape::File {
                    file: file.to_string(),
                    in_a: pa.exists(),
                });
                continue;
            }
            (true, true) => {}
        }
        diff.files += 1;
        if file.ends_with(".csv") {
            diff_csv(file, &pa, &pb, &mut diff)?;
        } else {
            let (la, lb) = if file == "summary.json" {
                (json_leaves(&pa)?, json_leaves(&pb)?)
            } else {
                (toml_leaves(&pa)?, toml_leaves(&pb)?)
            };
            diff_leaves(file, la, lb, file == "config.toml", &mut diff);
        }
    }
    Ok(diff)
}

/// A text file read whole (at most [`MAX_TEXT_BYTES`]).
fn read_text(path: &Path) -> Result<String> {
    crate::fsio::read_text_limited(path, "run file", MAX_TEXT_BYTES)
}

/// The leaves of `summary.json`: dotted keys (`controlled.observed`, array elements as `[i]`)
/// and their values as written.
fn json_leaves(path: &Path) -> Result<Vec<(String, String)>> {
    fn walk(prefix: String, v: &serde_json::Value, out: &mut Vec<(String, String)>) {
        match v {
            serde_json::Value::Object(m) => {
                for (k, x) in m {
                    let key = dotted(&prefix, k);
                    walk(key, x, out);
                }
            }
            serde_json::Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    walk(format!("{prefix}[{i}]"), x, out);
                }
            }
            serde_json::Value::String(s) => out.push((prefix, s.clone())),
            other => out.push((prefix, other.to_string())),
        }
    }
    let text = read_text(path)?;
    let v: serde_json::Value = serde_json::from_str(&text)
        .map_err(|e| bad(path, ErrorKind::InvalidData, format!("not valid JSON: {e}")))?;
    let mut out = Vec::new();
    walk(String::new(), &v, &mut out);
    Ok(out)
}

/// The leaves of `config.toml`: every configuration key (those left out at their defaults
/// included) where it parses as this version's configuration, else its own keys; array
/// elements as `[i]`.
fn toml_leaves(path: &Path) -> Result<Vec<(String, String)>> {
    fn walk(prefix: String, v: &toml::Value, out: &mut Vec<(String, String)>) {
        match v {
            toml::Value::Table(t) => {
                for (k, x) in t {
                    let key = dotted(&prefix, k);
                    walk(key, x, out);
                }
            }
            toml::Value::Array(a) => {
                for (i, x) in a.iter().enumerate() {
                    walk(format!("{prefix}[{i}]"), x, out);
                }
            }
            toml::Value::String(s) => out.push((prefix, s.clone())),
            other => out.push((prefix, other.to_string())),
        }
    }
    let text = read_text(path)?;
    let v = match Config::from_toml(&text, path) {
        Ok(c) => c.to_value(),
        Err(_) => toml::from_str::<toml::Value>(&text).map_err(|e| {
            bad(
                path,
                ErrorKind::InvalidData,
                format!("not valid TOML: {}", e.to_string().trim_end()),
            )
        })?,
    };
    let mut out = Vec::new();
    walk(String::new(), &v, &mut out);
    Ok(out)
}

/// Compares two files' keys, each a column of one row.
fn diff_leaves(
    file: &str,
    a: Vec<(String, String)>,
    b: Vec<(String, String)>,
    exact: bool,
    diff: &mut Diff,
) {
    let tol = diff.tolerance;
    let b_map: std::collections::HashMap<&str, &str> =
        b.iter().map(|(k, v)| (k.as_str(), v.as_str())).collect();
    let a_keys: std::collections::HashSet<&str> = a.iter().map(|(k, _)| k.as_str()).collect();
    for (key, va) in &a {
        let build = file == "summary.json" && BUILD_KEYS.contains(&key.as_str());
        match b_map.get(key.as_str()) {
            Some(vb) if build => {
                if va != vb {
                    diff.notes.push(format!(
                        "{file} `{key}` differs ({va} against {vb}): another build, not compared"
                    ));
                }
            }
            Some(vb) => {
                let mut acc = Accumulator::new(exact);
                acc.push(None, va, vb, &tol);
                diff.columns.push(acc.finish(file, key));
            }
            None if build => {}
            None => diff.shapes.push(Shape::Column {
                file: file.to_string(),
                name: key.clone(),
                in_a: true,
            }),
        }
    }
    for (key, _) in &b {
        let build = file == "summary.json" && BUILD_KEYS.contains(&key.as_str());
        if !build && !a_keys.contains(key.as_str()) {
            diff.shapes.push(Shape::Column {
                file: file.to_string(),
                name: key.clone(),
                in_a: false,
            });
        }
    }
}

/// A CSV reader of a run file.
fn csv_reader(path: &Path) -> Result<csv::Reader<std::fs::File>> {
    let file = std::fs::File::open(path).map_err(|e| crate::fsio::io_err("read", path, e))?;
    Ok(csv::ReaderBuilder::new()
        .has_headers(true)
        .from_reader(file))
}

/// A CSV error as an error of `ceslam diff`.
fn csv_error(path: &Path, e: csv::Error) -> Error {
    bad(
        path,
        ErrorKind::InvalidData,
        format!("not a readable CSV file: {e}"),
    )
}

/// Compares two CSV files column by column (by name) and row by row (in order).
fn diff_csv(file: &str, pa: &Path, pb: &Path, diff: &mut Diff) -> Result<()> {
    let tol = diff.tolerance;
    let (mut ra, mut rb) = (csv_reader(pa)?, csv_reader(pb)?);
    let ha = ra.headers().map_err(|e| csv_error(pa, e))?.clone();
    let hb = rb.headers().map_err(|e| csv_error(pb, e))?.clone();
    let mut pairs: Vec<(usize, usize, Accumulator)> = Vec::new();
    for (i, name) in ha.iter().enumerate() {
        match hb.iter().position(|n| n == name) {
            Some(j) => pairs.push((i, j, Accumulator::new(false))),
            None => diff.shapes.push(Shape::Column {
                file: file.to_string(),
                name: name.to_string(),
                in_a: true,
            }),
        }
    }
    for name in hb.iter().filter(|n| !ha.iter().any(|m| m == *n)) {
        diff.shapes.push(Shape::Column {
            file: file.to_string(),
            name: name.to_string(),
            in_a: false,
        });
    }
    let (mut xa, mut xb) = (csv::StringRecord::new(), csv::StringRecord::new());
    let (mut na, mut nb) = (0u64, 0u64);
    loop {
        let more_a = ra.read_record(&mut xa).map_err(|e| csv_error(pa, e))?;
        let more_b = rb.read_record(&mut xb).map_err(|e| csv_error(pb, e))?;
        na += u64::from(more_a);
        nb += u64::from(more_b);
        match (more_a, more_b) {
            (true, true) => {
                let line = xa.position().map(|p| p.line());
                for (i, j, acc) in &mut pairs {
                    acc.push(
                        line,
                        xa.get(*i).unwrap_or(""),
                        xb.get(*j).unwrap_or(""),
                        &tol,
                    );
                }
            }
            (false, false) => break,
            // One file is longer: count its rows.
            (true, false) => {
                while ra.read_record(&mut xa).map_err(|e| csv_error(pa, e))? {
                    na += 1;
                }
                break;
            }
            (false, true) => {
                while rb.read_record(&mut xb).map_err(|e| csv_error(pb, e))? {
                    nb += 1;
                }
                break;
            }
        }
    }
    if na != nb {
        diff.shapes.push(Shape::Rows {
            file: file.to_string(),
            a: na,
            b: nb,
        });
    }
    for (i, _, acc) in pairs {
        diff.columns.push(acc.finish(file, &ha[i]));
    }
    Ok(())
}
