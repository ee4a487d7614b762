//! What `ceslam run` and `ceslam bench` tell a user: run-folder names that tell evaluators
//! apart, the summary as JSON on stdout, flag errors that state the configuration's rule, an
//! occupied `--out` said as such, and a bench table that says what ran and how it scales.

mod common;

/// A small mission's flags (a second or two on the CPU path).
const SMALL: [&str; 7] = [
    "run",
    "-q",
    "--candidates",
    "20",
    "--iterations",
    "1",
    "--set=landmarks.count=8",
];

fn small(extra: &[&str]) -> Vec<String> {
    SMALL.iter().chain(extra).map(|s| s.to_string()).collect()
}

fn run_folder_line(stdout: &str) -> String {
    stdout
        .lines()
        .find_map(|l| l.strip_prefix("run folder: "))
        .unwrap_or_else(|| panic!("no `run folder:` line in {stdout:?}"))
        .to_string()
}

#[test]
fn default_folder_names_tell_backends_and_precisions_apart() {
    let dir = common::Scratch::new("run_output", "names");
    let name = |extra: &[&str]| {
        let args = small(extra);
        let args: Vec<&str> = args.iter().map(String::as_str).collect();
        run_folder_line(&common::ceslam_ok(&dir, &args))
    };
    let f64_cpu = name(&["--backend", "cpu"]);
    let f32_cpu = name(&["--backend", "cpu", "--precision", "f32"]);
    let auto = name(&[]);
    assert!(f64_cpu.ends_with("-cpu"), "{f64_cpu}");
    assert!(f32_cpu.ends_with("-cpu-f32"), "{f32_cpu}");
    assert!(!auto.ends_with("-2") && !auto.contains("-cpu"), "{auto}");
    // The same configuration again gets the next free name, not another's.
    let again = name(&["--backend", "cpu", "--precision", "f32"]);
    assert_eq!(again, format!("{f32_cpu}-2"));
}

#[test]
fn json_prints_the_run_folder_and_its_summary() {
    let dir = common::Scratch::new("run_output", "json");
    let args = small(&["--backend", "cpu", "--json", "--out", "o"]);
    let args: Vec<&str> = args.iter().map(String::as_str).collect();
    let stdout = common::ceslam_ok(&dir, &args);
    let value: serde_json::Value = serde_json::from_str(&stdout).expect("stdout is one JSON value");
    assert_eq!(value["run_folder"], "o");
    let file: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("o/summary.json")).unwrap())
            .unwrap();
    assert_eq!(value["summary"], file);
}

#[test]
fn count_flags_state_the_configuration_s_rule() {
    let dir = common::Scratch::new("run_output", "flags");
    for (flag, value, rule) in [
        (
            "--candidates",
            "-1",
            "an integer from 2 to 16777216 (`planner.candidates`)",
        ),
        (
            "--candidates",
            "1",
            "an integer from 2 to 16777216 (`planner.candidates`)",
        ),
        (
            "--iterations",
            "-3",
            "an integer from 1 to 65534 (`planner.iterations`)",
        ),
        (
            "--samples",
            "99999999999999999999999",
            "an integer from 1 to 65535 (`planner.samples`)",
        ),
        (
            "--orbits",
            "1.5",
            "an integer from 0 to 1000 (`mission.optimisation_orbits`)",
        ),
    ] {
        let err = common::ceslam_refused(&dir, &["run", flag, value], 2);
        assert!(err.contains(rule), "{flag} {value}: {err}");
        assert!(!err.contains("4294967295"), "{flag} {value}: {err}");
    }
    assert!(!dir.join("runs").exists());
}

#[test]
fn an_occupied_out_folder_is_said_as_such() {
    let dir = common::Scratch::new("run_output", "occupied");
    std::fs::create_dir_all(dir.join("taken")).unwrap();
    std::fs::write(dir.join("taken/notes.txt"), "mine").unwrap();
    let err = common::ceslam_refused(&dir, &["run", "--out", "taken"], 2);
    assert!(
        err.contains("the run folder taken cannot be used")
            && err.contains("does not exist yet or is empty"),
        "{err}"
    );
    assert!(!err.contains("invalid configuration"), "{err}");
    assert_eq!(
        std::fs::read_to_string(dir.join("taken/notes.txt")).unwrap(),
        "mine"
    );
}

