//! Symbolic links in place of what the binary writes are refused, never written through (the
//! run folder's `<dir>.lock` and `<dir>.partial`, a store's `.lock` and `runs.csv`); a large
//! TUO map says so before the work; bad flag values and huge bounds get readable messages.

mod common;
use common::{ceslam_in as ceslam, stdout_of_success as ok};

use std::io::{BufRead as _, BufReader};
use std::os::unix::fs::symlink;
use std::path::Path;
use std::process::{Command, Output, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use common::Scratch;

const BIN: &str = env!("CARGO_BIN_EXE_ceslam");

/// The smallest run: two CE iterations of 40 candidates on the CPU.
const SMALL: [&str; 7] = [
    "--backend",
    "cpu",
    "-q",
    "--candidates",
    "40",
    "--iterations",
    "2",
];

fn small_run(dir: &Path, out: &str) -> Output {
    let mut args = vec!["run"];
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(&["--out", out]);
    ceslam(dir, &args)
}

/// Exit status 2 and every needle in stderr; returns stderr.
fn refused(out: &Output, needles: &[&str]) -> String {
    let err = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(out.status.code(), Some(2), "expected a refusal, got: {err}");
    for n in needles {
        assert!(err.contains(n), "`{n}` not in: {err}");
    }
    err
}

fn is_link(p: &Path) -> bool {
    std::fs::symlink_metadata(p).is_ok_and(|m| m.file_type().is_symlink())
}

/// The words of the refusal of a link at `name`.
fn link_refusal(name: &str) -> [String; 3] {
    [
        format!("{name}: it is a symbolic link"),
        "will not write through a symbolic link".into(),
        "cannot write".into(),
    ]
}

fn refused_link(out: &Output, name: &str) -> String {
    let needles = link_refusal(name);
    refused(out, &needles.iter().map(String::as_str).collect::<Vec<_>>())
}

#[test]
fn a_symbolic_link_at_the_run_lock_is_refused_and_its_target_kept() {
    let d = Scratch::new("links", "run-lock");
    std::fs::write(d.join("precious.txt"), "keep me\n").unwrap();
    symlink("precious.txt", d.join("out1.lock")).unwrap();
    let err = refused_link(&small_run(&d, "out1"), "out1.lock");
    assert!(err.contains("(to precious.txt)"), "{err}");
    assert_eq!(
        std::fs::read_to_string(d.join("precious.txt")).unwrap(),
        "keep me\n"
    );
    assert!(is_link(&d.join("out1.lock")), "the link was removed");
    assert!(!d.join("out1").exists() && !d.join("out1.partial").exists());
    // A dangling link (nothing to overwrite, but a file would be made through it) too.
    std::fs::remove_file(d.join("out1.lock")).unwrap();
    symlink("made-through-the-link", d.join("out1.lock")).unwrap();
    refused_link(&small_run(&d, "out1"), "out1.lock");
    assert!(!d.join("made-through-the-link").exists());
    // Without the link the same run works and leaves no lock.
    std::fs::remove_file(d.join("out1.lock")).unwrap();
    ok(&small_run(&d, "out1"));
    assert!(d.join("out1/summary.json").is_file() && !d.join("out1.lock").exists());
}

#[test]
fn a_symbolic_link_at_the_partial_folder_is_refused_and_its_target_kept() {
    let d = Scratch::new("links", "partial");
    // A link to a file, and a link to a folder (which a run would otherwise fill or clear).
    std::fs::write(d.join("precious.txt"), "keep me\n").unwrap();
    symlink("precious.txt", d.join("out1.partial")).unwrap();
    refused_link(&small_run(&d, "out1"), "out1.partial");
    assert_eq!(
        std::fs::read_to_string(d.join("precious.txt")).unwrap(),
        "keep me\n"
    );
    assert!(is_link(&d.join("out1.partial")));
    std::fs::create_dir(d.join("keep")).unwrap();
    std::fs::write(d.join("keep/notes.txt"), "notes\n").unwrap();
    symlink("keep", d.join("out2.partial")).unwrap();
    refused_link(&small_run(&d, "out2"), "out2.partial");
    let kept: Vec<_> = std::fs::read_dir(d.join("keep"))
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    assert_eq!(kept, ["notes.txt"], "the linked folder was changed");
    assert_eq!(
        std::fs::read_to_string(d.join("keep/notes.txt")).unwrap(),
        "notes\n"
    );
    // Neither refused run leaves its lock or a run folder behind.
    for name in ["out1", "out2", "out1.lock", "out2.lock"] {
        assert!(!d.join(name).exists(), "{name} was left");
    }
}

/// A one-run mission study at the smallest size.
const SPEC: &str = "kind = \"mission\"\nseeds = 1\nbackend = \"cpu\"\n\
[config]\nplanner.candidates = 40\nplanner.iterations = 2\n\
[[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1]\n";

#[test]
fn symbolic_links_in_a_store_are_refused_and_their_targets_kept() {
    let d = Scratch::new("links", "store");
    std::fs::write(d.join("spec.toml"), SPEC).unwrap();
    let study = |extra: &[&str]| {
        let mut args = vec!["study", "spec.toml", "--out", "S", "-q"];
        args.extend_from_slice(extra);
        ceslam(&d, &args)
    };
    ok(&study(&[]));
    assert!(d.join("S/runs.csv").is_file() && !d.join("S/.lock").exists());
    // The store's lock.
    std::fs::write(d.join("precious.txt"), "keep me\n").unwrap();
    symlink("../precious.txt", d.join("S/.lock")).unwrap();
    refused_link(&study(&["--resume"]), "S/.lock");
    assert_eq!(
        std::fs::read_to_string(d.join("precious.txt")).unwrap(),
        "keep me\n"
    );
    assert!(is_link(&d.join("S/.lock")));
    std::fs::remove_file(d.join("S/.lock")).unwrap();
    // `runs.csv`, which a resumed store cuts to its last whole row and appends to.
    let runs = std::fs::read(d.join("S/runs.csv")).unwrap();
    std::fs::write(d.join("copy.csv"), &runs).unwrap();
    std::fs::remove_file(d.join("S/runs.csv")).unwrap();
    symlink("../copy.csv", d.join("S/runs.csv")).unwrap();
    refused_link(&study(&["--resume"]), "S/runs.csv");
    assert_eq!(std::fs::read(d.join("copy.csv")).unwrap(), runs);
    assert!(is_link(&d.join("S/runs.csv")) && !d.join("S/.lock").exists());
    // Put back, the store resumes.
    std::fs::remove_file(d.join("S/runs.csv")).unwrap();
    std::fs::write(d.join("S/runs.csv"), &runs).unwrap();
    ok(&study(&["--resume"]));
}

/// Spawns the binary, reads stderr until a line starting with `prefix` (or `within` passes),
/// kills it, and returns that line and when it came (a failure, with what was seen, if none).
fn line_then_kill(dir: &Path, args: &[&str], prefix: &str, within: Duration) -> (String, f64) {
    let mut child = Command::new(BIN)
        .args(args)
        .current_dir(dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let stderr = child.stderr.take().unwrap();
    let (tx, rx) = mpsc::channel();
    let reader = std::thread::spawn(move || {
        for line in BufReader::new(stderr).lines() {
            let Ok(line) = line else { break };
            if tx.send(line).is_err() {
                break;
            }
        }
    });
    let start = Instant::now();
    let mut seen = Vec::new();
    let mut found = None;
    while found.is_none() {
        match rx.recv_timeout(within.saturating_sub(start.elapsed())) {
            Ok(line) => {
                if line.starts_with(prefix) {
                    found = Some((line.clone(), start.elapsed().as_secs_f64()));
                }
                seen.push(line);
            }
            Err(_) => break,
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    drop(rx);
    let _ = reader.join();
    found.unwrap_or_else(|| panic!("no `{prefix}` line within {within:?}; stderr: {seen:?}"))
}

#[test]
fn a_large_tuo_map_says_so_before_the_work() {
    let d = Scratch::new("links", "large-tuo");
    let args = [
        "run",
        "--backend",
        "cpu",
        "-q",
        "--candidates",
        "40",
        "--iterations",
        "3",
        "--threads",
        "1",
        "--set",
        "landmarks.count=1000",
        "--out",
        "o",
    ];
    // The note comes before any filter step; 60 s allows for a loaded machine.
    let (line, after) = line_then_kill(&d, &args, "note: a large run:", Duration::from_secs(60));
    common::visible(&format!("large TUO map: after {after:.1} s: {line}"));
    assert!(
        line.contains("1000 landmarks") && line.contains("(tuo cost)"),
        "{line}"
    );
    assert!(!d.join("o").exists(), "a killed run left a complete folder");
}

#[test]
fn a_small_tuo_run_prints_no_note() {
    let d = Scratch::new("links", "small-tuo");
    let out = small_run(&d, "o");
    ok(&out);
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("a large run"), "{err}");
}

#[test]
fn non_finite_and_negative_flag_values_name_the_flag_and_the_rule() {
    let d = Scratch::new("messages", "flags");
    std::fs::write(d.join("spec.toml"), SPEC).unwrap();
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["run", "-q", "--elite-fraction", "-inf"],
            &[
                "'-inf'",
                "--elite-fraction",
                "not a finite number",
                "0 < elite_fraction <= 1",
            ],
        ),
        (
            &["run", "-q", "--elite-fraction", "inf"],
            &["'inf'", "--elite-fraction", "0 < elite_fraction <= 1"],
        ),
        (
            &["run", "-q", "--elite-fraction", "nan"],
            &["'nan'", "--elite-fraction", "planner.elite_fraction"],
        ),
        (
            &["run", "-q", "--elite-fraction", "half"],
            &["'half'", "--elite-fraction", "not a number"],
        ),
        (
            &["study", "spec.toml", "--shard", "-1"],
            &[
                "'-1'",
                "--shard",
                "a negative number",
                "i/n with integers 0 <= i < n",
            ],
        ),
        (
            &["study", "spec.toml", "--shard", "-1/2"],
            &["'-1/2'", "--shard", "a negative number"],
        ),
        (
            &["study", "spec.toml", "--shard", "2/2"],
            &["'2/2'", "--shard", "0 <= i < n"],
        ),
    ];
    for (args, needles) in cases {
        let err = refused(&ceslam(&d, args), needles);
        assert!(!err.contains("unexpected argument"), "{args:?}: {err}");
    }
    // A finite value out of range is still the configuration's refusal, naming the key.
    refused(
        &ceslam(&d, &["run", "-q", "--elite-fraction", "-0.5"]),
        &["`planner.elite_fraction` = -0.5", "0 < elite_fraction <= 1"],
    );
    assert!(!d.join("runs").exists() && !d.join("studies").exists());
}

#[test]
fn huge_bounds_are_written_short() {
    let d = Scratch::new("messages", "bounds");
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["--set", "orbit.d_max=1e300", "--set", "orbit.d_min=1e300"],
            &["`truth.process_sigma[0]` = 0.005", "from 1e294 to 1e300"],
        ),
        (
            &["--set", "orbit.d_max=1e300"],
            &["`orbit.d_min` = 15.7", "d_max/2 = 5e299"],
        ),
        (
            &["--set", "orbit.d_max=1e300", "--set", "orbit.d_min=1e301"],
            &["`orbit.d_min` = 1e301", "(d_max = 1e300)"],
        ),
        (
            &["--set", "sensor.psi0_deg=1e300"],
            &["`sensor.psi0_deg` = 1e300", "-360 <= psi0_deg <= 360"],
        ),
        // Short bounds keep their plain decimals.
        (
            &["--set", "truth.process_sigma[0]=1e-9"],
            &["from 0.0000292 to 29.2"],
        ),
    ];
    for (sets, needles) in cases {
        let mut args = vec!["run", "-q"];
        args.extend_from_slice(sets);
        let err = refused(&ceslam(&d, &args), needles);
        assert!(
            err.lines().all(|l| l.len() < 200),
            "{sets:?}: a long line: {err}"
        );
    }
}
