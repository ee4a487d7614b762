//! The rollout shaders (`shaders/`) against their CPU twins: the `f32` mirror of
//! `src/eval/rollout.rs` (same operations in the same order) and the `f64` reference.
//!
//! Every test prints the adapter it ran on. Without an adapter the tests are ignored (or, where
//! the build-time probe was wrong, print that they were skipped: `tests/common`), and fail when
//! `CESLAM_REQUIRE_GPU=1`. All GPU tests share one evaluator (one
//! device, pipelines compiled once per kernel shape) and so run one at a time.
//!
//! # Tolerances
//! - GPU vs CPU `f32` mirror, relative `1e-4`: the two perform the same `f32` operations in
//!   the same order, but not with the same bits, on any adapter. Measured on lavapipe by
//!   `tests/gpu_math.rs`: WGSL's `fma` is computed *unfused* there (`a·b` rounded, then `+ c`;
//!   Vulkan allows it), so 35 % of its results differ from the mirror's fused `mul_add`, by up
//!   to thousands of ulps under cancellation; `sin`, `cos`, `log` and `atan2` are within 1, 1,
//!   5 and 347 ulp of the correctly rounded value (`ceslam::math`'s: 1 ulp) and differ from the
//!   CPU's in 11 to 89 % of inputs; division and `sqrt` are correctly rounded (no difference).
//!   A hardware driver fuses `fma` but may contract `a·b + c` (SPIR-V without `NoContraction`
//!   allows it). Expected TCM, whose only device arithmetic is the fma chains, agrees to about
//!   `1e-5` (printed; `docs/PERFORMANCE.md`); `1e-4` is the requirement of the issue.
//! - GPU vs CPU `f64`, relative `1e-3`: adds the rounding of `f32` itself over a sector's
//!   chain of rank-1 downdates (measured and printed likewise).
//! - Bit identity holds between the GPU kernel variants on an adapter that compiles every
//!   kernel's arithmetic alike (lavapipe, see [`exact`]); elsewhere the tolerances above apply.
//! - Visibility and feasibility are discrete decisions on a θ (and, sampled, a truth) whose
//!   last bits differ between the paths as above, so a landmark or a bound within an ulp-level
//!   distance of the field-of-view edge or of ±θ_max can be decided apart, on every adapter.
//!   Such *flips* are detected per rollout (the landmark-steps seen differ), counted, printed
//!   and bounded by [`EDGE_FLIPS`]; rollouts without a flip are compared at the tolerance above.
//!   Measured: `ceslam run --backend gpu --cost tuo --rollout sampled --samples 4 --candidates
//!   32 --iterations 2 --seed 3` against `--backend cpu --precision f32` gives 3 of 384 costs a
//!   quarter landmark-step apart (one sample of four saw one landmark-step more).

use std::sync::{Mutex, OnceLock};

use ceslam::config::{Config, CostKind, RolloutMode};
use ceslam::eval::cpu::{score, CpuEvaluator, Precision};
use ceslam::eval::gpu::{GpuEvaluator, GpuOptions, RolloutDetail};
use ceslam::eval::problem::{SectorData, SectorProblem};
use ceslam::eval::rollout::{sample_terminal, Scratch};
use ceslam::eval::{Evaluator, Paths, Request};
use ceslam::mission::SectorStart;
use ceslam::model::params::Real;
use ceslam::planning::ce;
use rand::{Rng, SeedableRng};
use rayon::prelude::*;

mod common;

/// Relative tolerance of GPU against the CPU `f32` mirror.
const TOL_F32: f64 = 1e-4;
/// Relative tolerance of GPU against the CPU `f64` reference.
const TOL_F64: f64 = 1e-3;

static GPU: OnceLock<Mutex<Option<GpuEvaluator>>> = OnceLock::new();

use common::visible;

/// Whether the adapter is known to compile the same arithmetic to the same bits in every kernel
/// (no contraction of `a·b + c`, the same `fma` everywhere): Mesa's llvmpipe (lavapipe) is; a
/// hardware driver may contract one kernel's `a·b + c` and not another's (SPIR-V from naga
/// carries no `NoContraction`, and naga writes `fma()` as HLSL `mad()` on DX12). Identical
/// bits and elites between kernel variants are asserted only on such adapters. Against the CPU
/// `f32` mirror no adapter gives bits (the module docs): costs agree within [`TOL_F32`] and up
/// to [`EDGE_FLIPS`] of the rollouts may decide an edge apart, on every adapter.
fn exact(ev: &GpuEvaluator) -> bool {
    let info = ev.context().info();
    info.device_type == wgpu::DeviceType::Cpu && info.name.contains("llvmpipe")
}

/// The fraction of candidates (or rollouts) allowed a field-of-view edge (or θ bound) flip
/// between the GPU and the CPU `f32` mirror: 1 %, at least one.
const EDGE_FLIPS: f64 = 0.01;

fn flips_allowed(items: usize) -> usize {
    ((EDGE_FLIPS * items as f64).ceil() as usize).max(1)
}

/// Runs `f` on the shared evaluator, or reports the skip (a failure with `CESLAM_REQUIRE_GPU=1`).
fn with_gpu(test: &str, f: impl FnOnce(&mut GpuEvaluator)) {
    let cell = GPU.get_or_init(|| Mutex::new(common::gpu_evaluator("GPU tests")));
    let mut guard = cell.lock().unwrap_or_else(|p| p.into_inner());
    match guard.as_mut() {
        Some(ev) => {
            visible(&format!("{test}: adapter {}", ev.describe()));
            f(ev);
        }
        None => common::skip_gpu(test, "no GPU evaluator could be made"),
    }
}

/// A configuration whose sectors have `steps` filter steps at the paper's `δt` (5 boxes;
/// `300 / steps` sectors per orbit), with `landmarks` landmarks.
fn config(
    seed: u64,
    landmarks: u32,
    steps: u32,
    cost: CostKind,
    mode: RolloutMode,
    samples: u32,
) -> Config {
    let mut c = Config {
        seed,
        ..Default::default()
    };
    c.landmarks.count = landmarks;
    assert!(300 % steps == 0 && steps.is_multiple_of(5));
    c.timing.sectors = 300 / steps;
    c.timing.boxes = 5;
    c.timing.steps_per_box = steps / 5;
    c.planner.cost = cost;
    c.planner.rollout = mode;
    c.planner.samples = samples;
    c
}

/// The sector after one recognition orbit, from the mission's own filter.
fn problem(config: &Config) -> SectorProblem {
    SectorStart::new(config, SectorStart::first_planned(config))
        .unwrap()
        .problem(config)
        .unwrap()
}

/// `count` candidates: most with accelerations small enough for θ to stay within ±θ_max over
/// the sector, a few at the full bounds (mostly infeasible), and the null profile.
fn candidates(p: &SectorProblem, config: &Config, count: usize, seed: u64) -> Vec<f64> {
    let mut rng = rand::rngs::StdRng::seed_from_u64(seed);
    let m = p.boxes;
    let horizon = p.f64.params.dt * p.f64.steps as f64;
    let gentle = (2.0 * p.f64.params.theta_max / (horizon * horizon)).min(config.sensor.a_max);
    let mut out = Vec::with_capacity(count * m);
    for c in 0..count {
        let a = if c % 8 == 7 {
            config.sensor.a_max
        } else {
            gentle
        };
        for _ in 0..m {
            out.push(if c == 0 { 0.0 } else { rng.random_range(-a..a) });
        }
    }
    out
}

