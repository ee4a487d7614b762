//! The GPU batch evaluator: `shaders/rollout.wgsl` through wgpu, in `f32` (MODEL.md §8-9).
//!
//! Built once per run ([`GpuEvaluator::new`]): instance, adapter, device, bind group and
//! pipeline layouts; the compute pipelines are compiled once per kernel shape
//! ([`KernelLayout`]: state dimension, cost, mode) and kept. Per sector the tables of
//! [`SectorProblem::f32`] are uploaded once; per CE iteration only the candidates go up and
//! their costs come back.
//!
//! # Kernels
//! - `prepare` (one thread per candidate): actuation `½ R Σ η²` and the feasibility of the
//!   nominal θ path.
//! - `init` (one workgroup per rollout): the rollout's start state; in sampled mode the truth
//!   `x̂ + L z`.
//! - `tcm` (one workgroup of [`WORKGROUP_SIZE`] threads per rollout): the covariance sits in
//!   workgroup memory during a dispatch and the threads share each rank-1 update; between
//!   dispatches it is stored in a global buffer. `tuo_expected`, `tuo_sampled` (one thread per
//!   rollout): TUO needs no covariance.
//! - `finish` (one thread per candidate): the mean over samples plus actuation.
//!
//! # The loop budget
//! Mesa's llvmpipe/lavapipe (22.x) keeps one loop counter per shader invocation and stops
//! *every* loop of that invocation once 65,535 iterations have run in total, silently. So the
//! steps of a sector are cut into units (the predict of a step, or one landmark's update) and
//! the units into dispatches, such that the worst case (every landmark visible at every step)
//! runs at most [`LOOP_BUDGET`] loop iterations per invocation per dispatch, on the adapters whose
//! driver cuts loops (detected at start-up with [`probe_loop`]; elsewhere a sector is one
//! dispatch). The count of each
//! kernel's loops is [`KernelLayout::unit_cost`]; see `docs/PERFORMANCE.md` for the arithmetic.
//!
//! # Batches
//! Candidates and rollouts are processed in batches that fit the device's largest storage
//! binding and buffer and its dispatch size; a large request is split, never refused. A
//! request that cannot be split (one rollout's covariance larger than the workgroup memory, a
//! sector's tables larger than one binding) fails with [`Error::Gpu`] naming the limit.

use std::collections::HashMap;
use std::fmt;
use std::hash::{Hash, Hasher};
use std::sync::{Arc, Mutex};

use bytemuck::{Pod, Zeroable};

use super::sector::SectorProblem;
use super::Evaluator;
use crate::config::{CostKind, RiskForm, RolloutMode};
use crate::error::{Error, Result};
use crate::model::orbit::POSE;
use crate::rng::{
    Stream, MAX_BLOCK, MAX_FIELD, PHILOX_M0, PHILOX_M1, PHILOX_W0, PHILOX_W1, TWO_M24,
};

/// The WGSL source of the rollout kernels, without its generated header.
pub const SHADER_SOURCE: &str = include_str!("../../shaders/rollout.wgsl");

/// The WGSL source of the register-tiled TCM kernel, joined after [`SHADER_SOURCE`] and the
/// generated tile code ([`super::gpu_tiles::source`]).
pub const TILES_SOURCE: &str = include_str!("../../shaders/tcm_tiles.wgsl");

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

/// Size of the uniform `Sector` in bytes.
const SECTOR_BYTES: u64 = std::mem::size_of::<SectorUniform>() as u64;
/// Size of the uniform `Chunk` in bytes.
const CHUNK_BYTES: u64 = std::mem::size_of::<ChunkUniform>() as u64;
/// Size of one `CandState` in bytes.
const CAND_BYTES: u64 = std::mem::size_of::<CandState>() as u64;

/// Host twin of WGSL `Sector` (`shaders/rollout.wgsl`): the per-sector constants, uploaded
/// once per sector. Offsets count `f32` entries of the `tables` buffer.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct SectorUniform {
    /// Filter steps in the sector.
    pub steps: u32,
    /// Steps per box.
    pub steps_per_box: u32,
    /// Boxes per sector (entries per candidate).
    pub boxes: u32,
    /// Rollouts per candidate (1 in expected mode).
    pub samples: u32,
    /// Philox key word 0 (low half of the seed).
    pub key_lo: u32,
    /// Philox key word 1 (high half of the seed).
    pub key_hi: u32,
    /// Global sector index.
    pub sector: u32,
    /// Work units of a rollout: `steps · (landmarks + 1)`.
    pub total_units: u32,
    /// Offset of the per-step φ columns of `F`.
    pub off_g: u32,
    /// Offset of the per-(step, landmark) bearing and range test.
    pub off_sight: u32,
    /// Offset of the per-(step, landmark, component) `H` rows.
    pub off_h: u32,
    /// Offset of the mean at the sector's start.
    pub off_x0: u32,
    /// Offset of the packed covariance at the sector's start.
    pub off_p0: u32,
    /// Offset of its packed Cholesky factor (sampled mode).
    pub off_chol: u32,
    /// How `finish` folds the samples: 0 mean, 1 CVaR, 2 chance (`src/eval/risk.rs`).
    pub risk: u32,
    /// Chance form: landmark-steps a sample must see.
    pub chance_threshold: u32,
    /// Filter step `δt`.
    pub dt: f32,
    /// Mean motion `n`.
    pub mean_motion: f32,
    /// `α`.
    pub alpha: f32,
    /// `β`.
    pub beta: f32,
    /// Sensor range.
    pub range: f32,
    /// Half field of view in azimuth (rad).
    pub half_az: f32,
    /// Half field of view in elevation (rad).
    pub half_el: f32,
    /// Boresight offset `ψ0` (rad).
    pub psi0: f32,
    /// Largest `|θ|` (rad).
    pub theta_max: f32,
    /// Sensor rate at the sector's start.
    pub omega0: f32,
    /// θ of the mean at the sector's start.
    pub theta0: f32,
    /// Actuation weight `R`.
    pub actuation_weight: f32,
    /// `i_H` (w unused).
    pub i_h: [f32; 4],
    /// `j_H` (w unused).
    pub j_h: [f32; 4],
    /// `k_H` (w unused).
    pub k_h: [f32; 4],
    /// `Q` on `x, y, z, φ`.
    pub q_lo: [f32; 4],
    /// `Q` on `θ` (x; rest unused).
    pub q_hi: [f32; 4],
    /// Process noise σ on `x, y, z, φ`.
    pub q_sigma_lo: [f32; 4],
    /// Process noise σ on `θ` (x; rest unused).
    pub q_sigma_hi: [f32; 4],
    /// Measurement noise variances on `r, a, e` (w unused).
    pub r: [f32; 4],
    /// Measurement noise σ on `r, a, e` (w unused).
    pub r_sigma: [f32; 4],
    /// CVaR: how many of the worst samples `finish` averages.
    pub cvar_worst: u32,
    /// Padding.
    pub pad0: u32,
    /// Padding.
    pub pad1: u32,
    /// Padding.
    pub pad2: u32,
}

/// Host twin of WGSL `Chunk`: what one dispatch covers. One entry per dispatch, at a dynamic
/// offset of the chunk buffer.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct ChunkUniform {
    /// CE iteration (a key of the random numbers).
    pub iteration: u32,
    /// Index, among the evaluation's candidates, of the batch's first candidate.
    pub cand_base: u32,
    /// Candidates in the batch.
    pub candidates: u32,
    /// Batch-local index of the rollout in state slot 0.
    pub first_rollout: u32,
    /// Rollouts in the state buffer.
    pub rollouts: u32,
    /// First unit (step, rollout or step unit, by kernel).
    pub begin: u32,
    /// One past the last unit.
    pub end: u32,
    /// `finish`: the candidate of thread 0.
    pub cand_first: u32,
}

/// Host twin of WGSL `CandState`: per-candidate sums kept on the device during an evaluation.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Pod, Zeroable)]
pub struct CandState {
    /// Sensor rate of the nominal θ path.
    pub omega: f32,
    /// Nominal θ.
    pub theta: f32,
    /// `Σ η²` over the steps so far.
    pub sum: f32,
    /// 1 while θ stayed within ±θ_max.
    pub feasible: u32,
    /// Sum of the terminal costs of the samples folded so far.
    pub total: f32,
    /// Sum of their observed landmark-steps.
    pub observed: f32,
    /// `½ R Σ η²`.
    pub act: f32,
    /// Padding.
    pub pad: u32,
}

fn div_ceil(a: u64, b: u64) -> u64 {
    a.div_ceil(b)
}

/// Where a TCM rollout keeps its covariance during a dispatch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TcmVariant {
    /// In registers, one 6 × 6 tile per thread (`shaders/tcm_tiles.wgsl`): the fast kernel,
    /// up to [`MAX_TILE_THREADS`] tiles.
    Tiles,
    /// In workgroup memory (`tcm` in `shaders/rollout.wgsl`): the first kernel, kept for
    /// comparison; up to the adapter's workgroup storage.
    Workgroup,
    /// In the rollout's state slot in device memory, shared through storage barriers: any
    /// state dimension.
    Global,
}

impl TcmVariant {
    /// Every variant, fastest first.
    pub const ALL: [TcmVariant; 3] = [TcmVariant::Tiles, TcmVariant::Workgroup, TcmVariant::Global];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            TcmVariant::Tiles => "tiles",
            TcmVariant::Workgroup => "workgroup",
            TcmVariant::Global => "global",
        }
    }
}

