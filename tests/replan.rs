//! Closed-loop replanning, warm starts and the rollout budget:
//! `replan = "sector"` written out is today's run byte for byte; in a noise-free run box
//! replanning realises at least what each sector's first plan predicted; a warm-started CE
//! whose batch holds the previous plan never returns a worse cost than that plan's; the
//! budget is never exceeded.

#![expect(
    clippy::field_reassign_with_default,
    reason = "tests change a few fields of the defaults"
)]

mod common;
use std::path::{Path, PathBuf};

use ceslam::config::{Config, CostKind};
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::eval::problem::SectorProblem;
use ceslam::eval::Evaluator;
use ceslam::mission::{Run, Scenario};
use ceslam::planning::sector::{plan_sector, plan_with, warm_start, PlanOptions};

fn temp(name: &str) -> common::Scratch {
    common::Scratch::new("replan", name)
}

fn run(dir: &Path, out: &str, args: &[&str]) -> PathBuf {
    run_seedless(dir, out, &[&["--seed", "4"][..], args].concat())
}

fn run_seedless(dir: &Path, out: &str, args: &[&str]) -> PathBuf {
    let mut all = vec!["run", "--quiet", "--out", out];
    all.extend_from_slice(args);
    common::ceslam_ok(dir, &all);
    dir.join(out)
}

/// Rows of a CSV file as maps from column name to field.
fn csv(path: &Path) -> Vec<std::collections::HashMap<String, String>> {
    let text = std::fs::read_to_string(path).unwrap();
    let mut lines = text.lines();
    let head: Vec<String> = lines.next().unwrap().split(',').map(String::from).collect();
    lines
        .map(|l| {
            head.iter()
                .cloned()
                .zip(l.split(',').map(String::from))
                .collect()
        })
        .collect()
}

fn num(row: &std::collections::HashMap<String, String>, key: &str) -> f64 {
    row[key].parse().unwrap()
}

#[test]
fn replan_sector_written_out_is_the_default_run_byte_for_byte() {
    let dir = temp("sector");
    let config = dir.join("sector.toml");
    std::fs::write(
        &config,
        "[planner]\nreplan = \"sector\"\nrollout_budget = 0\nwarm_start = false\nsigma_floor = 0.1\nkeep_elites = 10\nnoise_beta = 0.0\n",
    )
    .unwrap();
    let common = ["--candidates", "200", "--ce-iterations", "4"];
    let a = run(&dir, "default", &common);
    let b = run(
        &dir,
        "explicit",
        &[&["--config", config.to_str().unwrap()][..], &common].concat(),
    );
    let mut names: Vec<_> = std::fs::read_dir(&a)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .collect();
    names.sort();
    assert_eq!(names.len(), 9, "{names:?}");
    assert!(!b.join("replans.csv").exists());
    for name in names {
        if name == "timing.json" {
            continue;
        }
        let (x, y) = (
            std::fs::read(a.join(&name)).unwrap(),
            std::fs::read(b.join(&name)).unwrap(),
        );
        assert!(x == y, "{name:?} differs");
    }
}

