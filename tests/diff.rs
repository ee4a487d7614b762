//! `ceslam diff` through the binary: equal runs, runs that differ, tolerances and bad input.

mod common;
use common::ceslam;

use std::path::{Path, PathBuf};
use std::sync::OnceLock;

/// A small run of `seed` into `dir/name`.
fn run(dir: &Path, name: &str, seed: u64) -> PathBuf {
    let out = dir.join(name);
    let seed = seed.to_string();
    let o = ceslam(&[
        "run",
        "--backend",
        "cpu",
        "-q",
        "--candidates",
        "40",
        "--iterations",
        "2",
        "--seed",
        &seed,
        "--out",
        out.to_str().unwrap(),
    ]);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    out
}

/// Two runs of seed 1 and one of seed 2, made once for every test of this file.
fn runs() -> &'static (common::Scratch, [PathBuf; 3]) {
    static RUNS: OnceLock<(common::Scratch, [PathBuf; 3])> = OnceLock::new();
    RUNS.get_or_init(|| {
        let dir = common::Scratch::new("diff", "runs");
        let r = [run(&dir, "a", 1), run(&dir, "b", 1), run(&dir, "c", 2)];
        (dir, r)
    })
}

/// `ceslam diff a b [extra]`: exit status, stdout, stderr.
fn diff(a: &Path, b: &Path, extra: &[&str]) -> (i32, String, String) {
    let mut args = vec!["diff", a.to_str().unwrap(), b.to_str().unwrap()];
    args.extend_from_slice(extra);
    let o = ceslam(&args);
    (
        o.status.code().unwrap(),
        String::from_utf8(o.stdout).unwrap(),
        String::from_utf8(o.stderr).unwrap(),
    )
}

/// A copy of run folder `from` into `to`, with `edit` applied to its `summary.json`.
fn copy_with_summary(from: &Path, to: &Path, edit: impl Fn(&str) -> String) {
    std::fs::create_dir_all(to).unwrap();
    for entry in std::fs::read_dir(from).unwrap() {
        let path = entry.unwrap().path();
        std::fs::copy(&path, to.join(path.file_name().unwrap())).unwrap();
    }
    let summary = std::fs::read_to_string(to.join("summary.json")).unwrap();
    let edited = edit(&summary);
    assert_ne!(edited, summary, "the edit changed nothing");
    std::fs::write(to.join("summary.json"), edited).unwrap();
}

/// `summary.json` with its `"landmark_rmse"` of the controlled run multiplied by `factor`.
fn scale_rmse(summary: &str, factor: f64) -> String {
    let mut v: serde_json::Value = serde_json::from_str(summary).unwrap();
    let x = &mut v["controlled"]["landmark_rmse"];
    *x = serde_json::json!(x.as_f64().unwrap() * factor);
    serde_json::to_string_pretty(&v).unwrap()
}

#[test]
fn two_runs_of_the_same_seed_are_identical() {
    let (_, [a, b, _]) = runs();
    let (code, out, err) = diff(a, b, &[]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.starts_with("identical: "), "{out}");
    assert!(out.contains("timing.json is not compared"), "{out}");
    // A folder against itself, too.
    let (code, out, _) = diff(a, a, &[]);
    assert_eq!(code, 0);
    assert!(out.contains("identical"), "{out}");
}

#[test]
fn runs_of_two_seeds_differ_in_the_trajectory() {
    let (_, [a, _, c]) = runs();
    let (code, out, err) = diff(a, c, &[]);
    assert_eq!(code, 1, "{out}{err}");
    assert!(out.starts_with("differ: "), "{out}");
    let row = out
        .lines()
        .find(|l| l.starts_with("trajectory.csv") && l.contains("true_x"))
        .unwrap_or_else(|| panic!("no trajectory.csv true_x row: {out}"));
    assert!(row.contains("numeric"), "{row}");
    // Discrete columns are counted, the seed among them.
    assert!(
        out.lines()
            .any(|l| l.starts_with("config.toml") && l.contains("seed") && l.contains("discrete")),
        "{out}"
    );
    assert!(
        out.lines()
            .any(|l| l.starts_with("trajectory.csv") && l.contains(" visible ")),
        "{out}"
    );
    // Most different first: the largest relative differences of the numeric rows never grow.
    let header = out.lines().find(|l| l.starts_with("file ")).unwrap();
    assert!(header.contains("max rel"), "{header}");
    let rel: Vec<f64> = out
        .lines()
        .skip_while(|l| !l.starts_with("file "))
        .skip(1)
        .map(|l| l.split_whitespace().collect::<Vec<_>>())
        .filter(|f| f.len() > 6 && f[2] == "numeric")
        .map(|f| f[6].parse().unwrap())
        .collect();
    assert!(rel.len() > 10, "{out}");
    assert!(rel.windows(2).all(|w| w[0] >= w[1]), "{rel:?}");
}

