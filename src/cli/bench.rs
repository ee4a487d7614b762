//! `ceslam bench`: rollout throughput by backend, batch size, landmarks, cost and mode, against
//! the floor (the machine's peak), as one table or JSON.

use std::time::{Duration, Instant};

use clap::Args;
use serde::Serialize;

use ceslam::bench::{f64_fma_peak, tuo_fast_and_reference, Workload};
use ceslam::config::{CostKind, RolloutMode};
use ceslam::eval::backend::{make_evaluator_with, Backend};
use ceslam::eval::cpu::Precision;
#[cfg(feature = "gpu")]
use ceslam::eval::gpu::{GpuOptions, TcmVariant};
use ceslam::eval::EvaluatorKind;

/// What `--tcm-kernel` takes: a GPU kernel, or (without the `gpu` feature) any word, refused.
#[cfg(feature = "gpu")]
type TcmKernel = TcmVariant;
#[cfg(not(feature = "gpu"))]
type TcmKernel = String;
use ceslam::planning::ce::{minimise, BatchCost};
use ceslam::planning::sector::settings;

#[derive(Args)]
pub struct BenchArgs {
    /// The base configuration of every workload (`-c FILE`, `--set key=value`); the list flags
    /// below then set the landmarks, cost, rollout, samples and candidates of each row.
    #[command(flatten)]
    source: super::ConfigArgs,
    /// Evaluator (see `run --backend`).
    #[arg(long, default_value_t = Backend::Auto, value_parser = super::choice::<Backend>(Backend::NAMES))]
    backend: Backend,
    /// Batch sizes (candidates per evaluation).
    #[arg(long, value_delimiter = ',', default_values_t = [256u32, 1024, 4096])]
    candidates: Vec<u32>,
    /// Landmark counts of the scenario.
    #[arg(long, value_delimiter = ',', default_values_t = [30u32])]
    landmarks: Vec<u32>,
    /// Cost functions.
    #[arg(long, value_delimiter = ',', default_values_t = [CostKind::Tcm, CostKind::Tuo], value_parser = super::choice::<CostKind>(CostKind::NAMES))]
    cost: Vec<CostKind>,
    /// Rollout modes (with both, the closing lines compare sampled against expected: the
    /// issue-11 targets).
    #[arg(long, value_delimiter = ',', default_values_t = [RolloutMode::Expected, RolloutMode::Sampled], value_parser = super::choice::<RolloutMode>(RolloutMode::NAMES))]
    rollout: Vec<RolloutMode>,
    /// Samples per candidate in sampled mode.
    #[arg(long, default_value_t = 4)]
    samples: u32,
    /// CPU threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Least time measured per row, milliseconds.
    #[arg(long, default_value_t = 1000)]
    min_time_ms: u64,
    /// The device's peak in GFLOP/s for the floor column; default: the CPU's measured f64 FMA
    /// peak × threads, or a known GPU's f32 FMA peak.
    #[arg(long)]
    peak_gflops: Option<f64>,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// TCM kernel of the GPU path: tiles (covariance in registers), workgroup (in workgroup
    /// memory), global (in device memory); default: tiles where it fits, else global.
    #[arg(long)]
    tcm_kernel: Option<TcmKernel>,
    /// Print the shader report instead (no device needed): per TCM kernel and landmark
    /// count, the warp instructions, barriers and memory of one landmark update estimated
    /// from naga's SPIR-V, and the issue-bound fraction of the f32 FMA peak.
    #[arg(long)]
    shader_report: bool,
}

/// One row of the table.
#[derive(Serialize)]
struct Row {
    backend: String,
    adapter: String,
    cost: String,
    rollout: String,
    candidates: usize,
    landmarks: usize,
    state_dim: usize,
    steps: usize,
    rollouts_per_s: f64,
    gflops: f64,
    covariance_gb_per_s: f64,
    fraction_of_floor: Option<f64>,
    ce_iteration_over_evaluation: f64,
    /// Sampled TUO on the CPU: `(fast, scalar reference)` sample-rollouts/s on one thread.
    #[serde(skip_serializing_if = "Option::is_none")]
    tuo_fast_and_reference_per_s: Option<(f64, f64)>,
    /// Whether the binary was built with debug assertions (the dev profile): its rates are
    /// then not a release build's.
    debug_assertions: bool,
}

/// A batch cost that hands back recorded costs: the CE iteration's host work, timed alone.
struct Replay<'a>(&'a [f64]);

