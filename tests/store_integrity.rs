//! A store's integrity through the binary: a merge killed midway is completed by running it
//! again (or, for a target an older ceslam left, refused with the way to recover); hand edits
//! of a store (a metric, a seed, `study.json`'s keys) and a shard a live study still writes are
//! refused by resume, merge and plot, naming the file, the row or key and what was expected;
//! stores written before digests existed are read and named unverified.

mod common;
use common::{ceslam, stderr_of_success as ok};

use std::path::{Path, PathBuf};
use std::process::{Command, Output, Stdio};
use std::time::{Duration, Instant};

use common::Scratch;

const BIN: &str = env!("CARGO_BIN_EXE_ceslam");

/// 2 grid points × 2 seeds of short TUO missions (4 runs).
const SPEC: &str = "kind = \"mission\"\nseeds = 2\nbackend = \"cpu\"\n\
[config]\nplanner.cost = \"tuo\"\nplanner.candidates = 50\nplanner.iterations = 2\n\
[[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n";

fn s(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn refused(out: &Output, needles: &[&str]) {
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "expected a refusal, got {err}");
    assert!(!err.contains("panicked"), "{err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` not in: {err}");
    }
}

/// The spec and its two shard stores `s0`, `s1` in `dir`.
fn shards(dir: &Path) -> (PathBuf, PathBuf, PathBuf) {
    let spec = dir.join("spec.toml");
    std::fs::write(&spec, SPEC).unwrap();
    let (s0, s1) = (dir.join("s0"), dir.join("s1"));
    for (shard, out) in [("0/2", &s0), ("1/2", &s1)] {
        ok(&ceslam(&[
            "study",
            s(&spec),
            "--out",
            s(out),
            "--shard",
            shard,
            "--jobs",
            "1",
            "-q",
        ]));
    }
    (spec, s0, s1)
}

fn merge(out: &Path, inputs: &[&Path]) -> Output {
    let mut args = vec!["study", "merge", "--out", s(out)];
    args.extend(inputs.iter().map(|p| s(p)));
    ceslam(&args)
}

/// Every file of a folder (hidden ones too) with its bytes, sorted by name.
fn files(dir: &Path) -> Vec<(String, Vec<u8>)> {
    let mut f: Vec<_> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap())
        .filter(|e| e.file_type().unwrap().is_file())
        .map(|e| {
            (
                e.file_name().to_string_lossy().into_owned(),
                std::fs::read(e.path()).unwrap(),
            )
        })
        .collect();
    f.sort();
    f
}

/// Replaces field `col` of the row of run `id` in `runs.csv` of `store` with `value`.
fn edit_field(store: &Path, id: u64, col: &str, value: &str) {
    let path = store.join("runs.csv");
    let text = std::fs::read_to_string(&path).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let c = lines[0].split(',').position(|h| h == col).unwrap();
    let line = lines
        .iter_mut()
        .find(|l| l.split(',').next() == Some(&id.to_string()))
        .unwrap();
    let mut f: Vec<&str> = line.split(',').collect();
    assert_ne!(f[c], value, "the edit changes the field");
    f[c] = value;
    *line = f.join(",");
    std::fs::write(&path, lines.join("\n") + "\n").unwrap();
}

/// Sets the key `key` of `study.json` of `store` to `value`.
fn edit_info(store: &Path, key: &str, value: serde_json::Value) {
    let path = store.join("study.json");
    let mut v: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
    assert_ne!(v[key], value, "the edit changes the key");
    v[key] = value;
    std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap() + "\n").unwrap();
}

/// A copy of the folder `from` at `to` (files only).
fn copy(from: &Path, to: &Path) {
    std::fs::create_dir_all(to).unwrap();
    for (name, bytes) in files(from) {
        std::fs::write(to.join(name), bytes).unwrap();
    }
}

