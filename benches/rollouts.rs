//! CPU rollout throughput at paper scale (30 landmarks, 50-step sector, TCM and TUO,
//! expected) on one thread and on all threads, against this machine's measured f64
//! multiply-add peak. `CESLAM_BENCH_QUICK=1` shrinks the batches for CI.
//!
//! Criterion reports time per batch; the closing table ("rollout summary") gives rollouts/s,
//! GFLOP/s from `ceslam::eval::flops`, the fraction of the probe's peak, the thread speedup
//! and the TUO/TCM rate ratio. See docs/PERFORMANCE.md.

use std::hint::black_box;
use std::time::{Duration, Instant};

use ceslam::config::{Config, CostKind};
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::eval::flops;
use ceslam::eval::sector::{Belief, SectorProblem};
use ceslam::eval::Evaluator;
use ceslam::mission::{Run, Scenario};
use ceslam::planning::sector::{plan_sector, settings};
use criterion::{criterion_group, Criterion, Throughput};

fn quick() -> bool {
    std::env::var_os("CESLAM_BENCH_QUICK").is_some()
}

/// A sector problem after one recognition orbit (all 30 landmarks mapped for seed 1), and a
/// batch of candidates that track the target: CE's iteration-0 draws scaled down, so that most
/// landmarks stay in view and the rollouts do the full update work.
fn workload(cost: CostKind, batch: usize) -> (SectorProblem, Vec<f64>, u64) {
    let mut config = Config::default();
    config.planner.cost = cost;
    let scenario = Scenario::new(&config).unwrap();
    let mut run = Run::new(&config, &scenario);
    for step in 1..=300 {
        run.advance(&config, &scenario, step, 0.0);
    }
    let problem = SectorProblem::new(
        &config,
        &scenario.params,
        6,
        Belief {
            x: &run.ekf.x,
            p: &run.ekf.p,
            omega: 0.0,
        },
    )
    .unwrap();
    // A TUO plan of the sector finds a profile that keeps the target in view; the batch is that
    // profile with small perturbations.
    let mut plan_config = config.clone();
    plan_config.planner.cost = CostKind::Tuo;
    plan_config.planner.candidates = 200;
    let tuo_problem = SectorProblem::new(
        &plan_config,
        &scenario.params,
        6,
        Belief {
            x: &run.ekf.x,
            p: &run.ekf.p,
            omega: 0.0,
        },
    )
    .unwrap();
    let mut ev = CpuEvaluator::new(Precision::F64, 0).unwrap();
    let plan = plan_sector(&plan_config, &tuo_problem, &mut ev, &mut ()).unwrap();
    let mut ce = settings(&config, 6);
    ce.candidates = batch;
    let mut candidates = vec![0.0; batch * 5];
    ce.sample(1, &plan.applied, &[0.01; 5], &mut candidates);
    // Landmark-steps in view, from the TUO cost of the same candidates (R = 0 there).
    let mut tuo = problem.clone();
    tuo.cost = CostKind::Tuo;
    tuo.f64.actuation_weight = 0.0;
    let mut costs = vec![0.0; batch];
    CpuEvaluator::new(Precision::F64, 1)
        .unwrap()
        .evaluate(&tuo, 0, &candidates, &mut costs)
        .unwrap();
    let observed: f64 = costs.iter().map(|c| -c).sum();
    (problem, candidates, observed as u64)
}

/// f64 FMA peak of one core: 12 independent 8-wide accumulators, so every FMA unit stays busy
/// whatever the latency. Returns flops per second.
fn fma_peak() -> f64 {
    let iters = if quick() { 2_000_000 } else { 20_000_000 };
    let mut acc = [[1.0f64; 8]; 12];
    let (a, b) = (black_box(0.999_999_9), black_box(1e-9));
    let start = Instant::now();
    for _ in 0..iters {
        for v in acc.iter_mut() {
            for x in v.iter_mut() {
                *x = x.mul_add(a, b);
            }
        }
    }
    let t = start.elapsed().as_secs_f64();
    black_box(acc);
    (iters as f64) * 12.0 * 8.0 * 2.0 / t
}