impl fmt::Display for TcmVariant {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(self.name())
    }
}

impl std::str::FromStr for TcmVariant {
    type Err = String;

    fn from_str(s: &str) -> std::result::Result<Self, String> {
        TcmVariant::ALL
            .into_iter()
            .find(|v| v.name() == s)
            .ok_or_else(|| format!("unknown TCM kernel `{s}`; allowed: tiles, workgroup, global"))
    }
}

/// The shape a set of pipelines is compiled for: the generated WGSL header's constants and the
/// per-rollout state layout derive from it.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct KernelLayout {
    /// State dimension `5 + 3Ñ`.
    pub n: u32,
    /// Mapped landmarks `Ñ`.
    pub landmarks: u32,
    /// Cost function.
    pub cost: CostKind,
    /// Rollout mode.
    pub mode: RolloutMode,
    /// Where a TCM rollout keeps its covariance (TUO: unused, [`TcmVariant::Workgroup`]).
    pub variant: TcmVariant,
}

impl Hash for KernelLayout {
    fn hash<H: Hasher>(&self, h: &mut H) {
        (
            self.n,
            self.landmarks,
            self.cost as u8,
            self.mode as u8,
            self.variant,
        )
            .hash(h);
    }
}

/// Which kernel a loop count is for.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Kernel {
    /// Actuation and feasibility; a unit is a step.
    Prepare,
    /// A rollout's start state; not chunked.
    Init,
    /// The rollout kernel of the layout's cost and mode; a unit is a predict or a landmark.
    Rollout,
    /// The sample means; a unit is a rollout.
    Finish,
}

impl KernelLayout {
    /// The layout of a sector problem, with the TCM covariance in workgroup memory (see
    /// [`KernelLayout::with_variant`]).
    pub fn of(problem: &SectorProblem) -> Self {
        let d = &problem.f32;
        KernelLayout {
            n: d.n as u32,
            landmarks: d.landmarks as u32,
            cost: problem.cost,
            mode: problem.mode,
            variant: TcmVariant::Workgroup,
        }
    }

    /// The same layout with the TCM covariance kept as `variant` says (TUO layouts keep
    /// [`TcmVariant::Workgroup`]: they have no covariance).
    pub fn with_variant(self, variant: TcmVariant) -> Self {
        KernelLayout {
            variant: if self.tcm() {
                variant
            } else {
                TcmVariant::Workgroup
            },
            ..self
        }
    }

    fn tiles(&self) -> bool {
        self.tcm() && self.variant == TcmVariant::Tiles
    }

    /// Tiles per side `S` of the padded covariance (register-tiled kernel): `6S ≥ n + 1`.
    pub fn tiles_per_side(&self) -> u32 {
        (self.n + 1).div_ceil(super::gpu_tiles::TILE)
    }

    /// Padded state dimension `NP = 6S` of the register-tiled kernel.
    pub fn padded(&self) -> u32 {
        super::gpu_tiles::TILE * self.tiles_per_side()
    }

    /// Tiles of the padded lower triangle, `S(S+1)/2`: one per thread.
    pub fn tile_count(&self) -> u32 {
        let s = self.tiles_per_side();
        s * (s + 1) / 2
    }

    /// Threads per rollout of the rollout kernel: the tiles or the padded rows, whichever is
    /// more, in whole warps of 32 (register-tiled), else [`WORKGROUP_SIZE`].
    pub fn rollout_threads(&self) -> u32 {
        if self.tiles() {
            self.tile_count().max(self.padded()).div_ceil(32) * 32
        } else {
            WORKGROUP_SIZE
        }
    }

    /// The thread of the register-tiled kernel that runs the scalar chain of each update: the
    /// first that forms no gain row when there is one, else thread 0.
    pub fn chain_thread(&self) -> u32 {
        if self.rollout_threads() > self.padded() {
            self.padded()
        } else {
            0
        }
    }

    fn tcm(&self) -> bool {
        self.cost == CostKind::Tcm
    }

    fn sampled(&self) -> bool {
        self.mode == RolloutMode::Sampled
    }

    /// `n(n+1)/2`.
    pub fn packed(&self) -> u32 {
        self.n * (self.n + 1) / 2
    }

    /// Entries of the workgroup covariance `wp` (1 when unused).
    pub fn p_wg(&self) -> u32 {
        if self.tcm() && self.variant == TcmVariant::Workgroup {
            self.packed()
        } else {
            1
        }
    }

    /// Entries of the workgroup gain directions `wb`: `b_0, b_1, b_2` (TCM), or the init's
    /// normals (sampled TUO); 1 when unused.
    pub fn b_wg(&self) -> u32 {
        if self.tcm() && !self.tiles() {
            3 * self.n
        } else if self.sampled() {
            self.n
        } else {
            1
        }
    }

    /// Entries of the workgroup EKF mean `wx` (the pose's 5 when unused: the shader indexes
    /// the pose entries with constants).
    pub fn x_wg(&self) -> u32 {
        if self.tcm() && self.sampled() {
            self.n
        } else {
            POSE as u32
        }
    }

    /// Offset of `P` in a rollout's state slot (after the 4-word header).
    pub fn off_p(&self) -> u32 {
        4
    }

    /// Offset of the EKF mean in a state slot.
    pub fn off_x(&self) -> u32 {
        self.off_p() + if self.tcm() { self.packed() } else { 0 }
    }

    /// Offset of the truth in a state slot.
    pub fn off_truth(&self) -> u32 {
        self.off_x()
            + if self.tcm() && self.sampled() {
                self.n
            } else {
                0
            }
    }

    /// `f32` entries of one rollout's state slot (a multiple of 4).
    pub fn stride(&self) -> u32 {
        let end = self.off_truth() + if self.sampled() { self.n } else { 0 };
        end.div_ceil(4) * 4
    }

    /// Work units per step: the predict and one per landmark.
    pub fn units_per_step(&self) -> u32 {
        self.landmarks + 1
    }

    /// Workgroup memory of the cooperative kernels in bytes: the arrays `wp`, `wb`, `wx`, the
    /// small arrays (`wh` 24, `wnu` 4, `wg` 4, `wz` 4, `wt` 8), a scalar and `whead` (16 bytes,
    /// with up to 12 of alignment).
    pub fn workgroup_bytes(&self) -> u64 {
        self.tile_workgroup_bytes()
            + 4 * (u64::from(self.p_wg())
                + u64::from(self.b_wg())
                + u64::from(self.x_wg())
                + 24
                + 4
                + 4
                + 4
                + 8
                + 1)
            + 16
            + 12
    }

    /// Workgroup memory of the register-tiled kernel's own arrays (0 for the other variants):
    /// `wcol` (8 columns of `NP`), `wbt` (`NP` × vec4) and `wcoef` (8).
    pub fn tile_workgroup_bytes(&self) -> u64 {
        if self.tiles() {
            4 * u64::from(self.wcol_wg()) + 16 * u64::from(self.padded()) + 4 * 8
        } else {
            0
        }
    }

    /// Entries of the register-tiled kernel's column array `wcol` (1 when unused).
    pub fn wcol_wg(&self) -> u32 {
        if self.tiles() {
            8 * self.padded()
        } else {
            1
        }
    }

    /// Worst-case loop iterations of one invocation of `kernel` for one unit of each kind,
    /// `(predict unit, landmark unit)`, every landmark taken as visible. For [`Kernel::Init`] the
    /// whole kernel is the first entry; for `Prepare` and `Finish` a unit is one iteration.
    ///
    /// Counted per loop of `shaders/rollout.wgsl`, each inner loop fully (`W` threads, `⌈n/W⌉`
    /// rows per thread, `⌈n(n+1)/2 / W⌉` packed entries per thread):
    /// - `tcm` predict unit: the unit loop (1); sampled: two Philox calls (2·10); thread 0's
    ///   position block and `Q` loops (6 + 4); the row loop with its 3-column inner loop
    ///   (`⌈(n−3)/W⌉·4`).
    /// - `tcm` landmark unit: the unit loop (1); sampled: three Philox calls for the noise
    ///   (30) and `linearise`'s component loop (3); `b_c = P h_cᵀ` (`⌈n/W⌉·(1+8)`); five
    ///   `dot8` and the last `s` (`6·8`); the two corrections of `b_1, b_2` (`2⌈n/W⌉`); the
    ///   triangle pass (`⌈n(n+1)/2 / W⌉`); sampled the mean (`⌈n/W⌉`).
    /// - `tuo_expected`: 1 per unit; `tuo_sampled`: predict 1 + two Philox calls, landmark 1.
    /// - `init`: the copies of `P` (and `x`), the normals (`⌈⌈n/4⌉/W⌉·(10+4)`), the truth
    ///   (`⌈n/W⌉·(1+n)`).
    pub fn unit_cost(&self, kernel: Kernel) -> (u64, u64) {
        let w = u64::from(WORKGROUP_SIZE);
        let n = u64::from(self.n);
        let np = u64::from(self.packed());
        let rows_n = div_ceil(n, w);
        let sampled = self.sampled();
        match kernel {
            Kernel::Prepare | Kernel::Finish => (1, 1),
            Kernel::Init => {
                let mut c = 0;
                if self.tcm() {
                    c += div_ceil(np, w) + if sampled { rows_n } else { 0 };
                }
                if sampled {
                    c += div_ceil(div_ceil(n, 4), w) * (PHILOX_LOOP + 4) + rows_n * (1 + n);
                }
                (c, 0)
            }
            Kernel::Rollout => match (self.cost, self.mode) {
                (CostKind::Tcm, _) if self.tiles() => {
                    // Straight-line tile, gain and chain code: only the unit loop, and in
                    // sampled mode thread 0's Philox rounds and `linearise`'s loop.
                    let noise = if sampled { 2 * PHILOX_LOOP } else { 0 };
                    let measure = if sampled { 3 * PHILOX_LOOP + 3 } else { 0 };
                    (1 + noise, 1 + measure)
                }
                (CostKind::Tcm, _) => {
                    let noise = if sampled { 2 * PHILOX_LOOP } else { 0 };
                    let predict = 1 + noise + 10 + div_ceil(n.saturating_sub(3), w) * 4;
                    let measure = if sampled { 3 * PHILOX_LOOP + 3 } else { 0 };
                    let update = rows_n * 9
                        + 6 * 8
                        + 2 * rows_n
                        + div_ceil(np, w)
                        + if sampled { rows_n } else { 0 };
                    (predict, 1 + measure + update)
                }
                (CostKind::Tuo, RolloutMode::Expected) => (1, 1),
                (CostKind::Tuo, RolloutMode::Sampled) => (1 + 2 * PHILOX_LOOP, 1),
            },
        }
    }

