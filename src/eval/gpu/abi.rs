//! The host twins of the WGSL structs and bindings (`shaders/bindings.wgsl`): the bytes the
//! host uploads and the bind group every rollout kernel declares.

use bytemuck::{Pod, Zeroable};

/// [`SectorUniform::common_word`] of a part whose candidates draw their own paths.
pub(super) const OWN_PATHS: u32 = u32::MAX;
/// Size of the uniform `Sector` in bytes.
pub(super) const SECTOR_BYTES: u64 = std::mem::size_of::<SectorUniform>() as u64;
/// Size of the uniform `Chunk` in bytes.
pub(super) const CHUNK_BYTES: u64 = std::mem::size_of::<ChunkUniform>() as u64;
/// Size of one `CandState` in bytes.
pub(super) const CAND_BYTES: u64 = std::mem::size_of::<CandState>() as u64;

/// Host twin of WGSL `Sector` (`shaders/bindings.wgsl`): the per-sector constants, uploaded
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
    /// The part's CE iteration (a key of the random numbers).
    pub iteration: u32,
    /// Index, among the dispatch's candidates, of the part's first candidate.
    pub part_first: u32,
    /// The candidate word every candidate of the part draws under ([`crate::eval::Paths`]),
    /// `OWN_PATHS` (`u32::MAX`) for each candidate its own.
    pub common_word: u32,
    /// Stopping screen: `a_max δt`, the rate one step of full braking removes
    /// ([`crate::eval::stopping::Braking`]).
    pub brake_step: f32,
    /// Stopping screen: `a_max K δt`, the rate one box of full braking removes.
    pub brake_box: f32,
    /// Stopping screen: `1 / (a_max K δt)`.
    pub inv_brake_box: f32,
    /// Stopping screen: `(K − 1) / 2`.
    pub brake_tail: f32,
}

/// How the kernels bind a buffer (`@group(0)`), host side of the shader's declarations.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum BindingKind {
    /// `var<uniform>`, with a dynamic offset or not.
    Uniform {
        /// Bound at a dynamic offset (one `Chunk` per dispatch).
        dynamic: bool,
    },
    /// `var<storage, read>` or `var<storage, read_write>`.
    Storage {
        /// `read` access only.
        read_only: bool,
    },
}

/// The bind group of every rollout kernel, binding by binding: `(binding, WGSL name, kind)`.
/// The evaluator builds its bind-group layout from this table, and `tests/gpu_layout.rs`
/// checks it against naga's reflection of each kernel shape.
pub const BINDINGS: [(u32, &str, BindingKind); 9] = [
    (0, "sectors", BindingKind::Storage { read_only: true }),
    (1, "chunk", BindingKind::Uniform { dynamic: true }),
    (2, "tables", BindingKind::Storage { read_only: true }),
    (3, "eta", BindingKind::Storage { read_only: true }),
    (4, "cand", BindingKind::Storage { read_only: false }),
    (5, "state", BindingKind::Storage { read_only: false }),
    (6, "costs", BindingKind::Storage { read_only: false }),
    (7, "terminals", BindingKind::Storage { read_only: false }),
    (8, "tables4", BindingKind::Storage { read_only: true }),
];

/// Host twin of WGSL `Chunk`: what one dispatch covers. One entry per dispatch, at a dynamic
/// offset of the chunk buffer.
#[repr(C)]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Pod, Zeroable)]
pub struct ChunkUniform {
    /// Parts (entries of the `sectors` binding) of the dispatch.
    pub parts: u32,
    /// Index, among the dispatch's candidates, of the batch's first candidate.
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
    /// Rollouts per candidate, the same in every part.
    pub samples: u32,
    /// Padding.
    pub pad0: u32,
    /// Padding.
    pub pad1: u32,
    /// Padding.
    pub pad2: u32,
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
