//! The CPU evaluator allocates nothing per candidate: its scratches (one per worker thread)
//! are kept across candidates and evaluations and sized for the problem before each batch
//! (whichever worker the pool gives which candidate), and a candidate's accelerations are
//! converted into a buffer of the scratch. Counted with a counting global allocator, one test
//! in this binary so that no other test allocates while it counts.

#![allow(
    clippy::field_reassign_with_default,
    reason = "tests change a few fields of the defaults"
)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

use ceslam::config::{Config, CostKind, RolloutMode};
use ceslam::eval::cpu::{CpuEvaluator, Precision};
use ceslam::eval::Evaluator;
use ceslam::mission::SectorStart;
use ceslam::planning::sector::settings;

/// The system allocator, counting allocations (and reallocations) while `COUNTING` is set.
struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static COUNT: AtomicUsize = AtomicUsize::new(0);

// SAFETY: every call is forwarded to `System` unchanged; the counter is only an atomic add.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded with the caller's layout.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: forwarded; `ptr` came from `System` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            COUNT.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded; `ptr` came from `System` with this layout.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static ALLOCATOR: Counting = Counting;

/// Allocations made while `f` runs.
fn allocations(f: impl FnOnce()) -> usize {
    COUNT.store(0, Ordering::SeqCst);
    COUNTING.store(true, Ordering::SeqCst);
    f();
    COUNTING.store(false, Ordering::SeqCst);
    COUNT.load(Ordering::SeqCst)
}

/// Allocations of one evaluation of a batch at most (rayon's bookkeeping: the job a call
/// injects into the pool may need a new block of its queue). Measured: 0 in every case below.
const PER_EVALUATION: usize = 2;

#[test]
fn a_second_evaluation_allocates_nothing_per_candidate() {
    let big = 64;
    // Every evaluator made before the first count and kept to the end: a dropped pool's
    // threads exit while later code runs, and an exiting thread may allocate (CI, 2026-12-25:
    // 1 to 3 allocations in the count that followed a drop, on one thread as on two).
    let mut evaluators: Vec<_> = [Precision::F64, Precision::F32]
        .into_iter()
        .flat_map(|precision| {
            [1, 2].map(|threads| {
                (
                    precision,
                    threads,
                    CpuEvaluator::new(precision, threads).unwrap(),
                )
            })
        })
        .collect();
    for (cost, mode) in [
        (CostKind::Tcm, RolloutMode::Expected),
        (CostKind::Tuo, RolloutMode::Expected),
        (CostKind::Tcm, RolloutMode::Sampled),
        (CostKind::Tuo, RolloutMode::Sampled),
    ] {
        let mut config = Config::default();
        config.landmarks.count = 30;
        config.planner.cost = cost;
        config.planner.rollout = mode;
        config.planner.samples = 4;
        let start = SectorStart::new(&config, SectorStart::first_planned(&config)).unwrap();
        let problem = start.problem(&config).unwrap();
        let m = problem.boxes;
        let mut ce = settings(&config, start.global);
        ce.candidates = big;
        let mut candidates = vec![0.0; big * m];
        ce.sample(0, &vec![0.0; m], &vec![0.0; m], &mut candidates);
        candidates.iter_mut().for_each(|e| *e *= 0.1);
        for (precision, threads, cpu) in &mut evaluators {
            let mut costs = vec![0.0; big];
            // One candidate first: every worker's scratch is built and sized for the
            // problem, though one worker at least has scored nothing (an earlier version
            // sized a scratch on its worker's first sample, and allocated in a later
            // batch when the pool had left a worker idle in the warm-up: CI, 2026-12-25).
            cpu.evaluate(&problem, 1, &candidates[..m], &mut costs[..1])
                .unwrap();
            let mut counts = Vec::new();
            for k in [8, big] {
                let (cands, out) = (&candidates[..k * m], &mut costs[..k]);
                let n = allocations(|| cpu.evaluate(&problem, 2, cands, out).unwrap());
                counts.push(n);
            }
            let feasible = costs.iter().filter(|c| c.is_finite()).count();
            assert!(feasible > big / 2, "{cost:?} {mode:?}: {feasible} feasible");
            let case = format!("{cost:?} {mode:?} {precision:?} {threads} threads");
            eprintln!("{case}: allocations for 8 and {big} candidates: {counts:?}");
            assert!(
                counts.iter().all(|&n| n <= PER_EVALUATION),
                "{case}: {counts:?} allocations, more than {PER_EVALUATION} per evaluation"
            );
        }
    }
}