/// Per-candidate `(cost, observed)` of the CPU path in precision `T`.
fn cpu_scores<T: Real>(
    p: &SectorProblem,
    d: &SectorData<T>,
    iteration: u32,
    cands: &[f64],
) -> Vec<(f64, f64)> {
    let m = p.boxes;
    (0..cands.len() / m)
        .into_par_iter()
        .map_init(
            || Scratch::<T>::new(d.n),
            |s, c| {
                let r = score(p, d, iteration, c as u32, &cands[c * m..(c + 1) * m], s);
                (r.cost.f64(), r.observed.f64())
            },
        )
        .collect()
}

/// Per-rollout `(terminal, seen)` of the CPU path in precision `T`, candidate-major; `None`
/// where `feasible` is false.
fn cpu_samples<T: Real>(
    p: &SectorProblem,
    d: &SectorData<T>,
    iteration: u32,
    cands: &[f64],
    feasible: &[bool],
) -> Vec<Option<(f64, u32)>> {
    let m = p.boxes;
    let k = p.samples as usize;
    (0..feasible.len() * k)
        .into_par_iter()
        .map_init(
            || Scratch::<T>::new(d.n),
            |s, g| {
                let c = g / k;
                if !feasible[c] {
                    return None;
                }
                let eta: Vec<T> = cands[c * m..(c + 1) * m]
                    .iter()
                    .map(|&e| T::of(e))
                    .collect();
                let r = sample_terminal(
                    d,
                    p.cost,
                    (p.seed, p.sector, iteration, c as u32),
                    (g % k) as u32,
                    &eta,
                    s,
                );
                Some((r.cost.f64(), r.observed.f64() as u32))
            },
        )
        .collect()
}

fn rel(a: f64, b: f64) -> f64 {
    if a == b {
        0.0
    } else {
        (a - b).abs() / b.abs().max(1e-30)
    }
}

fn label(p: &SectorProblem) -> String {
    format!(
        "{} {} seed {} landmarks {} steps {} K {}",
        p.cost,
        p.mode,
        p.seed,
        p.f64.landmarks,
        p.f64.steps,
        p.rollouts_per_candidate()
    )
}

/// What one comparison measured.
#[derive(Debug, Default)]
struct Measured {
    /// Worst relative error against the `f32` mirror (candidates / rollouts without a flip).
    e32: f64,
    /// Worst relative error against `f64` (likewise).
    e64: f64,
    /// Candidates (expected) or rollouts (sampled) whose seen count differs, GPU vs `f32`.
    flips_gpu_f32: usize,
    /// Likewise `f32` mirror vs `f64`.
    flips_f32_f64: usize,
    /// Items compared.
    items: usize,
}

/// Expected mode: GPU against both CPU paths, candidate by candidate. Returns the GPU costs.
fn compare_expected(
    ev: &mut GpuEvaluator,
    p: &SectorProblem,
    cands: &[f64],
    iteration: u32,
) -> (Measured, Vec<f64>, Vec<f64>) {
    let count = cands.len() / p.boxes;
    let mut gpu = vec![0.0; count];
    let details = ev.rollout_details(p, iteration, cands, &mut gpu).unwrap();
    let f32c = cpu_scores(p, &p.f32, iteration, cands);
    let f64c = cpu_scores(p, &p.f64, iteration, cands);
    let what = label(p);
    let mut m = Measured {
        items: count,
        ..Default::default()
    };
    for c in 0..count {
        let (g, (r32, o32), (r64, o64)) = (gpu[c], f32c[c], f64c[c]);
        assert!(!g.is_nan(), "{what}: candidate {c} is NaN");
        // Feasibility is the same f32 chain on both f32 paths, but θ's last bits can differ
        // (the module docs): a candidate at ±θ_max to an ulp may be decided apart, counted as
        // a flip.
        if g.is_infinite() != r32.is_infinite() {
            m.flips_gpu_f32 += 1;
            continue;
        }
        if g.is_infinite() {
            assert!(details[c].is_none());
            continue;
        }
        let seen = details[c].as_ref().expect("feasible rollout").seen;
        // Expected mode decides visibility on the same tables and a θ equal to an ulp or so.
        if f64::from(seen) != o32 {
            m.flips_gpu_f32 += 1;
            continue;
        }
        m.e32 = m.e32.max(rel(g, r32));
        if r64.is_finite() && o64 == o32 {
            m.e64 = m.e64.max(rel(g, r64));
        } else {
            m.flips_f32_f64 += 1;
        }
    }
    let feasible = gpu.iter().filter(|c| c.is_finite()).count();
    println!(
        "{what}: {count} candidates ({feasible} feasible): worst relative error vs f32 mirror {:.2e}, vs f64 {:.2e}; \
         visibility flips gpu/f32 {}, f32/f64 {}",
        m.e32, m.e64, m.flips_gpu_f32, m.flips_f32_f64
    );
    assert!(
        feasible * 2 > count,
        "{what}: too few feasible candidates ({feasible}) to test anything"
    );
    let allowed = flips_allowed(count);
    assert!(
        m.flips_gpu_f32 <= allowed,
        "{what}: the GPU saw other landmarks than the f32 mirror in {} candidates (allowed {allowed})",
        m.flips_gpu_f32
    );
    assert!(
        m.e32 <= TOL_F32,
        "{what}: GPU vs f32 mirror {:e} > {TOL_F32:e}",
        m.e32
    );
    assert!(
        m.e64 <= TOL_F64,
        "{what}: GPU vs f64 {:e} > {TOL_F64:e}",
        m.e64
    );
    // f32 against f64 visibility flips are decisions at the field-of-view edge in f32 itself,
    // shared by both f32 paths; they must stay rare.
    assert!(
        m.flips_f32_f64 * 20 <= count,
        "{what}: {} of {count} candidates flip between f32 and f64",
        m.flips_f32_f64
    );
    (m, gpu, f32c.iter().map(|c| c.0).collect())
}

/// The elite set the CE method takes (`ceslam::planning::ce::elites`), as a set.
fn elites(costs: &[f64], fraction: f64) -> Vec<usize> {
    let mut idx = ce::elites(costs, ce::elite_count(fraction, costs.len()));
    idx.sort_unstable();
    idx
}

