//! The binary's command line: `config` prints a parseable default, and every validation rule
//! of the configuration gives a non-zero exit, an error naming the field, the value and the
//! allowed range, no standard output and no run folder.

mod common;
use std::path::Path;
use std::process::Command;

use common::ceslam_in as ceslam;

fn temp_dir(name: &str) -> common::Scratch {
    common::Scratch::new("cli", name)
}

#[test]
fn config_prints_the_commented_default_file() {
    let dir = temp_dir("config");
    let out = ceslam(&dir, &["config"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("[planner]") && text.contains("# Elite fraction"));
    let parsed = ceslam::Config::from_toml(&text, Path::new("stdout")).unwrap();
    assert_eq!(parsed, ceslam::Config::default());
}

/// (TOML text or flags, what the error must name)
const CASES: &[(&str, &[&str])] = &[
    (
        "[orbit]\nmean_motion = -0.38\n",
        &["orbit.mean_motion", "-0.38", "> 0"],
    ),
    ("[orbit]\nd_max = nan\n", &["orbit.d_max", "NaN", "finite"]),
    (
        "[orbit]\nd_min = 30.0\n",
        &["orbit.d_min", "30", "d_min <= d_max"],
    ),
    ("[orbit]\nd_min = 14.0\n", &["orbit.d_min", "14", "d_max/2"]),
    (
        "[timing]\nsectors = 0\n",
        &["timing.sectors", "0", "1 to 65535"],
    ),
    ("[timing]\nboxes = 65\n", &["timing.boxes", "65", "1 to 64"]),
    (
        "[timing]\nsteps_per_box = 0\n",
        &["timing.steps_per_box", "0"],
    ),
    (
        "[timing]\nboxes = 64\nsteps_per_box = 2000\n",
        &["timing.steps_per_box", "2000", "65535"],
    ),
    ("[sensor]\nrange = -1.0\n", &["sensor.range", "-1"]),
    (
        "[sensor]\nhalf_fov_azimuth_deg = 90.0\n",
        &["sensor.half_fov_azimuth_deg", "90", "0 < value < 90"],
    ),
    (
        "[sensor]\nhalf_fov_elevation_deg = 0.0\n",
        &["sensor.half_fov_elevation_deg", "0"],
    ),
    (
        "[sensor]\ntheta_max_deg = 200.0\n",
        &["sensor.theta_max_deg", "200", "<= 180"],
    ),
    ("[sensor]\na_max = 0.0\n", &["sensor.a_max", "0", "> 0"]),
    (
        "[sensor]\npsi0_deg = 400.0\n",
        &["sensor.psi0_deg", "400", "360"],
    ),
    (
        "[landmarks]\ncount = 0\n",
        &["landmarks.count", "0", "1 to 1000"],
    ),
    (
        "[landmarks]\ncube_fraction = 1.5\n",
        &["landmarks.cube_fraction", "1.5", "<= 1"],
    ),
    (
        "[truth]\nprocess_sigma = [0.005, 0.005, -0.1, 0.005, 0.005]\n",
        &["truth.process_sigma[2]", "-0.1", ">= 0"],
    ),
    (
        "[truth]\nmeasurement_sigma = [0.005, inf, 0.005]\n",
        &["truth.measurement_sigma[1]", "inf"],
    ),
    (
        "[filter]\nmeasurement_sigma = [0.0, 0.005, 0.005]\n",
        &["filter.measurement_sigma[0]", "0", "> 0"],
    ),
    (
        "[filter]\nprocess_sigma = [0.005, 0.005, 0.005, nan, 0.005]\n",
        &["filter.process_sigma[3]", "NaN"],
    ),
    (
        "[filter]\ninitial_sigma = [-1.0, 0.01, 0.01, 0.001, 0.001]\n",
        &["filter.initial_sigma[0]", "-1"],
    ),
    (
        "[planner]\nsamples = 0\n",
        &["planner.samples", "0", "1 to 65535"],
    ),
    (
        "[planner]\ncandidates = 1\n",
        &["planner.candidates", "1", "2 to 16777216"],
    ),
    (
        "[planner]\niterations = 65535\n",
        &["planner.iterations", "65535", "1 to 65534"],
    ),
    (
        "[planner]\nelite_fraction = 0.0\n",
        &["planner.elite_fraction", "0", "0 < elite_fraction <= 1"],
    ),
    (
        "[planner]\nelite_fraction = 1.01\n",
        &["planner.elite_fraction", "1.01"],
    ),
    (
        "[planner]\ntolerance = -1e-3\n",
        &["planner.tolerance", "-0.001", ">= 0"],
    ),
    (
        "[planner]\nactuation_weight = -0.5\n",
        &["planner.actuation_weight", "-0.5", ">= 0"],
    ),
    ("[planner]\ncost = \"tca\"\n", &["tca", "tcm", "tuo"]),
    (
        "[planner]\ncandidates = \"many\"\n",
        &["candidates", "expected u32"],
    ),
    (
        "[planner]\ncandidatez = 10\n",
        &["candidatez", "unknown field"],
    ),
    ("bogus = 1\n", &["bogus", "unknown field"]),
    (
        "[mission]\nrecognition_orbits = 0\n",
        &["mission.recognition_orbits", "0", "1 to 1000"],
    ),
    (
        "[mission]\noptimisation_orbits = 20000\n",
        &["mission.optimisation_orbits", "20000"],
    ),
    // The joint sector limit names the key that broke it.
    (
        "[timing]\nsectors = 65535\n",
        &["timing.sectors", "65535 × (1 + 1) = 131070", "at most 65535"],
    ),
    // The run's filter steps are bounded (every step is kept in memory).
    (
        "[timing]\nsteps_per_box = 6000\n[mission]\noptimisation_orbits = 100\n",
        &["timing.steps_per_box", "18180000", "at most 1000000 steps"],
    ),
    (
        "[landmarks]\ncount = 1000\n[timing]\nsteps_per_box = 1000\n[mission]\noptimisation_orbits = 9\n",
        &["landmarks.count", "at most 50000000"],
    ),
    // TOML errors name the key with its section.
    (
        "[planner]\nsamples = 1.5\n",
        &["planner.samples", "expected u32"],
    ),
];

#[test]
fn every_validation_rule_is_refused_with_field_value_and_range() {
    let dir = temp_dir("rules");
    for (i, (toml, needles)) in CASES.iter().enumerate() {
        let file = dir.join(format!("case{i}.toml"));
        std::fs::write(&file, toml).unwrap();
        let out = ceslam(
            &dir,
            &["run", "--config", file.to_str().unwrap(), "--quiet"],
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {toml:?}: {err}");
        assert!(out.stdout.is_empty(), "case {toml:?} printed to stdout");
        for needle in *needles {
            assert!(
                err.contains(needle),
                "case {toml:?}: error {err:?} does not name {needle:?}"
            );
        }
    }
    assert!(
        !dir.join("runs").exists(),
        "a refused run left a run folder"
    );
}

#[test]
fn bad_flags_are_refused_like_bad_files() {
    let dir = temp_dir("flags");
    let cases: &[(&[&str], &[&str])] = &[
        (&["--candidates", "0"], &["planner.candidates", "0"]),
        (
            &["--elite-fraction", "-0.1"],
            &["planner.elite_fraction", "-0.1"],
        ),
        (
            &["--elite-fraction", "NaN"],
            &["planner.elite_fraction", "NaN"],
        ),
        (&["--samples", "70000"], &["planner.samples", "70000"]),
        (&["--ce-iterations", "0"], &["planner.iterations", "0"]),
        (&["--cost", "best"], &["best", "tcm", "tuo"]),
        (&["--rollout", "exact"], &["exact", "expected", "sampled"]),
        (&["--config", "missing.toml"], &["missing.toml"]),
    ];
    for (flags, needles) in cases {
        let mut args = vec!["run", "--quiet"];
        args.extend_from_slice(flags);
        let out = ceslam(&dir, &args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{flags:?} was accepted");
        assert!(out.stdout.is_empty());
        for needle in *needles {
            assert!(
                err.contains(needle),
                "{flags:?}: error {err:?} does not name {needle:?}"
            );
        }
    }
    assert!(!dir.join("runs").exists());
}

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

/// A fresh folder whose runs are short.
const FAST: &[&str] = &[
    "--candidates",
    "10",
    "--ce-iterations",
    "1",
    "--backend",
    "cpu",
];

fn run_args<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["run", "--quiet"];
    args.extend_from_slice(FAST);
    args.extend_from_slice(extra);
    args
}

const RUN_FILES: [&str; 9] = [
    "ce_costs.csv",
    "ce_history.csv",
    "config.toml",
    "landmarks.csv",
    "measurements.csv",
    "sectors.csv",
    "summary.json",
    "timing.json",
    "trajectory.csv",
];

fn files_of(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    names.sort();
    names
}

fn assert_complete_run(dir: &Path) {
    assert_eq!(files_of(dir), RUN_FILES, "{}", dir.display());
}

#[test]
fn seeds_above_2_pow_63_are_refused_before_the_work_and_the_largest_runs() {
    let dir = temp_dir("seed");
    let out = ceslam(
        &dir,
        &run_args(&["--seed", "9223372036854775808", "--out", "X"]),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--seed") && err.contains("9223372036854775807"),
        "{err}"
    );
    assert_eq!(
        files_of(&dir),
        Vec::<String>::new(),
        "a refused run left files"
    );
    // The largest seed runs and its config.toml holds it.
    let out = ceslam(
        &dir,
        &run_args(&["--seed", "9223372036854775807", "--out", "X"]),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_complete_run(&dir.join("X"));
    let config = std::fs::read_to_string(dir.join("X/config.toml")).unwrap();
    assert!(config.contains("seed = 9223372036854775807"), "{config}");
    // In a file, a seed above the limit is a TOML error naming the key.
    std::fs::write(dir.join("big.toml"), "seed = 9223372036854775808\n").unwrap();
    let out = ceslam(&dir, &run_args(&["--config", "big.toml", "--out", "Y"]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("`seed`"), "{err}");
    assert!(!dir.join("Y").exists());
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

/// A pid that no process has now (a child that ran and was reaped).
fn dead_pid() -> u32 {
    let mut child = Command::new("true").spawn().unwrap();
    let pid = child.id();
    child.wait().unwrap();
    pid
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

#[test]
fn arrays_of_the_wrong_length_or_type_are_refused_for_every_array_key() {
    let dir = temp_dir("arrays");
    let keys = [
        ("truth", "process_sigma", 5),
        ("truth", "measurement_sigma", 3),
        ("filter", "process_sigma", 5),
        ("filter", "measurement_sigma", 3),
        ("filter", "initial_sigma", 5),
    ];
    for (section, key, n) in keys {
        let good = vec!["0.005"; n];
        let long = [good.clone(), vec!["99"]].concat().join(", ");
        let typed = [good.clone(), vec!["99", "\"x\"", "[1]"]]
            .concat()
            .join(", ");
        let short = good[1..].join(", ");
        for (value, needle) in [
            (long, format!("invalid length {}", n + 1)),
            (typed, "invalid type".to_string()),
            (short, format!("invalid length {}", n - 1)),
        ] {
            let file = dir.join("a.toml");
            std::fs::write(&file, format!("[{section}]\n{key} = [{value}]\n")).unwrap();
            let out = ceslam(&dir, &["run", "-q", "--config", "a.toml"]);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(
                out.status.code(),
                Some(2),
                "{section}.{key} = [{value}]: {err}"
            );
            assert!(
                err.contains(&format!("`{section}.{key}`")) && err.contains(&needle),
                "{section}.{key} = [{value}]: {err}"
            );
        }
    }
    assert!(!dir.join("runs").exists());
}

#[test]
fn limits_and_flag_values_are_named_in_the_error() {
    let dir = temp_dir("limits");
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["--config", "/dev/zero"],
            &["/dev/zero", "at most 1048576 bytes"],
        ),
        (&["--threads", "5000"], &["--threads", "5000", "0 to 1024"]),
        (&["--candidates", "-1"], &["--candidates", "-1", "negative"]),
        (&["--seed", "-3"], &["--seed", "-3", "negative"]),
        (&["--threads", "-2"], &["--threads", "negative"]),
    ];
    for (flags, needles) in cases {
        let mut args = vec!["run", "--quiet"];
        args.extend_from_slice(flags);
        let out = ceslam(&dir, &args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flags:?}: {err}");
        for needle in *needles {
            assert!(err.contains(needle), "{flags:?}: {err:?} lacks {needle:?}");
        }
    }
    let out = ceslam(
        &dir,
        &["study", "x.toml", "--jobs", "64", "--threads", "64"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("jobs × threads <= 1024"), "{err}");
    // An I/O error prints the OS error once.
    let out = ceslam(&dir, &["run", "-q", "--config", "missing.toml"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
    assert_eq!(files_of(&dir), Vec::<String>::new());
}

#[test]
fn summary_json_tells_nan_from_infinity() {
    let dir = temp_dir("nan");
    // No optimisation orbit: the observation ratio is 0/0.
    let out = ceslam(&dir, &run_args(&["--orbits", "0", "--out", "X"]));
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let s: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("X/summary.json")).unwrap())
            .unwrap();
    assert!(s["observation_ratio"].is_null(), "undefined is null: {s}");
    assert!(s["controlled"]["landmark_rmse"].is_number());
}

/// A `WGPU_BACKEND` that names no backend is refused with the names allowed (wgpu itself only
/// logs it and searches nothing); a backend with no adapter says where it looked and how to
/// install a driver. Neither needs a GPU (but a build with the `gpu` feature).
#[cfg(feature = "gpu")]
#[test]
fn gpu_backend_choice_errors_say_what_to_do() {
    let dir = temp_dir("wgpu-backend");
    let out = Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args(["adapters"])
        .env("WGPU_BACKEND", "vulkn")
        .current_dir(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("unknown backend \"vulkn\"") && err.contains("vulkan (vk)"),
        "{err}"
    );
    // No DX12 on Linux: nothing found, and the help names the search and the driver packages.
    let out = Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args(["run", "--backend", "gpu", "--out", "never"])
        .env("WGPU_BACKEND", "dx12")
        .current_dir(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    for needle in [
        "backends DX12",
        "WGPU_BACKEND",
        "mesa-vulkan-drivers",
        "--backend cpu",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    assert!(!dir.join("never").join("summary.json").exists());
}

/// Column `name` of a CSV text, as strings, with the rows of run `run`.
fn column(text: &str, run: &str, name: &str) -> Vec<String> {
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (r, c) = (
        head.iter().position(|h| *h == "run").unwrap(),
        head.iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no {name}")),
    );
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[r] == run)
        .map(|f| f[c].to_string())
        .collect()
}

#[test]
fn trajectory_starts_at_step_0_with_the_h_frame_and_csv_conventions_hold() {
    let dir = temp_dir("conventions");
    // Noise-free truth, one orbit, 40 landmarks of which some are never seen.
    let out = ceslam(
        &dir,
        &run_args(&[
            "--orbits",
            "0",
            "--set",
            "truth.process_sigma=[0,0,0,0,0]",
            "--set",
            "landmarks.count=40",
            "--set",
            "landmarks.cube_fraction=1",
            "--out",
            "X",
        ]),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let traj = std::fs::read_to_string(dir.join("X/trajectory.csv")).unwrap();
    let num = |run: &str, name: &str| -> Vec<f64> {
        column(&traj, run, name)
            .iter()
            .map(|v| v.parse().unwrap())
            .collect()
    };
    for run in ["controlled", "uncontrolled"] {
        let step = column(&traj, run, "step");
        assert_eq!(step[0], "0", "{run}: first row is step 0");
        assert_eq!(step[1], "1");
        assert_eq!(step.len(), 301, "{run}: step 0 and one orbit of 300 steps");
        assert_eq!(column(&traj, run, "visible")[0], "0");
        let sigma = num(run, "sigma_phi");
        assert_eq!(sigma[0], 0.001, "the initial σ");
        let (x, y, z) = (num(run, "true_x"), num(run, "true_y"), num(run, "true_z"));
        let (hx, hy, hz) = (num(run, "h_x"), num(run, "h_y"), num(run, "h_z"));
        let (phi, theta, psi) = (
            num(run, "true_phi"),
            num(run, "true_theta"),
            num(run, "psi"),
        );
        // At t = 0 the chaser is on {H}'s x axis at d_max (MODEL.md §1), looking at the target.
        assert!((hx[0] - 29.2).abs() < 1e-9 && hy[0].abs() < 1e-9 && hz[0].abs() < 1e-9);
        assert!((psi[0] - std::f64::consts::PI).abs() < 1e-12, "{}", psi[0]);
        let (a, b) = (29.2, 15.7);
        // {H} from its definition (MODEL.md §1): i_H = x(0)/|x(0)|, k_H = x(0) × ẋ(0) normalised,
        // j_H = k_H × i_H, with ẋ(0) = (α n, 0, β n) of the CW solution.
        let cross = |u: [f64; 3], v: [f64; 3]| {
            [
                u[1] * v[2] - u[2] * v[1],
                u[2] * v[0] - u[0] * v[2],
                u[0] * v[1] - u[1] * v[0],
            ]
        };
        let unit = |u: [f64; 3]| {
            let l = (u[0] * u[0] + u[1] * u[1] + u[2] * u[2]).sqrt();
            u.map(|c| c / l)
        };
        let dot = |u: [f64; 3], v: [f64; 3]| u[0] * v[0] + u[1] * v[1] + u[2] * v[2];
        let (alpha, n) = (14.6, 0.38);
        let beta = (15.7f64.powi(2) - alpha * alpha).sqrt();
        let x0 = [x[0], y[0], z[0]];
        let i_h = unit(x0);
        let k_h = unit(cross(x0, [alpha * n, 0.0, beta * n]));
        let j_h = cross(k_h, i_h);
        assert!(hy[1] > 0.0, "counter-clockwise in {{H}}");
        for i in 0..x.len() {
            let c = [x[i], y[i], z[i]];
            for (axis, h) in [(i_h, hx[i]), (j_h, hy[i]), (k_h, hz[i])] {
                assert!(
                    (dot(c, axis) - h).abs() < 1e-9,
                    "step {i}: {h} against {}",
                    dot(c, axis)
                );
            }
            // A rotation keeps lengths; the orbit lies in {H}'s xy-plane on the ellipse with
            // semi-axes d_max and √(α² + β²) = d_min.
            let (g, h) = (
                (x[i] * x[i] + y[i] * y[i] + z[i] * z[i]).sqrt(),
                (hx[i] * hx[i] + hy[i] * hy[i] + hz[i] * hz[i]).sqrt(),
            );
            assert!(
                (g - h).abs() < 1e-9 * g,
                "step {i}: |x| {g} in {{G}}, {h} in {{H}}"
            );
            assert!(hz[i].abs() < 1e-6 * g, "step {i}: h_z {}", hz[i]);
            let e = (hx[i] / a).powi(2) + (hy[i] / b).powi(2);
            // (The discrete motion model leaves the closed ellipse by up to 2% mid-orbit.)
            assert!((e - 1.0).abs() < 0.03, "step {i}: off the ellipse by {e}");
            let want = phi[i] + theta[i] + std::f64::consts::PI;
            assert!(
                (psi[i] - want).abs() < 1e-12,
                "step {i}: ψ {} against {want}",
                psi[i]
            );
        }
    }
    // landmarks.csv: NaN for an estimate never made, -1 for a step never reached.
    let lm = std::fs::read_to_string(dir.join("X/landmarks.csv")).unwrap();
    let first = column(&lm, "uncontrolled", "first_seen_step");
    let est = column(&lm, "uncontrolled", "est_x");
    assert!(
        first.iter().all(|f| f.parse::<i64>().is_ok()),
        "integers: {first:?}"
    );
    let unseen: Vec<usize> = (0..first.len()).filter(|&i| first[i] == "-1").collect();
    assert!(!unseen.is_empty(), "some landmark is never seen: {first:?}");
    assert!(unseen.iter().all(|&i| est[i] == "NaN"), "{est:?}");
    assert!(
        !lm.contains(",,") && !lm.lines().any(|l| l.ends_with(',')),
        "no empty field"
    );
}

#[test]
fn config_prints_the_effective_configuration_of_file_and_sets() {
    let dir = temp_dir("config-set");
    std::fs::write(dir.join("c.toml"), "[planner]\ncandidates = 40\n").unwrap();
    let out = ceslam(
        &dir,
        &[
            "config",
            "-c",
            "c.toml",
            "--set",
            "planner.iterations=3",
            "--set",
            "planner.cost=tcm",
            "--set",
            "filter.measurement_sigma[1]=0.01",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("# Elite fraction"), "commented form: {text}");
    let c = ceslam::Config::from_toml(&text, Path::new("stdout")).unwrap();
    let mut want = ceslam::Config::default();
    want.planner.candidates = 40;
    want.planner.iterations = 3;
    want.planner.cost = ceslam::config::CostKind::Tcm;
    want.filter.measurement_sigma[1] = 0.01;
    assert_eq!(c, want);
}

#[test]
fn bad_sets_are_refused_with_key_value_and_what_is_allowed() {
    let dir = temp_dir("bad-set");
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["--set", "planner.candidatez=3"],
            &[
                "planner.candidatez",
                "planner.candidates",
                "a configuration key",
            ],
        ),
        (&["--set", "planner.candidates"], &["key=value"]),
        (
            &["--set", "planner.candidates=x"],
            &["planner.candidates", "an integer"],
        ),
        (
            &["--set", "planner.candidates=-4"],
            &["planner.candidates", "-4", "0 to 4294967295"],
        ),
        (
            &["--set", "planner.elite_fraction=2"],
            &["planner.elite_fraction", "0 < elite_fraction <= 1"],
        ),
        (
            &["--set", "planner.cost=tcx"],
            &["planner.cost", "tcx", "tcm", "tuo"],
        ),
        (
            &["--set", "truth.process_sigma=[1, 2]"],
            &["truth.process_sigma", "exactly 5"],
        ),
    ];
    for command in ["config", "run", "bench"] {
        for (flags, needles) in cases {
            let mut args = vec![command];
            args.extend_from_slice(flags);
            let out = ceslam(&dir, &args);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{command} {flags:?}: {err}");
            assert!(out.stdout.is_empty(), "{command} {flags:?} printed");
            for needle in *needles {
                assert!(
                    err.contains(needle),
                    "{command} {flags:?}: {err:?} lacks {needle:?}"
                );
            }
        }
    }
    assert_eq!(files_of(&dir), Vec::<String>::new());
}

#[test]
fn run_sets_keys_flags_keep_old_names_and_quiet_prints_the_folder() {
    let dir = temp_dir("run-set");
    // --ce-iterations and --orbits are the old names of --iterations and
    // --optimisation-orbits; --set comes after the named flags.
    let out = ceslam(
        &dir,
        &[
            "run",
            "-q",
            "--backend",
            "cpu",
            "--candidates",
            "10",
            "--ce-iterations",
            "1",
            "--orbits",
            "1",
            "--set",
            "planner.candidates=12",
            "--set",
            "timing.sectors=3",
            "--out",
            "A",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert_eq!(String::from_utf8_lossy(&out.stdout), "run folder: A\n");
    let c = ceslam::Config::from_file(&dir.join("A/config.toml")).unwrap();
    assert_eq!(
        (c.planner.candidates, c.planner.iterations, c.timing.sectors),
        (12, 1, 3)
    );
    let out = ceslam(
        &dir,
        &[
            "run",
            "-q",
            "--backend",
            "cpu",
            "--candidates",
            "10",
            "--iterations",
            "2",
            "--optimisation-orbits",
            "0",
            "--out",
            "B",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let c = ceslam::Config::from_file(&dir.join("B/config.toml")).unwrap();
    assert_eq!(
        (c.planner.iterations, c.mission.optimisation_orbits),
        (2, 0)
    );
    // The build is recorded.
    for file in ["A/summary.json", "A/timing.json"] {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(file)).unwrap()).unwrap();
        assert_eq!(s["ceslam_version"], env!("CARGO_PKG_VERSION"), "{file}");
        let commit = s["git_commit"].as_str().unwrap();
        assert!(
            commit == "unknown"
                || (commit.len() == 40 && commit.chars().all(|c| c.is_ascii_hexdigit())),
            "{file}: {commit}"
        );
    }
}

#[test]
fn study_sets_keys_of_the_base_and_refuses_swept_ones() {
    let dir = temp_dir("study-set");
    std::fs::write(
        dir.join("s.toml"),
        "kind = \"sector\"\nseeds = 1\nbackend = \"cpu\"\n[config.planner]\ncandidates = 10\niterations = 1\n[[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.2, 0.5]\n",
    )
    .unwrap();
    let out = ceslam(
        &dir,
        &[
            "study",
            "s.toml",
            "-q",
            "--out",
            "S",
            "--set",
            "planner.candidates=11",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("S/study.json")).unwrap()).unwrap();
    assert!(
        info["identity"]["base"]
            .as_str()
            .unwrap()
            .contains("candidates = 11"),
        "{info}"
    );
    assert_eq!(info["ceslam_version"], env!("CARGO_PKG_VERSION"));
    assert!(info["git_commit"].is_string());
    // Booleans are true/false in runs.csv too, and aggregate as fractions.
    let runs = std::fs::read_to_string(dir.join("S/runs.csv")).unwrap();
    let head: Vec<&str> = runs.lines().next().unwrap().split(',').collect();
    for name in ["applied", "converged"] {
        let c = head.iter().position(|h| *h == name).unwrap();
        for l in runs.lines().skip(1) {
            let v = l.split(',').nth(c).unwrap();
            assert!(v == "true" || v == "false", "{name} = {v}");
        }
    }
    let agg = std::fs::read_to_string(dir.join("S/aggregate.csv")).unwrap();
    let applied: Vec<&str> = agg.lines().filter(|l| l.contains(",applied,")).collect();
    assert_eq!(applied.len(), 2, "{agg}");
    for l in applied {
        let mean: f64 = l.split(',').nth(4).unwrap().parse().unwrap();
        assert!(mean == 0.0 || mean == 1.0, "{l}");
    }
    let out = ceslam(
        &dir,
        &[
            "study",
            "s.toml",
            "-q",
            "--out",
            "T",
            "--set",
            "planner.elite_fraction=0.3",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("planner.elite_fraction") && err.contains("sweep"),
        "{err}"
    );
    let out = ceslam(
        &dir,
        &[
            "study",
            "s.toml",
            "-q",
            "--out",
            "T",
            "--set",
            "planner.nope=1",
        ],
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(!dir.join("T").exists());
}
