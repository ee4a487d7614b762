//! Benchmark workloads at paper scale, shared by `ceslam bench` and the criterion benches.
//! Above the mission and the planner (it plans a sector to build its batch), so that the
//! evaluators below depend on neither.
//!
//! A workload is the first optimisation sector after the recognition orbits (one by default;
//! [`SectorStart`]) of the default scenario (with `landmarks` landmarks), and a batch of candidates that keep the target in
//! view: a TUO plan of the sector finds a tracking profile, and the batch is that profile with
//! small perturbations (σ = 0.01), so the rollouts do the full update work of a real CE
//! iteration near convergence.

use crate::config::{Config, CostKind, RolloutMode};
use crate::error::Result;
use crate::eval::cpu::{CpuEvaluator, Precision};
use crate::eval::flops;
use crate::eval::problem::SectorProblem;
use crate::eval::Evaluator;
use crate::mission::SectorStart;
use crate::planning::sector::{plan_sector, settings};

/// A sector problem and a batch of candidates for it.
#[derive(Clone, Debug)]
pub struct Workload {
    /// The sector.
    pub problem: SectorProblem,
    /// Row-major candidates, `boxes` entries each.
    pub candidates: Vec<f64>,
    /// Mapped landmarks in the belief.
    pub mapped: usize,
    /// Landmark-steps in view on the nominal path, summed over the batch (the flop model uses it
    /// for sampled mode too).
    pub observed: u64,
}

impl Workload {
    /// Builds the workload (see the module docs) on the default configuration.
    pub fn new(
        cost: CostKind,
        mode: RolloutMode,
        landmarks: u32,
        samples: u32,
        batch: usize,
    ) -> Result<Self> {
        Workload::with_config(&Config::default(), cost, mode, landmarks, samples, batch)
    }

    /// [`Workload::new`] on `base` (`ceslam bench -c FILE --set ...`): its orbit, timing,
    /// sensor, noise and planner keys, with the landmarks, cost, rollout and samples given.
    pub fn with_config(
        base: &Config,
        cost: CostKind,
        mode: RolloutMode,
        landmarks: u32,
        samples: u32,
        batch: usize,
    ) -> Result<Self> {
        let mut config = base.clone();
        config.landmarks.count = landmarks;
        config.planner.cost = cost;
        config.planner.rollout = mode;
        config.planner.samples = samples;
        let start = SectorStart::new(&config, SectorStart::first_planned(&config))?;
        let sector = start.global;
        let mut plan_config = config.clone();
        plan_config.planner.cost = CostKind::Tuo;
        plan_config.planner.rollout = RolloutMode::Expected;
        plan_config.planner.candidates = 200;
        let tuo = start.problem(&plan_config)?;
        let mut cpu = CpuEvaluator::new(Precision::F64, 0)?;
        let plan = plan_sector(&plan_config, &tuo, &mut cpu, &mut ())?;
        let problem = start.problem(&config)?;
        let mut ce = settings(&config, sector);
        ce.candidates = batch;
        let mut candidates = vec![0.0; batch * problem.boxes];
        ce.sample(
            1,
            &plan.applied,
            &vec![0.01; problem.boxes],
            &mut candidates,
        );
        // Landmark-steps in view: minus the TUO cost with R = 0, on the nominal path.
        let mut count = tuo.clone();
        count.f64.actuation_weight = 0.0;
        let mut costs = vec![0.0; batch];
        cpu.evaluate(&count, 0, &candidates, &mut costs)?;
        let observed = costs.iter().map(|c| -c).sum::<f64>().max(0.0) as u64;
        Ok(Workload {
            mapped: problem.f64.landmarks,
            problem,
            candidates,
            observed,
        })
    }

    /// Candidates in the batch.
    pub fn batch(&self) -> usize {
        self.candidates.len() / self.problem.boxes
    }

    /// Flops of the whole batch by the model of [`flops`] (TCM: predicts and landmark updates,
    /// times the samples in sampled mode; TUO: the visibility tests, 12 flops per landmark-step).
    pub fn flops(&self) -> u64 {
        let d = &self.problem.f64;
        let (n, steps) = (d.n as u64, d.steps as u64);
        let k = self.problem.rollouts_per_candidate();
        match self.problem.cost {
            CostKind::Tcm => {
                k * (self.batch() as u64 * steps * flops::predict(n)
                    + self.observed * flops::joint_update(n))
            }
            CostKind::Tuo => k * self.batch() as u64 * steps * d.landmarks as u64 * 12,
        }
    }

    /// Covariance bytes the batch's updates read and write by the model (TCM; 0 for TUO), at
    /// 4 bytes (GPU, f32) or 8 (CPU, f64) per number.
    pub fn covariance_bytes(&self, bytes_per_real: u64) -> u64 {
        match self.problem.cost {
            CostKind::Tcm => {
                self.problem.rollouts_per_candidate()
                    * self.observed
                    * flops::joint_update_bytes(self.problem.f64.n as u64, bytes_per_real)
            }
            CostKind::Tuo => 0,
        }
    }
}

