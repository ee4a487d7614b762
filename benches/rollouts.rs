//! Rollout throughput at paper scale (30 landmarks, 50-step sector, expected mode, and sampled
//! mode with K = 4 on all threads) for TCM and TUO, on one CPU thread and on all, against this machine's measured f64 multiply-add peak;
//! and, when an adapter is present, the GPU evaluator by batch size (256 to 65,536), landmarks
//! (10, 30, 60), cost and mode, in the same run. On a software adapter (lavapipe) the GPU
//! group shrinks to its smallest point: lavapipe validates the kernels, it does not run them
//! fast. `CESLAM_BENCH_QUICK=1` shrinks the batches and the timing for CI.
//!
//! A third group times one landmark update alone, and one blocked update of 4 landmarks at 30
//! and 100 landmarks (the kernels under every TCM rollout).
//! Criterion reports time per batch; the closing table ("rollout summary") gives rollouts/s,
//! GFLOP/s by the flop model of `ceslam::eval::flops`, the fraction of the probe's peak, the
//! thread speedup and the TUO/TCM rate ratio. See docs/PERFORMANCE.md.
#![allow(
    missing_docs,
    reason = "criterion_group! defines the undocumented `pub fn benches`"
)]

use std::hint::black_box;
use std::time::{Duration, Instant};

use ceslam::bench::{f64_fma_peak, Workload};
use ceslam::config::{CostKind, RolloutMode};
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::eval::flops;
#[cfg(feature = "gpu")]
use ceslam::eval::gpu::{GpuEvaluator, GpuOptions};
use ceslam::eval::Evaluator;
#[cfg(feature = "gpu")]
use ceslam::eval::EvaluatorKind;
use ceslam::model::blocked::{block_scratch, joint_update_block, Linearise};
use ceslam::model::filter::{joint_update, landmark_scratch, slot_base, Layout};
use ceslam::model::kernel::Aligned;
use criterion::{criterion_group, Criterion, Throughput};

fn quick() -> bool {
    std::env::var_os("CESLAM_BENCH_QUICK").is_some()
}

fn workload(cost: CostKind) -> Workload {
    let batch = if quick() { 16 } else { 128 } * if cost == CostKind::Tuo { 64 } else { 1 };
    Workload::new(cost, RolloutMode::Expected, 30, 1, batch).unwrap()
}

/// Samples per candidate of the sampled workloads.
const SAMPLES: u32 = 4;

/// A sampled workload with about as many sample-rollouts as the expected one has rollouts.
fn sampled_workload(cost: CostKind) -> Workload {
    let batch = if quick() { 16 } else { 128 } * if cost == CostKind::Tuo { 16 } else { 1 };
    Workload::new(
        cost,
        RolloutMode::Sampled,
        30,
        SAMPLES,
        batch / SAMPLES as usize,
    )
    .unwrap()
}

fn threads() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

fn bench_rollouts(c: &mut Criterion) {
    let mut group = c.benchmark_group("cpu_rollouts");
    group.sample_size(10);
    for cost in [CostKind::Tcm, CostKind::Tuo] {
        let w = workload(cost);
        group.throughput(Throughput::Elements(w.batch() as u64));
        for t in [1, threads()] {
            let mut ev = CpuEvaluator::new(Precision::F64, t).unwrap();
            let mut costs = vec![0.0; w.batch()];
            group.bench_function(format!("{cost}_expected_{t}threads"), |b| {
                b.iter(|| {
                    ev.evaluate(&w.problem, 0, &w.candidates, &mut costs)
                        .unwrap()
                })
            });
        }
        // Sampled mode: throughput in sample-rollouts.
        let w = sampled_workload(cost);
        group.throughput(Throughput::Elements(
            w.batch() as u64 * w.problem.rollouts_per_candidate(),
        ));
        let mut ev = CpuEvaluator::new(Precision::F64, threads()).unwrap();
        let mut costs = vec![0.0; w.batch()];
        group.bench_function(
            format!("{cost}_sampled_k{SAMPLES}_{}threads", threads()),
            |b| {
                b.iter(|| {
                    ev.evaluate(&w.problem, 0, &w.candidates, &mut costs)
                        .unwrap()
                })
            },
        );
    }
    group.finish();
}

