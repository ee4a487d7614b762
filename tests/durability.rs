//! Durability of what the binary writes, seen from the outside.
//!
//! - Item 12: the run folder's files and the folder itself are `fsync`ed before the rename of
//!   `<out>.partial` to `<out>` (the step that marks the folder complete), and the parent folder
//!   after it; a study store's `study.json`, `runs.csv` and `aggregate.csv` likewise (each
//!   `.tmp` synced before its rename, the store folder after it, each appended row synced
//!   before the next). Observed by running the binary under `strace -f -y` and reading the
//!   order of its `write`, `fsync`/`fdatasync`, `rename` and `mkdir` calls. Without a working
//!   `strace` on PATH at build time these tests are reported as ignored; where it is there but
//!   cannot trace (a sandbox) they print `SKIPPED`, and fail when `CESLAM_REQUIRE_STRACE=1` (`.ci/run`).
//! - Item 5: a valid run (and study) that takes minutes prints an estimate of its time within
//!   seconds, long before its end; killed then, it leaves no folder that looks complete.

use std::io::{BufRead as _, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_ceslam");

/// A fresh folder under the target's temporary directory (an absolute path).
fn scratch(name: &str) -> PathBuf {
    let d = Path::new(env!("CARGO_TARGET_TMPDIR")).join(format!("durability-{name}"));
    let _ = std::fs::remove_dir_all(&d);
    std::fs::create_dir_all(&d).unwrap();
    d
}

fn visible(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

/// Whether `strace` can trace here; `false` (after printing SKIPPED) where it cannot, a
/// failure with `CESLAM_REQUIRE_STRACE=1`.
fn strace_works(test: &str) -> bool {
    let probe = Command::new("strace")
        .args(["-f", "-o", "/dev/null", "true"])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .output();
    let why = match probe {
        Ok(o) if o.status.success() => return true,
        Ok(o) => format!(
            "strace cannot trace ({}): {}",
            o.status,
            String::from_utf8_lossy(&o.stderr).trim()
        ),
        Err(e) => format!("no strace ({e})"),
    };
    if std::env::var("CESLAM_REQUIRE_STRACE").as_deref() == Ok("1") {
        panic!("CESLAM_REQUIRE_STRACE=1 but {why}");
    }
    visible(&format!("{test} SKIPPED: {why}"));
    false
}

/// One traced call that matters here, in the order the trace gives.
#[derive(Debug, Clone, PartialEq)]
enum Call {
    /// `write`/`pwrite64`/`writev`/`pwritev` to the file at this path.
    Write(PathBuf),
    /// `fsync`/`fdatasync` of the file or folder at this path.
    Sync(PathBuf),
    /// A successful rename.
    Rename(PathBuf, PathBuf),
    /// `openat` with `O_CREAT`.
    Create(PathBuf),
    /// `mkdir`/`mkdirat`.
    Mkdir(PathBuf),
}

/// Runs the binary with `args` under strace; the binary must succeed. Returns the calls.
fn traced(dir: &Path, args: &[&str]) -> Vec<Call> {
    let log = dir.join("strace.log");
    let out = Command::new("strace")
        .args([
            "-f",
            "-y",
            "-s",
            "0",
            "-e",
            "trace=openat,write,pwrite64,writev,pwritev,fsync,fdatasync,\
             rename,renameat,renameat2,mkdir,mkdirat",
            "-o",
        ])
        .arg(&log)
        .arg(BIN)
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "ceslam {args:?} failed under strace: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    parse(&std::fs::read_to_string(&log).unwrap())
}

/// The path strace `-y` shows for the first argument (`5</a/b>`, `AT_FDCWD</a>`).
fn fd_path(args: &str) -> Option<PathBuf> {
    let open = args.find('<')?;
    let close = open + args[open..].find('>')?;
    Some(PathBuf::from(&args[open + 1..close]))
}

/// The quoted strings among `args`, in order; relative ones are joined to the folder of the
/// `<dirfd>` before them.
fn quoted_paths(args: &str) -> Vec<PathBuf> {
    let mut out = Vec::new();
    let mut rest = args;
    let mut base: Option<PathBuf> = None;
    loop {
        let q = rest.find('"');
        let a = rest.find('<');
        match (q, a) {
            (Some(q), a) if a.is_none_or(|a| q < a) => {
                let end = q + 1 + rest[q + 1..].find('"').expect("closing quote");
                let p = PathBuf::from(&rest[q + 1..end]);
                out.push(match &base {
                    Some(b) if p.is_relative() => b.join(p),
                    _ => p,
                });
                rest = &rest[end + 1..];
            }
            (_, Some(a)) => {
                let end = a + rest[a..].find('>').expect("closing >");
                base = Some(PathBuf::from(&rest[a + 1..end]));
                rest = &rest[end + 1..];
            }
            (None, None) => return out,
            (Some(_), None) => unreachable!(),
        }
    }
}

fn parse(log: &str) -> Vec<Call> {
    let mut calls = Vec::new();
    for line in log.lines() {
        // `PID call(args) = result`, or `PID call(args <unfinished ...>`.
        let line = line.split_once(' ').map_or(line, |(_, l)| l).trim_start();
        if line.starts_with("<...") || line.starts_with("+++") || line.starts_with("---") {
            continue;
        }
        let Some((name, args)) = line.split_once('(') else {
            continue;
        };
        let failed = line
            .rsplit_once(") = ")
            .is_some_and(|(_, r)| r.starts_with('-'));
        if failed {
            continue;
        }
        let call = match name {
            "write" | "pwrite64" | "writev" | "pwritev" => fd_path(args).map(Call::Write),
            "fsync" | "fdatasync" => fd_path(args).map(Call::Sync),
            "rename" | "renameat" | "renameat2" => {
                let p = quoted_paths(args);
                assert_eq!(p.len(), 2, "rename with two paths: {line}");
                Some(Call::Rename(p[0].clone(), p[1].clone()))
            }
            "mkdir" | "mkdirat" => quoted_paths(args).first().cloned().map(Call::Mkdir),
            "openat" if args.contains("O_CREAT") => {
                quoted_paths(args).first().cloned().map(Call::Create)
            }
            _ => None,
        };
        calls.extend(call);
    }
    calls
}

fn find(calls: &[Call], from: usize, to: usize, want: impl Fn(&Call) -> bool) -> Option<usize> {
    (from..to.min(calls.len())).find(|&i| want(&calls[i]))
}

fn synced(calls: &[Call], after: usize, before: usize, path: &Path) -> bool {
    find(calls, after + 1, before, |c| c == &Call::Sync(path.into())).is_some()
}

fn parent(p: &Path) -> PathBuf {
    p.parent().unwrap().to_path_buf()
}

/// The names of the files in `dir`.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    v.sort();
    v
}

/// The file `path` reached its final name by an atomic write: its last rename onto `path`
/// (at the returned index) came from `path.tmp`, which was synced after its last write and
/// before the rename, and the folder was synced after the rename and before the next rename.
fn assert_atomic(calls: &[Call], path: &Path) -> usize {
    let tmp = PathBuf::from(format!("{}.tmp", path.display()));
    let r = (0..calls.len())
        .rev()
        .find(|&i| matches!(&calls[i], Call::Rename(_, to) if to == path))
        .unwrap_or_else(|| panic!("no rename onto {}", path.display()));
    assert_eq!(
        calls[r],
        Call::Rename(tmp.clone(), path.into()),
        "{} is renamed from its .tmp",
        path.display()
    );
    let w = (0..r)
        .rev()
        .find(|&i| calls[i] == Call::Write(tmp.clone()))
        .unwrap_or_else(|| panic!("no write to {}", tmp.display()));
    assert!(
        synced(calls, w, r, &tmp),
        "{} is not fsynced between its last write (call {w}) and its rename (call {r})",
        tmp.display()
    );
    let next =
        find(calls, r + 1, calls.len(), |c| matches!(c, Call::Rename(..))).unwrap_or(calls.len());
    assert!(
        synced(calls, r, next, &parent(path)),
        "the folder of {} is not fsynced after its rename (call {r}) and before the next \
         rename",
        path.display()
    );
    r
}

#[test]
#[cfg_attr(
    skip_strace_tests,
    ignore = "strace not on PATH at build time (Debian: apt install strace)"
)]
fn a_run_folder_is_fsynced_before_the_rename_that_marks_it_complete() {
    if !strace_works("a_run_folder_is_fsynced_before_the_rename_that_marks_it_complete") {
        return;
    }
    let d = scratch("run");
    let out = d.join("run");
    let partial = d.join("run.partial");
    let calls = traced(
        &d,
        &[
            "run",
            "-q",
            "--backend",
            "cpu",
            "--candidates",
            "8",
            "--ce-iterations",
            "2",
            "--out",
            out.to_str().unwrap(),
        ],
    );
    let renames: Vec<usize> = (0..calls.len())
        .filter(|&i| calls[i] == Call::Rename(partial.clone(), out.clone()))
        .collect();
    assert_eq!(renames.len(), 1, "one rename of run.partial to run");
    let r = renames[0];
    // The .partial folder's entry in the parent is durable before anything goes into it.
    let m = find(&calls, 0, r, |c| c == &Call::Mkdir(partial.clone())).expect("mkdir .partial");
    let first_file = find(
        &calls,
        m,
        r,
        |c| matches!(c, Call::Create(p) if parent(p) == partial),
    )
    .expect("files created in run.partial");
    assert!(
        synced(&calls, m, first_file, &d),
        "the parent is not fsynced after mkdir run.partial"
    );
    let files = names(&out);
    for f in [
        "summary.json",
        "config.toml",
        "trajectory.csv",
        "timing.json",
    ] {
        assert!(files.contains(&f.to_string()), "{f} in {files:?}");
    }
    let mut last_create = 0;
    for f in &files {
        let p = partial.join(f);
        let c = find(&calls, 0, r, |c| c == &Call::Create(p.clone()))
            .unwrap_or_else(|| panic!("{} is not created before the rename", p.display()));
        last_create = last_create.max(c);
        let w = (0..r)
            .rev()
            .find(|&i| calls[i] == Call::Write(p.clone()))
            .unwrap_or_else(|| panic!("no write to {} before the rename", p.display()));
        assert!(
            synced(&calls, w, r, &p),
            "{} is not fsynced between its last write (call {w}) and the rename (call {r})",
            p.display()
        );
    }
    assert!(
        synced(&calls, last_create, r, &partial),
        "run.partial itself is not fsynced after its last file is made and before the rename"
    );
    assert!(
        synced(&calls, r, calls.len(), &d),
        "the parent folder is not fsynced after the rename"
    );
}