    /// Loop iterations of one dispatch of `kernel` outside its units: loading and storing the
    /// rollout's state and the terminal trace (`tcm`).
    pub fn fixed_cost(&self, kernel: Kernel) -> u64 {
        let w = u64::from(WORKGROUP_SIZE);
        match (kernel, self.cost) {
            (Kernel::Rollout, CostKind::Tcm) if self.tiles() => {
                // The tile-assignment loop, the mean's copies (sampled) and the trace.
                let n = u64::from(self.n);
                let w = u64::from(self.rollout_threads());
                u64::from(self.tiles_per_side())
                    + if self.sampled() {
                        2 * div_ceil(n, w)
                    } else {
                        0
                    }
                    + n
            }
            (Kernel::Rollout, CostKind::Tcm) if self.variant == TcmVariant::Global => {
                let n = u64::from(self.n);
                (if self.sampled() {
                    2 * div_ceil(n, w)
                } else {
                    0
                }) + n
            }
            (Kernel::Rollout, CostKind::Tcm) => {
                let n = u64::from(self.n);
                let io = 2 * div_ceil(u64::from(self.packed()), w)
                    + if self.sampled() {
                        2 * div_ceil(n, w)
                    } else {
                        0
                    };
                io + n
            }
            _ => 0,
        }
    }

    /// Cuts `total` units of `kernel` into dispatches `[begin, end)` within [`LOOP_BUDGET`].
    /// Rollout units are cut at step boundaries when a whole step fits the budget.
    pub fn chunks(&self, kernel: Kernel, total: u64) -> Result<Vec<(u32, u32)>> {
        self.chunks_within(kernel, total, LOOP_BUDGET)
    }

    /// [`KernelLayout::chunks`] within `budget` loop iterations per invocation and dispatch.
    pub fn chunks_within(
        &self,
        kernel: Kernel,
        total: u64,
        budget: u64,
    ) -> Result<Vec<(u32, u32)>> {
        let room = budget.saturating_sub(self.fixed_cost(kernel));
        let (predict, landmark) = self.unit_cost(kernel);
        let ups = u64::from(self.units_per_step());
        let step = predict + landmark * u64::from(self.landmarks);
        let per_chunk = if kernel == Kernel::Rollout && step <= room {
            (room / step) * ups
        } else {
            room / predict.max(landmark)
        };
        if per_chunk == 0 {
            return Err(Error::Gpu(format!(
                "one work unit of the {:?} kernel needs {} loop iterations, more than the per-dispatch loop budget of {budget} \
                 (state dimension {}): the covariance is too large for this evaluator",
                kernel,
                predict.max(landmark) + self.fixed_cost(kernel),
                self.n
            )));
        }
        let mut out = Vec::new();
        let mut begin = 0;
        while begin < total {
            let end = (begin + per_chunk).min(total);
            out.push((begin as u32, end as u32));
            begin = end;
        }
        Ok(out)
    }

    /// The WGSL header generated for this layout: every constant the shader shares with the
    /// host, from the Rust constants that define it.
    pub fn header(&self) -> String {
        let pi = std::f32::consts::PI;
        let consts: Vec<(&str, String)> = vec![
            ("WG", format!("{WORKGROUP_SIZE}u")),
            ("WG1", format!("{SINGLE_WORKGROUP_SIZE}u")),
            ("N", format!("{}u", self.n)),
            ("NL", format!("{}u", self.landmarks)),
            ("POSE", format!("{POSE}u")),
            ("PACKED", format!("{}u", self.packed())),
            ("P_WG", format!("{}u", self.p_wg())),
            ("B_WG", format!("{}u", self.b_wg())),
            ("X_WG", format!("{}u", self.x_wg())),
            ("STRIDE", format!("{}u", self.stride())),
            ("OFF_P", format!("{}u", self.off_p())),
            ("OFF_X", format!("{}u", self.off_x())),
            ("OFF_TRUTH", format!("{}u", self.off_truth())),
            ("UNITS", format!("{}u", self.units_per_step())),
            ("TCM", format!("{}", self.tcm())),
            ("SAMPLED", format!("{}", self.sampled())),
            (
                "P_GLOBAL",
                format!("{}", self.tcm() && self.variant == TcmVariant::Global),
            ),
            ("TILE", format!("{}u", super::gpu_tiles::TILE)),
            ("TS", format!("{}u", self.tiles_per_side())),
            ("NP", format!("{}u", self.padded())),
            ("TILES", format!("{}u", self.tile_count())),
            ("WGT", format!("{}u", self.rollout_threads())),
            ("CHAIN_T", format!("{}u", self.chain_thread())),
            ("WCOL_WG", format!("{}u", self.wcol_wg())),
            ("MAX_FIELD", format!("{MAX_FIELD}u")),
            ("MAX_BLOCK", format!("{MAX_BLOCK}u")),
            ("STREAM_STEP", format!("{}u", Stream::RolloutStep as u32)),
            ("STREAM_INIT", format!("{}u", Stream::RolloutInit as u32)),
            ("PHILOX_M0", format!("{PHILOX_M0:#x}u")),
            ("PHILOX_M1", format!("{PHILOX_M1:#x}u")),
            ("PHILOX_W0", format!("{PHILOX_W0:#x}u")),
            ("PHILOX_W1", format!("{PHILOX_W1:#x}u")),
            ("PI_F32", f32_literal(pi)),
            ("TAU_F32", f32_literal(pi + pi)),
            ("TWO_M24", f32_literal(TWO_M24)),
            ("F32_INF_BITS", format!("{:#x}u", f32::INFINITY.to_bits())),
        ];
        let mut s = String::from("// Generated by ceslam::eval::gpu::KernelLayout::header.\n");
        for (name, value) in consts {
            s.push_str(&format!("const {name} = {value};\n"));
        }
        s
    }

    /// The complete WGSL module: header and [`SHADER_SOURCE`], and for the register-tiled
    /// kernel the generated tile code and [`TILES_SOURCE`].
    pub fn source(&self) -> String {
        if self.tiles() {
            format!(
                "{}\n{SHADER_SOURCE}\n{}\n{TILES_SOURCE}",
                self.header(),
                super::gpu_tiles::source()
            )
        } else {
            format!("{}\n{SHADER_SOURCE}", self.header())
        }
    }

    /// Name of the rollout entry point of this layout.
    pub fn rollout_entry(&self) -> &'static str {
        match (self.cost, self.mode) {
            (CostKind::Tcm, _) if self.tiles() => "tcm_tiles",
            (CostKind::Tcm, _) => "tcm",
            (CostKind::Tuo, RolloutMode::Expected) => "tuo_expected",
            (CostKind::Tuo, RolloutMode::Sampled) => "tuo_sampled",
        }
    }
}

/// A WGSL `f32` literal that parses back to exactly `x` (Rust's shortest round-trip form;
/// `tests/gpu_layout.rs` checks the bits naga reads).
fn f32_literal(x: f32) -> String {
    format!("{x:e}f")
}

/// How [`GpuEvaluator::new`] picks and uses a device.
#[derive(Clone, Debug, Default)]
pub struct GpuOptions {
    /// Accept software (CPU) adapters such as lavapipe. Off, only hardware adapters are used
    /// (the CLI's `auto` backend); on, a software adapter is taken when no hardware one is
    /// available (`--backend gpu`).
    pub allow_software: bool,
    /// An upper bound, in bytes, on each per-candidate and per-rollout buffer, below the
    /// device's own limits. Smaller values force more batches (tests use it).
    pub max_buffer_bytes: Option<u64>,
    /// The TCM kernel variant; `None` picks the register-tiled kernel where it fits the
    /// adapter and the device-memory one elsewhere ([`GpuEvaluator::layout`]).
    pub tcm: Option<TcmVariant>,
    /// Create shader modules with wgpu's runtime checks (index clamps, loop counters) also
    /// where they are provably unnecessary. Off, modules are created trusted except on GL,
    /// where unchecked modules gave wrong numbers.
    pub checked: bool,
}

