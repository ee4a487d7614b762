//! Same seed and configuration give byte-identical output files for any thread count (and
//! `timing.json`, the wall-clock record, is the only file allowed to differ).

use std::path::Path;
use std::process::Command;

const FILES: [&str; 8] = [
    "summary.json",
    "sectors.csv",
    "ce_history.csv",
    "ce_costs.csv",
    "trajectory.csv",
    "landmarks.csv",
    "measurements.csv",
    "config.toml",
];

fn run(dir: &Path, out: &str, threads: &str, extra: &[&str]) {
    let mut args = vec![
        "run",
        "--quiet",
        "--seed",
        "7",
        "--out",
        out,
        "--threads",
        threads,
    ];
    args.extend_from_slice(extra);
    let status = Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args(&args)
        .current_dir(dir)
        .status()
        .unwrap();
    assert!(status.success(), "{args:?}");
}

fn compare(name: &str, extra: &[&str]) {
    let dir = std::env::temp_dir().join(format!("ceslam-det-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    run(&dir, "one", "1", extra);
    run(&dir, "two", "2", extra);
    run(&dir, "again", "2", extra);
    for file in FILES {
        let a = std::fs::read(dir.join("one").join(file)).unwrap();
        assert!(!a.is_empty(), "{file} is empty");
        for other in ["two", "again"] {
            let b = std::fs::read(dir.join(other).join(file)).unwrap();
            assert!(
                a == b,
                "{name}: {file} differs between 1 thread and {other}"
            );
        }
    }
    assert!(dir.join("one/timing.json").exists());
}

#[test]
fn tuo_expected_runs_are_byte_identical_across_thread_counts() {
    compare("tuo", &["--candidates", "300", "--ce-iterations", "5"]);
}

#[test]
fn tcm_sampled_runs_are_byte_identical_across_thread_counts() {
    compare(
        "tcm",
        &[
            "--cost",
            "tcm",
            "--rollout",
            "sampled",
            "--samples",
            "2",
            "--candidates",
            "24",
            "--ce-iterations",
            "2",
        ],
    );
}
