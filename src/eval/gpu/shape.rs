//! The kernel shape ([`KernelLayout`], [`TcmVariant`]) and what it fixes without a device: the
//! per-rollout state layout, the threads and the workgroup memory. The loop count of each
//! kernel's units and the cut of a sector's units into dispatches are in `loop_cost.rs`.

use std::fmt;
use std::hash::{Hash, Hasher};

use super::*;
use crate::eval::kinds::{CostKind, RolloutMode};
use crate::eval::problem::SectorProblem;
use crate::model::orbit::POSE;

/// Entries of the φ column of `F` per step in the tables (3, padded to 4).
pub(super) const G_ROW: u32 = 4;
/// Entries of the truth's pose in workgroup memory (5, padded to 8).
pub(super) const WT_WG: u32 = 8;
/// Entries of the innovations in workgroup memory (3, padded to 4).
pub(super) const NU_WG: u32 = 4;

pub(super) fn div_ceil(a: u64, b: u64) -> u64 {
    a.div_ceil(b)
}

/// Where a TCM rollout keeps its covariance during a dispatch.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TcmVariant {
    /// In registers, one 6 × 6 tile per thread (`shaders/tcm_tiles.wgsl`): the fast kernel,
    /// up to [`MAX_TILE_THREADS`] tiles.
    Tiles,
    /// In workgroup memory (`tcm` in `shaders/tcm.wgsl`): the first kernel, kept for
    /// comparison; up to the adapter's workgroup storage.
    Workgroup,
    /// In the rollout's state slot in device memory, the landmark updates of a step in blocks
    /// whose pose and landmark columns sit in workgroup memory (`shaders/tcm_panel.wgsl`): the
    /// maps the tiles cannot hold, where the adapter's workgroup memory holds the panel of a
    /// block of one landmark.
    Panel,
    /// In the rollout's state slot in device memory, shared through storage barriers: any
    /// state dimension (the fallback where the panel does not fit).
    Global,
}

impl TcmVariant {
    /// Every variant, fastest first.
    pub const ALL: [TcmVariant; 4] = [
        TcmVariant::Tiles,
        TcmVariant::Workgroup,
        TcmVariant::Panel,
        TcmVariant::Global,
    ];