/// One adapter as `ceslam adapters` lists it, with the limits this evaluator relies on.
#[derive(Clone, Debug, PartialEq)]
pub struct AdapterReport {
    /// Adapter name.
    pub name: String,
    /// Backend (Vulkan, Metal, Dx12, Gl).
    pub backend: String,
    /// Device type (DiscreteGpu, IntegratedGpu, VirtualGpu, Cpu, Other).
    pub device_type: String,
    /// Driver name.
    pub driver: String,
    /// Driver version information.
    pub driver_info: String,
    /// A software (CPU) implementation, used only with `--backend gpu`.
    pub software: bool,
    /// Whether it runs compute shaders.
    pub compute: bool,
    /// `max_compute_workgroup_storage_size`: bounds the covariance a TCM rollout keeps on chip.
    pub max_compute_workgroup_storage_size: u32,
    /// `max_compute_invocations_per_workgroup` (needs at least [`WORKGROUP_SIZE`]).
    pub max_compute_invocations_per_workgroup: u32,
    /// `max_compute_workgroup_size_x` (needs at least [`WORKGROUP_SIZE`]).
    pub max_compute_workgroup_size_x: u32,
    /// `max_compute_workgroups_per_dimension`: rollouts per dispatch.
    pub max_compute_workgroups_per_dimension: u32,
    /// `max_storage_buffer_binding_size`: bounds a batch's state and a sector's tables.
    pub max_storage_buffer_binding_size: u64,
    /// `max_buffer_size`.
    pub max_buffer_size: u64,
    /// `max_storage_buffers_per_shader_stage` (needs 5).
    pub max_storage_buffers_per_shader_stage: u32,
    /// `min_uniform_buffer_offset_alignment`: the stride of the per-dispatch descriptors.
    pub min_uniform_buffer_offset_alignment: u32,
    /// The largest landmark count the register-tiled TCM kernel takes (threads per
    /// workgroup and workgroup memory); larger maps run on the device-memory kernel.
    pub max_tcm_landmarks: u32,
    /// `None` if the evaluator can use it; else why not.
    pub unusable: Option<String>,
}

impl fmt::Display for AdapterReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = if self.software { " (software)" } else { "" };
        writeln!(
            f,
            "{} [{}, {}{}]",
            self.name, self.backend, self.device_type, kind
        )?;
        writeln!(f, "  driver: {} {}", self.driver, self.driver_info)?;
        writeln!(
            f,
            "  compute shaders: {}",
            if self.compute { "yes" } else { "no" }
        )?;
        writeln!(
            f,
            "  max_compute_workgroup_storage_size: {} B (register-tiled TCM kernel up to {} landmarks, device-memory kernel beyond)",
            self.max_compute_workgroup_storage_size, self.max_tcm_landmarks
        )?;
        writeln!(
            f,
            "  max_compute_invocations_per_workgroup: {}",
            self.max_compute_invocations_per_workgroup
        )?;
        writeln!(
            f,
            "  max_compute_workgroup_size_x: {}",
            self.max_compute_workgroup_size_x
        )?;
        writeln!(
            f,
            "  max_compute_workgroups_per_dimension: {}",
            self.max_compute_workgroups_per_dimension
        )?;
        writeln!(
            f,
            "  max_storage_buffer_binding_size: {} B",
            self.max_storage_buffer_binding_size
        )?;
        writeln!(f, "  max_buffer_size: {} B", self.max_buffer_size)?;
        writeln!(
            f,
            "  max_storage_buffers_per_shader_stage: {}",
            self.max_storage_buffers_per_shader_stage
        )?;
        writeln!(
            f,
            "  min_uniform_buffer_offset_alignment: {} B",
            self.min_uniform_buffer_offset_alignment
        )?;
        match &self.unusable {
            None => write!(f, "  usable: yes"),
            Some(why) => write!(f, "  usable: no ({why})"),
        }
    }
}

/// Storage buffers the kernels bind.
const STORAGE_BINDINGS: u32 = 5;

/// Why the evaluator cannot use an adapter, if it cannot.
fn unusable(adapter: &wgpu::Adapter) -> Option<String> {
    let l = adapter.limits();
    let compute = adapter
        .get_downlevel_capabilities()
        .flags
        .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS);
    if !compute {
        return Some("no compute shaders".into());
    }
    if l.max_compute_invocations_per_workgroup < WORKGROUP_SIZE {
        return Some(format!(
            "max_compute_invocations_per_workgroup {} < {WORKGROUP_SIZE}",
            l.max_compute_invocations_per_workgroup
        ));
    }
    if l.max_compute_workgroup_size_x < WORKGROUP_SIZE {
        return Some(format!(
            "max_compute_workgroup_size_x {} < {WORKGROUP_SIZE}",
            l.max_compute_workgroup_size_x
        ));
    }
    if l.max_storage_buffers_per_shader_stage < STORAGE_BINDINGS {
        return Some(format!(
            "max_storage_buffers_per_shader_stage {} < {STORAGE_BINDINGS}",
            l.max_storage_buffers_per_shader_stage
        ));
    }
    None
}

fn report(adapter: &wgpu::Adapter) -> AdapterReport {
    let info = adapter.get_info();
    let l = adapter.limits();
    let compute = adapter
        .get_downlevel_capabilities()
        .flags
        .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS);
    let mut max_tcm_landmarks = 0;
    for landmarks in 0..=1000u32 {
        let layout = KernelLayout {
            n: POSE as u32 + 3 * landmarks,
            landmarks,
            cost: CostKind::Tcm,
            mode: RolloutMode::Sampled,
            variant: TcmVariant::Tiles,
        };
        let most = l
            .max_compute_invocations_per_workgroup
            .min(l.max_compute_workgroup_size_x)
            .min(MAX_TILE_THREADS);
        if layout.rollout_threads() > most {
            break;
        }
        if layout.workgroup_bytes() > u64::from(l.max_compute_workgroup_storage_size) {
            break;
        }
        max_tcm_landmarks = landmarks;
    }
    AdapterReport {
        name: info.name.clone(),
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: info.driver.clone(),
        driver_info: info.driver_info.clone(),
        software: info.device_type == wgpu::DeviceType::Cpu,
        compute,
        max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
        max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
        max_compute_workgroup_size_x: l.max_compute_workgroup_size_x,
        max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
        max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
        max_buffer_size: l.max_buffer_size,
        max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
        min_uniform_buffer_offset_alignment: l.min_uniform_buffer_offset_alignment,
        max_tcm_landmarks,
        unusable: unusable(adapter),
    }
}

/// The wgpu instance over the backends `WGPU_BACKEND` names, or the primary ones (Vulkan, Metal,
/// DX12) when it is unset: GL only on request, since it is slow here and its EGL start-up
/// prints warnings on machines without a display.
fn instance() -> (wgpu::Instance, wgpu::Backends) {
    let backends = wgpu::Backends::from_env().unwrap_or(wgpu::Backends::PRIMARY);
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    desc.flags = wgpu::InstanceFlags::from_build_config().with_env();
    (wgpu::Instance::new(desc), backends)
}

/// Every adapter of the backends `WGPU_BACKEND` allows (the primary ones when unset), for
/// `ceslam adapters`.
pub fn list_adapters() -> Vec<AdapterReport> {
    let (instance, backends) = instance();
    pollster::block_on(instance.enumerate_adapters(backends))
        .iter()
        .map(report)
        .collect()
}

fn preference(info: &wgpu::AdapterInfo) -> (u8, u8) {
    let device = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    };
    let backend = match info.backend {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        _ => 1,
    };
    (device, backend)
}

fn one_line(a: &wgpu::Adapter) -> String {
    let i = a.get_info();
    format!("{} ({:?}, {:?})", i.name, i.backend, i.device_type)
}

/// Picks the adapter: those of `WGPU_BACKEND`'s backends whose name contains
/// `WGPU_ADAPTER_NAME` (case-insensitive; any when unset), software ones only with
/// `allow_software`, hardware before software, discrete before integrated, native APIs before GL.
fn select_adapter(options: &GpuOptions) -> Result<(wgpu::Instance, wgpu::Adapter)> {
    let (instance, backends) = instance();
    let adapters = pollster::block_on(instance.enumerate_adapters(backends));
    let found = || adapters.iter().map(one_line).collect::<Vec<_>>().join("; ");
    if adapters.is_empty() {
        return Err(Error::Gpu(format!(
            "no adapter found on the backends {backends:?} (set WGPU_BACKEND to choose others)"
        )));
    }
    let wanted = std::env::var("WGPU_ADAPTER_NAME")
        .ok()
        .map(|s| s.to_lowercase());
    let mut pool: Vec<&wgpu::Adapter> = adapters
        .iter()
        .filter(|a| {
            wanted
                .as_ref()
                .is_none_or(|w| a.get_info().name.to_lowercase().contains(w))
        })
        .collect();
    if let Some(w) = &wanted {
        if pool.is_empty() {
            return Err(Error::Gpu(format!(
                "WGPU_ADAPTER_NAME=\"{w}\" matches no adapter; found: {}",
                found()
            )));
        }
    }
    if !options.allow_software {
        pool.retain(|a| a.get_info().device_type != wgpu::DeviceType::Cpu);
        if pool.is_empty() {
            return Err(Error::Gpu(format!(
                "no hardware GPU adapter (found: {}); the automatic choice never uses a software adapter: \
                 choose `--backend gpu` to accept one, or `--backend cpu`",
                found()
            )));
        }
    }
    let reasons: Vec<String> = pool
        .iter()
        .filter_map(|a| unusable(a).map(|why| format!("{}: {why}", one_line(a))))
        .collect();
    pool.retain(|a| unusable(a).is_none());
    pool.sort_by_key(|a| preference(&a.get_info()));
    match pool.first() {
        Some(a) => {
            let a = (*a).clone();
            Ok((instance, a))
        }
        None => Err(Error::Gpu(format!(
            "no usable adapter: {}",
            reasons.join("; ")
        ))),
    }
}

