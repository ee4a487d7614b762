//! The study store through the binary: SIGKILL and resume, torn lines, shards and merge,
//! refusal of changed specs and foreign stores, sector studies' CE history.

mod common;
use common::{ceslam, stdout_of_success as ok};

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_ceslam");

/// A fresh folder under the target's temporary directory.
fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("study-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

/// 2 × 2 grid × 2 seeds of short TUO missions (8 runs, about a second).
const SPEC: &str = "kind = \"mission\"\nseeds = 2\nbackend = \"cpu\"\n\
[config]\nplanner.cost = \"tuo\"\nplanner.candidates = 50\nplanner.iterations = 2\n\
[[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n\
[[sweep]]\nkey = \"planner.actuation_weight\"\nvalues = [1e-4, 1e-3]\n";

fn write_spec(dir: &Path, text: &str) -> PathBuf {
    let p = dir.join("spec.toml");
    std::fs::write(&p, text).unwrap();
    p
}

fn refused(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "expected a refusal, got {err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` not in: {err}");
    }
}

/// Rows of a CSV file (no quoted fields in these stores), header first.
fn rows(path: &Path) -> Vec<Vec<String>> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.split(',').map(String::from).collect())
        .collect()
}

/// Rows without the last column (`wall_s`, the one value that differs between repeats).
fn without_wall(rows: &[Vec<String>]) -> Vec<Vec<String>> {
    rows.iter().map(|r| r[..r.len() - 1].to_vec()).collect()
}

fn study(spec: &Path, out: &Path, extra: &[&str]) -> Output {
    let mut args = vec![
        "study",
        spec.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "-q",
    ];
    args.extend_from_slice(extra);
    ceslam(&args)
}

/// Every run id exactly once, the file sorted by id.
fn assert_complete(runs: &[Vec<String>], n: u64) {
    let ids: Vec<u64> = runs[1..].iter().map(|r| r[0].parse().unwrap()).collect();
    assert_eq!(ids, (0..n).collect::<Vec<_>>());
}