#[test]
fn a_merge_killed_midway_is_completed_by_running_the_same_merge_again() {
    let dir = Scratch::new("integrity", "killed-merge");
    let (_, s0, s1) = shards(&dir);
    let reference = dir.join("reference");
    ok(&merge(&reference, &[&s0, &s1]));
    let want = files(&reference);
    assert_eq!(
        want.iter().map(|(n, _)| n.as_str()).collect::<Vec<_>>(),
        ["aggregate.csv", "runs.csv", "study.json"]
    );

    // What a merge killed while writing leaves: its folder beside the target, a partial store
    // in it and the lock of a process that no longer runs.
    let merged = dir.join("merged");
    let staging = dir.join(".merged.merging");
    std::fs::create_dir_all(staging.join("store")).unwrap();
    std::fs::write(
        staging.join("store").join("study.json"),
        &want.iter().find(|(n, _)| n == "study.json").unwrap().1,
    )
    .unwrap();
    std::fs::write(staging.join("store").join("runs.csv"), "run_id,gr").unwrap();
    std::fs::write(staging.join("store").join("runs.csv.tmp"), "run_id").unwrap();
    let dead = Command::new("true").spawn().unwrap();
    let dead_pid = dead.id();
    let _ = dead.wait_with_output();
    std::fs::write(
        staging.join(".lock"),
        format!("pid {dead_pid}\nhost {}\n", host()),
    )
    .unwrap();
    // An empty target folder made beforehand is taken as it is.
    std::fs::create_dir(&merged).unwrap();
    ok(&merge(&merged, &[&s0, &s1]));
    assert_eq!(
        files(&merged),
        want,
        "the merge done again equals one never killed"
    );
    assert!(!staging.exists(), "the merge's own folder is removed");

    // Killed at any moment, a merge leaves either the whole store or none, and the same merge
    // run again completes it.
    for (k, delay_ms) in [0u64, 1, 3, 6, 10, 20, 40].into_iter().enumerate() {
        let target = dir.join(format!("k{k}"));
        let mut child = Command::new(BIN)
            .args(["study", "merge", "--out", s(&target), s(&s0), s(&s1)])
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        std::thread::sleep(Duration::from_millis(delay_ms));
        let _ = child.kill();
        let _ = child.wait();
        let staged = dir.join(format!(".k{k}.merging"));
        if target.join("study.json").exists() {
            assert_eq!(
                files(&target),
                want,
                "killed after {delay_ms} ms: a whole store"
            );
            // Killed after the rename and before its own folder was removed, it leaves that
            // folder with at most its lock.
            if staged.exists() {
                assert!(files(&staged).iter().all(|(n, _)| n == ".lock"));
            }
        } else {
            if target.exists() {
                assert!(
                    files(&target).is_empty(),
                    "killed after {delay_ms} ms: {target:?} holds files"
                );
            }
            ok(&merge(&target, &[&s0, &s1]));
            assert_eq!(
                files(&target),
                want,
                "killed after {delay_ms} ms, merged again"
            );
            assert!(!staged.exists());
        }
    }
}

/// This machine's host name, as the lock file writes it.
fn host() -> String {
    std::fs::read_to_string("/proc/sys/kernel/hostname")
        .map(|s| s.trim().to_string())
        .unwrap_or_else(|_| "unknown".into())
}

#[test]
fn a_target_an_older_merge_left_is_refused_with_the_way_to_recover_and_kept() {
    let dir = Scratch::new("integrity", "older-merge");
    let (_, s0, s1) = shards(&dir);
    // An older ceslam killed in the middle of a merge left the store's files in the target.
    let merged = dir.join("merged");
    std::fs::create_dir(&merged).unwrap();
    let mut info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(s0.join("study.json")).unwrap()).unwrap();
    info["shard"] = serde_json::Value::Null;
    std::fs::write(merged.join("study.json"), info.to_string()).unwrap();
    std::fs::write(merged.join("runs.csv.tmp"), "run_id,grid").unwrap();
    std::fs::write(merged.join(".lock"), "pid 1\nhost elsewhere\n").unwrap();
    let before = files(&merged);
    let shown = s(&merged);
    refused(
        &merge(&merged, &[&s0, &s1]),
        &[
            "already holds a study store",
            &format!("rm -r {shown}"),
            "run the same merge",
            &format!("ceslam study SPEC --out {shown} --resume"),
        ],
    );
    assert_eq!(files(&merged), before, "nothing in the target is changed");
    // Done as the message says, the merge completes.
    std::fs::remove_dir_all(&merged).unwrap();
    ok(&merge(&merged, &[&s0, &s1]));
    assert_eq!(files(&merged).len(), 3);
}

