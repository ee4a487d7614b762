//! Run folders: never overwritten or shared, named from the configuration, claimed before the work,
//! reclaimed after a killed run, removed after a failed write.

use super::*;

#[test]
fn an_existing_run_folder_is_never_overwritten() {
    let dir = temp_dir("out");
    let busy = dir.join("busy");
    std::fs::create_dir_all(&busy).unwrap();
    std::fs::write(busy.join("keep.txt"), "precious").unwrap();
    let out = ceslam(
        &dir,
        &[
            "run",
            "--quiet",
            "--out",
            "busy",
            "--candidates",
            "10",
            "--ce-iterations",
            "1",
        ],
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out"));
    assert_eq!(
        std::fs::read_to_string(busy.join("keep.txt")).unwrap(),
        "precious"
    );
    assert_eq!(std::fs::read_dir(&busy).unwrap().count(), 1);
}

#[test]
fn concurrent_runs_with_one_default_folder_each_get_their_own_complete_folder() {
    let dir = temp_dir("concurrent");
    // The three runs of a round have one configuration, so one default name to race for; the
    // rounds differ in one key, so in their names.
    for round in 0..3 {
        let children: Vec<_> = (0..3)
            .map(|_| {
                let candidates = (10 + round).to_string();
                Command::new(env!("CARGO_BIN_EXE_ceslam"))
                    .args([
                        "run",
                        "--quiet",
                        "--backend",
                        "cpu",
                        "--ce-iterations",
                        "1",
                        "--candidates",
                        &candidates,
                    ])
                    .current_dir(&dir)
                    .stderr(std::process::Stdio::piped())
                    .spawn()
                    .unwrap()
            })
            .collect();
        for c in children {
            let out = c.wait_with_output().unwrap();
            assert!(
                out.status.success(),
                "round {round}: {}",
                String::from_utf8_lossy(&out.stderr)
            );
        }
    }
    let runs = dir.join("runs");
    let mut expected: Vec<String> = (10..=12)
        .flat_map(|c| {
            let base = format!("tuo-seed1-candidates-{c}-iterations-1-cpu");
            [base.clone(), format!("{base}-2"), format!("{base}-3")]
        })
        .collect();
    expected.sort();
    assert_eq!(files_of(&runs), expected, "no .partial or .lock is left");
    let mut seen = Vec::new();
    for name in &expected {
        let folder = runs.join(name);
        assert_complete_run(&folder);
        // Every file of a folder comes from one run: the candidates of its configuration are
        // the candidates of its CE history.
        let config: ceslam::Config =
            toml::from_str(&std::fs::read_to_string(folder.join("config.toml")).unwrap()).unwrap();
        let history = std::fs::read_to_string(folder.join("ce_history.csv")).unwrap();
        for line in history.lines().skip(1) {
            let candidates: u32 = line.split(',').nth(2).unwrap().parse().unwrap();
            assert_eq!(
                candidates, config.planner.candidates,
                "{name} mixes two runs"
            );
        }
        seen.push(config.planner.candidates);
    }
    seen.sort();
    assert_eq!(seen, [10, 10, 10, 11, 11, 11, 12, 12, 12]);
}

/// The default folder is named from the configuration: the same configuration the same name
/// (a second run takes `-2`), one key changed another name, a hashed name for many keys.
#[test]
fn default_run_folders_are_named_from_the_keys_away_from_their_defaults() {
    let dir = temp_dir("names");
    let folder = |extra: &[&str]| {
        let out = ceslam(&dir, &run_args(extra));
        assert!(
            out.status.success(),
            "{}",
            String::from_utf8_lossy(&out.stderr)
        );
        let stdout = String::from_utf8(out.stdout).unwrap();
        stdout
            .lines()
            .find_map(|l| l.strip_prefix("run folder: "))
            .unwrap_or_else(|| panic!("no run folder line: {stdout}"))
            .to_string()
    };
    // `--backend cpu` (in FAST) ends every name in `-cpu`.
    let base = "runs/tuo-seed1-candidates-10-iterations-1";
    assert_eq!(folder(&[]), format!("{base}-cpu"));
    assert_eq!(folder(&[]), format!("{base}-cpu-2"));
    assert_eq!(
        folder(&["--seed", "3"]),
        "runs/tuo-seed3-candidates-10-iterations-1-cpu"
    );
    assert_eq!(
        folder(&["--set", "planner.tolerance=0.01"]),
        format!("{base}-tolerance-0.01-cpu")
    );
    let hashed = folder(&["--set", "truth.process_sigma=[0,0,0,0,0]"]);
    let hash = hashed
        .strip_prefix("runs/tuo-seed1-h")
        .and_then(|h| h.strip_suffix("-cpu"))
        .unwrap();
    assert!(
        hash.len() == 8 && hash.chars().all(|c| c.is_ascii_hexdigit()),
        "{hashed}"
    );
    for name in [&format!("{base}-cpu"), &hashed] {
        assert_complete_run(&dir.join(name));
    }
}

#[test]
fn a_killed_runs_leftovers_are_reclaimed_and_a_live_runs_folder_refused() {
    let dir = temp_dir("reclaim");
    // What `kill -9` leaves: the lock naming a dead pid and a half-written `.partial`.
    std::fs::create_dir_all(dir.join("X.partial")).unwrap();
    std::fs::write(dir.join("X.partial/summary.json"), "{").unwrap();
    let host = ceslam::fsio::host_name();
    std::fs::write(
        dir.join("X.lock"),
        format!("pid {}\nhost {host}\n", dead_pid()),
    )
    .unwrap();
    let out = ceslam(&dir, &run_args(&["--out", "X"]));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_complete_run(&dir.join("X"));
    assert_eq!(files_of(&dir), ["X"]);
    // A folder a live process holds is refused, naming the holder; nothing of it is touched.
    let lock = ceslam::fsio::Lock::acquire(&dir.join("Y.lock"), "test").unwrap();
    let out = ceslam(&dir, &run_args(&["--out", "Y"]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains(&format!("pid {} on host {host}", std::process::id())),
        "{err}"
    );
    assert!(!dir.join("Y").exists() && !dir.join("Y.partial").exists());
    drop(lock);
    let out = ceslam(&dir, &run_args(&["--out", "Y"]));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(files_of(&dir), ["X", "Y"]);
}

#[test]
fn output_targets_are_checked_before_the_work() {
    let dir = temp_dir("targets");
    // A target that cannot be written fails at once, not after the run: this run (TCM over
    // 1000 candidates) would take minutes.
    let mut child = Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args([
            "run",
            "-q",
            "--cost",
            "tcm",
            "--backend",
            "cpu",
            "--out",
            "/proc/ceslam-x",
        ])
        .current_dir(&dir)
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let start = std::time::Instant::now();
    while child.try_wait().unwrap().is_none() {
        if start.elapsed() > std::time::Duration::from_secs(60) {
            let _ = child.kill();
            panic!("--out /proc/ceslam-x was not refused before the work");
        }
        std::thread::sleep(std::time::Duration::from_millis(50));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("/proc/ceslam-x"), "{err}");
    // A trailing slash names the folder itself.
    let out = ceslam(&dir, &run_args(&["--out", "newdir/"]));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_complete_run(&dir.join("newdir"));
    // The same target again is refused (it is not empty), and nothing is left beside it.
    let out = ceslam(&dir, &run_args(&["--out", "newdir/"]));
    assert_eq!(out.status.code(), Some(2));
    assert_eq!(files_of(&dir), ["newdir"]);
    // A dangling symbolic link is refused before the work and nothing is left.
    std::os::unix::fs::symlink("nowhere", dir.join("link")).unwrap();
    let out = ceslam(&dir, &run_args(&["--out", "link"]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("symbolic link"), "{err}");
    assert_eq!(files_of(&dir), ["link", "newdir"]);
}

#[test]
fn a_failed_write_removes_its_partial_folder_so_the_same_out_works_after() {
    use ceslam::eval::backend::{make_evaluator, Backend};
    use ceslam::eval::cpu::Precision;
    let dir = temp_dir("failed-write");
    let mut config = ceslam::Config::default();
    config.planner.candidates = 10;
    config.planner.iterations = 1;
    let (mut evaluator, _) = make_evaluator(Backend::Cpu, Precision::F64, 1).unwrap();
    let report = ceslam::mission::run_mission(&config, evaluator.as_mut(), &mut ()).unwrap();
    let timing = ceslam::output::Timing {
        evaluator: "cpu".into(),
        simd: "portable",
        wall_s: 0.0,
        rollouts: 0,
        rollouts_per_s: f64::INFINITY,
    };
    let out = dir.join("X");
    let folder = ceslam::output::claim_folder(Some(&out), "unused").unwrap();
    // Sabotage: a folder where a file must go makes the write fail.
    std::fs::create_dir(dir.join("X.partial/trajectory.csv")).unwrap();
    let e = ceslam::output::write_run(folder, &report, &timing).unwrap_err();
    assert!(e.to_string().contains("trajectory.csv"), "{e}");
    assert_eq!(
        files_of(&dir),
        Vec::<String>::new(),
        "the failed write left files"
    );
    let folder = ceslam::output::claim_folder(Some(&out), "unused").unwrap();
    ceslam::output::write_run(folder, &report, &timing).unwrap();
    assert_complete_run(&out);
    assert_eq!(files_of(&dir), ["X"]);
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("timing.json")).unwrap()).unwrap();
    assert_eq!(timing["rollouts_per_s"], "inf");
}
