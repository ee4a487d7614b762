//! Runs and studies that cannot finish stop cleanly, through the binary: a configuration whose
//! derived times overflow is refused before anything is written; a run that leaves
//! floating-point range stops with exit status 3 and no folder; SIGINT and SIGTERM stop a run
//! (130, 143) leaving no folder, lock or `.partial`, and a study leaving a store that
//! `--resume` completes with the rows of an uninterrupted study; an invalid `WGPU_BACKEND` or
//! `WGPU_ADAPTER_NAME` is refused under `--backend auto`.

mod common;
use common::ceslam_in as ceslam;

use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use common::Scratch;

const BIN: &str = env!("CARGO_BIN_EXE_ceslam");

/// Neither `<out>` nor `<out>.partial` nor `<out>.lock` exists under `dir`.
fn nothing_left(dir: &Path, out: &str) {
    for name in [
        out.to_string(),
        format!("{out}.partial"),
        format!("{out}.lock"),
    ] {
        assert!(!dir.join(&name).exists(), "{name} was left behind");
    }
}

#[test]
fn a_mean_motion_whose_period_overflows_is_refused_before_anything_is_written() {
    let dir = Scratch::new("stopping", "mean-motion");
    let out = ceslam(
        &dir,
        &[
            "run",
            "--set",
            "orbit.mean_motion=5e-324",
            "-q",
            "--out",
            "x",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    for needle in [
        "`orbit.mean_motion` = 5e-324",
        "derived times are finite",
        "period 2π/n = inf s",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    assert!(
        out.stdout.is_empty(),
        "{}",
        String::from_utf8_lossy(&out.stdout)
    );
    nothing_left(&dir, "x");
}

/// Lengths of 1e153 around a target at 1e154: every key is within its range, but the pose
/// covariance grows past the largest float during the recognition orbit (step 183 of 600).
const OVERFLOWING: [&str; 8] = [
    "orbit.d_max=1e154",
    "orbit.d_min=1e154",
    "sensor.range=2e154",
    "truth.process_sigma=[1e153, 1e153, 1e153, 0.005, 0.005]",
    "truth.measurement_sigma=[1e148, 0.005, 0.005]",
    "filter.process_sigma=[1e153, 1e153, 1e153, 0.005, 0.005]",
    "filter.measurement_sigma=[1e148, 0.005, 0.005]",
    "filter.initial_sigma=[1e153, 1e153, 1e153, 0.001, 0.001]",
];

#[test]
fn a_run_that_leaves_floating_point_range_stops_with_status_3_and_no_folder() {
    let dir = Scratch::new("stopping", "overflow");
    let mut args = vec!["run", "--backend", "cpu", "-q", "--out", "x"];
    for set in OVERFLOWING {
        args.extend(["--set", set]);
    }
    let out = ceslam(&dir, &args);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(3), "{err}");
    for needle in [
        "numerical failure: the run (recognition orbits) left floating-point range at step ",
        "the covariance's variance of x (P[0,0]) = inf",
        "no run folder was written (x.partial and x.lock removed)",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    // Mid-way: not the first step, not the last.
    let step: u32 = err
        .split("at step ")
        .nth(1)
        .and_then(|t| t.split(' ').next())
        .and_then(|s| s.parse().ok())
        .expect("a step number");
    assert!(step > 1 && step < 600, "step {step}: {err}");
    nothing_left(&dir, "x");
}

/// Waits for `path` to exist while `child` runs (generous: the machine may be loaded).
fn wait_for(child: &mut Child, path: &Path) {
    let start = Instant::now();
    while !path.exists() {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("ceslam ended ({status}) before {} appeared", path.display());
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "{} did not appear",
            path.display()
        );
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Sends `signal` to `child` and waits for it to end; its exit code and stderr.
fn signal_and_wait(child: Child, signal: i32) -> (Option<i32>, String) {
    let pid = i32::try_from(child.id()).unwrap();
    // SAFETY: `kill` with the pid of our own child, which has not been reaped yet.
    assert_eq!(unsafe { libc::kill(pid, signal) }, 0, "kill failed");
    let start = Instant::now();
    let mut child = child;
    loop {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        if start.elapsed() > Duration::from_secs(120) {
            let _ = child.kill();
            panic!("ceslam did not stop within 120 s of signal {signal}");
        }
        std::thread::sleep(Duration::from_millis(10));
    }
    let out = child.wait_with_output().unwrap();
    (
        out.status.code(),
        String::from_utf8_lossy(&out.stderr).to_string(),
    )
}

/// A run of 50 optimisation orbits (a minute or more), signalled once it has claimed its
/// folder: it stops with `128 + signal` and leaves nothing.
fn signalled_run(name: &str, signal: i32, status: i32, signal_name: &str) {
    let dir = Scratch::new("stopping", name);
    let child = Command::new(BIN)
        .args(["run", "--backend", "cpu", "--threads", "1", "-q"])
        .args(["--optimisation-orbits", "50", "--out", "r"])
        .current_dir(&dir)
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let mut child = child;
    wait_for(&mut child, &dir.join("r.partial"));
    // Into the work: the recognition orbit or the first CE iterations.
    std::thread::sleep(Duration::from_millis(300));
    let (code, err) = signal_and_wait(child, signal);
    assert_eq!(code, Some(status), "{err}");
    for needle in [
        format!("stopped by {signal_name} (signal {signal})"),
        "no run folder was written (r.partial and r.lock removed)".to_string(),
    ] {
        assert!(err.contains(&needle), "`{needle}` not in: {err}");
    }
    nothing_left(&dir, "r");
}

#[test]
fn sigint_stops_a_run_with_130_and_leaves_nothing() {
    signalled_run("sigint", libc::SIGINT, 130, "SIGINT");
}

#[test]
fn sigterm_stops_a_run_with_143_and_leaves_nothing() {
    signalled_run("sigterm", libc::SIGTERM, 143, "SIGTERM");
}

/// 3 × 2 grid × 4 seeds of short TUO missions: 24 runs, one at a time.
const SPEC: &str = "kind = \"mission\"\nseeds = 4\nbackend = \"cpu\"\n\
[config]\nplanner.cost = \"tuo\"\nplanner.candidates = 50\nplanner.iterations = 2\n\
[[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2, 0.3]\n\
[[sweep]]\nkey = \"planner.actuation_weight\"\nvalues = [1e-4, 1e-3]\n";

/// `runs.csv` without its last column (`wall_s`, the one value that differs between repeats).
fn rows_without_wall(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').map_or(l, |(head, _)| head).to_string())
        .collect()
}

#[test]
fn sigterm_stops_a_study_that_resume_then_completes_as_if_never_stopped() {
    let dir = Scratch::new("stopping", "study");
    std::fs::write(dir.join("spec.toml"), SPEC).unwrap();
    let study = |out: &str, extra: &[&str]| {
        let mut c = Command::new(BIN);
        c.args(["study", "spec.toml", "--out", out, "-q"])
            .args(["--jobs", "1", "--threads", "1"])
            .args(extra)
            .current_dir(&dir);
        c
    };
    let mut child = study("s", &[])
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let runs_csv = dir.join("s").join("runs.csv");
    let start = Instant::now();
    // The header and one run.
    while std::fs::read_to_string(&runs_csv).map_or(0, |t| t.lines().count()) < 2 {
        if let Some(status) = child.try_wait().unwrap() {
            panic!("the study ended ({status}) before its first run was written");
        }
        assert!(
            start.elapsed() < Duration::from_secs(120),
            "no rows appeared"
        );
        std::thread::sleep(Duration::from_millis(5));
    }
    let (code, err) = signal_and_wait(child, libc::SIGTERM);
    assert_eq!(code, Some(143), "{err}");
    for needle in [
        "stopped by SIGTERM (signal 15): the store s holds ",
        "`ceslam study spec.toml --out s --resume` runs the rest",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    let held = std::fs::read_to_string(&runs_csv).unwrap().lines().count() - 1;
    assert!(
        held < 24,
        "the study finished before the signal: nothing tested"
    );
    assert!(
        err.contains(&format!("holds {held} of its 24 runs")),
        "{err}"
    );
    assert!(
        !dir.join("s").join(".lock").exists(),
        "the store's lock was left"
    );
    assert!(!dir.join("s").join("aggregate.csv").exists());

    let resumed = study("s", &["--resume"]).output().unwrap();
    assert!(
        resumed.status.success(),
        "{}",
        String::from_utf8_lossy(&resumed.stderr)
    );
    let whole = study("w", &[]).output().unwrap();
    assert!(
        whole.status.success(),
        "{}",
        String::from_utf8_lossy(&whole.stderr)
    );
    let (a, b) = (
        rows_without_wall(&runs_csv),
        rows_without_wall(&dir.join("w").join("runs.csv")),
    );
    assert_eq!(a.len(), 25);
    assert_eq!(a, b, "the resumed store differs from an uninterrupted one");
}

/// `--backend auto` refuses an adapter choice of the environment that cannot be met (before
/// any folder is made) instead of running the CPU path unseen under `-q`.
#[cfg(feature = "gpu")]
#[test]
fn auto_refuses_an_invalid_wgpu_backend_or_adapter_name() {
    let dir = Scratch::new("stopping", "wgpu-env");
    let run = |var: &str, value: &str| {
        Command::new(BIN)
            .args(["run", "--backend", "auto", "-q", "--out", "x"])
            .env(var, value)
            .current_dir(&dir)
            .output()
            .unwrap()
    };
    let out = run("WGPU_BACKEND", "vulkn");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("WGPU_BACKEND=\"vulkn\": unknown backend \"vulkn\"")
            && err.contains("allowed: a comma-separated list of vulkan (vk)"),
        "{err}"
    );
    nothing_left(&dir, "x");
    let out = run("WGPU_ADAPTER_NAME", "no-such-adapter");
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("WGPU_ADAPTER_NAME=\"no-such-adapter\" matches no adapter")
            && err.contains("of one of the adapters on the backends"),
        "{err}"
    );
    nothing_left(&dir, "x");
}
