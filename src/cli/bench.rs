//! `ceslam bench`: rollout throughput by backend, thread count, batch size, landmarks, cost and
//! mode, against the machine's peak measured in the same run, as one table or JSON.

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
    /// Rollout modes (with both, the closing lines give sampled's cost against expected's).
    #[arg(long, value_delimiter = ',', default_values_t = [RolloutMode::Expected, RolloutMode::Sampled], value_parser = super::choice::<RolloutMode>(RolloutMode::NAMES))]
    rollout: Vec<RolloutMode>,
    /// Samples per candidate in sampled mode.
    #[arg(long, default_value_t = 4)]
    samples: u32,
    /// CPU thread counts, one set of rows each (0: one per core); e.g. `--threads 1,2` gives
    /// the scaling from one thread to two.
    #[arg(long, value_delimiter = ',', default_values_t = [0usize])]
    threads: Vec<usize>,
    /// Least time measured per row, milliseconds (split over `--rounds`).
    #[arg(long, default_value_t = 1000)]
    min_time_ms: u64,
    /// Rounds per row: each times the evaluation for `min-time-ms / rounds` between two probes
    /// of the CPU's FMA rate, and the row gives the median over the rounds (a shared machine
    /// loses a share of a core in phases; a probe next to each round measures the same phase).
    #[arg(long, default_value_t = 5, value_parser = clap::value_parser!(u32).range(1..=1000))]
    rounds: u32,
    /// The device's peak in GFLOP/s for the "of peak" column; default: the CPU's f64 FMA rate
    /// measured in this run × threads, or a known GPU's published f32 FMA peak.
    #[arg(long)]
    peak_gflops: Option<f64>,
    /// Print JSON instead of the table.
    #[arg(long)]
    json: bool,
    /// TCM kernel of the GPU path: tiles (covariance in registers), workgroup (in workgroup
    /// memory), panel (in device memory, landmark updates in blocks on a panel in workgroup
    /// memory), global (in device memory); default: tiles where it fits, else panel where its
    /// panel fits, else global.
    #[arg(long)]
    tcm_kernel: Option<TcmKernel>,
    /// Print the shader report instead (no device needed): per TCM kernel and landmark
    /// count, the warp instructions, barriers and memory of one landmark update estimated
    /// from naga's SPIR-V, and the issue-bound fraction of the f32 FMA peak.
    #[arg(long)]
    shader_report: bool,
    /// Print the complete WGSL module a pipeline is created from (the generated header and
    /// the joined sources) instead, for KERNEL: a TCM kernel (tiles, workgroup, global) or
    /// `tuo`, at the first of `--landmarks` and `--rollout`; no device needed. For naga or
    /// any other counter: `ceslam bench --shader-source tiles > tiles.wgsl`.
    #[arg(long, value_name = "KERNEL")]
    shader_source: Option<String>,
    /// With `--shader-source`: the module as built for a device with subgroup operations
    /// (the step's visibility masks by `subgroupOr`), which the GPU path uses where the
    /// adapter has them.
    #[arg(long, requires = "shader_source")]
    subgroups: bool,
}

/// One row of the table.
#[derive(Serialize)]
struct Row {
    /// The evaluator that ran: `cpu` or `gpu` (never `auto`).
    backend: String,
    adapter: String,
    /// CPU worker threads (1 on the GPU path).
    threads: usize,
    cost: String,
    rollout: String,
    candidates: usize,
    landmarks: usize,
    state_dim: usize,
    steps: usize,
    /// The median over the rounds.
    rollouts_per_s: f64,
    /// The best round.
    rollouts_per_s_best: f64,
    rounds: u32,
    /// Rollouts/s over `threads` × the same row's rate on the fewest threads measured, × that
    /// count (1 for the fewest itself).
    thread_efficiency: f64,
    gflops: f64,
    /// TCM only: TUO has no covariance.
    covariance_gb_per_s: Option<f64>,
    /// GFLOP/s over the peak (TCM only: TUO's work is visibility tests, not flops): on the CPU
    /// the median over the rounds of each round's GFLOP/s over the better of the probes just
    /// before and just after it.
    fraction_of_peak: Option<f64>,
    /// The peak of this row in GFLOP/s (on the CPU the median of the rounds' probes × threads).
    peak_gflops: Option<f64>,
    ce_iteration_over_evaluation: f64,
    /// Sampled TUO on the CPU: `(fast, scalar reference)` sample-rollouts/s on one thread.
    #[serde(skip_serializing_if = "Option::is_none")]
    tuo_fast_and_reference_per_s: Option<(f64, f64)>,
    /// Whether the binary was built with debug assertions (the dev profile): its rates are
    /// then not a release build's.
    debug_assertions: bool,
}