#[test]
#[cfg_attr(
    skip_strace_tests,
    ignore = "strace not on PATH at build time (Debian: apt install strace)"
)]
fn a_study_stores_files_are_fsynced_before_their_renames_and_each_row_before_the_next() {
    let test = "a_study_stores_files_are_fsynced_before_their_renames_and_each_row_before_the_next";
    if !strace_works(test) {
        return;
    }
    let d = scratch("study");
    let spec = d.join("spec.toml");
    std::fs::write(
        &spec,
        "kind = \"mission\"\nseeds = 2\nbackend = \"cpu\"\n\
         [config]\nplanner.cost = \"tuo\"\nplanner.candidates = 8\nplanner.iterations = 2\n\
         [[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n",
    )
    .unwrap();
    let store = d.join("store");
    let calls = traced(
        &d,
        &[
            "study",
            spec.to_str().unwrap(),
            "-q",
            "--out",
            store.to_str().unwrap(),
        ],
    );
    let files = names(&store);
    assert_eq!(files, ["aggregate.csv", "runs.csv", "study.json"]);
    // The store folder's entry is durable before study.json is written into it.
    let m = find(&calls, 0, calls.len(), |c| c == &Call::Mkdir(store.clone())).expect("mkdir");
    let info = assert_atomic(&calls, &store.join("study.json"));
    assert!(
        synced(&calls, m, info, &d),
        "the parent is not fsynced between mkdir store and the rename of study.json"
    );
    // runs.csv: made in place, its folder synced before the first row; every write synced
    // before the next one and before the sorted copy replaces it.
    let runs = store.join("runs.csv");
    let sorted = assert_atomic(&calls, &runs);
    let writes: Vec<usize> = (0..sorted)
        .filter(|&i| calls[i] == Call::Write(runs.clone()))
        .collect();
    assert_eq!(
        writes.len(),
        1 + 4,
        "a header and one row per run: {writes:?}"
    );
    let made = find(&calls, 0, writes[0], |c| c == &Call::Create(runs.clone())).expect("created");
    assert!(
        synced(&calls, made, writes[1], &store),
        "the store folder is not fsynced after runs.csv is made and before its first row"
    );
    for (k, &w) in writes.iter().enumerate() {
        let next = writes.get(k + 1).copied().unwrap_or(sorted);
        assert!(
            synced(&calls, w, next, &runs),
            "write {k} to runs.csv (call {w}) is not fsynced before call {next}"
        );
    }
    assert_atomic(&calls, &store.join("aggregate.csv"));
}