#[test]
fn bench_rows_say_what_ran_and_how_it_scales_over_threads() {
    let dir = common::Scratch::new("run_output", "bench");
    let args = [
        "bench",
        "--backend",
        "auto",
        "--threads",
        "1,2",
        "--candidates",
        "16",
        "--landmarks",
        "8",
        "--cost",
        "tcm,tuo",
        "--rollout",
        "expected",
        "--min-time-ms",
        "20",
        "--peak-gflops",
        "10",
    ];
    let json = common::ceslam_ok(&dir, &[&args[..], &["--json"]].concat());
    let rows: Vec<serde_json::Value> = serde_json::from_str(&json).unwrap();
    // With `auto` and no hardware GPU the CPU path runs, and the rows say so.
    let cpu: Vec<&serde_json::Value> = rows.iter().filter(|r| r["backend"] == "cpu").collect();
    if cpu.is_empty() {
        return common::visible(
            "bench_rows…: a hardware GPU ran `auto`; the thread rows are the CPU path's",
        );
    }
    assert!(rows.iter().all(|r| r["backend"] != "auto"));
    assert_eq!(cpu.len(), 4, "{json}");
    for r in &cpu {
        let threads = r["threads"].as_u64().unwrap();
        assert!(threads == 1 || threads == 2, "{r}");
        let eff = r["thread_efficiency"].as_f64().unwrap();
        if threads == 1 {
            assert_eq!(eff, 1.0, "{r}");
        } else {
            // Against the one-thread row of the same workload.
            let one = cpu
                .iter()
                .find(|o| o["threads"] == 1 && o["cost"] == r["cost"])
                .unwrap();
            let want = r["rollouts_per_s"].as_f64().unwrap()
                / (2.0 * one["rollouts_per_s"].as_f64().unwrap());
            assert!((eff - want).abs() < 1e-12 * want, "{r} {one}");
        }
        let tcm = r["cost"] == "tcm";
        assert_eq!(r["covariance_gb_per_s"].is_null(), !tcm, "{r}");
        assert_eq!(r["fraction_of_peak"].is_null(), !tcm, "{r}");
        if tcm {
            let want = r["gflops"].as_f64().unwrap() / (10.0 * 1.0);
            assert!(
                (r["fraction_of_peak"].as_f64().unwrap() - want).abs() < 1e-12,
                "{r}"
            );
        }
    }
    let table = common::ceslam_ok(&dir, &args);
    for needle in ["scaling", "of peak", "CE iter/eval", "a whole CE iteration"] {
        assert!(table.contains(needle), "{needle}: {table}");
    }
    for internal in ["target", "NOT met", "floor"] {
        assert!(!table.contains(internal), "{internal}: {table}");
    }
}

/// Without `--peak-gflops` every round of a CPU row sits between two probes of the FMA rate:
/// the row gives the median round and the best, and its fraction of peak is the median of the
/// rounds' own fractions; `--rounds 0` is refused by name.
#[test]
fn bench_rounds_pair_each_measurement_with_its_probe() {
    let dir = common::Scratch::new("run_output", "bench_rounds");
    let args = [
        "bench",
        "--backend",
        "cpu",
        "--threads",
        "1",
        "--candidates",
        "8",
        "--landmarks",
        "6",
        "--cost",
        "tcm",
        "--rollout",
        "expected",
        "--min-time-ms",
        "30",
        "--rounds",
        "3",
        "--json",
    ];
    let json = common::ceslam_ok(&dir, &args);
    let rows: Vec<serde_json::Value> = serde_json::from_str(&json).unwrap();
    assert_eq!(rows.len(), 1, "{json}");
    let r = &rows[0];
    assert_eq!(r["rounds"], 3, "{r}");
    let (median, best) = (
        r["rollouts_per_s"].as_f64().unwrap(),
        r["rollouts_per_s_best"].as_f64().unwrap(),
    );
    assert!(median > 0.0 && best >= median, "{r}");
    let (fraction, peak) = (
        r["fraction_of_peak"].as_f64().unwrap(),
        r["peak_gflops"].as_f64().unwrap(),
    );
    // Not a measured bound: a round can catch a better phase of the host than both of its
    // probes, so a fraction somewhat above 1 is possible; 1.5 only catches a probe or a flop
    // count that is off by a large factor.
    assert!(peak > 0.0 && fraction > 0.0 && fraction < 1.5, "{r}");
    let err = common::ceslam_refused(&dir, &["bench", "--backend", "cpu", "--rounds", "0"], 2);
    assert!(
        err.contains("--rounds") && err.contains("1..=1000"),
        "{err}"
    );
}