/// Each tampering of a shard is refused by merge, resume and plot with `needles` in the
/// message, and the shard is left as it is.
fn refused_everywhere(spec: &Path, shard: &Path, out: &Path, other: &Path, needles: &[&str]) {
    let before = files(shard);
    refused(&merge(out, &[shard, other]), needles);
    assert!(!out.exists(), "a refused merge makes no target");
    refused(
        &ceslam(&[
            "study",
            s(spec),
            "--out",
            s(shard),
            "--shard",
            "0/2",
            "--resume",
            "-q",
        ]),
        needles,
    );
    refused(&ceslam(&["plot", s(shard), "-q"]), needles);
    assert_eq!(files(shard), before, "the refused store is left as it is");
}

/// A tampering: its name, the edit and what the refusal says.
type Case<'a> = (&'a str, &'a dyn Fn(&Path), &'a [&'a str]);

#[test]
fn hand_edited_shards_are_refused_by_name() {
    let dir = Scratch::new("integrity", "tampered");
    let (spec, s0, s1) = shards(&dir);
    let out = dir.join("merged");
    let cases: [Case; 6] = [
        (
            "metric",
            &|p| {
                let text = std::fs::read_to_string(p.join("runs.csv")).unwrap();
                let h: Vec<&str> = text.lines().next().unwrap().split(',').collect();
                let c = h.iter().position(|x| *x == "tuo_controlled").unwrap();
                let row = text.lines().find(|l| l.starts_with("2,")).unwrap();
                let v: f64 = row.split(',').nth(c).unwrap().parse().unwrap();
                edit_field(p, 2, "tuo_controlled", &format!("{}", v + 1.0));
            },
            &["runs.csv, run_id 2", "does not match its values", "hash to"],
        ),
        (
            "nan",
            &|p| edit_field(p, 0, "rmse_controlled", "NaN"),
            &["runs.csv, run_id 0", "does not match its values"],
        ),
        (
            "seed",
            &|p| edit_field(p, 2, "seed", "0"),
            &["runs.csv, run_id 2", "seed is 0 but run 2 has seed 1"],
        ),
        (
            "seeds",
            &|p| edit_info(p, "seeds", 3.into()),
            &["study.json", "`seeds` was changed", "holds 3"],
        ),
        (
            "spec_text",
            &|p| edit_info(p, "spec_text", (SPEC.to_string() + "# edited\n").into()),
            &["study.json", "`spec_text` was changed"],
        ),
        (
            "digest",
            &|p| edit_field(p, 0, "digest", "0000"),
            &["runs.csv, run_id 0", "its digest 0000 does not match"],
        ),
    ];
    for (name, tamper, needles) in cases {
        let shard = dir.join(format!("t-{name}"));
        copy(&s0, &shard);
        tamper(&shard);
        refused_everywhere(&spec, &shard, &out, &s1, needles);
    }
    // The shards themselves check out.
    ok(&merge(&out, &[&s0, &s1]));
}

#[test]
fn a_shard_a_live_study_still_writes_is_not_merged() {
    let dir = Scratch::new("integrity", "live");
    let (_, s0, _) = shards(&dir);
    // A long study on shard 1/2 of the same spec, still running while the merge is tried.
    let spec = dir.join("long.toml");
    std::fs::write(&spec, SPEC.replace("seeds = 2", "seeds = 400")).unwrap();
    let live = dir.join("live");
    let mut child = Command::new(BIN)
        .args([
            "study",
            s(&spec),
            "--out",
            s(&live),
            "--shard",
            "1/2",
            "--jobs",
            "1",
            "-q",
        ])
        .stdout(Stdio::null())
        .stderr(Stdio::null())
        .spawn()
        .unwrap();
    let start = Instant::now();
    while !(live.join("study.json").exists() && live.join("runs.csv").exists()) {
        assert!(
            start.elapsed() < Duration::from_secs(60),
            "the study did not start"
        );
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = dir.join("merged");
    let merged = merge(&out, &[&live]);
    let pid = child.id();
    let _ = child.kill();
    let _ = child.wait();
    refused(
        &merged,
        &[
            &format!("the study store {}", s(&live)),
            "still being written",
            &format!("pid {pid}"),
        ],
    );
    assert!(!out.exists());
    // Killed, its lock is stale: the shard merges (with the other spec's shard refused).
    ok(&merge(&out, &[&live]));
    refused(&merge(&dir.join("m2"), &[&live, &s0]), &["different spec"]);
}

#[test]
fn stores_without_digests_are_read_and_named_unverified() {
    let dir = Scratch::new("integrity", "older");
    let (spec, s0, s1) = shards(&dir);
    // The stores an older ceslam wrote: no `digests` in study.json, no `digest` column.
    for store in [&s0, &s1] {
        let path = store.join("study.json");
        let mut v: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(&path).unwrap()).unwrap();
        v.as_object_mut().unwrap().remove("digests").unwrap();
        std::fs::write(&path, serde_json::to_string_pretty(&v).unwrap() + "\n").unwrap();
        let text = std::fs::read_to_string(store.join("runs.csv")).unwrap();
        let c = text
            .lines()
            .next()
            .unwrap()
            .split(',')
            .position(|h| h == "digest")
            .unwrap();
        let stripped: String = text
            .lines()
            .map(|l| {
                let mut f: Vec<&str> = l.split(',').collect();
                f.remove(c);
                f.join(",") + "\n"
            })
            .collect();
        std::fs::write(store.join("runs.csv"), stripped).unwrap();
    }
    let note = "written before stores carried digests: its values are unverified";
    let resumed = ok(&ceslam(&[
        "study",
        s(&spec),
        "--out",
        s(&s0),
        "--shard",
        "0/2",
        "--resume",
    ]));
    assert!(resumed.contains(note), "{resumed}");
    let merged = dir.join("merged");
    let m = ok(&merge(&merged, &[&s0, &s1]));
    assert!(
        m.contains(note) && m.contains("so is the merged store"),
        "{m}"
    );
    assert!(!std::fs::read_to_string(merged.join("runs.csv"))
        .unwrap()
        .contains("digest"));
    let plotted = ok(&ceslam(&["plot", s(&merged), "-q"]));
    assert!(plotted.contains(note), "{plotted}");
    // What can be checked without digests still is: a seed that contradicts its run id.
    edit_field(&s1, 3, "seed", "0");
    refused(
        &merge(&dir.join("m2"), &[&s0, &s1]),
        &["runs.csv, run_id 3", "seed is 0 but run 3 has seed 2"],
    );
    // A store with digests and one without are not merged into one.
    let fresh = dir.join("fresh");
    ok(&ceslam(&[
        "study",
        s(&spec),
        "--out",
        s(&fresh),
        "--shard",
        "1/2",
        "-q",
    ]));
    refused(
        &merge(&dir.join("m3"), &[&s0, &fresh]),
        &["carries digests but", "does not"],
    );
    // The real stores of docs/studies are read: compared, with the note.
    let docs = Path::new(env!("CARGO_MANIFEST_DIR")).join("docs/studies/robust-arms");
    let compared = ok(&ceslam(&[
        "study",
        "compare",
        s(&docs),
        "--reference",
        "arm=expected",
        "--metric",
        "tuo_controlled",
        "--out",
        s(&dir.join("cmp")),
    ]));
    assert!(compared.contains(note), "{compared}");
}