/// With no truth noise the belief's mean is the truth (zero innovations, landmarks placed by
/// exact measurements), so each replan's batch holds the rest of the previous plan at the cost
/// it was predicted at, or better (landmarks mapped since count too): box replanning realises
/// at least the landmark-steps the first plan of each sector predicted, `⌈−cost⌉` of its
/// applied profile (TUO's actuation term is below one landmark-step).
#[test]
fn noise_free_box_replanning_realises_at_least_the_first_plans_prediction() {
    let dir = temp("noise-free");
    // A strong planner, and a weak one (20 candidates, 2 iterations, σ floored at a_max) where
    // only the kept previous plan holds the line: with keep_elites = 0 instead, seed 3 realises
    // 92 landmark-steps fewer than predicted in one sector (checked by hand).
    for (seed, planner) in [
        ("1", "candidates = 200\niterations = 5"),
        ("2", "candidates = 200\niterations = 5"),
        (
            "1",
            "candidates = 20\niterations = 2\nkeep_elites = 1\nsigma_floor = 0.8",
        ),
        (
            "2",
            "candidates = 20\niterations = 2\nkeep_elites = 1\nsigma_floor = 0.8",
        ),
        (
            "3",
            "candidates = 20\niterations = 2\nkeep_elites = 1\nsigma_floor = 0.8",
        ),
    ] {
        let name = format!("seed-{seed}-{}", planner.len());
        let config = dir.join(format!("{name}.toml"));
        std::fs::write(
            &config,
            format!(
                "seed = {seed}\n[truth]\nprocess_sigma = [0.0, 0.0, 0.0, 0.0, 0.0]\nmeasurement_sigma = [0.0, 0.0, 0.0]\n\
                 [planner]\nreplan = \"box\"\n{planner}\n"
            ),
        )
        .unwrap();
        let out = run_seedless(&dir, &name, &["--config", config.to_str().unwrap()]);
        let sectors = csv(&out.join("sectors.csv"));
        let replans = csv(&out.join("replans.csv"));
        assert_eq!(sectors.len(), 6);
        assert_eq!(replans.len(), 6 * 5);
        let mut strict = 0;
        for s in &sectors {
            assert_eq!(s["recovery"], "false");
            let predicted = num(s, "ce_best").min(num(s, "null_cost"));
            let predicted = (-predicted).ceil();
            let realised = num(s, "observed_controlled");
            assert!(
                realised >= predicted,
                "seed {seed} sector {}: realised {realised} < predicted {predicted}",
                s["sector"]
            );
            strict += usize::from(realised > predicted);
        }
        // Each replan after the first is warm-started from the previous one.
        for r in &replans {
            assert_eq!(r["warm"], (r["replan"] != "0").to_string());
        }
        println!("seed {seed}: {strict} of 6 sectors realised more than predicted");
    }
}

fn sector_problem(config: &Config, sector: u32, steps: u32) -> SectorProblem {
    let scenario = Scenario::new(config).unwrap();
    let mut run = Run::new(config, &scenario);
    run.coast(config, &scenario, steps);
    SectorProblem::new(config, &scenario.params, sector, run.belief()).unwrap()
}

/// The previous plan is put into the first batch (the executed profile first), so the warm CE's
/// best is never worse than its cost on the new problem, whatever the problem, seed or key.
#[test]
fn a_warm_started_plan_is_never_worse_than_the_previous_plan() {
    let mut checked = 0;
    for (cost, landmarks) in [(CostKind::Tuo, 30), (CostKind::Tcm, 8)] {
        for seed in [1, 2, 3] {
            let mut config = Config::default();
            config.seed = seed;
            config.planner.cost = cost;
            config.landmarks.count = landmarks;
            config.planner.candidates = 40;
            config.planner.iterations = 3;
            config.planner.keep_elites = 1;
            let mut ev = CpuEvaluator::new(Precision::F64, 1).unwrap();
            let first = sector_problem(&config, 6, 300);
            let plan = plan_sector(&config, &first, &mut ev, &mut ()).unwrap();
            // The next sector's problem, 50 steps on, coasting; and the same problem again.
            for (problem, shift) in [(sector_problem(&config, 7, 350), 0), (first.clone(), 0)] {
                let mut previous = [0.0];
                ev.evaluate(&problem, 7, &plan.applied, &mut previous)
                    .unwrap();
                for replan in [1, 3] {
                    let warm = warm_start(&config, &plan.ce, &plan.applied, shift, problem.boxes);
                    assert_eq!(warm.elites[0], plan.applied);
                    let options = PlanOptions {
                        replan,
                        iterations: None,
                        warm: Some(warm),
                    };
                    let next = plan_with(&config, &problem, &mut ev, &mut (), &options).unwrap();
                    assert!(
                        next.ce.best_cost <= previous[0],
                        "{cost} seed {seed}: warm best {} worse than the previous plan's {}",
                        next.ce.best_cost,
                        previous[0]
                    );
                    if previous[0].is_finite() {
                        checked += 1;
                    }
                }
            }
        }
    }
    assert!(checked >= 12, "only {checked} feasible previous plans");
}