#[test]
fn sigkill_then_resume_finishes_every_run_once_and_keeps_earlier_rows() {
    let dir = scratch("kill");
    // 2 × 3 grid × 3 seeds = 18 runs, one at a time, so the kill lands mid-study.
    let spec = write_spec(
        &dir,
        &SPEC
            .replace("seeds = 2", "seeds = 3")
            .replace("values = [0.1, 0.2]", "values = [0.1, 0.2, 0.3]"),
    );
    let store = dir.join("store");
    let runs_csv = store.join("runs.csv");
    let mut child = Command::new(BIN)
        .args([
            "study",
            spec.to_str().unwrap(),
            "--out",
            store.to_str().unwrap(),
        ])
        .args(["-q", "--jobs", "1", "--threads", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    loop {
        let n = std::fs::read_to_string(&runs_csv).map_or(0, |t| t.lines().count());
        if n >= 4 {
            break; // header + 3 runs
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no rows appeared"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    child.kill().unwrap(); // SIGKILL on Unix
    let status = child.wait().unwrap();
    assert!(!status.success(), "the study finished before the kill");
    let before = std::fs::read_to_string(&runs_csv).unwrap();
    let complete_before: Vec<&str> = before
        .split_inclusive('\n')
        .filter(|l| l.ends_with('\n'))
        .collect();
    assert!(
        complete_before.len() < 19,
        "the kill came too late to test anything"
    );
    assert!(!store.join("aggregate.csv").exists());

    ok(&study(&spec, &store, &["--resume"]));
    let after = std::fs::read_to_string(&runs_csv).unwrap();
    for line in &complete_before {
        assert!(
            after.contains(line),
            "row changed or lost by the resume: {line}"
        );
    }
    let runs = rows(&runs_csv);
    assert_complete(&runs, 18);
    assert!(store.join("aggregate.csv").exists());

    // Same results as an uninterrupted study (wall time aside).
    let reference = dir.join("reference");
    ok(&study(&spec, &reference, &[]));
    assert_eq!(
        without_wall(&runs),
        without_wall(&rows(&reference.join("runs.csv")))
    );
    assert_eq!(
        std::fs::read(store.join("aggregate.csv")).unwrap(),
        std::fs::read(reference.join("aggregate.csv")).unwrap()
    );
}

#[test]
fn a_torn_last_line_is_dropped_and_its_run_redone() {
    let dir = scratch("torn");
    let spec = write_spec(&dir, SPEC);
    let store = dir.join("store");
    ok(&study(&spec, &store, &[]));
    let runs_csv = store.join("runs.csv");
    let full = rows(&runs_csv);
    let text = std::fs::read_to_string(&runs_csv).unwrap();
    let lines: Vec<&str> = text.split_inclusive('\n').collect();
    // Drop the last row and tear the one before it in the middle, as a kill -9 mid-write would.
    let torn = &lines[lines.len() - 2][..20];
    let cut = lines[..lines.len() - 2].concat() + torn;
    std::fs::write(&runs_csv, &cut).unwrap();
    std::fs::remove_file(store.join("aggregate.csv")).unwrap();
    ok(&study(&spec, &store, &["--resume"]));
    let again = rows(&runs_csv);
    assert_complete(&again, 8);
    assert_eq!(without_wall(&again), without_wall(&full));
    // The six untouched rows are byte-identical, wall time included.
    assert_eq!(again[..7], full[..7]);
}

#[test]
fn two_shards_merged_equal_the_single_process_study() {
    let dir = scratch("shards");
    let spec = write_spec(&dir, SPEC);
    let whole = dir.join("whole");
    ok(&study(&spec, &whole, &[]));
    let (s0, s1, merged) = (dir.join("s0"), dir.join("s1"), dir.join("merged"));
    ok(&study(&spec, &s0, &["--shard", "0/2"]));
    ok(&study(&spec, &s1, &["--shard", "1/2", "--jobs", "1"]));
    let ids = |p: &Path| -> Vec<u64> {
        rows(&p.join("runs.csv"))[1..]
            .iter()
            .map(|r| r[0].parse().unwrap())
            .collect()
    };
    assert_eq!(ids(&s0), [0, 2, 4, 6]);
    assert_eq!(ids(&s1), [1, 3, 5, 7]);
    let out = ceslam(&[
        "study",
        "merge",
        "--out",
        merged.to_str().unwrap(),
        s1.to_str().unwrap(),
        s0.to_str().unwrap(),
    ]);
    ok(&out);
    let (a, b) = (
        rows(&merged.join("runs.csv")),
        rows(&whole.join("runs.csv")),
    );
    assert_complete(&a, 8);
    assert_eq!(
        without_wall(&a),
        without_wall(&b),
        "row for row, wall time aside"
    );
    assert_eq!(
        std::fs::read(merged.join("aggregate.csv")).unwrap(),
        std::fs::read(whole.join("aggregate.csv")).unwrap()
    );
    let json = |p: &Path| -> serde_json::Value {
        serde_json::from_str(&std::fs::read_to_string(p.join("study.json")).unwrap()).unwrap()
    };
    assert_eq!(json(&merged), json(&whole));
}

#[test]
fn changed_specs_foreign_stores_and_duplicates_are_refused() {
    let dir = scratch("refuse");
    let spec = write_spec(&dir, SPEC);
    let store = dir.join("store");
    ok(&study(&spec, &store, &["--shard", "0/2"]));
    // Without --resume an existing store is never touched.
    refused(&study(&spec, &store, &["--shard", "0/2"]), &["--resume"]);
    // The same spec, another shard.
    refused(
        &study(&spec, &store, &["--resume", "--shard", "1/2"]),
        &["shard 0/2"],
    );
    // A changed spec.
    let changed = dir.join("changed.toml");
    std::fs::write(&changed, SPEC.replace("seeds = 2", "seeds = 3")).unwrap();
    refused(
        &study(&changed, &store, &["--resume", "--shard", "0/2"]),
        &["different spec", "seeds"],
    );
    let changed_base = dir.join("changed-base.toml");
    std::fs::write(
        &changed_base,
        SPEC.replace("candidates = 50", "candidates = 60"),
    )
    .unwrap();
    refused(
        &study(&changed_base, &store, &["--resume", "--shard", "0/2"]),
        &["different spec", "base"],
    );
    // A folder that is not a store.
    let other = dir.join("not-a-store");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "x").unwrap();
    refused(&study(&spec, &other, &["--resume"]), &["not empty"]);
    // Merge: a duplicate shard, and a store of another spec.
    let s = store.to_str().unwrap();
    refused(
        &ceslam(&[
            "study",
            "merge",
            "--out",
            dir.join("m1").to_str().unwrap(),
            s,
            s,
        ]),
        &["also in"],
    );
    let foreign = dir.join("foreign");
    ok(&study(&changed, &foreign, &["--shard", "1/2"]));
    refused(
        &ceslam(&[
            "study",
            "merge",
            "--out",
            dir.join("m2").to_str().unwrap(),
            s,
            foreign.to_str().unwrap(),
        ]),
        &["different spec"],
    );
    assert!(!dir.join("m1").exists() && !dir.join("m2").exists());
    // A bad value in a sweep names the key, the value and the rule, before anything is written.
    let bad = dir.join("bad.toml");
    std::fs::write(&bad, SPEC.replace("[0.1, 0.2]", "[0.1, 1.5]")).unwrap();
    refused(
        &study(&bad, &dir.join("bad-store"), &[]),
        &["planner.elite_fraction", "1.5", "<= 1"],
    );
    assert!(!dir.join("bad-store").exists());
}

#[test]
fn a_sector_study_records_the_cost_history_of_every_run() {
    let dir = scratch("sector");
    let spec = write_spec(
        &dir,
        "kind = \"sector\"\nseeds = 2\nbackend = \"cpu\"\nsector = 7\n\
         [config]\nplanner.candidates = 60\nplanner.iterations = 4\nplanner.tolerance = 0.0\n\
         [[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.3]\n",
    );
    let store = dir.join("store");
    ok(&study(&spec, &store, &["--shard", "0/2"]));
    ok(&study(&spec, &dir.join("s1"), &["--shard", "1/2"]));
    let merged = dir.join("merged");
    ok(&ceslam(&[
        "study",
        "merge",
        "--out",
        merged.to_str().unwrap(),
        store.to_str().unwrap(),
        dir.join("s1").to_str().unwrap(),
    ]));
    let whole = dir.join("whole");
    ok(&study(&spec, &whole, &[]));
    // A store killed after runs 2 and 3 wrote their CE tables but before their rows in
    // runs.csv committed them (the last cost row torn in the middle), then resumed.
    let resumed = dir.join("resumed");
    std::fs::create_dir_all(&resumed).unwrap();
    for name in DETAIL_FILES.iter().chain(&["study.json", "runs.csv"]) {
        std::fs::copy(whole.join(name), resumed.join(name)).unwrap();
    }
    let runs_text = std::fs::read_to_string(whole.join("runs.csv")).unwrap();
    let kept: String = runs_text.split_inclusive('\n').take(3).collect();
    std::fs::write(resumed.join("runs.csv"), kept).unwrap();
    let costs_text = std::fs::read_to_string(whole.join("costs.csv")).unwrap();
    std::fs::write(
        resumed.join("costs.csv"),
        &costs_text[..costs_text.len() - 3],
    )
    .unwrap();
    ok(&study(&spec, &resumed, &["--resume"]));
    for name in DETAIL_FILES {
        let reference = std::fs::read(whole.join(name)).unwrap();
        assert_eq!(
            std::fs::read(merged.join(name)).unwrap(),
            reference,
            "{name}: merged shards"
        );
        assert_eq!(
            std::fs::read(resumed.join(name)).unwrap(),
            reference,
            "{name}: killed and resumed"
        );
    }
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("study.json")).unwrap()).unwrap();
    assert_eq!(info["ce_detail"], true);
    let runs = rows(&whole.join("runs.csv"));
    let history = rows(&whole.join("history.csv"));
    let costs = rows(&whole.join("costs.csv"));
    let distribution = rows(&whole.join("distribution.csv"));
    assert_eq!(costs[0], ["run_id", "iteration", "rank", "cost"]);
    assert_eq!(
        distribution[0],
        ["run_id", "iteration", "box", "mu", "sigma"]
    );
    let col = |name: &str| runs[0].iter().position(|h| h == name).unwrap();
    let hcol = |name: &str| history[0].iter().position(|h| h == name).unwrap();
    assert_complete(&runs, 4);
    for r in &runs[1..] {
        let its: Vec<&Vec<String>> = history[1..].iter().filter(|h| h[0] == r[0]).collect();
        assert_eq!(its.len(), 4, "tolerance 0 runs every iteration");
        assert_eq!(r[col("ce_iterations")], "4");
        let last = its.last().unwrap();
        assert_eq!(last[hcol("best_cost")], r[col("ce_best")]);
        assert_eq!(last[hcol("null_cost")], r[col("null_cost")]);
        let best: Vec<f64> = its
            .iter()
            .map(|h| h[hcol("best_cost")].parse().unwrap())
            .collect();
        assert!(
            best.windows(2).all(|w| w[1] <= w[0]),
            "best so far never rises: {best:?}"
        );
        for h in &its {
            let (min, max): (f64, f64) = (
                h[hcol("min")].parse().unwrap(),
                h[hcol("max")].parse().unwrap(),
            );
            assert!(min <= max);
            // The iteration's sorted costs: as many as candidates, ascending, from min to
            // max, ranks 0, 1, …; and the sampling distribution, one μ and σ > 0 per box.
            let of_it = |t: &[Vec<String>]| -> Vec<Vec<String>> {
                t[1..]
                    .iter()
                    .filter(|c| c[0] == r[0] && c[1] == h[hcol("iteration")])
                    .cloned()
                    .collect()
            };
            let c = of_it(&costs);
            assert_eq!(c.len().to_string(), h[hcol("candidates")]);
            let values: Vec<f64> = c.iter().map(|c| c[3].parse().unwrap()).collect();
            assert!(values.windows(2).all(|w| w[0] <= w[1]), "{values:?}");
            assert_eq!((values[0], values[values.len() - 1]), (min, max));
            assert!(c.iter().enumerate().all(|(k, c)| c[2] == k.to_string()));
            let d = of_it(&distribution);
            assert_eq!(
                d.len(),
                5,
                "one row per box (timing.boxes = 5, the default)"
            );
            for (k, row) in d.iter().enumerate() {
                assert_eq!(row[2], (k + 1).to_string());
                let (mu, sigma): (f64, f64) = (row[3].parse().unwrap(), row[4].parse().unwrap());
                assert!(mu.is_finite() && sigma > 0.0, "{row:?}");
            }
        }
    }
}

/// The per-iteration tables of a sector store.
const DETAIL_FILES: [&str; 3] = ["history.csv", "costs.csv", "distribution.csv"];

#[test]
fn a_second_process_on_a_store_is_refused_and_a_killed_holders_lock_is_stale() {
    let dir = scratch("lock");
    // 3 × 2 grid × 8 seeds = 48 runs, one at a time: the first process is still running when
    // the second starts.
    let spec = write_spec(
        &dir,
        &SPEC
            .replace("seeds = 2", "seeds = 8")
            .replace("values = [0.1, 0.2]", "values = [0.1, 0.2, 0.3]"),
    );
    let store = dir.join("store");
    let mut first = Command::new(BIN)
        .args([
            "study",
            spec.to_str().unwrap(),
            "--out",
            store.to_str().unwrap(),
        ])
        .args(["-q", "--jobs", "1", "--threads", "1"])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while std::fs::read_to_string(store.join("runs.csv")).map_or(0, |t| t.lines().count()) < 2 {
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no rows appeared"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let second = study(&spec, &store, &["--resume"]);
    let still_running = first.try_wait().unwrap().is_none();
    first.kill().unwrap();
    first.wait().unwrap();
    assert!(
        still_running,
        "the first study ended before the second started"
    );
    refused(
        &second,
        &[
            "in use by pid",
            &format!("pid {}", first.id()),
            &ceslam::fsio::host_name(),
        ],
    );
    // The killed holder's lock is stale: the next --resume takes it over and finishes the
    // store, every run once.
    assert!(store.join(".lock").exists());
    ok(&study(&spec, &store, &["--resume"]));
    assert_complete(&rows(&store.join("runs.csv")), 48);
    assert!(!store.join(".lock").exists());
    // plot and merge read the store.
    ok(&ceslam(&[
        "study",
        "merge",
        "--out",
        dir.join("merged").to_str().unwrap(),
        store.to_str().unwrap(),
    ]));
}

#[test]
fn a_store_killed_while_being_made_is_made_again() {
    let dir = scratch("made");
    let spec = write_spec(&dir, SPEC);
    // What a kill during the creation of the store leaves: only study.json.tmp (and a lock).
    for (name, resume) in [("resumed", true), ("fresh", false)] {
        let store = dir.join(name);
        std::fs::create_dir_all(&store).unwrap();
        std::fs::write(store.join("study.json.tmp"), "{").unwrap();
        let extra: &[&str] = if resume { &["--resume"] } else { &[] };
        ok(&study(&spec, &store, extra));
        assert_complete(&rows(&store.join("runs.csv")), 8);
        assert!(!store.join("study.json.tmp").exists());
    }
    // Anything else in the folder is still refused.
    let other = dir.join("other");
    std::fs::create_dir_all(&other).unwrap();
    std::fs::write(other.join("notes.txt"), "keep").unwrap();
    refused(&study(&spec, &other, &["--resume"]), &["not empty"]);
    assert_eq!(std::fs::read_dir(&other).unwrap().count(), 1);
}

#[test]
fn grid_seed_and_range_limits_are_refused_up_front_without_a_store() {
    let dir = scratch("limits");
    let cases: &[(&str, &[&str])] = &[
        (
            "kind = \"mission\"\nseeds = 1\n[[sweep]]\nkey = \"planner.tolerance\"\nlinspace = [0.0, 1.0, 100000]\n[[sweep]]\nkey = \"planner.actuation_weight\"\nlinspace = [0.0, 1.0, 100000]\n",
            &["100000 × 100000 = 10000000000 grid points", "at most 100000"],
        ),
        (
            "kind = \"mission\"\nseeds = 4294967295\n",
            &["`seeds` = 4294967295", "1 to 1000000"],
        ),
        (
            "kind = \"mission\"\nseeds = 1000\n[[sweep]]\nkey = \"planner.tolerance\"\nlinspace = [0.0, 1.0, 20000]\n",
            &["20000000 runs", "at most 10000000"],
        ),
        (
            "kind = \"mission\"\nseeds = 1\n[[sweep]]\nkey = \"planner.tolerance\"\nrange = { from = 0.0, to = 1.0, step = 1e-300 }\n",
            &["planner.tolerance", "too many values", "1e-300"],
        ),
        (
            "kind = \"mission\"\nseeds = 2\nfirst_seed = 9223372036854775807\n",
            &["`first_seed` = 9223372036854775807", "2^63"],
        ),
        (
            "kind = \"mission\"\nseeds = 1\n[config]\nplanner.candidates = \"x\"\n",
            &["planner.candidates", "expected u32"],
        ),
    ];
    for (text, needles) in cases {
        let spec = write_spec(&dir, text);
        let store = dir.join("store");
        refused(&study(&spec, &store, &[]), needles);
        assert!(!store.exists(), "a refused spec left a store");
    }
}

#[test]
fn repeated_rows_left_by_two_unlocked_processes_are_repaired_by_resume() {
    let dir = scratch("repeats");
    let spec = write_spec(&dir, SPEC);
    let store = dir.join("store");
    ok(&study(&spec, &store, &[]));
    let runs_csv = store.join("runs.csv");
    let reference = std::fs::read_to_string(&runs_csv).unwrap();
    // What two concurrent --resume left before the lock: run 2 twice, the wall time aside.
    let row2 = reference.lines().nth(3).unwrap();
    assert!(row2.starts_with("2,"), "{row2}");
    let (body, _) = row2.rsplit_once(',').unwrap();
    std::fs::write(&runs_csv, format!("{reference}{body},99.5\n")).unwrap();
    let merged = dir.join("merged");
    refused(
        &ceslam(&[
            "study",
            "merge",
            "--out",
            merged.to_str().unwrap(),
            store.to_str().unwrap(),
        ]),
        &["run_id 2 appears twice", "--resume"],
    );
    ok(&study(&spec, &store, &["--resume"]));
    assert_eq!(std::fs::read_to_string(&runs_csv).unwrap(), reference);
    ok(&ceslam(&[
        "study",
        "merge",
        "--out",
        merged.to_str().unwrap(),
        store.to_str().unwrap(),
    ]));
    // Rows of one run that differ are refused, and the store is left as it is.
    let (head, _) = body.rsplit_once(',').unwrap();
    let changed = format!("{reference}{head},123,0.5\n");
    std::fs::write(&runs_csv, &changed).unwrap();
    refused(
        &study(&spec, &store, &["--resume"]),
        &["run_id 2 appears twice with different results"],
    );
    assert_eq!(std::fs::read_to_string(&runs_csv).unwrap(), changed);
}

/// A metric of `runs.csv` as a number (`true`/`false` are 1/0), as `aggregate.csv` reads it.
fn metric(s: &str) -> f64 {
    match s {
        "true" => 1.0,
        "false" => 0.0,
        other => other.parse().unwrap_or(f64::NAN),
    }
}

#[test]
fn a_lower_confidence_level_gives_narrower_intervals_of_the_t_width() {
    let dir = scratch("confidence");
    let at = |level: &str| -> PathBuf {
        let sub = dir.join(level);
        std::fs::create_dir_all(&sub).unwrap();
        let spec = write_spec(&sub, &format!("confidence = {level}\n{SPEC}"));
        let store = sub.join("store");
        ok(&study(&spec, &store, &[]));
        store
    };
    let (s90, s95) = (at("0.90"), at("0.95"));
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s90.join("study.json")).unwrap()).unwrap();
    assert_eq!(info["confidence"], 0.9);
    let (a90, a95) = (
        rows(&s90.join("aggregate.csv")),
        rows(&s95.join("aggregate.csv")),
    );
    let col = |t: &[Vec<String>], name: &str| t[0].iter().position(|h| h == name).unwrap();
    assert!(a90[0].contains(&"ci90_lo".to_string()) && a90[0].contains(&"ci90_hi".to_string()));
    assert!(a95[0].contains(&"ci95_lo".to_string()));
    // Two seeds per grid point: one degree of freedom, Student's t is the Cauchy distribution
    // and its quantile is tan(π (p − 1/2)) in closed form.
    let t90 = ceslam::math::tan(std::f64::consts::PI * 0.45);
    let runs = rows(&s90.join("runs.csv"));
    let rcol = |name: &str| runs[0].iter().position(|h| h == name).unwrap();
    let mut checked = 0;
    for (r90, r95) in a90[1..].iter().zip(&a95[1..]) {
        let (metric_name, grid) = (&r90[col(&a90, "metric")], &r90[col(&a90, "grid")]);
        assert_eq!(
            (metric_name, grid),
            (&r95[col(&a95, "metric")], &r95[col(&a95, "grid")])
        );
        let value = |r: &[String], t: &[Vec<String>], name: &str| -> f64 {
            r[col(t, name)].parse().unwrap()
        };
        let w90 = value(r90, &a90, "ci90_hi") - value(r90, &a90, "ci90_lo");
        let w95 = value(r95, &a95, "ci95_hi") - value(r95, &a95, "ci95_lo");
        let xs: Vec<f64> = runs[1..]
            .iter()
            .filter(|r| &r[rcol("grid")] == grid)
            .map(|r| metric(&r[rcol(metric_name)]))
            .filter(|x| x.is_finite())
            .collect();
        if xs.len() != 2 {
            continue;
        }
        let mean = (xs[0] + xs[1]) / 2.0;
        let std = ((xs[0] - mean).powi(2) + (xs[1] - mean).powi(2)).sqrt();
        let half = t90 * std / 2f64.sqrt();
        let scale = mean.abs().max(half).max(1e-300);
        assert!(
            (value(r90, &a90, "ci90_lo") - (mean - half)).abs() <= 1e-9 * scale
                && (value(r90, &a90, "ci90_hi") - (mean + half)).abs() <= 1e-9 * scale,
            "{metric_name} at grid {grid}: {r90:?} against mean {mean} ± {half}"
        );
        if std > 0.0 {
            assert!(w90 < w95, "{metric_name} at grid {grid}: {w90} >= {w95}");
            checked += 1;
        }
    }
    assert!(checked > 10, "only {checked} metrics varied between seeds");
}