/// An adapter, its device and queue, and the validation errors the device reported.
pub struct GpuContext {
    _instance: wgpu::Instance,
    /// The adapter.
    pub adapter: wgpu::Adapter,
    /// The device, created with the adapter's own limits.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    info: wgpu::AdapterInfo,
    errors: Arc<Mutex<Vec<String>>>,
}

impl GpuContext {
    /// Selects an adapter (see [`GpuOptions`], `WGPU_BACKEND`, `WGPU_ADAPTER_NAME`) and opens a
    /// device with all of its limits.
    pub fn new(options: &GpuOptions) -> Result<Self> {
        let (instance, adapter) = select_adapter(options)?;
        let desc = wgpu::DeviceDescriptor {
            label: Some("ceslam rollouts"),
            required_features: wgpu::Features::empty(),
            required_limits: adapter.limits(),
            memory_hints: wgpu::MemoryHints::Performance,
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc)).map_err(|e| {
            Error::Gpu(format!(
                "cannot open a device on {}: {e}",
                one_line(&adapter)
            ))
        })?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            sink.lock().expect("error sink").push(e.to_string());
        }));
        let info = adapter.get_info();
        Ok(GpuContext {
            _instance: instance,
            adapter,
            device,
            queue,
            info,
            errors,
        })
    }

    /// The adapter's description.
    pub fn info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// One line naming backend, adapter and driver.
    pub fn describe(&self) -> String {
        let i = &self.info;
        let driver = [i.driver.as_str(), i.driver_info.as_str()]
            .iter()
            .filter(|s| !s.is_empty())
            .copied()
            .collect::<Vec<_>>()
            .join(" ");
        format!(
            "{:?}: {} ({:?}{})",
            i.backend,
            i.name,
            i.device_type,
            if driver.is_empty() {
                String::new()
            } else {
                format!(", {driver}")
            }
        )
    }

    fn check(&self, what: &str) -> Result<()> {
        let mut errors = self.errors.lock().expect("error sink");
        if errors.is_empty() {
            Ok(())
        } else {
            let all = errors.drain(..).collect::<Vec<_>>().join("; ");
            Err(Error::Gpu(format!("{what}: {all}")))
        }
    }
}

/// The pipelines of one [`KernelLayout`].
struct Kernels {
    prepare: wgpu::ComputePipeline,
    init: wgpu::ComputePipeline,
    rollout: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
}

/// A buffer that grows on demand.
struct Grow {
    buffer: wgpu::Buffer,
    usage: wgpu::BufferUsages,
    label: &'static str,
}

impl Grow {
    fn new(device: &wgpu::Device, label: &'static str, usage: wgpu::BufferUsages) -> Self {
        Grow {
            buffer: device.create_buffer(&wgpu::BufferDescriptor {
                label: Some(label),
                size: 256,
                usage,
                mapped_at_creation: false,
            }),
            usage,
            label,
        }
    }

    /// Makes room for `bytes`; true if the buffer was replaced.
    fn ensure(&mut self, device: &wgpu::Device, bytes: u64) -> bool {
        let bytes = bytes.max(16).div_ceil(16) * 16;
        if self.buffer.size() >= bytes {
            return false;
        }
        self.buffer = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some(self.label),
            size: bytes,
            usage: self.usage,
            mapped_at_creation: false,
        });
        true
    }
}

/// The current sector's uploaded state.
struct SectorState {
    fingerprint: u64,
    layout: KernelLayout,
    uniform: SectorUniform,
}

/// One dispatch of an evaluation.
struct Op {
    kernel: Kernel,
    chunk: ChunkUniform,
    groups: u32,
}

/// One rollout's result, for tests and diagnostics ([`GpuEvaluator::rollout_details`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutDetail {
    /// Terminal cost: `trace(P)` (TCM) or minus the landmark-steps seen (TUO).
    pub terminal: f32,
    /// Landmark-steps seen.
    pub seen: u32,
    /// The final packed covariance (TCM), else empty.
    pub p: Vec<f32>,
}

/// The wgpu evaluator (see the module docs).
pub struct GpuEvaluator {
    ctx: GpuContext,
    options: GpuOptions,
    bind_layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
    kernels: HashMap<KernelLayout, Kernels>,
    sector: Option<SectorState>,
    sector_buf: wgpu::Buffer,
    chunks: Grow,
    tables: Grow,
    eta: Grow,
    cand: Grow,
    state: Grow,
    costs: Grow,
    /// CVaR: the batch's terminal costs, one per rollout.
    terminals: Grow,
    readback: Grow,
    bind_group: Option<wgpu::BindGroup>,
    chunk_stride: u64,
    loop_budget: u64,
}

impl GpuEvaluator {
    /// Opens a device as [`GpuContext::new`] does and builds the evaluator on it.
    pub fn new(options: GpuOptions) -> Result<Self> {
        let ctx = GpuContext::new(&options)?;
        Self::with_context(ctx, options)
    }