#[test]
fn a_hand_edited_summary_number_differs_only_there() {
    let (dir, [a, _, _]) = runs();
    let edited = dir.join("edited");
    copy_with_summary(a, &edited, |s| scale_rmse(s, 1.001));
    let (code, out, err) = diff(a, &edited, &[]);
    assert_eq!(code, 1, "{out}{err}");
    let rows: Vec<&str> = out
        .lines()
        .skip_while(|l| !l.starts_with("file "))
        .skip(1)
        .filter(|l| !l.starts_with("note:"))
        .collect();
    assert_eq!(rows.len(), 1, "{out}");
    assert!(
        rows[0].starts_with("summary.json") && rows[0].contains("controlled.landmark_rmse"),
        "{out}"
    );
    assert!(rows[0].contains("1/1") && rows[0].contains("9.99"), "{out}");
    assert!(out.contains("1 of "), "{out}");
    // Within a loose tolerance it passes, and says by how much it differs.
    let (code, out, err) = diff(a, &edited, &["--rtol", "1"]);
    assert_eq!(code, 0, "{out}{err}");
    assert!(out.starts_with("equal within rtol 1, atol 0"), "{out}");
    assert!(out.contains("controlled.landmark_rmse"), "{out}");
    // So does an absolute tolerance of its size, not one below it.
    assert_eq!(diff(a, &edited, &["--atol", "1e-3"]).0, 0);
    assert_eq!(diff(a, &edited, &["--atol", "1e-6"]).0, 1);
}

#[test]
fn files_and_rows_that_differ_in_shape_are_reported() {
    let (dir, [a, _, _]) = runs();
    let cut = dir.join("cut");
    copy_with_summary(a, &cut, |s| {
        s.replace("\"seed\": 1,", "\"seed\": 1, \"extra\": 3,")
    });
    std::fs::remove_file(cut.join("ce_costs.csv")).unwrap();
    let landmarks = std::fs::read_to_string(cut.join("landmarks.csv")).unwrap();
    let fewer: String = landmarks
        .lines()
        .take(5)
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(cut.join("landmarks.csv"), fewer).unwrap();
    let (code, out, err) = diff(a, &cut, &[]);
    assert_eq!(code, 1, "{out}{err}");
    assert!(out.contains("3 differences of shape"), "{out}");
    assert!(
        out.contains(&format!("ce_costs.csv: only in {}", a.display())),
        "{out}"
    );
    assert!(out.contains("landmarks.csv: 60 rows against 4"), "{out}");
    assert!(
        out.contains(&format!("summary.json: `extra` only in {}", cut.display())),
        "{out}"
    );
}

#[test]
fn a_folder_that_is_not_a_run_folder_is_bad_input() {
    let (dir, [a, _, _]) = runs();
    let empty = dir.join("not-a-run");
    std::fs::create_dir_all(&empty).unwrap();
    let (code, out, err) = diff(a, &empty, &[]);
    assert_eq!(code, 2, "{out}{err}");
    assert!(out.is_empty(), "{out}");
    assert!(
        err.contains(&empty.display().to_string())
            && err.contains("not a run folder")
            && err.contains("summary.json"),
        "{err}"
    );
    let missing = dir.join("missing");
    let (code, _, err) = diff(&missing, a, &[]);
    assert_eq!(code, 2);
    assert!(err.contains(&missing.display().to_string()), "{err}");
    // A file that is not what it should be.
    let broken = dir.join("broken");
    copy_with_summary(a, &broken, |_| "{ not json".to_string());
    let (code, _, err) = diff(a, &broken, &[]);
    assert_eq!(code, 2);
    assert!(
        err.contains("summary.json") && err.contains("not valid JSON"),
        "{err}"
    );
    // A bad tolerance is refused by the parser.
    let (code, _, err) = diff(a, a, &["--rtol", "-1"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("a finite number, 0 or more"), "{err}");
}