/// Iterations of each of the five runs of the FMA probe around a round (about 0.1 s on a
/// 2 GHz core with one 256-bit FMA per cycle).
const PROBE_ITERATIONS: u64 = 4_000_000;

/// The median of a non-empty list (the mean of the middle two for an even length).
fn median(v: &[f64]) -> f64 {
    let mut s = v.to_vec();
    s.sort_by(f64::total_cmp);
    let m = s.len() / 2;
    if s.len() % 2 == 1 {
        s[m]
    } else {
        (s[m - 1] + s[m]) / 2.0
    }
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

/// The one-minute load average and the cores, when the machine is busy enough to lower the
/// rates: a load of at least half a core before the bench starts.
fn busy() -> Option<(f64, usize)> {
    let load: f64 = std::fs::read_to_string("/proc/loadavg")
        .ok()?
        .split_whitespace()
        .next()?
        .parse()
        .ok()?;
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    (load >= 0.5).then_some((load, cores))
}

pub fn bench(args: BenchArgs) -> anyhow::Result<()> {
    if let Some(kernel) = &args.shader_source {
        let (landmarks, mode) = (args.landmarks[0], args.rollout[0]);
        #[cfg(feature = "gpu")]
        return super::shader_report::print_source(kernel, landmarks, mode, args.subgroups);
        #[cfg(not(feature = "gpu"))]
        anyhow::bail!(
            "--shader-source {kernel} ({landmarks} landmarks, {mode}): {}",
            ceslam::eval::backend::NO_GPU_FEATURE
        );
    }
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
        None => ceslam::eval::backend::GpuOptions::default(),
    };
    if cfg!(debug_assertions) {
        // The dev profile is optimised but keeps overflow checks, which stop loops from
        // vectorising (the sampled TUO screen ran scalar there, docs/PERFORMANCE.md).
        eprintln!(
            "warning: this binary is not a release build (debug assertions and overflow checks \
             on): its rates are not those of the shipped code; measure with `cargo run --release -- bench`"
        );
    }
    if let Some((load, cores)) = busy() {
        eprintln!(
            "warning: the machine is busy (load average {load:.2} on {cores} cores before the bench \
             started): the rates and the peak probe are lower than on an idle machine; the \
             fractions of peak, measured in the same run, suffer less"
        );
    }
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let mut thread_counts: Vec<usize> = args
        .threads
        .iter()
        .map(|&t| if t == 0 { cores } else { t })
        .collect();
    thread_counts.dedup();
    let min_time = Duration::from_millis(args.min_time_ms);
    let mut rows: Vec<Row> = Vec::new();
    let mut header = Vec::new();
    for (t_index, &threads) in thread_counts.iter().enumerate() {
        #[allow(
            clippy::clone_on_copy,
            reason = "GpuOptions is Copy only without the gpu feature"
        )]
        let (mut evaluator, fallback) =
            make_evaluator_with(args.backend, Precision::F64, threads, gpu.clone())?;
        if let Some(why) = &fallback {
            eprintln!("note: benchmarking the CPU path; {why}");
        }
        let adapter = evaluator.describe();
        let kind = evaluator.kind();
        let on_cpu = matches!(kind, EvaluatorKind::Cpu { .. });
        if !on_cpu && t_index > 0 {
            // The GPU path has no thread count: one set of rows.
            break;
        }
        let ran = if on_cpu { "cpu" } else { "gpu" };
        // The CPU's peak is probed around every round (below); this one is for the header.
        let probe = (args.peak_gflops.is_none() && on_cpu)
            .then_some(|| f64_fma_peak(PROBE_ITERATIONS) / 1e9 * threads as f64);
        let peak = match (args.peak_gflops, &kind) {
            (Some(p), _) => Some(p),
            (None, EvaluatorKind::Cpu { .. }) => probe.map(|p| p()),
            (None, EvaluatorKind::Gpu { adapter, .. }) => known_gpu_peak(adapter),
        };
        header.push(format!(
            "{ran}: {adapter}; peak {}",
            match (peak, args.peak_gflops, on_cpu) {
                (None, _, _) => "unknown (pass --peak-gflops)".to_string(),
                (Some(p), Some(_), _) => format!("{p:.1} GFLOP/s (--peak-gflops)"),
                (Some(p), None, true) => format!(
                    "{p:.1} GFLOP/s (f64 FMA rate measured by a probe in this run: {:.1} per core × {threads} thread{})",
                    p / threads as f64,
                    if threads == 1 { "" } else { "s" }
                ),
                (Some(p), None, false) => format!("{p:.1} GFLOP/s (the card's published f32 FMA peak)"),
            }
        ));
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
                        let rollouts = w.batch() as f64 * w.problem.rollouts_per_candidate() as f64;
                        let round_time = min_time / args.rounds;
                        let mut before = probe.map(|p| p());
                        let (mut round_s, mut round_peak) = (Vec::new(), Vec::new());
                        for _ in 0..args.rounds {
                            let start = Instant::now();
                            let mut reps = 0u32;
                            while reps == 0 || start.elapsed() < round_time {
                                evaluator.evaluate(&w.problem, 0, &w.candidates, &mut costs)?;
                                reps += 1;
                            }
                            round_s.push(start.elapsed().as_secs_f64() / f64::from(reps));
                            let after = probe.map(|p| p());
                            round_peak.push(match (before, after) {
                                (Some(b), Some(a)) => Some(b.max(a)),
                                _ => peak,
                            });
                            before = after;
                        }
                        let eval_s = median(&round_s);
                        let best_s = round_s.iter().copied().fold(f64::INFINITY, f64::min);
                        let round_fraction: Option<Vec<f64>> = round_s
                            .iter()
                            .zip(&round_peak)
                            .map(|(&t, p)| p.map(|p| w.flops() as f64 / t / 1e9 / p))
                            .collect();
                        let row_peak = round_peak
                            .iter()
                            .copied()
                            .collect::<Option<Vec<f64>>>()
                            .map(|p| median(&p));
                        // A whole CE iteration is sampling, evaluation, sorting and the elite
                        // refit: time the host part with the evaluation replaced by these costs.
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
                        let fast_and_reference = (on_cpu
                            && t_index == 0
                            && cost == CostKind::Tuo
                            && mode == RolloutMode::Sampled)
                            .then(|| tuo_fast_and_reference(&w, args.samples, min_time / 4));
                        let rollouts_per_s = rollouts / eval_s;
                        let gflops = w.flops() as f64 / eval_s / 1e9;
                        let bytes = w.covariance_bytes(if on_cpu { 8 } else { 4 });
                        let tcm = cost == CostKind::Tcm;
                        // The same row on the fewest threads measured, for the scaling.
                        let fewest = rows.iter().find(|r| {
                            r.threads == thread_counts[0]
                                && r.cost == cost.to_string()
                                && r.rollout == mode.to_string()
                                && r.candidates == w.batch()
                                && r.landmarks == w.mapped
                        });
                        let thread_efficiency = fewest.map_or(1.0, |f| {
                            rollouts_per_s * f.threads as f64 / (f.rollouts_per_s * threads as f64)
                        });
                        rows.push(Row {
                            backend: ran.to_string(),
                            adapter: adapter.clone(),
                            threads: if on_cpu { threads } else { 1 },
                            cost: cost.to_string(),
                            rollout: mode.to_string(),
                            candidates: w.batch(),
                            landmarks: w.mapped,
                            state_dim: w.problem.f64.n,
                            steps: w.problem.f64.steps,
                            rollouts_per_s,
                            rollouts_per_s_best: rollouts / best_s,
                            rounds: args.rounds,
                            thread_efficiency,
                            gflops,
                            covariance_gb_per_s: tcm.then(|| bytes as f64 / eval_s / 1e9),
                            fraction_of_peak: round_fraction.filter(|_| tcm).map(|f| median(&f)),
                            peak_gflops: row_peak,
                            ce_iteration_over_evaluation: ce_s / eval_s,
                            tuo_fast_and_reference_per_s: fast_and_reference,
                            debug_assertions: cfg!(debug_assertions),
                        });
                    }
                }
            }
        }
    }
    if args.json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    for line in &header {
        println!("{line}");
    }
    println!(
        "{:<7} {:>7} {:<5} {:<9} {:>10} {:>9} {:>5} {:>14} {:>7} {:>10} {:>9} {:>8} {:>12}",
        "backend",
        "threads",
        "cost",
        "rollout",
        "candidates",
        "landmarks",
        "steps",
        "rollouts/s",
        "scaling",
        "GFLOP/s",
        "GB/s",
        "of peak",
        "CE iter/eval"
    );
    print_rows(&rows);
    println!(
        "scaling: rollouts/s per thread against the same row on {} thread{}; GFLOP/s and GB/s: \
         by the flop and covariance-traffic model of the TCM update (TUO's work is visibility \
         tests, not flops, and has no covariance: `-`); of peak: GFLOP/s over the peak above; \
         CE iter/eval: a whole CE iteration (sampling, evaluation, sorting, elite refit) over the \
         evaluation alone.",
        thread_counts[0],
        if thread_counts[0] == 1 { "" } else { "s" }
    );
    print_sampled_against_expected(&rows, args.samples);
    Ok(())
}