    /// Builds the evaluator on an existing context.
    pub fn with_context(ctx: GpuContext, options: GpuOptions) -> Result<Self> {
        if let Some(why) = unusable(&ctx.adapter) {
            return Err(Error::Gpu(format!(
                "{} cannot run the rollout kernels: {why}",
                ctx.describe()
            )));
        }
        let device = &ctx.device;
        let storage = |binding: u32, read_only: bool| wgpu::BindGroupLayoutEntry {
            binding,
            visibility: wgpu::ShaderStages::COMPUTE,
            ty: wgpu::BindingType::Buffer {
                ty: wgpu::BufferBindingType::Storage { read_only },
                has_dynamic_offset: false,
                min_binding_size: None,
            },
            count: None,
        };
        let bind_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("rollout bindings"),
            entries: &[
                wgpu::BindGroupLayoutEntry {
                    binding: 0,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: false,
                        min_binding_size: wgpu::BufferSize::new(SECTOR_BYTES),
                    },
                    count: None,
                },
                wgpu::BindGroupLayoutEntry {
                    binding: 1,
                    visibility: wgpu::ShaderStages::COMPUTE,
                    ty: wgpu::BindingType::Buffer {
                        ty: wgpu::BufferBindingType::Uniform,
                        has_dynamic_offset: true,
                        min_binding_size: wgpu::BufferSize::new(CHUNK_BYTES),
                    },
                    count: None,
                },
                storage(2, true),
                storage(3, true),
                storage(4, false),
                storage(5, false),
                storage(6, false),
                storage(7, false),
            ],
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("rollout pipeline layout"),
            bind_group_layouts: &[Some(&bind_layout)],
            immediate_size: 0,
        });
        let usage_rw = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC;
        let sector_buf = device.create_buffer(&wgpu::BufferDescriptor {
            label: Some("sector"),
            size: SECTOR_BYTES,
            usage: wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            mapped_at_creation: false,
        });
        let chunk_stride =
            u64::from(ctx.device.limits().min_uniform_buffer_offset_alignment).max(CHUNK_BYTES);
        // The loop budget only where the driver cuts long loops (llvmpipe): detected by
        // running a loop past the known limit, not by the adapter's name.
        let probe = 2 * LLVMPIPE_LOOP_LIMIT as u32;
        let loop_budget = if probe_loop(&ctx, probe)? < probe {
            LOOP_BUDGET
        } else {
            UNLIMITED_BUDGET
        };
        let ev = GpuEvaluator {
            chunks: Grow::new(
                device,
                "chunks",
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            ),
            tables: Grow::new(device, "tables", usage_rw),
            eta: Grow::new(device, "eta", usage_rw),
            cand: Grow::new(device, "cand", usage_rw),
            state: Grow::new(device, "state", usage_rw),
            costs: Grow::new(device, "costs", usage_rw),
            terminals: Grow::new(device, "terminals", usage_rw),
            readback: Grow::new(
                device,
                "readback",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            sector_buf,
            bind_layout,
            pipeline_layout,
            kernels: HashMap::new(),
            sector: None,
            bind_group: None,
            chunk_stride,
            loop_budget,
            options,
            ctx,
        };
        ev.ctx.check("building the evaluator")?;
        Ok(ev)
    }

    /// The device context.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// The per-dispatch loop budget in use: [`LOOP_BUDGET`] where the driver cuts long loops
    /// (detected at start-up with [`probe_loop`]), `None` where it does not (a sector's units
    /// then run in one dispatch).
    pub fn loop_budget(&self) -> Option<u64> {
        (self.loop_budget != UNLIMITED_BUDGET).then_some(self.loop_budget)
    }

    /// Changes the TCM kernel variant and the runtime checks of the modules built from now on
    /// (tests and benchmarks compare them on one device); the next evaluation re-uploads its
    /// sector.
    pub fn set_kernel_options(&mut self, tcm: Option<TcmVariant>, checked: bool) {
        if self.options.checked != checked {
            self.kernels.clear();
        }
        self.options.tcm = tcm;
        self.options.checked = checked;
        self.sector = None;
    }

    /// The largest per-candidate or per-rollout buffer the evaluator will allocate, bytes.
    fn buffer_limit(&self) -> u64 {
        let l = self.ctx.device.limits();
        let mut limit = l
            .max_storage_buffer_binding_size
            .min(l.max_buffer_size)
            .min(u64::from(u32::MAX) & !15);
        if let Some(cap) = self.options.max_buffer_bytes {
            limit = limit.min(cap);
        }
        limit
    }

    /// Why `layout` cannot run on this device, if it cannot: threads per workgroup,
    /// workgroup memory, the loop budget or the buffer limit.
    fn misfit(&self, layout: &KernelLayout) -> Option<String> {
        let l = self.ctx.device.limits();
        let threads = layout.rollout_threads();
        let most = l
            .max_compute_invocations_per_workgroup
            .min(l.max_compute_workgroup_size_x);
        if layout.tiles() && threads > MAX_TILE_THREADS.min(most) {
            return Some(format!(
                "{threads} threads per rollout ({} tiles), more than {} (max_compute_invocations_per_workgroup {}, \
                 max_compute_workgroup_size_x {}, register budget {MAX_TILE_THREADS})",
                layout.tile_count(),
                MAX_TILE_THREADS.min(most),
                l.max_compute_invocations_per_workgroup,
                l.max_compute_workgroup_size_x
            ));
        }
        if (layout.tcm() || layout.sampled())
            && layout.workgroup_bytes() > u64::from(l.max_compute_workgroup_storage_size)
        {
            return Some(format!(
                "{} bytes of workgroup memory, more than max_compute_workgroup_storage_size {}",
                layout.workgroup_bytes(),
                l.max_compute_workgroup_storage_size
            ));
        }
        if let Err(e) = layout.chunks_within(Kernel::Rollout, 1, self.loop_budget) {
            return Some(e.to_string());
        }
        let init = layout.unit_cost(Kernel::Init).0;
        if init > self.loop_budget {
            return Some(format!(
                "the init kernel needs {init} loop iterations, over the per-dispatch budget of {}",
                self.loop_budget
            ));
        }
        let slot = 4 * u64::from(layout.stride());
        if slot > self.buffer_limit() {
            return Some(format!(
                "one rollout's state needs {slot} bytes, more than the buffer limit of {} bytes (max_storage_buffer_binding_size {})",
                self.buffer_limit(),
                l.max_storage_buffer_binding_size
            ));
        }
        None
    }

    /// The layout `problem` runs with on this device: the TCM variant of the options or, by
    /// default, the register-tiled kernel where it fits and the device-memory kernel
    /// elsewhere. Fails, naming the limit and the largest map that fits, when none does.
    pub fn layout(&self, problem: &SectorProblem) -> Result<KernelLayout> {
        let base = KernelLayout::of(problem);
        let candidates: Vec<TcmVariant> = match (base.tcm(), self.options.tcm) {
            (false, _) => vec![TcmVariant::Workgroup],
            (true, Some(v)) => vec![v],
            (true, None) => vec![TcmVariant::Tiles, TcmVariant::Global],
        };
        let mut why = Vec::new();
        for &v in &candidates {
            let layout = base.with_variant(v);
            match self.misfit(&layout) {
                None => return Ok(layout),
                Some(w) => why.push(if base.tcm() {
                    format!("{v} kernel: {w}")
                } else {
                    w
                }),
            }
        }
        let largest = (0..base.landmarks).rev().find(|&l| {
            let smaller = KernelLayout {
                n: POSE as u32 + 3 * l,
                landmarks: l,
                ..base
            };
            candidates
                .iter()
                .any(|&v| self.misfit(&smaller.with_variant(v)).is_none())
        });
        Err(Error::Gpu(format!(
            "a {} {} rollout of state dimension {} ({} landmarks) does not fit {}: {}; the largest that fits has {} landmarks",
            base.mode,
            base.cost,
            base.n,
            base.landmarks,
            self.ctx.describe(),
            why.join("; "),
            largest.map_or("no".to_string(), |l| l.to_string())
        )))
    }

    fn kernels(&mut self, layout: KernelLayout) -> Result<&Kernels> {
        if !self.kernels.contains_key(&layout) {
            if let Some(why) = self.misfit(&layout) {
                return Err(Error::Gpu(format!(
                    "a {} {} rollout of state dimension {} ({} landmarks) does not fit {}: {why}",
                    layout.mode,
                    layout.cost,
                    layout.n,
                    layout.landmarks,
                    self.ctx.describe()
                )));
            }
            let device = &self.ctx.device;
            let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
            let source = layout.source();
            let desc = wgpu::ShaderModuleDescriptor {
                label: Some("rollout.wgsl"),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            };
            let module = if self.options.checked || self.ctx.info.backend == wgpu::Backend::Gl {
                device.create_shader_module(desc)
            } else {
                // SAFETY: every index of the kernels is in range by construction (each
                // shader's header comment and `docs/PERFORMANCE.md` give the argument;
                // `tests/gpu_rollout.rs` compares checked and trusted modules bit for bit),
                // every loop is bounded by a constant or a uniform, and every divisor is a
                // validated non-zero count.
                unsafe {
                    device
                        .create_shader_module_trusted(desc, wgpu::ShaderRuntimeChecks::unchecked())
                }
            };
            let pipeline = |entry: &str| {
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(entry),
                    layout: Some(&self.pipeline_layout),
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: None,
                })
            };
            let kernels = Kernels {
                prepare: pipeline("prepare"),
                init: pipeline("init"),
                rollout: pipeline(layout.rollout_entry()),
                finish: pipeline("finish"),
            };
            if let Some(e) = pollster::block_on(scope.pop()) {
                return Err(Error::Gpu(format!(
                    "building the rollout pipelines for {layout:?}: {e}"
                )));
            }
            self.kernels.insert(layout, kernels);
        }
        Ok(&self.kernels[&layout])
    }

    /// Uploads the sector's tables unless they are already on the device.
    fn ensure_sector(&mut self, problem: &SectorProblem) -> Result<()> {
        let fingerprint = fingerprint(problem);
        if self
            .sector
            .as_ref()
            .is_some_and(|s| s.fingerprint == fingerprint)
        {
            return Ok(());
        }
        let layout = self.layout(problem)?;
        self.kernels(layout)?;
        let d = &problem.f32;
        let (n, nl, steps) = (d.n, d.landmarks, d.steps);
        let expected = problem.mode == RolloutMode::Expected;
        let tcm = problem.cost == CostKind::Tcm;
        let mut tables: Vec<f32> = Vec::new();
        let offset = |tables: &mut Vec<f32>, part: &[f32]| {
            let at = tables.len() as u32;
            tables.extend_from_slice(part);
            at
        };
        let off_x0 = offset(&mut tables, &d.x0);
        let off_p0 = offset(&mut tables, &d.p0);
        let off_chol = offset(&mut tables, if expected { &[] } else { &d.chol });
        let g: Vec<f32> = if expected && tcm {
            d.g.iter().flat_map(|g| [g[0], g[1], g[2], 0.0]).collect()
        } else {
            Vec::new()
        };
        let off_g = offset(&mut tables, &g);
        let sight: Vec<f32> = if expected {
            d.bearing
                .iter()
                .zip(&d.in_range)
                .flat_map(|(&b, &r)| [b, if r { 1.0 } else { 0.0 }])
                .collect()
        } else {
            Vec::new()
        };
        let off_sight = offset(&mut tables, &sight);
        let h: Vec<f32> = if expected && tcm {
            d.h.iter().flatten().copied().collect()
        } else {
            Vec::new()
        };
        let off_h = offset(&mut tables, &h);
        let bytes = 4 * tables.len() as u64;
        let l = self.ctx.device.limits();
        let binding = l.max_storage_buffer_binding_size.min(l.max_buffer_size);
        if bytes > binding {
            return Err(Error::Gpu(format!(
                "the sector's tables ({steps} steps, {nl} landmarks, state dimension {n}) need {bytes} bytes in one storage binding; \
                 the adapter's max_storage_buffer_binding_size is {} bytes (max_buffer_size {})",
                l.max_storage_buffer_binding_size, l.max_buffer_size
            )));
        }
        if self.tables.ensure(&self.ctx.device, bytes) {
            self.bind_group = None;
        }
        self.ctx
            .queue
            .write_buffer(&self.tables.buffer, 0, bytemuck::cast_slice(&tables));
        let p = &d.params;
        let total_units = steps as u64 * u64::from(layout.units_per_step());
        if total_units > u64::from(u32::MAX) {
            return Err(Error::Gpu(format!(
                "{total_units} work units per rollout exceed the 32-bit unit counter"
            )));
        }
        let v4 = |a: [f32; 3]| [a[0], a[1], a[2], 0.0];
        let uniform = SectorUniform {
            steps: steps as u32,
            steps_per_box: d.steps_per_box as u32,
            boxes: problem.boxes as u32,
            samples: problem.rollouts_per_candidate() as u32,
            key_lo: problem.seed as u32,
            key_hi: (problem.seed >> 32) as u32,
            sector: problem.sector,
            total_units: total_units as u32,
            off_g,
            off_sight,
            off_h,
            off_x0,
            off_p0,
            off_chol,
            risk: match problem.risk.form {
                RiskForm::Mean => 0,
                RiskForm::Cvar => 1,
                RiskForm::Chance => 2,
            },
            chance_threshold: problem.risk.threshold,
            dt: p.dt,
            mean_motion: p.n,
            alpha: p.alpha,
            beta: p.beta,
            range: p.range,
            half_az: p.half_az,
            half_el: p.half_el,
            psi0: p.psi0,
            theta_max: p.theta_max,
            omega0: d.omega0,
            theta0: d.x0[4],
            actuation_weight: d.actuation_weight,
            i_h: v4(p.i_h),
            j_h: v4(p.j_h),
            k_h: v4(p.k_h),
            q_lo: [p.q[0], p.q[1], p.q[2], p.q[3]],
            q_hi: [p.q[4], 0.0, 0.0, 0.0],
            q_sigma_lo: [p.q_sigma[0], p.q_sigma[1], p.q_sigma[2], p.q_sigma[3]],
            q_sigma_hi: [p.q_sigma[4], 0.0, 0.0, 0.0],
            r: v4(p.r),
            r_sigma: v4(p.r_sigma),
            cvar_worst: problem.risk.worst,
            pad0: 0,
            pad1: 0,
            pad2: 0,
        };
        self.ctx
            .queue
            .write_buffer(&self.sector_buf, 0, bytemuck::bytes_of(&uniform));
        self.sector = Some(SectorState {
            fingerprint,
            layout,
            uniform,
        });
        self.ctx.check("uploading the sector's tables")
    }

    fn bind_group(&mut self) -> &wgpu::BindGroup {
        if self.bind_group.is_none() {
            fn entire(g: &Grow) -> wgpu::BindingResource<'_> {
                g.buffer.as_entire_binding()
            }
            let bg = self
                .ctx
                .device
                .create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("rollout bind group"),
                    layout: &self.bind_layout,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: self.sector_buf.as_entire_binding(),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                buffer: &self.chunks.buffer,
                                offset: 0,
                                size: wgpu::BufferSize::new(CHUNK_BYTES),
                            }),
                        },
                        wgpu::BindGroupEntry {
                            binding: 2,
                            resource: entire(&self.tables),
                        },
                        wgpu::BindGroupEntry {
                            binding: 3,
                            resource: entire(&self.eta),
                        },
                        wgpu::BindGroupEntry {
                            binding: 4,
                            resource: entire(&self.cand),
                        },
                        wgpu::BindGroupEntry {
                            binding: 5,
                            resource: entire(&self.state),
                        },
                        wgpu::BindGroupEntry {
                            binding: 6,
                            resource: entire(&self.costs),
                        },
                        wgpu::BindGroupEntry {
                            binding: 7,
                            resource: entire(&self.terminals),
                        },
                    ],
                });
            self.bind_group = Some(bg);
        }
        self.bind_group.as_ref().expect("just built")
    }

    /// Candidates per batch and rollouts per state batch for the current sector.
    fn batch_sizes(&self, layout: KernelLayout, boxes: usize) -> Result<(u64, u64)> {
        let l = self.ctx.device.limits();
        let limit = self.buffer_limit();
        let groups = u64::from(l.max_compute_workgroups_per_dimension);
        let per_cand = (4 * boxes as u64).max(CAND_BYTES);
        let cand_cap = (limit / per_cand).min(groups * u64::from(SINGLE_WORKGROUP_SIZE));
        let slot = 4 * u64::from(layout.stride());
        let roll_cap = (limit / slot).min(groups);
        if cand_cap == 0 {
            return Err(Error::Gpu(format!("one candidate needs {per_cand} bytes, more than the buffer limit of {limit} bytes (max_storage_buffer_binding_size)")));
        }
        if roll_cap == 0 {
            return Err(Error::Gpu(format!(
                "one rollout's state (dimension {}) needs {slot} bytes, more than the buffer limit of {limit} bytes (max_storage_buffer_binding_size {})",
                layout.n, l.max_storage_buffer_binding_size
            )));
        }
        Ok((cand_cap, roll_cap))
    }

    /// Scores `candidates`; with `details`, also collects every rollout's result (in candidate,
    /// then sample order; `None` for infeasible candidates).
    fn run(
        &mut self,
        problem: &SectorProblem,
        iteration: u32,
        candidates: &[f64],
        costs: &mut [f64],
        mut details: Option<&mut Vec<Option<RolloutDetail>>>,
    ) -> Result<()> {
        if problem.risk.form == RiskForm::Cvar {
            // `finish` ranks a candidate's K samples against each other in one invocation.
            let k = u64::from(problem.samples);
            if k * k + 2 * k > LOOP_BUDGET {
                return Err(Error::Gpu(format!(
                    "planner.risk = \"cvar\" with planner.samples = {k} needs {} loop iterations in one GPU invocation, over the budget of {LOOP_BUDGET}; \
                     allowed on the GPU: samples <= 127 (or use --backend cpu)",
                    k * k + 2 * k
                )));
            }
        }
        let m = problem.boxes;
        assert_eq!(
            candidates.len(),
            costs.len() * m,
            "one row of `boxes` entries per cost"
        );
        if costs.is_empty() {
            return Ok(());
        }
        self.ensure_sector(problem)?;
        let sector = self.sector.as_ref().expect("sector uploaded");
        let layout = sector.layout;
        let steps = u64::from(sector.uniform.steps);
        let total_units = u64::from(sector.uniform.total_units);
        let k = problem.rollouts_per_candidate();
        let (cand_cap, roll_cap) = self.batch_sizes(layout, m)?;
        let budget = self.loop_budget;
        let prepare_chunks = layout.chunks_within(Kernel::Prepare, steps, budget)?;
        let rollout_chunks = layout.chunks_within(Kernel::Rollout, total_units, budget)?;
        let init_cost = layout.unit_cost(Kernel::Init).0;
        if init_cost > budget {
            return Err(Error::Gpu(format!("the init kernel needs {init_cost} loop iterations for state dimension {}, over the budget of {budget}", layout.n)));
        }
        let total = costs.len() as u64;
        // Candidate and rollout indices are 32-bit on the device (and key the random numbers):
        // a batch never holds more than 2³² − 1 rollouts, and the candidates of one
        // evaluation are numbered below 2³².
        if total > u64::from(u32::MAX) {
            return Err(Error::Gpu(format!(
                "{total} candidates in one evaluation; the GPU path numbers candidates in 32 bits: at most {}",
                u32::MAX
            )));
        }
        let cand_cap = cand_cap.min(u64::from(u32::MAX) / k).max(1);
        let mut c0 = 0u64;
        while c0 < total {
            let cn = (total - c0).min(cand_cap);
            let rollouts = cn * k;
            let rn_max = rollouts.min(roll_cap);
            // Buffers for this batch.
            let device = &self.ctx.device;
            let mut fresh = false;
            fresh |= self.eta.ensure(device, 4 * cn * m as u64);
            fresh |= self.cand.ensure(device, CAND_BYTES * cn);
            fresh |= self.costs.ensure(device, 4 * cn);
            if problem.risk.form == RiskForm::Cvar {
                if 4 * rollouts > self.buffer_limit() {
                    return Err(Error::Gpu(format!(
                        "planner.risk = \"cvar\": {rollouts} terminal costs per batch exceed the adapter's buffer limit of {} bytes",
                        self.buffer_limit()
                    )));
                }
                fresh |= self.terminals.ensure(device, 4 * rollouts);
            }
            fresh |= self
                .state
                .ensure(device, 4 * u64::from(layout.stride()) * rn_max);
            self.readback.ensure(
                device,
                (4 * cn).max(if details.is_some() {
                    4 * u64::from(layout.stride()) * rn_max
                } else {
                    0
                }),
            );
            let eta: Vec<f32> = candidates[(c0 as usize) * m..((c0 + cn) as usize) * m]
                .iter()
                .map(|&e| e as f32)
                .collect();
            self.ctx
                .queue
                .write_buffer(&self.eta.buffer, 0, bytemuck::cast_slice(&eta));
            let base = ChunkUniform {
                iteration,
                cand_base: c0 as u32,
                candidates: cn as u32,
                ..Default::default()
            };
            let single = |items: u64| div_ceil(items, u64::from(SINGLE_WORKGROUP_SIZE)) as u32;
            // Plan: prepare, then per state batch init, rollout chunks, finish chunks.
            let mut ops = Vec::new();
            for &(b, e) in &prepare_chunks {
                ops.push(Op {
                    kernel: Kernel::Prepare,
                    chunk: ChunkUniform {
                        begin: b,
                        end: e,
                        ..base
                    },
                    groups: single(cn),
                });
            }
            let mut batches = Vec::new();
            let mut g0 = 0u64;
            while g0 < rollouts {
                let rn = (rollouts - g0).min(roll_cap);
                let batch = ChunkUniform {
                    first_rollout: g0 as u32,
                    rollouts: rn as u32,
                    ..base
                };
                let mut batch_ops = vec![Op {
                    kernel: Kernel::Init,
                    chunk: batch,
                    groups: rn as u32,
                }];
                let groups = if layout.tcm() { rn as u32 } else { single(rn) };
                for &(b, e) in &rollout_chunks {
                    batch_ops.push(Op {
                        kernel: Kernel::Rollout,
                        chunk: ChunkUniform {
                            begin: b,
                            end: e,
                            ..batch
                        },
                        groups,
                    });
                }
                let mut f = g0;
                while f < g0 + rn {
                    let fe = (f + budget).min(g0 + rn);
                    let first_c = f / k;
                    let last_c = (fe - 1) / k;
                    batch_ops.push(Op {
                        kernel: Kernel::Finish,
                        chunk: ChunkUniform {
                            begin: f as u32,
                            end: fe as u32,
                            cand_first: first_c as u32,
                            ..batch
                        },
                        groups: single(last_c - first_c + 1),
                    });
                    f = fe;
                }
                batches.push((g0, rn, batch_ops));
                g0 += rn;
            }
            // Descriptors: one per dispatch.
            let n_ops = ops.len() + batches.iter().map(|b| b.2.len()).sum::<usize>();
            if self
                .chunks
                .ensure(&self.ctx.device, self.chunk_stride * n_ops as u64)
            {
                fresh = true;
            }
            if fresh {
                self.bind_group = None;
            }
            let stride = self.chunk_stride as usize;
            let mut blob = vec![0u8; stride * n_ops];
            let mut offsets = Vec::with_capacity(n_ops);
            for (slot, op) in ops
                .iter()
                .chain(batches.iter().flat_map(|b| b.2.iter()))
                .enumerate()
            {
                blob[slot * stride..slot * stride + CHUNK_BYTES as usize]
                    .copy_from_slice(bytemuck::bytes_of(&op.chunk));
                offsets.push((slot * stride) as u32);
            }
            self.ctx.queue.write_buffer(&self.chunks.buffer, 0, &blob);
            self.bind_group();
            let mut next = 0usize;
            // The prepare ops go with the first state batch's submission.
            let mut pending: Vec<&Op> = ops.iter().collect();
            for (g0, rn, batch_ops) in &batches {
                let mut encoder =
                    self.ctx
                        .device
                        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                            label: Some("rollouts"),
                        });
                {
                    let kernels = &self.kernels[&layout];
                    let bg = self.bind_group.as_ref().expect("bind group");
                    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("rollouts"),
                        timestamp_writes: None,
                    });
                    for op in pending.drain(..).chain(batch_ops.iter()) {
                        let pipeline = match op.kernel {
                            Kernel::Prepare => &kernels.prepare,
                            Kernel::Init => &kernels.init,
                            Kernel::Rollout => &kernels.rollout,
                            Kernel::Finish => &kernels.finish,
                        };
                        pass.set_pipeline(pipeline);
                        pass.set_bind_group(0, bg, &[offsets[next]]);
                        pass.dispatch_workgroups(op.groups.max(1), 1, 1);
                        next += 1;
                    }
                }
                let detail_bytes = 4 * u64::from(layout.stride()) * rn;
                if details.is_some() {
                    encoder.copy_buffer_to_buffer(
                        &self.state.buffer,
                        0,
                        &self.readback.buffer,
                        0,
                        detail_bytes,
                    );
                }
                self.ctx.queue.submit([encoder.finish()]);
                if let Some(out) = details.as_deref_mut() {
                    let words: Vec<f32> = self.read_back(detail_bytes)?;
                    let feasible = self.read_feasible(cn)?;
                    let s = layout.stride() as usize;
                    for r in 0..*rn as usize {
                        let g = *g0 as usize + r;
                        if !feasible[g / k as usize] {
                            out.push(None);
                            continue;
                        }
                        let slot = &words[r * s..(r + 1) * s];
                        let p = if layout.tcm() {
                            slot[layout.off_p() as usize
                                ..(layout.off_p() + layout.packed()) as usize]
                                .to_vec()
                        } else {
                            Vec::new()
                        };
                        out.push(Some(RolloutDetail {
                            terminal: slot[3],
                            seen: slot[2].to_bits(),
                            p,
                        }));
                    }
                }
            }
            let mut encoder =
                self.ctx
                    .device
                    .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                        label: Some("costs"),
                    });
            encoder.copy_buffer_to_buffer(&self.costs.buffer, 0, &self.readback.buffer, 0, 4 * cn);
            self.ctx.queue.submit([encoder.finish()]);
            let out: Vec<f32> = self.read_back(4 * cn)?;
            for (dst, &v) in costs[c0 as usize..(c0 + cn) as usize].iter_mut().zip(&out) {
                *dst = f64::from(v);
            }
            c0 += cn;
        }
        self.ctx.check("running the rollouts")
    }

    fn read_feasible(&self, cn: u64) -> Result<Vec<bool>> {
        let mut encoder = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("feasible"),
            });
        encoder.copy_buffer_to_buffer(
            &self.cand.buffer,
            0,
            &self.readback.buffer,
            0,
            CAND_BYTES * cn,
        );
        self.ctx.queue.submit([encoder.finish()]);
        let words: Vec<CandState> = self.read_back(CAND_BYTES * cn)?;
        Ok(words.iter().map(|c| c.feasible != 0).collect())
    }

    /// Maps the first `bytes` of the readback buffer (after the last submission) and copies them.
    fn read_back<T: Pod>(&self, bytes: u64) -> Result<Vec<T>> {
        let slice = self.readback.buffer.slice(..bytes);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.ctx
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::Gpu(format!("waiting for the device: {e}")))?;
        rx.recv()
            .map_err(|e| Error::Gpu(format!("readback callback dropped: {e}")))?
            .map_err(|e| Error::Gpu(format!("mapping the readback buffer: {e}")))?;
        let out = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::Gpu(format!("reading the readback buffer: {e}")))?;
            bytemuck::cast_slice::<u8, T>(&view).to_vec()
        };
        self.readback.buffer.unmap();
        self.ctx.check("reading results back")?;
        Ok(out)
    }

    /// Every rollout's terminal cost, landmark-steps and final covariance (TCM), in candidate
    /// then sample order, `None` for infeasible candidates; also writes the costs. For tests
    /// and diagnostics: it reads the whole state back after each batch.
    pub fn rollout_details(
        &mut self,
        problem: &SectorProblem,
        iteration: u32,
        candidates: &[f64],
        costs: &mut [f64],
    ) -> Result<Vec<Option<RolloutDetail>>> {
        let mut out = Vec::new();
        self.run(problem, iteration, candidates, costs, Some(&mut out))?;
        Ok(out)
    }
}

