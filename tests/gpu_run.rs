//! `ceslam run --backend gpu` on whatever adapter is present (lavapipe in CI) reproduces the CPU
//! run: the same profiles applied in every sector and the same summary.
//!
//! The CE decisions depend on the order of the costs only. In expected TUO mode the GPU and the
//! CPU `f32` mirror give identical costs (docs/PERFORMANCE.md), so the runs must agree exactly; in TCM
//! mode costs agree to ~1e-5 relative, so a profile may differ only by a near-tie, and the
//! summaries are compared within 1e-3 relative.

use std::path::{Path, PathBuf};

mod common;

fn gpu_available() -> bool {
    common::gpu_listed("gpu_run")
}

fn run(dir: &Path, out: &str, args: &[&str]) -> PathBuf {
    let mut all = vec!["run", "--quiet", "--seed", "3", "--out", out];
    all.extend_from_slice(args);
    common::ceslam_ok(dir, &all);
    dir.join(out)
}

fn summary(dir: &Path) -> serde_json::Value {
    serde_json::from_str(&std::fs::read_to_string(dir.join("summary.json")).unwrap()).unwrap()
}

/// Every number of two JSON trees agrees within `rel` relative (or exactly when `rel` is 0).
/// `realised_minus_predicted`, a difference of two nearly equal sums, agrees within `rel` of
/// `predicted_cost`, the cost it is a part of.
fn assert_close(a: &serde_json::Value, b: &serde_json::Value, rel: f64, path: &str) {
    use serde_json::Value;
    match (a, b) {
        (Value::Object(x), Value::Object(y)) => {
            for (k, v) in x {
                if k == "realised_minus_predicted" {
                    let scale = x["predicted_cost"].as_f64().unwrap().abs();
                    let (p, q) = (v.as_f64().unwrap(), y[k].as_f64().unwrap());
                    assert!((p - q).abs() <= rel * scale, "{path}.{k}: {p} vs {q}");
                    continue;
                }
                assert_close(v, &y[k], rel, &format!("{path}.{k}"));
            }
        }
        (Value::Number(x), Value::Number(y)) => {
            let (x, y) = (x.as_f64().unwrap(), y.as_f64().unwrap());
            assert!(
                (x - y).abs() <= rel * x.abs().max(y.abs()),
                "{path}: {x} vs {y}"
            );
        }
        _ => assert_eq!(a, b, "{path}"),
    }
}

/// The costs of sampled TUO on the fresh paths (`fresh_best`, `fresh_null` and what is made of
/// them) may differ between the GPU and the CPU `f32` mirror on lavapipe by a landmark-step of a
/// sample seen by one path and not the other: a field-of-view edge flip that the rollout
/// comparisons count (`tests/gpu_rollout.rs`, at most 1 % of rollouts) and whose cause is not
/// yet found. Every other column must be equal, and where a fresh
/// column differs the difference must be a whole number of a sample's landmark-steps (`k/K`,
/// or `w/K` for a sample that crosses the chance threshold, `w` whole) in at most `rows` rows.
fn assert_same_up_to_sample_flips(a: &str, b: &str, samples: f64, rows: usize, what: &str) {
    let split = |t: &str| -> Vec<Vec<String>> {
        t.lines()
            .map(|l| l.split(',').map(String::from).collect())
            .collect()
    };
    let (ta, tb) = (split(a), split(b));
    assert_eq!(ta.len(), tb.len(), "{what}: rows");
    assert_eq!(ta[0], tb[0], "{what}: header");
    let fresh = [
        "fresh_best",
        "fresh_null",
        "predicted",
        "realised_minus_predicted",
    ];
    let mut differing = 0;
    for (ra, rb) in ta[1..].iter().zip(&tb[1..]) {
        let mut differs = false;
        for (c, name) in ta[0].iter().enumerate() {
            if ra[c] == rb[c] {
                continue;
            }
            assert!(
                fresh.contains(&name.as_str()),
                "{what}: column {name} differs ({} vs {})",
                ra[c],
                rb[c]
            );
            let d = (ra[c].parse::<f64>().unwrap() - rb[c].parse::<f64>().unwrap()) * samples;
            assert!(
                (d - d.round()).abs() < 0.02,
                "{what}: {name} differs by {d}/K, not a whole landmark-step of a sample"
            );
            differs = true;
        }
        differing += usize::from(differs);
    }
    assert!(differing <= rows, "{what}: {differing} rows differ");
}