/// The stopping screen at the sector's end (`prepare`'s `stop_point` against the f32 mirror's
/// `Braking::can_stop`): one box of outward acceleration `s`, then coasting, keeps the nominal
/// θ inside ±θ_max up to a larger `s` than the one from which the sensor can still stop inside,
/// so the screen alone rejects the profiles between. GPU and f32 mirror agree on every profile
/// of a sweep through that edge. At the edge itself, bisected in `s` until one rounding
/// decides, lavapipe (Mesa 22.3) is bit for bit the same expression with every `fma` computed
/// as a rounded product and a rounded sum (measured: its edge is exactly that emulation's,
/// one f32 step of `s` from the mirror's, whose `mul_add` is fused); so the two edges are
/// asserted within one f32 step of each other and, on lavapipe, the GPU's to be the
/// emulation's.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn the_stopping_screen_matches_cpu() {
    with_gpu("the_stopping_screen_matches_cpu", |ev| {
        for cost in [CostKind::Tuo, CostKind::Tcm] {
            let config = config(3, 12, 50, cost, RolloutMode::Expected, 1);
            let p = problem(&config);
            let (m, d) = (p.boxes, &p.f32);
            let profile = |s: f64| {
                let mut v = vec![0.0; m];
                v[0] = s;
                v
            };
            // The nominal θ path and its end, with `fma` fused (the mirror, rollout.rs
            // `actuation`) or as a rounded product and a rounded sum (lavapipe).
            let path = |s: f64, fused: bool| {
                let fma = |a: f32, b: f32, c: f32| if fused { a.mul_add(b, c) } else { a * b + c };
                let eta: Vec<f32> = profile(s).iter().map(|&e| e as f32).collect();
                let (mut omega, mut theta, mut inside) = (d.omega0, d.x0[4], true);
                for k in 0..d.steps {
                    omega = fma(eta[k / d.steps_per_box], d.params.dt, omega);
                    theta = fma(omega, d.params.dt, theta);
                    inside &= theta.abs() <= d.params.theta_max;
                }
                (inside, theta, omega)
            };
            // `stop_point` with every fma unfused (stopping.rs's expression otherwise).
            let unfused = |s: f64| {
                let (inside, theta, omega) = path(s, false);
                let b = d.braking;
                let w = omega.abs();
                let m = ((w * b.inv_per_box).ceil() - 1.0).max(0.0);
                let st = m * b.steps;
                let r = -m * b.per_box + w;
                let full = -b.per_step * (0.5 * st * (st + 1.0)) + st * w;
                let steps = r * b.tail + full;
                let signed = if omega < 0.0 { -steps } else { steps };
                inside && (signed * b.dt + theta).abs() <= d.params.theta_max
            };
            let feasible = |s: f64| cpu_scores(&p, d, 0, &profile(s))[0].0.is_finite();
            let edge = |f: &mut dyn FnMut(f64) -> bool| {
                let (mut lo, mut hi) = (0.3, 0.76);
                assert!(
                    f(lo) && !f(hi),
                    "{cost}: the edge lies between {lo} and {hi}"
                );
                while hi - lo > 1e-15 {
                    let mid = 0.5 * (lo + hi);
                    if f(mid) {
                        lo = mid;
                    } else {
                        hi = mid;
                    }
                }
                (lo, hi)
            };
            let (inside, theta, omega) = path(0.76, true);
            assert!(
                inside,
                "{cost}: s = 0.76 stays inside all the way (θ {theta}, ω {omega}) but cannot stop"
            );
            let mirror_edge = edge(&mut |s| feasible(s));
            let mut gpu_feasible = |s: f64| {
                let mut c = [0.0];
                ev.evaluate(&p, 0, &profile(s), &mut c).unwrap();
                c[0].is_finite()
            };
            let gpu_edge = edge(&mut gpu_feasible);
            let step =
                |a: f64, b: f64| ((a as f32).to_bits() as i64 - (b as f32).to_bits() as i64).abs();
            assert!(
                step(gpu_edge.0, mirror_edge.0) <= 1,
                "{cost}: GPU edge {gpu_edge:?}, mirror edge {mirror_edge:?}"
            );
            if exact(ev) {
                assert_eq!(
                    gpu_edge,
                    edge(&mut |s| unfused(s)),
                    "{cost}: lavapipe's edge"
                );
            }
            let mut cands = Vec::new();
            // Dense in [0.70, 0.76], across the edge, and a few below it.
            for i in 0..64 {
                cands.extend(profile(0.70 + 0.06 * f64::from(i) / 63.0));
            }
            for i in 0..16 {
                cands.extend(profile(0.3 + 0.4 * f64::from(i) / 16.0));
            }
            let count = cands.len() / m;
            let mut gpu = vec![0.0; count];
            ev.evaluate(&p, 0, &cands, &mut gpu).unwrap();
            let mirror = cpu_scores(&p, d, 0, &cands);
            let screened = (0..count)
                .filter(|&c| path(cands[c * m], true).0 && mirror[c].0.is_infinite())
                .count();
            for c in 0..count {
                assert_eq!(
                    gpu[c].is_infinite(),
                    mirror[c].0.is_infinite(),
                    "{cost}: profile {c} (s = {}): gpu {}, f32 {}",
                    cands[c * m],
                    gpu[c],
                    mirror[c].0
                );
            }
            println!(
                "{cost}: screen edge at s = {} (mirror), {} (GPU); {screened} of {count} profiles \
                 inside ±θ_max all the way but unable to stop, alike on GPU and f32 mirror",
                mirror_edge.0, gpu_edge.0
            );
            assert!(screened >= 10, "{cost}: {screened} profiles screened");
        }
    });
}

/// Expected mode, both costs, random seeds, 64-512 candidates, 5-30 landmarks, 10-50 steps;
/// the elite sets of GPU and f32 mirror are equal.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn expected_costs_match_cpu() {
    with_gpu("expected_costs_match_cpu", |ev| {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        for (landmarks, steps, count) in [
            (5u32, 10u32, 512usize),
            (12, 50, 256),
            (30, 50, 64),
            (20, 10, 128),
        ] {
            for cost in [CostKind::Tcm, CostKind::Tuo] {
                let seed = rng.random_range(1..1_000_000);
                let c = config(seed, landmarks, steps, cost, RolloutMode::Expected, 1);
                let p = problem(&c);
                let cands = candidates(&p, &c, count, seed ^ 0xabc);
                let (_, gpu, cpu) = compare_expected(ev, &p, &cands, rng.random_range(0..10));
                assert_eq!(
                    elites(&gpu, c.planner.elite_fraction),
                    elites(&cpu, c.planner.elite_fraction),
                    "{}: elite sets differ",
                    label(&p)
                );
            }
        }
    });
}

/// Sampled mode: GPU against both CPU paths, rollout by rollout (per-sample terminal costs and
/// seen counts) and candidate by candidate where no sample flipped.
fn compare_sampled(
    ev: &mut GpuEvaluator,
    p: &SectorProblem,
    cands: &[f64],
    iteration: u32,
) -> Measured {
    let count = cands.len() / p.boxes;
    let k = p.samples as usize;
    let mut gpu = vec![0.0; count];
    let details = ev.rollout_details(p, iteration, cands, &mut gpu).unwrap();
    let f32c = cpu_scores(p, &p.f32, iteration, cands);
    let feasible: Vec<bool> = f32c.iter().map(|c| c.0.is_finite()).collect();
    let s32 = cpu_samples(p, &p.f32, iteration, cands, &feasible);
    let s64 = cpu_samples(p, &p.f64, iteration, cands, &feasible);
    let what = label(p);
    let mut m = Measured {
        items: count * k,
        ..Default::default()
    };
    let mut flipped_candidates = vec![false; count];
    for g in 0..count * k {
        let c = g / k;
        assert_eq!(
            details[g].is_some(),
            feasible[c],
            "{what}: rollout {g} feasibility"
        );
        let (Some(d), Some((t32, n32)), Some((t64, n64))) = (&details[g], s32[g], s64[g]) else {
            continue;
        };
        let RolloutDetail { terminal, seen, .. } = d;
        assert!(
            terminal.is_finite(),
            "{what}: rollout {g} terminal {terminal}"
        );
        if *seen != n32 {
            m.flips_gpu_f32 += 1;
            flipped_candidates[c] = true;
            continue;
        }
        m.e32 = m.e32.max(rel(f64::from(*terminal), t32));
        if n64 == n32 {
            m.e64 = m.e64.max(rel(f64::from(*terminal), t64));
        } else {
            m.flips_f32_f64 += 1;
        }
    }
    let mut cost_err: f64 = 0.0;
    for c in 0..count {
        assert_eq!(
            gpu[c].is_infinite(),
            !feasible[c],
            "{what}: candidate {c} feasibility"
        );
        if feasible[c] && !flipped_candidates[c] {
            cost_err = cost_err.max(rel(gpu[c], f32c[c].0));
        }
    }
    let live = feasible.iter().filter(|&&f| f).count();
    println!(
        "{what}: {count} candidates ({live} feasible), {} rollouts: worst relative error per sample vs f32 mirror {:.2e}, vs f64 {:.2e}, \
         per candidate vs f32 {cost_err:.2e}; visibility flips gpu/f32 {} rollouts, f32/f64 {} rollouts",
        count * k,
        m.e32,
        m.e64,
        m.flips_gpu_f32,
        m.flips_f32_f64
    );
    assert!(
        live * 2 > count,
        "{what}: too few feasible candidates ({live})"
    );
    assert!(
        m.e32 <= TOL_F32 && cost_err <= TOL_F32,
        "{what}: GPU vs f32 mirror {:e} / {cost_err:e} > {TOL_F32:e}",
        m.e32
    );
    assert!(
        m.e64 <= TOL_F64,
        "{what}: GPU vs f64 {:e} > {TOL_F64:e}",
        m.e64
    );
    // A flip needs a landmark within rounding distance of the field-of-view edge: rare.
    assert!(
        m.flips_gpu_f32 * 100 <= count * k,
        "{what}: {} of {} rollouts flip between GPU and f32",
        m.flips_gpu_f32,
        count * k
    );
    assert!(
        m.flips_f32_f64 * 20 <= count * k,
        "{what}: {} of {} rollouts flip between f32 and f64",
        m.flips_f32_f64,
        count * k
    );
    m
}