/// A hash of everything of a problem the device copy depends on.
fn fingerprint(problem: &SectorProblem) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    let d = &problem.f32;
    (
        problem.seed,
        problem.sector,
        problem.cost as u8,
        problem.mode as u8,
        problem.samples,
        problem.boxes,
        problem.risk.form as u8,
        problem.risk.worst,
        problem.risk.threshold,
    )
        .hash(&mut h);
    (
        d.n,
        d.landmarks,
        d.steps,
        d.steps_per_box,
        d.omega0.to_bits(),
        d.actuation_weight.to_bits(),
    )
        .hash(&mut h);
    let bits = |v: &[f32], h: &mut std::collections::hash_map::DefaultHasher| {
        v.iter().for_each(|x| x.to_bits().hash(h))
    };
    bits(&d.x0, &mut h);
    bits(&d.p0, &mut h);
    bits(&d.chol, &mut h);
    bits(&d.bearing, &mut h);
    d.in_range.hash(&mut h);
    d.g.iter().for_each(|g| bits(g, &mut h));
    d.h.iter().for_each(|r| bits(r, &mut h));
    format!("{:?}", d.params).hash(&mut h);
    h.finish()
}

impl Evaluator for GpuEvaluator {
    fn describe(&self) -> String {
        let tcm = match self.options.tcm {
            Some(v) => format!("TCM kernel {v}"),
            None => "TCM kernel tiles, global beyond".to_string(),
        };
        format!("gpu ({}, f32, {tcm})", self.ctx.describe())
    }

