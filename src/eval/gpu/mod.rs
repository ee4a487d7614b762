//! The GPU batch evaluator: the WGSL modules under `shaders/` through wgpu, in `f32` (MODEL.md §8-9).
//!
//! Built once per run ([`GpuEvaluator::new`]): instance, adapter, device, bind group and
//! pipeline layouts; the compute pipelines are compiled once per kernel shape
//! ([`KernelLayout`]: state dimension, cost, mode) and kept. Per sector the tables of
//! [`SectorProblem::f32`](crate::eval::SectorProblem::f32) are uploaded once; per CE iteration only the candidates go up and
//! their costs come back.
//!
//! # Kernels
//! - `prepare` (one thread per candidate): actuation `½ R Σ η²` and the feasibility of the
//!   nominal θ path, the stopping screen at its end included ([`crate::eval::stopping`]).
//! - `init` (one workgroup per rollout): the rollout's start state; in sampled mode the truth
//!   `x̂ + L z`.
//! - TCM, one workgroup per rollout, in one of four variants ([`TcmVariant`], chosen from the
//!   adapter's limits by [`GpuEvaluator::layout`]): `tcm_tiles` (`shaders/tcm_tiles.wgsl`,
//!   the default where it fits) keeps the covariance in registers, one 6 × 6 tile per thread;
//!   `tcm` (`shaders/tcm.wgsl`, [`WORKGROUP_SIZE`] threads) keeps it in workgroup memory
//!   or, for any size, in the rollout's device-memory slot (`global`); `tcm_panel`
//!   (`shaders/tcm_panel.wgsl`, the default beyond the tiles) keeps it in the device-memory
//!   slot and applies a step's landmark updates in blocks whose columns sit in workgroup
//!   memory. Between dispatches it is stored in the global `state` buffer. All four give the
//!   same bits. The step loop is written once (`shaders/tcm_steps.wgsl`); each TCM kernel
//!   module defines its covariance's load, predict, landmark update and store under the
//!   names the loop calls. The step's visibility masks come from `flag_word`: by
//!   `subgroupOr` on a device with subgroup operations (`shaders/flag_word_subgroups.wgsl`,
//!   [`KernelLayout::source_with`], [`GpuOptions::without_subgroups`]), else packed by one
//!   thread (`shaders/flag_word.wgsl`); the same integers either way.
//! - `tuo_expected`, `tuo_sample` (one thread per rollout): TUO needs no covariance.
//! - `finish` (one thread per candidate): the mean over samples plus actuation.
//!
//! # The loop budget
//! Mesa's llvmpipe/lavapipe (22.x) keeps one loop counter per shader invocation and stops
//! *every* loop of that invocation once 65,535 iterations have run in total, silently. So the
//! steps of a sector are cut into units (the predict of a step, or one landmark's update) and
//! the units into dispatches, such that the worst case (every landmark visible at every step)
//! runs at most [`LOOP_BUDGET`] loop iterations per invocation per dispatch, on the adapters
//! whose driver cuts loops (detected at start-up with [`probe_loop`]; elsewhere a sector is
//! one dispatch). The count of each kernel's loops is [`KernelLayout::unit_cost`]; see
//! `docs/PERFORMANCE.md` for the arithmetic.
//!
//! # Batches
//! Candidates and rollouts are processed in batches that fit the device's largest storage
//! binding and buffer and its dispatch size; a large request is split, never refused. A
//! request that cannot be split (no TCM variant fits, a sector's tables larger than one
//! binding) fails with [`Error::Gpu`](crate::error::Error::Gpu) naming the limit.