/// Sampled mode, both costs, random seeds and sizes.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn sampled_costs_match_cpu() {
    with_gpu("sampled_costs_match_cpu", |ev| {
        let mut rng = rand::rngs::StdRng::seed_from_u64(12);
        let mut flips = (0, 0, 0);
        for (landmarks, steps, count, samples) in [
            (5u32, 10u32, 64usize, 4u32),
            (12, 50, 64, 4),
            (30, 50, 64, 2),
            (20, 10, 128, 3),
        ] {
            for cost in [CostKind::Tcm, CostKind::Tuo] {
                let seed = rng.random_range(1..1_000_000);
                let c = config(seed, landmarks, steps, cost, RolloutMode::Sampled, samples);
                let p = problem(&c);
                let cands = candidates(&p, &c, count, seed ^ 0xdef);
                let m = compare_sampled(ev, &p, &cands, rng.random_range(0..10));
                flips = (
                    flips.0 + m.flips_gpu_f32,
                    flips.1 + m.flips_f32_f64,
                    flips.2 + m.items,
                );
            }
        }
        println!(
            "sampled: visibility flips GPU/f32 {} and f32/f64 {} in {} rollouts",
            flips.0, flips.1, flips.2
        );
    });
}

/// Common random numbers (`Paths::Common`): every candidate of a request draws the paths of
/// the common word, so on the device each candidate's cost is, bit for bit, its cost scored
/// alone as the first candidate of a request of its own (word 0), wherever it stands in the
/// batch; and the costs agree with the CPU `f32` mirror's under the same word as the sampled
/// costs do.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn common_paths_match_alone_and_cpu() {
    with_gpu("common_paths_match_alone_and_cpu", |ev| {
        for (cost, landmarks, samples) in [(CostKind::Tuo, 12u32, 4u32), (CostKind::Tcm, 8, 2)] {
            let c = config(91, landmarks, 50, cost, RolloutMode::Sampled, samples);
            let p = problem(&c);
            let count = 24;
            let cands = candidates(&p, &c, count, 17);
            let m = p.boxes;
            let common = |ev: &mut dyn Evaluator, word: u32| {
                let mut costs = vec![0.0; count];
                ev.evaluate_many(&mut [Request {
                    problem: &p,
                    iteration: 3,
                    paths: Paths::Common(word),
                    candidates: &cands,
                    costs: &mut costs,
                }])
                .unwrap();
                costs
            };
            let gpu0 = common(ev, 0);
            for i in 0..count {
                let mut alone = [0.0];
                ev.evaluate(&p, 3, &cands[i * m..(i + 1) * m], &mut alone)
                    .unwrap();
                assert_eq!(
                    alone[0].to_bits(),
                    gpu0[i].to_bits(),
                    "{}: candidate {i} under word 0 differs from its own first-candidate cost",
                    label(&p)
                );
            }
            let gpu5 = common(ev, 5);
            let mut cpu = CpuEvaluator::new(Precision::F32, 0).unwrap();
            let cpu5 = common(&mut cpu, 5);
            let off = gpu5
                .iter()
                .zip(&cpu5)
                .filter(|(g, c)| g.is_finite() != c.is_finite() || rel(**g, **c) > TOL_F32)
                .count();
            println!(
                "{}: common word 5, {off} of {count} candidates off the f32 mirror by more than {TOL_F32:e}",
                label(&p)
            );
            assert!(
                off <= flips_allowed(count),
                "{}: {off} of {count} candidates differ from the CPU f32 mirror",
                label(&p)
            );
            assert_ne!(gpu0, gpu5, "another common word draws other paths");
        }
    });
}

/// Smallest eigenvalue, relative Frobenius distance to `reference`, and NaN-freedom of a packed
/// `f32` covariance.
fn psd_report(p: &[f32], reference: &[f64], n: usize) -> (f64, f64, f64) {
    assert!(
        p.iter().all(|v| v.is_finite()),
        "covariance has NaN or infinity"
    );
    let m = nalgebra::DMatrix::from_fn(n, n, |i, j| {
        f64::from(
            p[if i >= j {
                i * (i + 1) / 2 + j
            } else {
                j * (j + 1) / 2 + i
            }],
        )
    });
    let r = nalgebra::DMatrix::from_fn(n, n, |i, j| {
        reference[if i >= j {
            i * (i + 1) / 2 + j
        } else {
            j * (j + 1) / 2 + i
        }]
    });
    let eig = m.clone().symmetric_eigen().eigenvalues;
    let eig_ref = r.clone().symmetric_eigen().eigenvalues;
    (eig.min(), eig_ref.min(), (&m - &r).norm() / r.norm())
}

/// A whole orbit in one sector (300 steps, 30 landmarks): the step chunks keep every
/// invocation within the loop budget (a single dispatch would pass llvmpipe's 65,535-iteration
/// limit and return wrong numbers), costs still match, and the f32 covariance of both f32 paths
/// stays positive definite, finite and close to the f64 one.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn long_horizon_matches_and_stays_positive_definite() {
    with_gpu("long_horizon_matches_and_stays_positive_definite", |ev| {
        let c = config(7, 30, 300, CostKind::Tcm, RolloutMode::Expected, 1);
        let p = problem(&c);
        let n = p.f64.n;
        let layout = ceslam::eval::gpu::KernelLayout::of(&p);
        let whole = 300 * layout.step_cost(ceslam::eval::gpu::Kernel::Rollout);
        println!("worst-case loop iterations of one invocation over the sector: {whole} (budget per dispatch {})", ceslam::eval::gpu::LOOP_BUDGET);
        assert!(
            whole > ceslam::eval::gpu::LLVMPIPE_LOOP_LIMIT,
            "the test must exceed the driver's limit to catch it"
        );
        let cands = candidates(&p, &c, 64, 99);
        let mut gpu = vec![0.0; 64];
        let details = ev.rollout_details(&p, 0, &cands, &mut gpu).unwrap();
        let f32c = cpu_scores(&p, &p.f32, 0, &cands);
        let f64c = cpu_scores(&p, &p.f64, 0, &cands);
        let (mut e32, mut e64) = (0.0f64, 0.0f64);
        let mut checked = 0;
        let mut s32 = Scratch::<f32>::new(n);
        let mut s64 = Scratch::<f64>::new(n);
        let (mut worst_eig, mut worst_frob) = (f64::INFINITY, 0.0f64);
        for cand in 0..64 {
            if !gpu[cand].is_finite() {
                assert!(f32c[cand].0.is_infinite());
                continue;
            }
            e32 = e32.max(rel(gpu[cand], f32c[cand].0));
            if f64c[cand].1 == f32c[cand].1 {
                e64 = e64.max(rel(gpu[cand], f64c[cand].0));
            }
            if cand % 8 == 0 {
                let eta = &cands[cand * p.boxes..(cand + 1) * p.boxes];
                score(&p, &p.f32, 0, cand as u32, eta, &mut s32);
                score(&p, &p.f64, 0, cand as u32, eta, &mut s64);
                let gp = &details[cand].as_ref().expect("feasible").p;
                let (lg, l64, fg) = psd_report(gp, &s64.covariance(), n);
                let (lc, _, fc) = psd_report(&s32.covariance(), &s64.covariance(), n);
                println!("candidate {cand}: λ_min GPU {lg:.3e}, f32 mirror {lc:.3e}, f64 {l64:.3e}; ‖P − P64‖/‖P64‖ GPU {fg:.2e}, f32 mirror {fc:.2e}");
                assert!(
                    lg > 0.0 && lc > 0.0,
                    "f32 covariance lost positive definiteness"
                );
                worst_eig = worst_eig.min(lg.min(lc) / l64);
                worst_frob = worst_frob.max(fg.max(fc));
                checked += 1;
            }
        }
        println!("{}: worst relative error vs f32 mirror {e32:.2e}, vs f64 {e64:.2e}; λ_min ratio f32/f64 ≥ {worst_eig:.3}, ‖ΔP‖/‖P‖ ≤ {worst_frob:.2e}", label(&p));
        assert!(checked >= 4);
        assert!(e32 <= TOL_F32 && e64 <= TOL_F64, "{e32:e} {e64:e}");
        // Frobenius distance of the f32 covariance to the f64 one: f32 rounding, amplified by
        // the chain of downdates; 1e-3 is the f64 tolerance of the costs.
        assert!(worst_frob <= TOL_F64, "{worst_frob:e}");
    });
}