/// Spawns the binary, waits up to `within` for a stderr line starting with `estimate:`, kills
/// it, and returns that line (a failure, with the stderr seen, when none came).
fn estimate_then_kill(dir: &Path, args: &[&str], within: Duration) -> String {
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
        let left = within.saturating_sub(start.elapsed());
        match rx.recv_timeout(left) {
            Ok(line) => {
                if line.starts_with("estimate:") {
                    found = Some(line.clone());
                }
                seen.push(line);
            }
            Err(_) => break,
        }
    }
    let still_running = child.try_wait().unwrap().is_none();
    let _ = child.kill();
    let _ = child.wait();
    drop(rx);
    let _ = reader.join();
    let line = found.unwrap_or_else(|| {
        panic!("no estimate within {within:?} (still running: {still_running}); stderr: {seen:?}")
    });
    assert!(
        still_running,
        "the work ended before the estimate was checked"
    );
    visible(&format!(
        "{:?} after {:.1} s: {line}",
        args[0],
        start.elapsed().as_secs_f64()
    ));
    line
}

#[test]
fn a_long_valid_run_prints_its_estimate_early_and_a_killed_run_never_looks_complete() {
    let d = scratch("long-run");
    let out = d.join("long");
    // Up to 120 million rollouts (60,000 CE iterations of 2,000 candidates): an hour on two
    // cores, minutes on any machine, valid; the estimate follows the first CE iteration.
    let line = estimate_then_kill(
        &d,
        &[
            "run",
            "--backend",
            "cpu",
            "--orbits",
            "1000",
            "--candidates",
            "2000",
            "--out",
            out.to_str().unwrap(),
        ],
        Duration::from_secs(20),
    );
    assert!(
        line.contains("CE iterations done") && line.contains("to go"),
        "{line}"
    );
    assert!(!out.exists(), "a killed run left {}", out.display());
    for name in names(&d) {
        let p = d.join(&name);
        assert!(
            !p.is_dir() || name.ends_with(".partial"),
            "a killed run left the folder {name} without .partial"
        );
    }
}

#[test]
fn a_long_valid_study_prints_its_estimate_early_and_a_killed_one_is_not_complete() {
    let d = scratch("long-study");
    let spec = d.join("long.toml");
    // 2,000 default missions: half an hour on two cores, minutes on any machine, valid.
    std::fs::write(
        &spec,
        "kind = \"mission\"\nseeds = 2000\nbackend = \"cpu\"\n[config]\nplanner.cost = \"tuo\"\n",
    )
    .unwrap();
    let store = d.join("store");
    let line = estimate_then_kill(
        &d,
        &[
            "study",
            spec.to_str().unwrap(),
            "--out",
            store.to_str().unwrap(),
        ],
        Duration::from_secs(20),
    );
    assert!(line.contains("of 2000 runs done"), "{line}");
    // Killed: resumable (study.json there), not complete (no aggregate.csv, rows missing).
    assert!(store.join("study.json").is_file());
    assert!(!store.join("aggregate.csv").exists());
    let rows = std::fs::read_to_string(store.join("runs.csv"))
        .unwrap()
        .lines()
        .count();
    assert!((2..2001).contains(&rows), "{rows} lines in runs.csv");
}
