//! Calls an evaluator directly, without the planner: builds the sector problem of the first
//! optimisation sector (after one recognition orbit), scores a handful of acceleration
//! profiles on the CPU evaluator, and on the GPU when a hardware adapter is found (the GPU
//! path runs in `f32`, so its costs agree with the CPU's to about 1e-4, not bit for bit).
//!
//! ```sh
//! cargo run --release --example evaluate_candidates          # a hardware GPU if there is one
//! cargo run --release --example evaluate_candidates -- gpu   # any adapter, software ones too
//! ```
//!
//! Costs are TUO costs (minus the landmark-steps in view, plus actuation): lower is better,
//! `inf` marks a profile that drives the sensor past ±θ_max.

use ceslam::eval::backend::{make_evaluator, Backend};
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::eval::{Evaluator, EvaluatorKind, SectorProblem};
use ceslam::mission::{Run, Scenario};
use ceslam::Config;

fn main() -> ceslam::Result<()> {
    // `gpu`: any adapter, a software one (lavapipe) included; nothing: a hardware GPU or none.
    let backend = match std::env::args().nth(1).as_deref() {
        None => Backend::Auto,
        Some("gpu") => Backend::Gpu,
        Some(other) => {
            eprintln!("evaluate_candidates: unknown argument `{other}`; allowed: `gpu` or nothing");
            std::process::exit(2);
        }
    };
    let config = Config::default();
    let t = &config.timing;

    // The belief after the recognition orbit: the filter run with no control.
    let scenario = Scenario::new(&config)?;
    let mut run = Run::new(&config, &scenario);
    let recognition = config.mission.recognition_orbits * t.sectors;
    run.coast(&config, &scenario, recognition * t.boxes * t.steps_per_box);
    let problem = SectorProblem::new(&config, &scenario.params, recognition, run.belief())?;

    // One profile per row, one acceleration per box (`problem.boxes` of them).
    let m = problem.boxes;
    let a = config.sensor.a_max;
    let profiles: Vec<(&str, Vec<f64>)> = vec![
        ("null (no control)", vec![0.0; m]),
        ("+a_max/4, then back", back_and_forth(m, a / 4.0)),
        ("-a_max/4, then back", back_and_forth(m, -a / 4.0)),
        ("+a_max/2 every box", vec![a / 2.0; m]),
        (
            "-a_max in box 1",
            (0..m).map(|b| if b == 0 { -a } else { 0.0 }).collect(),
        ),
    ];
    let candidates: Vec<f64> = profiles.iter().flat_map(|(_, p)| p.clone()).collect();

    let mut cpu = CpuEvaluator::new(Precision::F64, 0)?;
    let mut cpu_costs = vec![0.0; profiles.len()];
    // Iteration 0 keys the random numbers (expected mode draws none).
    cpu.evaluate(&problem, 0, &candidates, &mut cpu_costs)?;

    // `auto`: a hardware GPU if there is one (never a software adapter such as lavapipe).
    let (mut gpu, why_not) = make_evaluator(backend, Precision::F32, 0)?;
    let gpu_costs = match gpu.kind() {
        EvaluatorKind::Gpu { .. } => {
            let mut costs = vec![0.0; profiles.len()];
            gpu.evaluate(&problem, 0, &candidates, &mut costs)?;
            Some(costs)
        }
        EvaluatorKind::Cpu { .. } => None,
    };

    println!(
        "sector {} ({} mapped landmarks, {} boxes), {} cost",
        problem.sector, problem.f64.landmarks, m, problem.cost
    );
    println!("{:<22} {:>12} {:>12}", "profile", "CPU (f64)", "GPU (f32)");
    for (i, (name, _)) in profiles.iter().enumerate() {
        let g = gpu_costs
            .as_ref()
            .map_or("-".to_string(), |c| format!("{:.4}", c[i]));
        println!("{name:<22} {:>12.4} {g:>12}", cpu_costs[i]);
    }
    println!("CPU: {}", cpu.describe());
    match (&gpu_costs, why_not) {
        (Some(_), _) => println!("GPU: {}", gpu.describe()),
        (None, Some(why)) => println!(
            "GPU: not used ({}); run this example with the argument `gpu` to use any adapter, \
             software ones included",
            why.split(": choose").next().unwrap_or(&why)
        ),
        (None, None) => println!("GPU: not used"),
    }
    Ok(())
}

/// `+v` in the first half of the boxes and `−v` in the second: the sensor turns and comes back.
fn back_and_forth(m: usize, v: f64) -> Vec<f64> {
    (0..m).map(|b| if 2 * b < m { v } else { -v }).collect()
}