/// On this adapter a loop of `LOOP_BUDGET` iterations runs in full (the budget's premise);
/// what a loop past llvmpipe's limit does here is printed.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn loop_budget_holds_on_this_adapter() {
    use ceslam::eval::gpu::{probe_loop, LLVMPIPE_LOOP_LIMIT, LOOP_BUDGET};
    with_gpu("loop_budget_holds_on_this_adapter", |ev| {
        let budget = LOOP_BUDGET as u32;
        assert_eq!(probe_loop(ev.context(), budget).unwrap(), budget);
        let long = 4 * LLVMPIPE_LOOP_LIMIT as u32;
        let ran = probe_loop(ev.context(), long).unwrap();
        println!(
            "a loop of {long} iterations ran {ran} ({})",
            if ran == long {
                "no limit"
            } else {
                "truncated: the driver's loop limit"
            }
        );
        assert!(
            ran == long || u64::from(ran) >= LOOP_BUDGET,
            "the driver stops loops below the budget: {ran}"
        );
        // The evaluator cuts dispatches by the budget exactly where the driver needs it.
        assert_eq!(
            ev.loop_budget(),
            (ran < long).then_some(LOOP_BUDGET),
            "the evaluator's loop budget does not follow the probe"
        );
    });
}

/// A full CE plan of one sector picks the same profile on the GPU as on the f32 mirror: the
/// elite sets agree in every iteration, so the candidates drawn agree too.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn plan_sector_picks_the_same_profile() {
    use ceslam::planning::sector::plan_sector;
    with_gpu("plan_sector_picks_the_same_profile", |ev| {
        for cost in [CostKind::Tcm, CostKind::Tuo] {
            let mut c = config(21, 20, 50, cost, RolloutMode::Expected, 1);
            c.planner.candidates = 96;
            c.planner.iterations = 4;
            let p = problem(&c);
            let gpu = plan_sector(&c, &p, ev, &mut ()).unwrap();
            let mut cpu_ev = CpuEvaluator::new(Precision::F32, 0).unwrap();
            let cpu = plan_sector(&c, &p, &mut cpu_ev, &mut ()).unwrap();
            let mut ref_ev = CpuEvaluator::new(Precision::F64, 0).unwrap();
            let reference = plan_sector(&c, &p, &mut ref_ev, &mut ()).unwrap();
            println!(
                "{}: GPU applied {:?} (CE best {:.6e}, null {:.6e}); f32 {:?} ({:.6e}); f64 {:?} ({:.6e})",
                label(&p),
                gpu.applied,
                gpu.ce.best_cost,
                gpu.null_cost,
                cpu.applied,
                cpu.ce.best_cost,
                reference.applied,
                reference.ce.best_cost
            );
            if !exact(ev) {
                // A near-tie at the elite boundary may order differently on an adapter that
                // contracts; the plans must still be equally good.
                assert!(rel(gpu.ce.best_cost, cpu.ce.best_cost) <= 1e-3);
                assert!(rel(gpu.null_cost, cpu.null_cost) <= TOL_F32);
                continue;
            }
            assert_eq!(gpu.ce.history.len(), cpu.ce.history.len());
            for (g, r) in gpu.ce.history.iter().zip(&cpu.ce.history) {
                assert_eq!(
                    g.mu, r.mu,
                    "iteration {}: μ differs (elite sets differ)",
                    g.iteration
                );
                assert_eq!(g.sigma, r.sigma, "iteration {}: σ differs", g.iteration);
            }
            assert_eq!(gpu.used_ce, cpu.used_ce);
            assert_eq!(gpu.applied, cpu.applied);
            assert!(rel(gpu.ce.best_cost, cpu.ce.best_cost) <= TOL_F32);
            assert!(rel(gpu.null_cost, cpu.null_cost) <= TOL_F32);
            assert!(rel(gpu.null_cost, reference.null_cost) <= TOL_F64);
        }
    });
}

/// A batch larger than the buffers allow is split (candidates into batches, rollouts into
/// state batches that cut through a candidate's samples) with bit-identical costs.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn split_batches_give_identical_costs() {
    with_gpu("split_batches_give_identical_costs", |ev| {
        let cases = [
            // TUO expected: 16-byte state slots, 32-byte candidate records; 1 KiB buffers
            // hold 32 candidates, so 100 candidates take 4 candidate batches.
            (
                CostKind::Tuo,
                RolloutMode::Expected,
                1u32,
                1024u64,
                100usize,
            ),
            // Sampled TCM: ~3.8 KB state slots; 64 KiB buffers hold 17 rollouts, so the 4
            // samples of a candidate straddle state batches.
            (CostKind::Tcm, RolloutMode::Sampled, 4, 64 * 1024, 24),
        ];
        for (cost, mode, samples, cap, count) in cases {
            let c = config(31, 12, 50, cost, mode, samples);
            let p = problem(&c);
            let cands = candidates(&p, &c, count, 5);
            let mut whole = vec![0.0; count];
            ev.evaluate(&p, 1, &cands, &mut whole).unwrap();
            let mut small = GpuEvaluator::new(GpuOptions {
                allow_software: true,
                max_buffer_bytes: Some(cap),
                ..GpuOptions::default()
            })
            .unwrap();
            let mut split = vec![0.0; count];
            small.evaluate(&p, 1, &cands, &mut split).unwrap();
            println!(
                "{}: {count} candidates with {cap}-byte buffers: identical = {}",
                label(&p),
                whole == split
            );
            for (a, b) in whole.iter().zip(&split) {
                assert_eq!(
                    a.to_bits(),
                    b.to_bits(),
                    "{}: split batches changed a cost",
                    label(&p)
                );
            }
        }
    });
}