    /// The name used on the command line and in reports.
    pub fn name(self) -> &'static str {
        match self {
            TcmVariant::Tiles => "tiles",
            TcmVariant::Workgroup => "workgroup",
            TcmVariant::Panel => "panel",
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
            .ok_or_else(|| {
                format!("unknown TCM kernel `{s}`; allowed: tiles, workgroup, panel, global")
            })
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
    /// Landmarks per block of the panel kernel, 1 to [`PANEL_BLOCK`] (the evaluator takes the
    /// largest whose panel fits the adapter's workgroup memory); unused by the other variants.
    pub block: u32,
}

impl Hash for KernelLayout {
    fn hash<H: Hasher>(&self, h: &mut H) {
        (
            self.n,
            self.landmarks,
            self.cost as u8,
            self.mode as u8,
            self.variant,
            self.block,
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
            block: PANEL_BLOCK,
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

    /// The same layout with panel blocks of `block` landmarks (clamped to 1 ..= [`PANEL_BLOCK`]).
    pub fn with_block(self, block: u32) -> Self {
        KernelLayout {
            block: block.clamp(1, PANEL_BLOCK),
            ..self
        }
    }

    /// Whether this is the panel kernel's layout.
    pub fn panel(&self) -> bool {
        self.tcm() && self.variant == TcmVariant::Panel
    }

    /// Columns of the panel kernel's panel: the 5 pose columns and 3 per block landmark.
    pub fn panel_columns(&self) -> u32 {
        POSE as u32 + 3 * self.block.clamp(1, PANEL_BLOCK)
    }

    /// Whether the covariance lives in the state slot in device memory (`global`, `panel`).
    pub(super) fn p_global(&self) -> bool {
        self.tcm() && matches!(self.variant, TcmVariant::Global | TcmVariant::Panel)
    }

    pub(super) fn tiles(&self) -> bool {
        self.tcm() && self.variant == TcmVariant::Tiles
    }

    /// Tiles per side `S` of the padded covariance (register-tiled kernel): `6S ≥ n + 1`.
    pub fn tiles_per_side(&self) -> u32 {
        (self.n + 1).div_ceil(super::tcm_tiles::TILE)
    }

    /// Padded state dimension `NP = 6S` of the register-tiled kernel.
    pub fn padded(&self) -> u32 {
        super::tcm_tiles::TILE * self.tiles_per_side()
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

    pub(super) fn tcm(&self) -> bool {
        self.cost == CostKind::Tcm
    }

    pub(super) fn sampled(&self) -> bool {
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

    /// Entries of the workgroup gain directions `wb`: `b_0, b_1, b_2` (TCM), the panel of the
    /// panel kernel ([`KernelLayout::panel_columns`] columns of `n`), or the init's normals
    /// (sampled TUO); 1 when unused.
    pub fn b_wg(&self) -> u32 {
        if self.panel() {
            self.panel_columns() * self.n
        } else if self.tcm() && !self.tiles() {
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

    /// Entries of the TCM kernels' visibility flags `wvis`, one per landmark (1 when unused
    /// or without landmarks).
    pub fn vis_wg(&self) -> u32 {
        if self.tcm() {
            self.landmarks.max(1)
        } else {
            1
        }
    }

    /// Entries of the sampled TCM kernels' measurements `wz`, three per landmark (1 when
    /// unused).
    pub fn z_wg(&self) -> u32 {
        if self.tcm() && self.sampled() {
            3 * self.landmarks.max(1)
        } else {
            1
        }
    }

    /// The first of the three threads that linearise a visible landmark's measurement in
    /// sampled mode (one H row each): for the register tiles the last three of the workgroup
    /// when they own no tile (a warp that publishes little), else thread 0.
    pub fn linearise_thread(&self) -> u32 {
        let threads = self.rollout_threads();
        if self.tiles() && threads >= self.tile_count() + 3 {
            threads - 3
        } else {
            0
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
    /// step's sights `wvis` and `wz` (TCM: 1 per landmark, sampled TCM 3 more; 1 each
    /// otherwise), the
    /// small arrays (`wh` 24, `wnu` 4, `wg` 4, `wt` 8), a scalar and `whead` (16 bytes, with up
    /// to 12 of alignment). The register-tiled kernel uses its own arrays instead of `wp` and
    /// `wb`; `init` (which uses `wb`) needs less than that.
    pub fn workgroup_bytes(&self) -> u64 {
        let small = 24 + 4 + 4 + 8 + 1 + u64::from(self.vis_wg()) + u64::from(self.z_wg());
        if self.tiles() {
            self.tile_workgroup_bytes() + 4 * (u64::from(self.x_wg()) + small) + 16 + 12
        } else {
            4 * (u64::from(self.p_wg()) + u64::from(self.b_wg()) + u64::from(self.x_wg()) + small)
                + 16
                + 12
        }
    }

    /// Workgroup memory of the register-tiled kernel's own arrays (0 for the other variants):
    /// `wcol` (`2·NP` × vec4), `wbt` and `wcc` (`NP` × vec4 each) and `wcoef` (2 × vec4).
    pub fn tile_workgroup_bytes(&self) -> u64 {
        if self.tiles() {
            16 * u64::from(self.wcol_wg()) + 2 * 16 * u64::from(self.padded()) + 16 * 2
        } else {
            0
        }
    }

    /// Vectors of the register-tiled kernel's column array `wcol` (1 when unused).
    pub fn wcol_wg(&self) -> u32 {
        if self.tiles() {
            2 * self.padded()
        } else {
            1
        }
    }
}