#[cfg(feature = "gpu")]
fn bench_gpu(c: &mut Criterion) {
    let mut gpu = match GpuEvaluator::new(GpuOptions {
        allow_software: true,
        ..GpuOptions::default()
    }) {
        Ok(g) => g,
        Err(e) => {
            println!("gpu_rollouts: skipped, no GPU adapter ({e})");
            return;
        }
    };
    let description = gpu.describe();
    let software = matches!(gpu.kind(), EvaluatorKind::Gpu { software: true, .. }) || quick();
    println!("gpu_rollouts on {description}");
    let (batches, landmarks, modes): (&[usize], &[u32], &[RolloutMode]) = if software {
        (&[256], &[10], &[RolloutMode::Expected])
    } else {
        (
            &[256, 1024, 4096, 16384, 65536],
            &[10, 30, 60],
            &[RolloutMode::Expected, RolloutMode::Sampled],
        )
    };
    let mut group = c.benchmark_group("gpu_rollouts");
    group.sample_size(10);
    for &l in landmarks {
        for cost in [CostKind::Tcm, CostKind::Tuo] {
            for &mode in modes {
                for &batch in batches {
                    let w = Workload::new(cost, mode, l, 4, batch).unwrap();
                    let mut costs = vec![0.0; w.batch()];
                    if let Err(e) = gpu.evaluate(&w.problem, 0, &w.candidates, &mut costs) {
                        println!("gpu_rollouts {cost}/{mode}/{l} landmarks/{batch}: skipped ({e})");
                        continue;
                    }
                    group.throughput(Throughput::Elements(
                        w.batch() as u64 * w.problem.rollouts_per_candidate(),
                    ));
                    group.bench_function(format!("{cost}_{mode}_{l}lm_{batch}"), |b| {
                        b.iter(|| {
                            gpu.evaluate(&w.problem, 0, &w.candidates, &mut costs)
                                .unwrap()
                        })
                    });
                }
            }
        }
    }
    group.finish();
}

/// Rollouts per second of `w` on `ev`: the best of 3 windows of at least `min_time` each (a
/// throughput, like the peak probe: on a shared 2-core virtual machine a single window often
/// loses a slice of one core to something else, which hits the 2-thread case hardest).
fn rate(ev: &mut CpuEvaluator, w: &Workload, min_time: Duration) -> f64 {
    let mut costs = vec![0.0; w.batch()];
    let mut best = 0.0f64;
    for _ in 0..3 {
        let start = Instant::now();
        let mut done = 0usize;
        while start.elapsed() < min_time || done == 0 {
            ev.evaluate(&w.problem, 0, &w.candidates, &mut costs)
                .unwrap();
            done += w.batch();
        }
        best = best.max(done as f64 / start.elapsed().as_secs_f64());
    }
    black_box(&costs);
    best
}