/// Several sector problems in one call of `evaluate_many`: those that share a kernel layout
/// run in one dispatch (one part each), and every request gets the bits it gets alone. The
/// requests mix seeds, iterations (the null profile's among them), modes and costs, with a
/// part of zero candidates; the whole call is one submission and one readback per group of
/// requests that share a layout.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn several_problems_in_one_dispatch_match_one_by_one() {
    use ceslam::planning::sector::NULL_ITERATION;
    with_gpu("several_problems_in_one_dispatch_match_one_by_one", |ev| {
        let specs = [
            (
                41u64,
                CostKind::Tcm,
                RolloutMode::Expected,
                1u32,
                0u32,
                12usize,
            ),
            (42, CostKind::Tcm, RolloutMode::Expected, 1, 3, 9),
            (
                43,
                CostKind::Tcm,
                RolloutMode::Expected,
                1,
                NULL_ITERATION,
                1,
            ),
            (44, CostKind::Tcm, RolloutMode::Expected, 1, 1, 0),
            (45, CostKind::Tuo, RolloutMode::Sampled, 4, 2, 10),
            (46, CostKind::Tuo, RolloutMode::Sampled, 4, 0, 7),
            (47, CostKind::Tcm, RolloutMode::Sampled, 2, 5, 5),
            (48, CostKind::Tcm, RolloutMode::Sampled, 2, 6, 6),
        ];
        let problems: Vec<(SectorProblem, Vec<f64>, u32)> = specs
            .iter()
            .map(|&(seed, cost, mode, samples, iteration, count)| {
                let c = config(seed, 8, 50, cost, mode, samples);
                let p = problem(&c);
                let cands = candidates(&p, &c, count.max(1), seed)[..count * p.boxes].to_vec();
                (p, cands, iteration)
            })
            .collect();
        let alone: Vec<Vec<f64>> = problems
            .iter()
            .map(|(p, cands, it)| {
                let mut costs = vec![0.0; cands.len() / p.boxes];
                ev.evaluate(p, *it, cands, &mut costs).unwrap();
                costs
            })
            .collect();
        let mut together: Vec<Vec<f64>> = problems
            .iter()
            .map(|(p, cands, _)| vec![0.0; cands.len() / p.boxes])
            .collect();
        let before = ev.transfers();
        {
            let mut requests: Vec<Request<'_>> = problems
                .iter()
                .zip(together.iter_mut())
                .map(|((p, cands, it), costs)| Request {
                    problem: p,
                    iteration: *it,
                    paths: Paths::Own,
                    candidates: cands,
                    costs,
                })
                .collect();
            ev.evaluate_many(&mut requests).unwrap();
        }
        let after = ev.transfers();
        // Three layouts: expected TCM, sampled TUO, sampled TCM.
        assert_eq!(
            after.submits - before.submits,
            3,
            "one submission per layout"
        );
        assert_eq!(
            after.readbacks - before.readbacks,
            3,
            "one readback per layout"
        );
        for (i, (a, t)) in alone.iter().zip(&together).enumerate() {
            println!(
                "request {i} ({}): {} costs, identical = {}",
                label(&problems[i].0),
                a.len(),
                a == t
            );
            for (x, y) in a.iter().zip(t) {
                assert_eq!(
                    x.to_bits(),
                    y.to_bits(),
                    "request {i}: a cost differs from its own evaluation"
                );
            }
        }
    });
}

/// The pipeline cache: where the adapter has one (Vulkan, lavapipe included), building the
/// kernels writes it to its folder, and a second evaluator that starts from the file gives the
/// same bits. Elsewhere no file is named.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn pipeline_cache_is_written_and_reused() {
    use ceslam::eval::gpu::PipelineCacheDir;
    with_gpu("pipeline_cache_is_written_and_reused", |shared| {
        let dir =
            std::env::temp_dir().join(format!("ceslam-pipeline-cache-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let options = GpuOptions {
            allow_software: true,
            pipeline_cache: Some(PipelineCacheDir::At(dir.clone())),
            ..GpuOptions::default()
        };
        let c = config(51, 6, 50, CostKind::Tcm, RolloutMode::Expected, 1);
        let p = problem(&c);
        let cands = candidates(&p, &c, 16, 3);
        let costs = |ev: &mut GpuEvaluator| {
            let mut out = vec![0.0; 16];
            ev.evaluate(&p, 0, &cands, &mut out).unwrap();
            out.iter().map(|x| x.to_bits()).collect::<Vec<_>>()
        };
        let mut first = GpuEvaluator::new(options.clone()).unwrap();
        let a = costs(&mut first);
        let has_cache = shared
            .context()
            .device
            .features()
            .contains(wgpu::Features::PIPELINE_CACHE);
        match first.pipeline_cache_file() {
            Some(file) => {
                assert!(has_cache);
                let bytes = std::fs::metadata(file).map(|m| m.len()).unwrap_or(0);
                println!("pipeline cache {}: {bytes} bytes", file.display());
                assert!(bytes > 0, "the cache file was written");
                let mut second = GpuEvaluator::new(options).unwrap();
                assert_eq!(second.pipeline_cache_file(), Some(file));
                assert_eq!(
                    costs(&mut second),
                    a,
                    "the cached pipelines give other bits"
                );
            }
            None => {
                println!("this adapter has no pipeline cache");
                assert!(!has_cache || shared.context().info().backend != wgpu::Backend::Vulkan);
            }
        }
        let _ = std::fs::remove_dir_all(&dir);
    });
}

/// The four TCM kernels (covariance in registers, in workgroup memory, in device memory with
/// the panel of a block of landmarks in workgroup memory, in device memory alone) and trusted
/// against checked modules give the same bits: same operations in the same order, only the
/// distribution of the work differs. Expected and sampled mode, 1-30 landmarks.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn tcm_variants_agree_bit_for_bit() {
    use ceslam::eval::gpu::TcmVariant;
    with_gpu("tcm_variants_agree_bit_for_bit", |ev| {
        let cases = [
            (1u32, RolloutMode::Expected, 1u32),
            (5, RolloutMode::Expected, 1),
            (30, RolloutMode::Expected, 1),
            (3, RolloutMode::Sampled, 2),
            (12, RolloutMode::Sampled, 2),
        ];
        let runs = [
            (Some(TcmVariant::Workgroup), true),
            (Some(TcmVariant::Tiles), true),
            (Some(TcmVariant::Tiles), false),
            (Some(TcmVariant::Global), false),
            (Some(TcmVariant::Panel), false),
            (Some(TcmVariant::Panel), true),
        ];
        for (landmarks, mode, samples) in cases {
            let c = config(41, landmarks, 10, CostKind::Tcm, mode, samples);
            let p = problem(&c);
            let cands = candidates(&p, &c, 12, 3);
            let mut reference: Option<(Vec<f64>, Vec<Option<RolloutDetail>>)> = None;
            for (tcm, checked) in runs {
                ev.set_kernel_options(tcm, checked);
                let mut costs = vec![0.0; 12];
                let details = ev.rollout_details(&p, 2, &cands, &mut costs).unwrap();
                let what = format!("{} {tcm:?} checked {checked}", label(&p));
                match &reference {
                    None => reference = Some((costs, details)),
                    Some((rc, rd)) if exact(ev) => {
                        for (a, b) in rc.iter().zip(&costs) {
                            assert_eq!(a.to_bits(), b.to_bits(), "{what}: cost {a} vs {b}");
                        }
                        assert_eq!(rd, &details, "{what}: rollout details differ");
                    }
                    Some((rc, _)) => {
                        // Kernels compiled apart may contract differently.
                        for (a, b) in rc.iter().zip(&costs) {
                            assert!(a == b || rel(*a, *b) <= TOL_F32, "{what}: cost {a} vs {b}");
                        }
                    }
                }
            }
            println!(
                "{}: {} kernel builds agree bit for bit",
                label(&p),
                runs.len()
            );
        }
        ev.set_kernel_options(None, false);
    });
}