//!
//! # Files
//! The evaluator is a plan and an engine: everything that can be decided without a device is
//! plain data (`abi`, `shape`, `source`, `plan`), and `evaluator.rs` only executes a plan.
//! - `adapters.rs`: the adapters, their report ([`AdapterReport`]) and the choice among them.
//! - `device.rs`: the opened device ([`GpuContext`]); the loop probe.
//! - `abi.rs`: the host twins of the WGSL structs and the bind group ([`BINDINGS`]).
//! - `shape.rs`: the kernel shape ([`KernelLayout`], [`TcmVariant`]): state layout,
//!   workgroup sizes and memory.
//! - `loop_cost.rs`: the loop counts of each kernel's units and the cut of a sector into
//!   dispatches within [`LOOP_BUDGET`].
//! - `source.rs`: the WGSL a pipeline is created from: the generated header and the modules
//!   under `shaders/` that its kernels use, joined in one order ([`PIPELINES`]).
//! - `tcm_tiles.rs`: the generated code of the register-tiled TCM kernel
//!   (`shaders/tcm_tiles.wgsl`).
//! - `tcm_panel.rs`: the panel kernel's block size and loop counts (`shaders/tcm_panel.wgsl`).
//! - `fit.rs`: which kernel shape fits the device, and the batch sizes its buffers allow.
//! - `plan.rs`: the dispatch plan of an evaluation (candidate and state batches, every
//!   dispatch and its descriptor), unit-tested without a device.
//! - `options.rs`: [`GpuOptions`] and the pipeline cache's folder.
//! - `pipelines.rs`: the pipelines of a kernel shape and the pipeline cache.
//! - `buffers.rs`: the device buffers, grown on demand, and their bind group.
//! - `uploads.rs`: a sector problem's tables and uniform, and its fingerprint.
//! - `evaluator.rs`: [`GpuEvaluator`]: builds the plan and executes it; `evaluator/readback.rs`:
//!   what it reads back (costs, feasibility, rollout details).
//! - `shader_report/`: the shader report (from naga's SPIR-V: instruction counts of each kernel
//!   shape with the rollout loop, peak live registers, and an H100 model of residency, bytes and
//!   the binding fraction of peak).

mod abi;
mod adapters;
mod buffers;
mod device;
mod evaluator;
mod fit;
mod loop_cost;
mod options;
mod pipelines;
mod plan;
pub mod shader_report;
mod shape;
mod source;
pub mod tcm_panel;
pub mod tcm_tiles;
mod uploads;

pub use abi::{BindingKind, CandState, ChunkUniform, SectorUniform, BINDINGS};
pub use adapters::{
    adapter_name_from_env, backends_from_env, check_env_choice, list_adapters, no_adapter_help,
    AdapterReport,
};
pub use device::{probe_loop, GpuContext, LOOP_PROBE_SOURCE};
pub use evaluator::{GpuEvaluator, RolloutDetail, Transfers};
pub use options::{default_pipeline_cache_dir, GpuOptions, PipelineCacheDir};
pub use shape::{Kernel, KernelLayout, TcmVariant};
pub use source::{Piece, PIPELINES};

/// The most landmarks per block of the panel kernel (its straight-line triangle pass has four
/// steps).
pub const PANEL_BLOCK: u32 = 4;

/// The most threads the register-tiled TCM kernel may use per rollout: each holds a 6 × 6
/// tile (36 registers) and its working values (about 90 registers in all), so 512 threads
/// stay within a 64 K-register multiprocessor.
pub const MAX_TILE_THREADS: u32 = 512;

/// Threads of a cooperative kernel: one workgroup scores one rollout (`init`, `tcm`).
pub const WORKGROUP_SIZE: u32 = 128;

/// Threads per workgroup of the one-thread-per-item kernels (`prepare`, `finish`, `tuo_*`).
pub const SINGLE_WORKGROUP_SIZE: u32 = 64;

/// The loop iterations per invocation per dispatch the host plans for.
///
/// llvmpipe stops every loop of an invocation after [`LLVMPIPE_LOOP_LIMIT`] iterations in
/// total. The budget is a quarter of that: the count of [`KernelLayout::unit_cost`] is exact
/// for the loops written in the shader, and the factor of four covers loops a compiler might
/// add (for instance by not unrolling a fixed-length loop that the count treats as one).
pub const LOOP_BUDGET: u64 = 16_384;

/// The budget on adapters that run loops to the end: large enough that a sector is one
/// dispatch, small enough that unit counts stay 32-bit.
const UNLIMITED_BUDGET: u64 = 1 << 31;

/// The total loop iterations after which llvmpipe (Mesa 22.x) silently ends every loop of an
/// invocation (`LP_MAX_TGSI_LOOP_ITERATIONS`).
pub const LLVMPIPE_LOOP_LIMIT: u64 = 65_535;

/// Loop iterations of one Philox4x32-10 call (its ten rounds).
const PHILOX_LOOP: u64 = 10;