fn summary() {
    let min_time = Duration::from_millis(if quick() { 200 } else { 2000 });
    let threads = threads();
    let peak = f64_fma_peak(if quick() { 2_000_000 } else { 20_000_000 });
    let tcm = workload(CostKind::Tcm);
    let tuo = workload(CostKind::Tuo);
    let per_rollout = tcm.flops() as f64 / tcm.batch() as f64;
    let mut one = CpuEvaluator::new(Precision::F64, 1).unwrap();
    let mut all = CpuEvaluator::new(Precision::F64, threads).unwrap();
    let (r1, rn) = (
        rate(&mut one, &tcm, min_time),
        rate(&mut all, &tcm, min_time),
    );
    let (t1, tn) = (
        rate(&mut one, &tuo, min_time),
        rate(&mut all, &tuo, min_time),
    );
    println!(
        "\nrollout summary (n = {}, {} steps, {:.1} landmarks in view on average)",
        tcm.problem.f64.n,
        tcm.problem.f64.steps,
        tcm.observed as f64 / (tcm.problem.f64.steps * tcm.batch()) as f64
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
        ("tcm expected, 1 thread".to_string(), r1, 1),
        (format!("tcm expected, {threads} threads"), rn, threads),
    ] {
        let g = r * per_rollout;
        println!(
            "{name:<24} {r:>12.1} {:>10.2} {:>9.1}%",
            g / 1e9,
            100.0 * g / (peak * cores as f64)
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
    // Sampled mode, all threads, per sample-rollout (rate() counts candidates).
    let (stuo, stcm) = (
        sampled_workload(CostKind::Tuo),
        sampled_workload(CostKind::Tcm),
    );
    let k = f64::from(SAMPLES);
    let su = rate(&mut all, &stuo, min_time) * k;
    let sc = rate(&mut all, &stcm, min_time) * k;
    println!(
        "{:<24} {su:>12.0}   {:.2}x slower per rollout than expected (target <= 3x)",
        format!("tuo sampled K={SAMPLES}, {threads} thr"),
        tn / su
    );
    println!(
        "{:<24} {sc:>12.1}   a candidate costs {:.2} x K expected rollouts (target <= 1.3)",
        format!("tcm sampled K={SAMPLES}, {threads} thr"),
        rn / sc
    );
}

/// A positive definite `n × n` covariance for the kernel benches, `diagonal` on the diagonal and
/// 0.01 off it, in the padded layout: the layout and the aligned buffer.
fn covariance(n: usize, diagonal: f64) -> (Layout, Aligned<f64>) {
    let layout = Layout::padded(n);
    let mut canonical = vec![0.0; n * (n + 1) / 2];
    for i in 0..n {
        for j in 0..=i {
            canonical[i * (i + 1) / 2 + j] = if i == j { diagonal } else { 0.01 };
        }
    }
    let mut p = Aligned::zeroed(layout.len());
    layout.load(&canonical, &mut p);
    (layout, p)
}

/// One landmark update at paper scale (n = 95, padded layout, aligned buffers), the inner
/// loop of every TCM rollout; throughput in flops of the flop model (so "Gelem/s" reads as
/// GFLOP/s). The landmark slot walks through all 30 so every column block is exercised.
fn bench_joint_update(c: &mut Criterion) {
    let n = 95;
    let (layout, p0) = covariance(n, 10.0);
    let mut p = p0.clone();
    let mut scratch = Aligned::zeroed(landmark_scratch(&layout));
    let h: [[f64; 8]; 3] =
        std::array::from_fn(|c| std::array::from_fn(|k| 0.1 + 0.01 * (8 * c + k) as f64));
    let var = [1e3; 3];
    let mut group = c.benchmark_group("cpu_kernel");
    group.throughput(Throughput::Elements(flops::joint_update(n as u64)));
    let mut slot = 0;
    group.bench_function("joint_update_n95_f64", |b| {
        b.iter(|| {
            slot = (slot + 1) % 30;
            if slot == 0 {
                p.copy_from_slice(&p0);
            }
            joint_update(
                &mut p,
                &layout,
                slot_base(slot),
                &h,
                &var,
                &mut scratch,
                None,
            );
        })
    });
    group.finish();
}

/// One blocked update of 4 landmarks (`ceslam::model::blocked`, the update every expected TCM
/// rollout runs for the landmarks one step sees) at 30 and 100 landmarks; throughput in flops
/// of the flop model (4 single updates). The pass over the triangle is most of it: this is
/// where the pass kernels (`ceslam::model::pairs`) are compared.
fn bench_blocked_update(c: &mut Criterion) {
    let mut group = c.benchmark_group("cpu_kernel");
    for landmarks in [30usize, 100] {
        let n = 5 + 3 * landmarks;
        let (layout, p0) = covariance(n, n as f64);
        let mut p = p0.clone();
        let mut scratch = Aligned::zeroed(block_scratch(&layout, 4));
        let h: Vec<[[f64; 8]; 3]> = (0..4)
            .map(|k| {
                std::array::from_fn(|c| {
                    std::array::from_fn(|t| 0.1 + 0.01 * (k + 8 * c + t) as f64)
                })
            })
            .collect();
        // Spread over the map, so that the panel's columns lie far apart.
        let bases: Vec<usize> = (0..4)
            .map(|k| slot_base((2 * k + 1) * landmarks / 8))
            .collect();
        let var = [1e3; 3];
        group.throughput(Throughput::Elements(4 * flops::joint_update(n as u64)));
        let mut count = 0;
        group.bench_function(format!("blocked_update_4of{landmarks}lm_f64"), |b| {
            b.iter(|| {
                count += 1;
                if count % 64 == 0 {
                    p.copy_from_slice(&p0);
                }
                joint_update_block(
                    &mut p,
                    &layout,
                    &bases,
                    &var,
                    &mut scratch,
                    Linearise::Given(&h),
                );
            })
        });
    }
    group.finish();
}

#[cfg(feature = "gpu")]
criterion_group!(
    benches,
    bench_joint_update,
    bench_blocked_update,
    bench_rollouts,
    bench_gpu
);
#[cfg(not(feature = "gpu"))]
criterion_group!(
    benches,
    bench_joint_update,
    bench_blocked_update,
    bench_rollouts
);

fn main() {
    benches();
    Criterion::default().configure_from_args().final_summary();
    summary();
}