    fn evaluate(
        &mut self,
        problem: &SectorProblem,
        iteration: u32,
        candidates: &[f64],
        costs: &mut [f64],
    ) -> Result<()> {
        self.run(problem, iteration, candidates, costs, None)
    }
}

/// The WGSL source of the loop probe (`shaders/loop_probe.wgsl`).
pub const LOOP_PROBE_SOURCE: &str = include_str!("../../shaders/loop_probe.wgsl");

/// Runs a single loop of `iterations` iterations in one invocation on `ctx`'s device and
/// returns how many it really executed (llvmpipe stops at [`LLVMPIPE_LOOP_LIMIT`]).
pub fn probe_loop(ctx: &GpuContext, iterations: u32) -> Result<u32> {
    let device = &ctx.device;
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("loop_probe.wgsl"),
        source: wgpu::ShaderSource::Wgsl(LOOP_PROBE_SOURCE.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("loop probe"),
        layout: None,
        module: &module,
        entry_point: Some("probe"),
        compilation_options: Default::default(),
        cache: None,
    });
    let data = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("probe data"),
        size: 16,
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let read = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("probe read"),
        size: 16,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    ctx.queue
        .write_buffer(&data, 0, bytemuck::cast_slice(&[iterations, 0, 0, 0]));
    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("probe"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: data.as_entire_binding(),
        }],
    });
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("probe"),
    });
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("probe"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(1, 1, 1);
    }
    encoder.copy_buffer_to_buffer(&data, 0, &read, 0, 16);
    ctx.queue.submit([encoder.finish()]);
    if let Some(e) = pollster::block_on(scope.pop()) {
        return Err(Error::Gpu(format!("loop probe: {e}")));
    }
    let slice = read.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| Error::Gpu(format!("waiting for the device: {e}")))?;
    rx.recv()
        .map_err(|e| Error::Gpu(format!("probe callback dropped: {e}")))?
        .map_err(|e| Error::Gpu(format!("mapping the probe buffer: {e}")))?;
    let executed = {
        let view = slice
            .get_mapped_range()
            .map_err(|e| Error::Gpu(format!("reading the probe buffer: {e}")))?;
        bytemuck::cast_slice::<u8, u32>(&view)[1]
    };
    read.unmap();
    ctx.check("loop probe")?;
    Ok(executed)
}