impl BatchCost for Replay<'_> {
    fn cost_batch(
        &mut self,
        _iteration: u32,
        _candidates: &[f64],
        costs: &mut [f64],
    ) -> ceslam::Result<()> {
        costs.copy_from_slice(self.0);
        Ok(())
    }
}

/// Published f32 FMA peaks (GFLOP/s, non-tensor) of GPUs this project has been measured on.
fn known_gpu_peak(adapter: &str) -> Option<f64> {
    let a = adapter.to_ascii_lowercase();
    if a.contains("h100") && a.contains("pcie") {
        Some(51_200.0)
    } else if a.contains("h100") || a.contains("h200") {
        Some(66_900.0)
    } else {
        None
    }
}

pub fn bench(args: BenchArgs) -> anyhow::Result<()> {
    if args.shader_report {
        #[cfg(feature = "gpu")]
        return super::shader_report::print(&args.landmarks, args.json);
        #[cfg(not(feature = "gpu"))]
        anyhow::bail!("--shader-report: {}", ceslam::eval::backend::NO_GPU_FEATURE);
    }
    let base = args.source.apply(&args.source.file()?)?;
    #[cfg(feature = "gpu")]
    let gpu = GpuOptions {
        tcm: args.tcm_kernel,
        ..GpuOptions::default()
    };
    #[cfg(not(feature = "gpu"))]
    let gpu = match args.tcm_kernel {
        Some(_) => anyhow::bail!("--tcm-kernel: {}", ceslam::eval::backend::NO_GPU_FEATURE),
        None => Default::default(),
    };
    let (mut evaluator, fallback) =
        make_evaluator_with(args.backend, Precision::F64, args.threads, gpu)?;
    if let Some(why) = fallback {
        eprintln!("note: benchmarking the CPU path; {why}");
    }
    if cfg!(debug_assertions) {
        // The dev profile is optimised but keeps overflow checks, which stop loops from
        // vectorising (the sampled TUO screen ran scalar there, docs/PERFORMANCE.md).
        eprintln!(
            "warning: this binary is not a release build (debug assertions and overflow checks \
             on): its rates are not those of the shipped code; measure with `cargo run --release -- bench`"
        );
    }
    let adapter = evaluator.describe();
    let kind = evaluator.kind();
    let on_cpu = matches!(kind, EvaluatorKind::Cpu { .. });
    let peak = match (args.peak_gflops, &kind) {
        (Some(p), _) => Some(p),
        (None, EvaluatorKind::Cpu { .. }) => {
            let threads = if args.threads == 0 {
                std::thread::available_parallelism().map_or(1, |n| n.get())
            } else {
                args.threads
            };
            Some(f64_fma_peak(20_000_000) / 1e9 * threads as f64)
        }
        (None, EvaluatorKind::Gpu { adapter, .. }) => known_gpu_peak(adapter),
    };
    let min_time = Duration::from_millis(args.min_time_ms);
    let mut rows = Vec::new();
    for &landmarks in &args.landmarks {
        for &cost in &args.cost {
            for &mode in &args.rollout {
                for &batch in &args.candidates {
                    let w = Workload::with_config(
                        &base,
                        cost,
                        mode,
                        landmarks,
                        args.samples,
                        batch as usize,
                    )?;
                    let mut costs = vec![0.0; w.batch()];
                    evaluator.evaluate(&w.problem, 0, &w.candidates, &mut costs)?; // warm-up
                    let start = Instant::now();
                    let mut reps = 0u32;
                    while reps == 0 || start.elapsed() < min_time {
                        evaluator.evaluate(&w.problem, 0, &w.candidates, &mut costs)?;
                        reps += 1;
                    }
                    let eval_s = start.elapsed().as_secs_f64() / f64::from(reps);
                    // A whole CE iteration is sampling, evaluation, sorting and the elite refit:
                    // time the host part with the evaluation replaced by these costs.
                    let mut config = base.clone();
                    config.planner.candidates = batch;
                    config.planner.iterations = 1;
                    let ce = settings(&config, w.problem.sector);
                    let start = Instant::now();
                    let mut ce_reps = 0u32;
                    while ce_reps == 0 || start.elapsed() < min_time / 4 {
                        minimise(&ce, &mut Replay(&costs), &mut ())?;
                        ce_reps += 1;
                    }
                    let host_s = start.elapsed().as_secs_f64() / f64::from(ce_reps);
                    let ce_s = eval_s + host_s;
                    let fast_and_reference =
                        (on_cpu && cost == CostKind::Tuo && mode == RolloutMode::Sampled)
                            .then(|| tuo_fast_and_reference(&w, args.samples, min_time / 4));
                    let rollouts = w.batch() as f64 * w.problem.rollouts_per_candidate() as f64;
                    let gflops = w.flops() as f64 / eval_s / 1e9;
                    let bytes = w.covariance_bytes(if on_cpu { 8 } else { 4 });
                    rows.push(Row {
                        backend: args.backend.to_string(),
                        adapter: adapter.clone(),
                        cost: cost.to_string(),
                        rollout: mode.to_string(),
                        candidates: w.batch(),
                        landmarks: w.mapped,
                        state_dim: w.problem.f64.n,
                        steps: w.problem.f64.steps,
                        rollouts_per_s: rollouts / eval_s,
                        gflops,
                        covariance_gb_per_s: bytes as f64 / eval_s / 1e9,
                        fraction_of_floor: peak
                            .filter(|_| cost == CostKind::Tcm)
                            .map(|p| gflops / p),
                        ce_iteration_over_evaluation: ce_s / eval_s,
                        tuo_fast_and_reference_per_s: fast_and_reference,
                        debug_assertions: cfg!(debug_assertions),
                    });
                }
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!(
        "adapter: {adapter}; peak for the floor: {}",
        peak.map_or("unknown (pass --peak-gflops)".to_string(), |p| format!(
            "{p:.1} GFLOP/s"
        ))
    );
    println!(
        "{:<8} {:<5} {:<9} {:>10} {:>9} {:>5} {:>14} {:>10} {:>9} {:>9} {:>10}",
        "backend",
        "cost",
        "rollout",
        "candidates",
        "landmarks",
        "steps",
        "rollouts/s",
        "GFLOP/s",
        "GB/s",
        "of floor",
        "CE it/eval"
    );
    print_rows(&rows);
    print_targets(&rows, args.samples);
    Ok(())
}

/// Sampled against expected, per cost, landmark count and batch: TUO's rate per
/// sample-rollout against a third of the expected rate, TCM's time per candidate against
/// 1.3 × K expected rollouts; on the CPU also TUO's fast path against its scalar reference
/// (the scalar one-normal, one-landmark rollout) on one thread, against a 7× speed-up.
fn print_targets(rows: &[Row], samples: u32) {
    for s in rows.iter().filter(|r| r.rollout == "sampled") {
        if let Some((fast, reference)) = s.tuo_fast_and_reference_per_s {
            let speedup = fast / reference;
            println!(
                "sampled tuo ({} candidates, K = {samples}, one thread): fast path {fast:.0} sample-rollouts/s, scalar reference {reference:.0}/s: {speedup:.2}x (target >= 7x) {}",
                s.candidates,
                if speedup >= 7.0 { "met" } else { "NOT met" }
            );
        }
        let Some(e) = rows.iter().find(|e| {
            e.rollout == "expected"
                && e.cost == s.cost
                && e.candidates == s.candidates
                && e.landmarks == s.landmarks
        }) else {
            continue;
        };
        let ratio = e.rollouts_per_s / s.rollouts_per_s;
        if s.cost == "tuo" {
            println!(
                "sampled tuo ({} candidates, K = {samples}): {:.0} sample-rollouts/s, expected {:.0}/s: {ratio:.2}x slower per rollout (target <= 3x) {}",
                s.candidates,
                s.rollouts_per_s,
                e.rollouts_per_s,
                if ratio <= 3.0 { "met" } else { "NOT met" }
            );
        } else {
            println!(
                "sampled tcm ({} candidates, K = {samples}): a candidate costs {ratio:.2} x K expected rollouts (target <= 1.3) {}",
                s.candidates,
                if ratio <= 1.3 { "met" } else { "NOT met" }
            );
        }
    }
}

fn print_rows(rows: &[Row]) {
    for r in rows {
        println!(
            "{:<8} {:<5} {:<9} {:>10} {:>9} {:>5} {:>14.1} {:>10.2} {:>9.2} {:>9} {:>10.2}",
            r.backend,
            r.cost,
            r.rollout,
            r.candidates,
            r.landmarks,
            r.steps,
            r.rollouts_per_s,
            r.gflops,
            r.covariance_gb_per_s,
            r.fraction_of_floor
                .map_or("-".to_string(), |f| format!("{:.1}%", 100.0 * f)),
            r.ce_iteration_over_evaluation
        );
    }
}