/// Sampled against expected, per cost, thread count, landmark count and batch: TUO's rate per
/// sample-rollout against the expected rate, TCM's time per candidate in expected rollouts;
/// on the CPU also TUO's fast path against its scalar reference (the scalar one-normal,
/// one-landmark rollout) on one thread.
fn print_sampled_against_expected(rows: &[Row], samples: u32) {
    for s in rows.iter().filter(|r| r.rollout == "sampled") {
        if let Some((fast, reference)) = s.tuo_fast_and_reference_per_s {
            println!(
                "sampled tuo ({} candidates, K = {samples}, one thread): fast path {fast:.0} \
                 sample-rollouts/s, scalar reference {reference:.0}/s: {:.2}x faster",
                s.candidates,
                fast / reference
            );
        }
        let Some(e) = rows.iter().find(|e| {
            e.rollout == "expected"
                && e.cost == s.cost
                && e.threads == s.threads
                && e.candidates == s.candidates
                && e.landmarks == s.landmarks
        }) else {
            continue;
        };
        let ratio = e.rollouts_per_s / s.rollouts_per_s;
        if s.cost == "tuo" {
            println!(
                "sampled tuo ({} candidates, K = {samples}, {} threads): {:.0} sample-rollouts/s \
                 against expected {:.0}/s: {ratio:.2}x the time per rollout",
                s.candidates, s.threads, s.rollouts_per_s, e.rollouts_per_s,
            );
        } else {
            println!(
                "sampled tcm ({} candidates, K = {samples}, {} threads): a candidate costs \
                 {ratio:.2} x K expected rollouts",
                s.candidates, s.threads
            );
        }
    }
}

fn print_rows(rows: &[Row]) {
    let or_dash = |v: Option<String>| v.unwrap_or_else(|| "-".to_string());
    for r in rows {
        println!(
            "{:<7} {:>7} {:<5} {:<9} {:>10} {:>9} {:>5} {:>14.1} {:>7} {:>10} {:>9} {:>8} {:>12.2}",
            r.backend,
            r.threads,
            r.cost,
            r.rollout,
            r.candidates,
            r.landmarks,
            r.steps,
            r.rollouts_per_s,
            format!("{:.0}%", 100.0 * r.thread_efficiency),
            or_dash(r.covariance_gb_per_s.map(|_| format!("{:.2}", r.gflops))),
            or_dash(r.covariance_gb_per_s.map(|g| format!("{g:.2}"))),
            or_dash(r.fraction_of_peak.map(|f| format!("{:.1}%", 100.0 * f))),
            r.ce_iteration_over_evaluation
        );
    }
}