/// Sampled TCM with dispatches that start inside a step: a loop budget of a few units cuts
/// every step (at the predict, at landmarks in both visibility words, one past the first 32),
/// and each dispatch rebuilds the step's sights from the stored truth, which its predict had
/// already moved. Every kernel gives the bits of the run cut at step boundaries, and matches
/// the CPU `f32` mirror. 35 landmarks: two words of visibility flags.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn sampled_dispatches_cut_inside_steps_keep_the_bits() {
    use ceslam::eval::gpu::{Kernel, TcmVariant};
    with_gpu("sampled_dispatches_cut_inside_steps_keep_the_bits", |ev| {
        let c = config(23, 35, 10, CostKind::Tcm, RolloutMode::Sampled, 2);
        let p = problem(&c);
        let count = 6;
        let cands = candidates(&p, &c, count, 17);
        let budget = ev.loop_budget();
        for variant in [
            TcmVariant::Tiles,
            TcmVariant::Workgroup,
            TcmVariant::Global,
            TcmVariant::Panel,
        ] {
            ev.set_kernel_options(Some(variant), false);
            ev.set_loop_budget(budget);
            let mut whole = vec![0.0; count];
            let whole_details = ev.rollout_details(&p, 4, &cands, &mut whole).unwrap();
            // A budget of at most 7 units at full cost and less than a step (36 units): the
            // cuts move through the step (7 and 36 are coprime; `tiles`' cheap landmark units
            // leave room for 2 of its costlier predicts).
            ev.set_loop_budget(None);
            let layout = ev.layout(&p).unwrap();
            assert_eq!(layout.variant, variant);
            let (predict, landmark) = layout.unit_cost(Kernel::Rollout);
            let worst = predict.max(landmark + layout.pack_cost(Kernel::Rollout));
            let units = 7.min((layout.step_cost(Kernel::Rollout) - 1) / worst);
            assert!(units >= 2, "{variant}: {units} units per dispatch");
            let small = layout.fixed_cost(Kernel::Rollout) + units * worst;
            let total = 10 * u64::from(layout.units_per_step());
            let cuts = layout.chunks_within(Kernel::Rollout, total, small).unwrap();
            let ups = layout.units_per_step();
            let inside: Vec<u32> = cuts
                .iter()
                .map(|&(b, _)| b % ups)
                .filter(|&i| i != 0)
                .collect();
            assert!(
                inside.iter().any(|&i| i > 33) && inside.iter().any(|&i| (2..32).contains(&i)),
                "{variant}: the cuts {cuts:?} do not start inside both flag words"
            );
            ev.set_loop_budget(Some(small));
            let mut cut = vec![0.0; count];
            let cut_details = ev.rollout_details(&p, 4, &cands, &mut cut).unwrap();
            for (a, b) in whole.iter().zip(&cut) {
                assert_eq!(a.to_bits(), b.to_bits(), "{variant}: cost {a} vs {b}");
            }
            assert_eq!(
                whole_details, cut_details,
                "{variant}: rollout details differ"
            );
            let m = compare_sampled(ev, &p, &cands, 4);
            println!(
                "{} {variant}: {} dispatches per batch, {} starting inside a step: identical bits; \
                 vs f32 mirror {:.2e}, {} flips",
                label(&p),
                cuts.len(),
                inside.len(),
                m.e32,
                m.flips_gpu_f32
            );
        }
        ev.set_loop_budget(budget);
        ev.set_kernel_options(None, false);
    });
}

/// The step's flag words by subgroup operations (`flag_word_subgroups.wgsl`, where the device
/// has them: lavapipe's Vulkan adapter does, with 8 lanes) give the bits of the module
/// without them: 35 landmarks (two words, the second partial), both modes on `tiles` (160
/// threads) and sampled `panel` (128), sampled also with dispatches cut inside steps (the
/// resumed dispatch's first word).
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn subgroup_flag_words_keep_the_bits() {
    use ceslam::eval::gpu::{Kernel, TcmVariant};
    with_gpu("subgroup_flag_words_keep_the_bits", |ev| {
        ev.set_subgroups(true);
        if !ev.uses_subgroups() {
            assert!(
                !ev.describe().contains("Vulkan"),
                "lavapipe's Vulkan adapter has subgroups: {}",
                ev.describe()
            );
            common::skip_gpu(
                "subgroup_flag_words_keep_the_bits",
                "the adapter has no subgroup operations",
            );
            return;
        }
        let budget = ev.loop_budget();
        for (variant, mode, samples) in [
            (TcmVariant::Tiles, RolloutMode::Expected, 1),
            (TcmVariant::Tiles, RolloutMode::Sampled, 2),
            (TcmVariant::Panel, RolloutMode::Sampled, 2),
        ] {
            let c = config(29, 35, 10, CostKind::Tcm, mode, samples);
            let p = problem(&c);
            let count = 6;
            let cands = candidates(&p, &c, count, 5);
            ev.set_kernel_options(Some(variant), false);
            let run = |ev: &mut GpuEvaluator, subgroups: bool, budget: Option<u64>| {
                ev.set_subgroups(subgroups);
                ev.set_loop_budget(budget);
                assert_eq!(ev.uses_subgroups(), subgroups);
                let mut costs = vec![0.0; count];
                let details = ev.rollout_details(&p, 4, &cands, &mut costs).unwrap();
                (costs, details)
            };
            let plain = run(ev, false, budget);
            let mut runs = vec![("subgroups", run(ev, true, budget))];
            if mode == RolloutMode::Sampled {
                // About 5 units a dispatch: most dispatches start inside a step.
                let layout = ev.layout(&p).unwrap();
                let (predict, landmark) = layout.unit_cost(Kernel::Rollout);
                let worst = predict.max(landmark + layout.pack_cost(Kernel::Rollout));
                let units = 5.min((layout.step_cost(Kernel::Rollout) - 1) / worst);
                let small = layout.fixed_cost(Kernel::Rollout) + units * worst;
                runs.push(("subgroups, cut inside steps", run(ev, true, Some(small))));
            }
            for (what, (costs, details)) in &runs {
                for (a, b) in plain.0.iter().zip(costs) {
                    assert_eq!(
                        a.to_bits(),
                        b.to_bits(),
                        "{variant} {mode:?} {what}: {a} vs {b}"
                    );
                }
                assert_eq!(
                    &plain.1, details,
                    "{variant} {mode:?} {what}: details differ"
                );
            }
            println!(
                "{} {variant}: with subgroups ({} runs) the bits of the plain module",
                label(&p),
                runs.len()
            );
        }
        ev.set_subgroups(true);
        ev.set_loop_budget(budget);
        ev.set_kernel_options(None, false);
    });
}

/// A map too large for the register tiles and the workgroup memory (100 landmarks, state
/// dimension 305) runs on a device-memory kernel (the panel kernel where the adapter's
/// workgroup memory holds its panel, else `global`) and matches the CPU f32 mirror; forcing
/// the workgroup-memory kernel fails with an error that names the limit and the largest map
/// that fits.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn large_maps_run_on_the_device_memory_kernel() {
    use ceslam::eval::gpu::{KernelLayout, TcmVariant};
    with_gpu("large_maps_run_on_the_device_memory_kernel", |ev| {
        let c = config(3, 100, 10, CostKind::Tcm, RolloutMode::Expected, 1);
        let p = problem(&c);
        ev.set_kernel_options(None, false);
        let layout = ev.layout(&p).unwrap();
        println!(
            "100 landmarks: {} kernel, block {}",
            layout.variant, layout.block
        );
        let limit = u64::from(
            ev.context()
                .device
                .limits()
                .max_compute_workgroup_storage_size,
        );
        let panel = KernelLayout::of(&p)
            .with_variant(TcmVariant::Panel)
            .with_block(1);
        if panel.workgroup_bytes() <= limit {
            assert_eq!(layout.variant, TcmVariant::Panel);
            assert!(layout.workgroup_bytes() <= limit);
            assert!(
                layout.block == ceslam::eval::gpu::PANEL_BLOCK
                    || layout.with_block(layout.block + 1).workgroup_bytes() > limit,
                "the largest block that fits: {layout:?}"
            );
        } else {
            assert_eq!(layout.variant, TcmVariant::Global);
        }
        let cands = candidates(&p, &c, 6, 9);
        let (m, _, _) = compare_expected(ev, &p, &cands, 0);
        println!("100 landmarks, device-memory kernel: vs f32 {:.2e}", m.e32);
        ev.set_kernel_options(Some(TcmVariant::Workgroup), false);
        let fits = (1..=100u32)
            .rev()
            .find(|&l| {
                KernelLayout {
                    n: 5 + 3 * l,
                    landmarks: l,
                    cost: CostKind::Tcm,
                    mode: RolloutMode::Expected,
                    variant: TcmVariant::Workgroup,
                    block: ceslam::eval::gpu::PANEL_BLOCK,
                }
                .workgroup_bytes()
                    <= limit
            })
            .unwrap();
        let mut costs = vec![0.0; 2];
        let err = ev
            .evaluate(&p, 0, &[0.0; 10], &mut costs)
            .unwrap_err()
            .to_string();
        ev.set_kernel_options(None, false);
        println!("forced workgroup kernel: {err}");
        assert!(
            err.contains("max_compute_workgroup_storage_size")
                && err.contains(&limit.to_string())
                && err.contains(&format!("the largest that fits has {fits} landmarks")),
            "{err}"
        );
    });
}