/// This core's f64 multiply-add peak, measured by a probe: 12 independent accumulators of one
/// vector register each at the level's width (8 `f64` with AVX-512, 4 with AVX2, 2 on the
/// baseline), so every FMA unit stays busy whatever its latency and nothing is spilled; the
/// best of 5 runs of `iterations` (a peak: on a shared or virtual machine a single short run
/// often catches a slice of time lost to something else). Returns flops per second.
pub fn f64_fma_peak(iterations: u64) -> f64 {
    (0..5).map(|_| fma_probe(iterations)).fold(0.0, f64::max)
}

fn fma_probe(iterations: u64) -> f64 {
    match crate::simd::Simd::detected() {
        // SAFETY: the CPU has the level's instructions (detected).
        #[cfg(target_arch = "x86_64")]
        crate::simd::Simd::Avx512 => unsafe { fma_probe_avx512(iterations) },
        // SAFETY: as above.
        #[cfg(target_arch = "x86_64")]
        crate::simd::Simd::Avx2Fma => unsafe { fma_probe_avx2(iterations) },
        _ => fma_probe_loop::<2>(iterations),
    }
}

/// The probe compiled for AVX-512: the accumulators in `zmm` registers.
///
/// # Safety
/// The CPU must have AVX-512F and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f,fma")]
unsafe fn fma_probe_avx512(iterations: u64) -> f64 {
    fma_probe_loop::<8>(iterations)
}

/// The probe compiled for AVX2 and FMA: the accumulators in `ymm` registers (12 of the 16; with
/// 8-wide accumulators, 24 registers' worth, every one lived in memory, and on AMD Zen 5 the
/// probe read 35-39 GFLOP/s where 4-wide ones read about half the AVX-512 probe's rate).
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
unsafe fn fma_probe_avx2(iterations: u64) -> f64 {
    fma_probe_loop::<4>(iterations)
}

/// The probe's loop, inlined into the version for each instruction set: 12 accumulators of
/// `W` lanes.
#[inline(always)]
fn fma_probe_loop<const W: usize>(iterations: u64) -> f64 {
    let mut acc = [[1.0f64; W]; 12];
    let (a, b) = (
        std::hint::black_box(0.999_999_9),
        std::hint::black_box(1e-9),
    );
    let start = std::time::Instant::now();
    for _ in 0..iterations {
        for v in acc.iter_mut() {
            for x in v.iter_mut() {
                *x = x.mul_add(a, b);
            }
        }
    }
    let t = start.elapsed().as_secs_f64();
    std::hint::black_box(acc);
    iterations as f64 * 12.0 * W as f64 * 2.0 / t
}

/// Sample-rollouts per second of sampled TUO on one thread, `(fast, reference)`: the fast path
/// ([`crate::eval::rollout::sample_terminal`]) and the scalar reference it is tested against
/// ([`crate::eval::rollout::sample_terminal_reference`], one normal and one landmark at a time,
/// the rollout of the code before the fast path), over the workload's candidates and `samples`
/// samples each, in `f64`, in alternating windows of at least `min_time` (best of three each),
/// so that both see the same machine: the fast path's speed-up over the reference, measured in
/// one run.
pub fn tuo_fast_and_reference(
    w: &Workload,
    samples: u32,
    min_time: std::time::Duration,
) -> (f64, f64) {
    use crate::eval::rollout::{sample_terminal, sample_terminal_reference, Scratch};
    use crate::eval::sampled::Draws;
    let p = &w.problem;
    let d = &p.f64;
    let mut s = Scratch::<f64>::new(d.n);
    let boxes = p.boxes;
    let mut window = |reference: bool| {
        let start = std::time::Instant::now();
        let mut count = 0u64;
        let mut sink = 0.0;
        while count == 0 || start.elapsed() < min_time {
            for (c, eta) in w.candidates.chunks(boxes).enumerate() {
                let key = (p.seed, p.sector, 0, c as u32);
                for sample in 0..samples {
                    let r = if reference {
                        sample_terminal_reference(
                            d,
                            CostKind::Tuo,
                            key,
                            sample,
                            eta,
                            &mut s,
                            Draws::Philox,
                        )
                    } else {
                        sample_terminal(d, CostKind::Tuo, key, sample, eta, &mut s)
                    };
                    sink += r.cost;
                    count += 1;
                }
            }
        }
        std::hint::black_box(sink);
        count as f64 / start.elapsed().as_secs_f64()
    };
    let (mut fast, mut reference) = (0.0f64, 0.0f64);
    for _ in 0..3 {
        fast = fast.max(window(false));
        reference = reference.max(window(true));
    }
    (fast, reference)
}