fn temp(name: &str) -> common::Scratch {
    common::Scratch::new("gpu-run", name)
}

#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn gpu_run_reproduces_the_cpu_run_tuo() {
    if !gpu_available() {
        return;
    }
    let dir = temp("tuo");
    let common = ["--candidates", "256", "--ce-iterations", "4"];
    let gpu = run(&dir, "gpu", &[&["--backend", "gpu"][..], &common].concat());
    let cpu = run(
        &dir,
        "cpu",
        &[&["--backend", "cpu", "--precision", "f32"][..], &common].concat(),
    );
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(gpu.join("timing.json")).unwrap()).unwrap();
    println!("gpu run on {}", timing["evaluator"]);
    assert!(
        timing["evaluator"].as_str().unwrap().starts_with("gpu"),
        "{timing}"
    );
    let info = timing["evaluator"].as_str().unwrap().to_string();
    if !info.contains("llvmpipe") {
        // A driver that contracts `a·b + c` may see a landmark on the field-of-view edge
        // differently (tests/gpu_rollout.rs, `exact`): the summaries agree within 1e-3.
        assert_close(&summary(&gpu), &summary(&cpu), 1e-3, "summary");
        return;
    }
    for file in [
        "sectors.csv",
        "ce_history.csv",
        "trajectory.csv",
        "summary.json",
    ] {
        let (a, b) = (
            std::fs::read(gpu.join(file)).unwrap(),
            std::fs::read(cpu.join(file)).unwrap(),
        );
        assert!(
            a == b,
            "{file} differs between --backend gpu and --backend cpu --precision f32"
        );
    }
}

#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn gpu_run_reproduces_the_cpu_run_tcm() {
    if !gpu_available() {
        return;
    }
    let dir = temp("tcm");
    let config = dir.join("small.toml");
    // Few landmarks and candidates: lavapipe runs the cooperative TCM kernel slowly.
    std::fs::write(
        &config,
        "[landmarks]\ncount = 6\n[planner]\ncost = \"tcm\"\ncandidates = 32\niterations = 2\n",
    )
    .unwrap();
    let c = config.to_str().unwrap();
    let gpu = run(&dir, "gpu", &["--config", c, "--backend", "gpu"]);
    let cpu = run(
        &dir,
        "cpu",
        &["--config", c, "--backend", "cpu", "--precision", "f32"],
    );
    let cpu64 = run(&dir, "cpu64", &["--config", c, "--backend", "cpu"]);
    assert_close(&summary(&gpu), &summary(&cpu), 1e-3, "summary");
    assert_close(&summary(&gpu), &summary(&cpu64), 1e-3, "summary");
}

/// A study on the GPU runs its seeds together, their CE batches scored in shared dispatches
/// (`eval::gather`), and stores what it stores when the runs go one at a time: the same rows,
/// but for the wall time.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn gpu_study_scores_runs_together_with_the_same_results() {
    if !gpu_available() {
        return;
    }
    let dir = temp("study");
    let spec = dir.join("spec.toml");
    std::fs::write(
        &spec,
        "kind = \"mission\"\nseeds = 4\nbackend = \"gpu\"\n\
         [config]\nplanner.cost = \"tuo\"\nplanner.candidates = 64\nplanner.iterations = 2\n\
         mission.optimisation_orbits = 1\n",
    )
    .unwrap();
    let study = |out: &str, extra: &[&str]| -> (Vec<String>, String) {
        let mut args = vec!["study", spec.to_str().unwrap(), "--out", out];
        args.extend_from_slice(extra);
        let o = common::ceslam_in(&dir, &args);
        let err = String::from_utf8_lossy(&o.stderr).to_string();
        assert!(o.status.success(), "{args:?}: {err}");
        let text = std::fs::read_to_string(dir.join(out).join("runs.csv")).unwrap();
        let mut rows: Vec<String> = text
            .lines()
            .map(|l| l.rsplit_once(',').map_or(l, |(a, _)| a).to_string())
            .collect();
        rows.sort();
        (rows, err)
    };
    let (together, note) = study("together", &[]);
    let (alone, _) = study("alone", &["--jobs", "1"]);
    assert!(
        note.contains("4 runs at a time share"),
        "the study says it gathers runs: {note}"
    );
    assert_eq!(together.len(), 5, "a header and four runs");
    assert_eq!(together, alone, "gathered batches changed a run");
}