/// The panel kernel (issue 19) on the maps beyond the register tiles: expected TCM at 61, 100
/// and 200 landmarks (blocks of 4, 4 and 2 in lavapipe's 32 KiB), sampled at 61 and 100 (few
/// candidates, short sectors: 200 landmarks take minutes per kernel on lavapipe): the automatic
/// choice where the adapter's workgroup memory holds its panel, the bits of `global` (costs and
/// rollout details), and the CPU `f32` mirror within [`TOL_F32`] with no visibility flip on an
/// exact adapter.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn panel_kernel_matches_global_and_the_cpu_mirror() {
    use ceslam::eval::gpu::{KernelLayout, TcmVariant};
    with_gpu("panel_kernel_matches_global_and_the_cpu_mirror", |ev| {
        let limit = u64::from(
            ev.context()
                .device
                .limits()
                .max_compute_workgroup_storage_size,
        );
        let cases = [
            (61u32, RolloutMode::Expected, 1u32, 10u32),
            (100, RolloutMode::Expected, 1, 10),
            (200, RolloutMode::Expected, 1, 5),
            (61, RolloutMode::Sampled, 2, 10),
            (100, RolloutMode::Sampled, 2, 5),
        ];
        let mut worst: f64 = 0.0;
        for (landmarks, mode, samples, steps) in cases {
            let c = config(13, landmarks, steps, CostKind::Tcm, mode, samples);
            let p = problem(&c);
            let what = label(&p);
            let count = 3;
            let cands = candidates(&p, &c, count, 29);
            ev.set_kernel_options(None, false);
            let chosen = ev.layout(&p).unwrap();
            let smallest = KernelLayout::of(&p)
                .with_variant(TcmVariant::Panel)
                .with_block(1);
            if smallest.workgroup_bytes() > limit {
                assert_eq!(chosen.variant, TcmVariant::Global, "{what}");
                println!("{what}: the panel does not fit {limit} B; global chosen");
                continue;
            }
            assert_eq!(chosen.variant, TcmVariant::Panel, "{what}");
            let mut panel = vec![0.0; count];
            let panel_details = ev.rollout_details(&p, 1, &cands, &mut panel).unwrap();
            ev.set_kernel_options(Some(TcmVariant::Global), false);
            let mut global = vec![0.0; count];
            let global_details = ev.rollout_details(&p, 1, &cands, &mut global).unwrap();
            ev.set_kernel_options(None, false);
            for (a, b) in panel.iter().zip(&global) {
                if exact(ev) {
                    assert_eq!(a.to_bits(), b.to_bits(), "{what}: panel {a} vs global {b}");
                } else {
                    assert!(a == b || rel(*a, *b) <= TOL_F32, "{what}: {a} vs {b}");
                }
            }
            if exact(ev) {
                assert_eq!(
                    panel_details, global_details,
                    "{what}: rollout details differ"
                );
            }
            // Against the CPU f32 mirror: costs, and in sampled mode each rollout.
            let f32c = cpu_scores(&p, &p.f32, 1, &cands);
            let feasible: Vec<bool> = f32c.iter().map(|r| r.0.is_finite()).collect();
            let live = feasible.iter().filter(|&&f| f).count();
            assert!(
                live * 2 > count,
                "{what}: too few feasible candidates ({live})"
            );
            let mut e32: f64 = 0.0;
            let mut flips = 0;
            for (cand, (g, (r32, _))) in panel.iter().zip(&f32c).enumerate() {
                assert_eq!(
                    g.is_infinite(),
                    r32.is_infinite(),
                    "{what}: {cand} feasibility"
                );
                if g.is_finite() {
                    e32 = e32.max(rel(*g, *r32));
                }
            }
            if mode == RolloutMode::Sampled {
                let s32 = cpu_samples(&p, &p.f32, 1, &cands, &feasible);
                for (g, (d, r)) in panel_details.iter().zip(&s32).enumerate() {
                    assert_eq!(d.is_some(), r.is_some(), "{what}: rollout {g} feasibility");
                    if let (Some(d), Some((t32, n32))) = (d, r) {
                        if d.seen != *n32 {
                            flips += 1;
                        } else {
                            e32 = e32.max(rel(f64::from(d.terminal), *t32));
                        }
                    }
                }
            } else {
                for (d, (_, o32)) in panel_details.iter().zip(&f32c) {
                    if let Some(d) = d {
                        if f64::from(d.seen) != *o32 {
                            flips += 1;
                        }
                    }
                }
            }
            println!(
                "{what}: panel kernel, block {}: the bits of global; vs f32 mirror {e32:.2e}, {flips} flips",
                chosen.block
            );
            assert!(
                e32 <= TOL_F32,
                "{what}: panel vs f32 mirror {e32:e} > {TOL_F32:e}"
            );
            assert!(
                flips <= flips_allowed(count * samples as usize),
                "{what}: {flips} flips"
            );
            worst = worst.max(e32);
        }
        println!("panel kernel: worst relative error vs the f32 mirror {worst:.2e}");
    });
}

/// `list_adapters` reports the evaluator's own adapter with the limits it relies on, and the
/// automatic choice (software refused) either finds a hardware adapter or says why not.
#[test]
#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]
fn adapters_are_listed_with_their_limits() {
    use ceslam::eval::gpu::list_adapters;
    with_gpu("adapters_are_listed_with_their_limits", |ev| {
        let reports = list_adapters().unwrap();
        for r in &reports {
            println!("{r}");
        }
        let info = ev.context().info();
        let mine = reports
            .iter()
            .find(|r| r.name == info.name)
            .expect("the evaluator's adapter is listed");
        assert_eq!(
            mine.max_compute_workgroup_storage_size,
            ev.context()
                .adapter
                .limits()
                .max_compute_workgroup_storage_size
        );
        assert!(mine.unusable.is_none(), "{mine}");
        let text = mine.to_string();
        for limit in [
            "max_compute_workgroup_storage_size",
            "max_storage_buffer_binding_size",
            "max_buffer_size",
            "max_compute_invocations_per_workgroup",
        ] {
            assert!(text.contains(limit), "{text}");
        }
        match GpuEvaluator::new(GpuOptions {
            allow_software: false,
            ..GpuOptions::default()
        }) {
            Ok(hw) => {
                println!("automatic choice: {}", hw.describe());
                assert_ne!(hw.context().info().device_type, wgpu::DeviceType::Cpu);
            }
            Err(e) => {
                println!("automatic choice: {e}");
                assert!(
                    reports.iter().all(|r| r.software || r.unusable.is_some()),
                    "{e}"
                );
                assert!(e.to_string().contains("software"), "{e}");
            }
        }
    });
}
