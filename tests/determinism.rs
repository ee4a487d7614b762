//! Same seed and configuration give byte-identical output files for any thread count (and
//! `timing.json`, the wall-clock record, is the only file allowed to differ).

mod common;

use std::path::Path;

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
    common::ceslam_ok(dir, &args);
}

fn compare(name: &str, extra: &[&str]) {
    compare_with(name, None, extra);
}

/// As [`compare`], with a configuration file of `toml` (and `replans.csv` compared too).
fn compare_with(name: &str, toml: Option<&str>, extra: &[&str]) {
    let dir = common::Scratch::new("det", name);
    let config = dir.join("config.toml");
    let mut extra = extra.to_vec();
    if let Some(text) = toml {
        std::fs::write(&config, text).unwrap();
        extra.extend(["--config", config.to_str().unwrap()]);
    }
    let extra = &extra[..];
    run(&dir, "one", "1", extra);
    run(&dir, "two", "2", extra);
    run(&dir, "again", "2", extra);
    let replans = toml.is_some_and(|t| t.contains("replan = \"box\""));
    for file in FILES.iter().chain(replans.then_some(&"replans.csv")) {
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

/// Every option of closed-loop replanning at once (box replans, warm starts across two
/// orbits, coloured noise, a rollout budget), expected TUO.
#[test]
fn replanning_runs_are_byte_identical_across_thread_counts() {
    compare_with(
        "replan",
        Some(
            "[planner]\nreplan = \"box\"\nwarm_start = true\nnoise_beta = 1.5\nrollout_budget = 3000\nkeep_elites = 5\nsigma_floor = 0.05\ncandidates = 200\niterations = 6\n[mission]\noptimisation_orbits = 2\n",
        ),
        &[],
    );
}

/// Box replanning in sampled TCM mode with CVaR (the sampled draws keyed per replan).
#[test]
fn sampled_replanning_runs_are_byte_identical_across_thread_counts() {
    compare_with(
        "replan-sampled",
        Some(
            "[landmarks]\ncount = 8\n[planner]\ncost = \"tcm\"\nrollout = \"sampled\"\nsamples = 3\nrisk = \"cvar\"\nreplan = \"box\"\nnoise_beta = 1.0\ncandidates = 16\niterations = 2\n",
        ),
        &[],
    );
}

/// Sampled TUO with the chance form, box replans warm-started across two orbits, coloured
/// noise and a rollout budget that binds: the options the other runs here leave out (the
/// chance form, and warm starts and the budget in sampled mode).
#[test]
fn sampled_chance_replanning_runs_are_byte_identical_across_thread_counts() {
    compare_with(
        "replan-chance",
        Some(
            "[landmarks]\ncount = 10\n[planner]\nrollout = \"sampled\"\nsamples = 3\nrisk = \"chance\"\nchance_threshold = 40\nreplan = \"box\"\nwarm_start = true\nnoise_beta = 0.5\nrollout_budget = 400\ncandidates = 16\niterations = 4\n[mission]\noptimisation_orbits = 2\n",
        ),
        &[],
    );
}