/// Box replanning (shorter problems each box, warm starts across two orbits, coloured noise)
/// through `--backend gpu`: expected TUO, so on lavapipe the run is the CPU `f32` run exactly.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn gpu_run_reproduces_the_cpu_run_replan_box() {
    replan_box(
        "replan",
        "[planner]\nreplan = \"box\"\nwarm_start = true\nnoise_beta = 1.0\ncandidates = 128\niterations = 3\n[mission]\noptimisation_orbits = 2\n",
        12,
        None,
    );
}

/// The same in sampled TUO mode with CVaR: each replan keys its samples apart (its iteration
/// and null keys), and the shorter problems' samples match the CPU `f32` mirror's.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn gpu_run_reproduces_the_cpu_run_replan_box_sampled() {
    replan_box(
        "replan-sampled",
        "[landmarks]\ncount = 10\n[planner]\nrollout = \"sampled\"\nsamples = 2\nrisk = \"cvar\"\nreplan = \"box\"\ncandidates = 32\niterations = 2\n",
        6,
        Some(2),
    );
}

/// The chance form through `--backend gpu` with box replans and a binding rollout budget:
/// each replan's threshold is what is left of τ after its executed boxes, on the device as on
/// the CPU `f32` path.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn gpu_run_reproduces_the_cpu_run_replan_box_chance() {
    replan_box(
        "replan-chance",
        "[landmarks]\ncount = 10\n[planner]\nrollout = \"sampled\"\nsamples = 3\nrisk = \"chance\"\nchance_threshold = 40\nreplan = \"box\"\nrollout_budget = 600\ncandidates = 32\niterations = 3\n",
        6,
        Some(3),
    );
}

/// Runs `toml` through `--backend gpu` and the CPU `f32` mirror and compares the run folders;
/// `samples` is `planner.samples` of a sampled configuration (`None`: expected mode).
fn replan_box(name: &str, toml: &str, sectors: usize, samples: Option<u32>) {
    if !gpu_available() {
        return;
    }
    let dir = temp(name);
    let config = dir.join("replan.toml");
    std::fs::write(&config, toml).unwrap();
    let c = config.to_str().unwrap();
    let gpu = run(&dir, "gpu", &["--config", c, "--backend", "gpu"]);
    let cpu = run(
        &dir,
        "cpu",
        &["--config", c, "--backend", "cpu", "--precision", "f32"],
    );
    let timing: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(gpu.join("timing.json")).unwrap()).unwrap();
    let info = timing["evaluator"].as_str().unwrap().to_string();
    assert!(info.starts_with("gpu"), "{timing}");
    let replans = std::fs::read_to_string(gpu.join("replans.csv")).unwrap();
    assert_eq!(replans.lines().count(), 1 + sectors * 5, "{replans}");
    if !info.contains("llvmpipe") {
        assert_close(&summary(&gpu), &summary(&cpu), 1e-3, "summary");
        return;
    }
    // The decisions and everything the mission did are the same bits.
    for file in ["replans.csv", "ce_history.csv", "trajectory.csv"] {
        let (a, b) = (
            std::fs::read(gpu.join(file)).unwrap(),
            std::fs::read(cpu.join(file)).unwrap(),
        );
        assert!(
            a == b,
            "{file} differs between --backend gpu and --backend cpu --precision f32"
        );
    }
    let read = |d: &Path, f: &str| std::fs::read_to_string(d.join(f)).unwrap();
    let Some(samples) = samples.map(f64::from) else {
        for file in ["sectors.csv", "summary.json"] {
            assert_eq!(read(&gpu, file), read(&cpu, file), "{file}");
        }
        return;
    };
    assert_same_up_to_sample_flips(
        &read(&gpu, "sectors.csv"),
        &read(&cpu, "sectors.csv"),
        samples,
        1,
        "sectors.csv",
    );
    let (mut sa, mut sb) = (summary(&gpu), summary(&cpu));
    for k in ["predicted_cost", "realised_minus_predicted"] {
        let d = (sa[k].as_f64().unwrap() - sb[k].as_f64().unwrap()) * samples;
        assert!((d - d.round()).abs() < 0.02, "summary {k}: {d}/K");
        sa[k] = serde_json::Value::Null;
        sb[k] = serde_json::Value::Null;
    }
    assert_eq!(sa, sb, "summary.json beyond the fresh costs");
}