fn rate(
    ev: &mut CpuEvaluator,
    problem: &SectorProblem,
    candidates: &[f64],
    min_time: Duration,
) -> f64 {
    let batch = candidates.len() / 5;
    let mut costs = vec![0.0; batch];
    let start = Instant::now();
    let mut done = 0usize;
    while start.elapsed() < min_time || done == 0 {
        ev.evaluate(problem, 0, candidates, &mut costs).unwrap();
        done += batch;
    }
    black_box(&costs);
    done as f64 / start.elapsed().as_secs_f64()
}

fn bench_rollouts(c: &mut Criterion) {
    let batch = if quick() { 16 } else { 128 };
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut group = c.benchmark_group("cpu_rollouts");
    group.sample_size(10);
    for cost in [CostKind::Tcm, CostKind::Tuo] {
        let (problem, candidates, _) = workload(
            cost,
            if cost == CostKind::Tuo {
                batch * 64
            } else {
                batch
            },
        );
        let n = candidates.len() / 5;
        group.throughput(Throughput::Elements(n as u64));
        for t in [1, threads] {
            let mut ev = CpuEvaluator::new(Precision::F64, t).unwrap();
            let mut costs = vec![0.0; n];
            group.bench_function(format!("{cost}_expected_{t}threads"), |b| {
                b.iter(|| ev.evaluate(&problem, 0, &candidates, &mut costs).unwrap())
            });
        }
    }
    group.finish();
}

fn summary() {
    let min_time = Duration::from_millis(if quick() { 200 } else { 3000 });
    let threads = std::thread::available_parallelism().map_or(1, |n| n.get());
    let batch = if quick() { 16 } else { 128 };
    let peak = fma_peak();
    let (tcm, cands, observed) = workload(CostKind::Tcm, batch);
    let n = tcm.f64.n as u64;
    let per_rollout = flops::expected_tcm(n, 50, observed) as f64 / batch as f64;
    let mut one = CpuEvaluator::new(Precision::F64, 1).unwrap();
    let mut all = CpuEvaluator::new(Precision::F64, threads).unwrap();
    let r1 = rate(&mut one, &tcm, &cands, min_time);
    let rn = rate(&mut all, &tcm, &cands, min_time);
    let (tuo, tuo_cands, _) = workload(CostKind::Tuo, batch * 64);
    let t1 = rate(&mut one, &tuo, &tuo_cands, min_time);
    let tn = rate(&mut all, &tuo, &tuo_cands, min_time);
    println!(
        "\nrollout summary (n = {n}, 50 steps, {:.1} landmarks in view on average)",
        observed as f64 / (50.0 * batch as f64)
    );
    println!(
        "f64 FMA peak (probe, one core): {:.1} GFLOP/s; {threads} cores: {:.1} GFLOP/s",
        peak / 1e9,
        peak * threads as f64 / 1e9
    );
    println!("flops per TCM rollout: {:.2} MFLOP", per_rollout / 1e6);
    println!(
        "{:<24} {:>12} {:>10} {:>10}",
        "case", "rollouts/s", "GFLOP/s", "of peak"
    );
    for (name, r, cores) in [
        ("tcm expected, 1 thread", r1, 1.0),
        (
            &format!("tcm expected, {threads} threads") as &str,
            rn,
            threads as f64,
        ),
    ] {
        let g = r * per_rollout;
        println!(
            "{name:<24} {r:>12.1} {:>10.2} {:>9.1}%",
            g / 1e9,
            100.0 * g / (peak * cores)
        );
    }
    println!("{:<24} {t1:>12.0}", "tuo expected, 1 thread");
    println!(
        "{:<24} {tn:>12.0}",
        format!("tuo expected, {threads} threads")
    );
    println!(
        "thread speedup (tcm): {:.2}x; tuo/tcm rate ratio: {:.0}x (1 thread)",
        rn / r1,
        t1 / r1
    );
}

criterion_group!(benches, bench_rollouts);

fn main() {
    benches();
    criterion::Criterion::default()
        .configure_from_args()
        .final_summary();
    summary();
}