/// A budget caps the rollouts of every sector, split over its plans; without one, box
/// replanning runs every plan to `iterations`.
#[test]
fn the_rollout_budget_caps_every_sector() {
    let dir = temp("budget");
    for (replan, budget) in [("sector", 1500), ("box", 1500), ("box", 3000)] {
        let config = dir.join(format!("{replan}-{budget}.toml"));
        std::fs::write(
            &config,
            format!(
                "[planner]\nreplan = \"{replan}\"\nrollout_budget = {budget}\ncandidates = 100\niterations = 10\nwarm_start = true\n[mission]\noptimisation_orbits = 2\n"
            ),
        )
        .unwrap();
        let out = run(
            &dir,
            &format!("{replan}-{budget}"),
            &["--config", config.to_str().unwrap()],
        );
        for s in csv(&out.join("sectors.csv")) {
            let spent = num(&s, "rollouts");
            assert!(spent <= budget as f64, "{replan}: {spent} > {budget}");
            // At least one CE iteration and the null profile per plan.
            let plans = if replan == "box" { 5.0 } else { 1.0 };
            assert!(spent >= plans * 101.0, "{replan}: {spent}");
        }
    }
}

/// The shipped robustness specs parse, validate every grid point and have the sizes their
/// comments give; the CI-sized one runs, and every sector keeps to its budget.
#[test]
fn the_robustness_studies_parse_and_the_ci_one_runs() {
    use ceslam::study::spec::StudySpec;
    let examples = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("examples")
        .join("specs");
    for (name, runs) in [
        ("robust.toml", 480),
        ("robust-expected.toml", 240),
        ("robust-ci.toml", 8),
        ("robust-tcm.toml", 120),
        ("robust-tcm-expected.toml", 120),
    ] {
        let spec = StudySpec::from_file(&examples.join(name)).unwrap();
        assert_eq!(spec.runs(), runs, "{name}");
        for g in 0..spec.grid_points() {
            spec.config(g, 1).unwrap();
        }
    }
    let dir = temp("study");
    common::ceslam_ok(
        &dir,
        &[
            "study",
            examples.join("robust-ci.toml").to_str().unwrap(),
            "--out",
            "store",
        ],
    );
    let rows = csv(&dir.join("store/runs.csv"));
    assert_eq!(rows.len(), 8);
    for r in &rows {
        // 12 planned sectors (two orbits of six), 220 rollouts each at most.
        assert!(num(r, "rollouts") <= 12.0 * 220.0, "{r:?}");
        assert!(num(r, "observed_controlled") > 0.0);
    }
    assert!(dir.join("store/aggregate.csv").exists());
}

/// A replan's horizon is the rest of its sector: `m − j` boxes and their steps, and the chance
/// form's threshold what is left to see, `τ` less the landmark-steps already seen (at least 0).
#[test]
fn a_replans_problem_covers_the_rest_of_the_sector() {
    use ceslam::config::{RiskForm, RolloutMode};
    let mut config = Config::default();
    config.planner.rollout = RolloutMode::Sampled;
    config.planner.risk = RiskForm::Chance;
    config.planner.chance_threshold = 151;
    let scenario = Scenario::new(&config).unwrap();
    let mut run = Run::new(&config, &scenario);
    run.coast(&config, &scenario, 300);
    for (boxes, seen, threshold) in [(5, 0, 151), (4, 30, 121), (2, 100, 51), (1, 400, 0)] {
        let p = SectorProblem::with_boxes(&config, &scenario.params, 6, run.belief(), boxes, seen)
            .unwrap();
        assert_eq!(p.boxes, boxes);
        assert_eq!(p.f64.steps, 10 * boxes);
        assert_eq!(p.risk.threshold, threshold, "{boxes} boxes");
        assert_eq!(
            p.risk.per_hit as usize,
            p.f64.steps * p.f64.landmarks + 1,
            "{boxes} boxes"
        );
    }
}