/// Two named arms (expected and sampled rollouts) × a sweep of ρ × 2 seeds of the short TUO
/// missions of [`SPEC`]: 8 runs.
const ARMS_SPEC: &str = "kind = \"mission\"\nseeds = 2\nbackend = \"cpu\"\n\
[config]\nplanner.cost = \"tuo\"\nplanner.candidates = 50\nplanner.iterations = 2\n\
[[arm]]\nname = \"expected\"\nset = { \"planner.rollout\" = \"expected\" }\n\
[[arm]]\nname = \"sampled-2\"\nset = { \"planner.rollout\" = \"sampled\", \"planner.samples\" = 2 }\n\
[[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n";

#[test]
fn a_study_of_named_arms_has_an_arm_column_and_its_shards_merge_to_it() {
    let dir = scratch("arms");
    let spec = write_spec(&dir, ARMS_SPEC);
    let whole = dir.join("whole");
    ok(&study(&spec, &whole, &[]));
    let runs = rows(&whole.join("runs.csv"));
    assert_complete(&runs, 8);
    assert_eq!(
        runs[0][..5],
        ["run_id", "grid", "seed", "arm", "planner.elite_fraction"]
    );
    let arms: Vec<&str> = runs[1..].iter().map(|r| r[3].as_str()).collect();
    assert_eq!(
        arms,
        ["expected"; 4]
            .iter()
            .chain(&["sampled-2"; 4])
            .copied()
            .collect::<Vec<_>>()
    );
    let rho: Vec<&str> = runs[1..].iter().map(|r| r[4].as_str()).collect();
    assert_eq!(
        rho,
        ["0.1", "0.1", "0.2", "0.2", "0.1", "0.1", "0.2", "0.2"]
    );
    // The same seeds in both arms, and the arms' settings took effect: sampled rollouts
    // cost 2 rollouts per candidate.
    let col = |name: &str| runs[0].iter().position(|h| h == name).unwrap();
    let rollouts = |r: &Vec<String>| -> f64 { r[col("rollouts")].parse().unwrap() };
    for (e, s) in runs[1..5].iter().zip(&runs[5..9]) {
        assert_eq!(e[col("seed")], s[col("seed")]);
        assert!(rollouts(s) > rollouts(e), "{e:?} against {s:?}");
    }
    let aggregate = rows(&whole.join("aggregate.csv"));
    assert_eq!(aggregate[0][..3], ["grid", "arm", "planner.elite_fraction"]);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(whole.join("study.json")).unwrap()).unwrap();
    assert_eq!(info["axes"][0]["key"], "arm");
    assert_eq!(
        info["axes"][0]["values"],
        serde_json::json!(["expected", "sampled-2"])
    );
    assert_eq!(info["arms"][1]["name"], "sampled-2");
    assert_eq!(info["arms"][1]["set"]["planner.samples"], "2");
    assert_eq!(info["identity"]["arms"][1]["set"]["planner.samples"], 2);
    // A complete store resumes to itself; a --set of a key an arm sets is refused.
    ok(&study(&spec, &whole, &["--resume"]));
    refused(
        &study(&spec, &dir.join("refused"), &["--set", "planner.samples=4"]),
        &["`planner.samples` is set by arm `sampled-2`"],
    );
    assert!(!dir.join("refused").exists());
    // Shards 0/2 and 1/2, merged, equal the single-process store.
    let (s0, s1, merged) = (dir.join("s0"), dir.join("s1"), dir.join("merged"));
    ok(&study(&spec, &s0, &["--shard", "0/2"]));
    ok(&study(&spec, &s1, &["--shard", "1/2", "--jobs", "1"]));
    ok(&ceslam(&[
        "study",
        "merge",
        "--out",
        merged.to_str().unwrap(),
        s0.to_str().unwrap(),
        s1.to_str().unwrap(),
    ]));
    let m = rows(&merged.join("runs.csv"));
    assert_complete(&m, 8);
    assert_eq!(without_wall(&m), without_wall(&runs));
    for name in ["aggregate.csv", "study.json"] {
        assert_eq!(
            std::fs::read(merged.join(name)).unwrap(),
            std::fs::read(whole.join(name)).unwrap(),
            "{name}"
        );
    }
    // The figures draw the arms as one of the axes.
    ok(&ceslam(&["plot", merged.to_str().unwrap()]));
    assert!(merged.join("figures").join("vs_arm.svg").exists());
}
