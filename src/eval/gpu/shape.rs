//! The kernel shape ([`KernelLayout`], [`TcmVariant`]) and everything derived from it without a
//! device: the per-rollout state layout, workgroup sizes, the loop count of each kernel's
//! units and the cut of a sector's units into dispatches within the loop budget.

use std::fmt;
use std::hash::{Hash, Hasher};

use super::*;
use crate::error::{Error, Result};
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

    /// Entries of the sampled TCM kernels' visibility flags `wvis`, one per landmark (1 when
    /// unused or without landmarks).
    pub fn vis_wg(&self) -> u32 {
        if self.tcm() && self.sampled() {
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
    /// step's sights `wvis` and `wz` (sampled TCM: 1 and 3 per landmark; 1 each otherwise), the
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
    /// `wcol` (`2·NP` × vec4), `wbt` (`NP` × vec4) and `wcoef` (2 × vec4).
    pub fn tile_workgroup_bytes(&self) -> u64 {
        if self.tiles() {
            16 * u64::from(self.wcol_wg()) + 16 * u64::from(self.padded()) + 16 * 2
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

    /// Worst-case loop iterations of one invocation of `kernel` for one unit of each kind,
    /// `(predict unit, landmark unit)`, every landmark taken as visible. For [`Kernel::Init`] the
    /// whole kernel is the first entry; for `Prepare` and `Finish` a unit is one iteration.
    ///
    /// Counted per loop of the shaders, each inner loop fully (`W` threads, `⌈n/W⌉`
    /// rows per thread, `⌈n(n+1)/2 / W⌉` packed entries per thread):
    /// - `tcm` predict unit: the unit loop (1); sampled: two Philox calls (2·10) and the
    ///   step's sights (`sampled_sights`: `⌈Ñ/W⌉` landmarks, each up to two Philox calls,
    ///   `⌈Ñ/W⌉·(1+20)`); thread 0's position block and `Q` loops (6 + 4); the row loop with
    ///   its 3-column inner loop (`⌈(n−3)/W⌉·4`).
    /// - `tcm` landmark unit: the unit loop (1); sampled: thread 0's packing of 32 visibility
    ///   flags (`min(Ñ, 32)`, counted on every landmark unit); `b_c = P h_cᵀ` (`⌈n/W⌉·(1+8)`);
    ///   five `dot8` and the last `s` (`6·8`); the two corrections of `b_1, b_2` (`2⌈n/W⌉`);
    ///   the triangle pass (`⌈n(n+1)/2 / W⌉`); sampled the mean (`⌈n/W⌉`).
    /// - `tcm_tiles`: straight-line tile code; the unit loop, and in sampled mode the same
    ///   Philox, sights and packing loops with `W` its own thread count.
    /// - `tuo_expected`: 1 per unit; `tuo_sample`: predict 1 + two Philox calls, landmark 1.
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
                    // sampled mode the Philox rounds, the sights and the flag packing.
                    let noise = if sampled {
                        2 * PHILOX_LOOP + self.sights_cost(self.rollout_threads())
                    } else {
                        0
                    };
                    let measure = if sampled { self.pack_cost() } else { 0 };
                    (1 + noise, 1 + measure)
                }
                (CostKind::Tcm, _) if self.panel() => {
                    let noise = if sampled {
                        2 * PHILOX_LOOP + self.sights_cost(WORKGROUP_SIZE)
                    } else {
                        0
                    };
                    let predict = 1 + noise + 10 + div_ceil(n.saturating_sub(3), w) * 4;
                    let measure = if sampled { self.pack_cost() } else { 0 };
                    (predict, 1 + measure + super::tcm_panel::landmark_cost(self))
                }
                (CostKind::Tcm, _) => {
                    let noise = if sampled {
                        2 * PHILOX_LOOP + self.sights_cost(WORKGROUP_SIZE)
                    } else {
                        0
                    };
                    let predict = 1 + noise + 10 + div_ceil(n.saturating_sub(3), w) * 4;
                    let measure = if sampled { self.pack_cost() } else { 0 };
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

    /// Loop iterations of `sampled_sights` with `threads` threads: `⌈Ñ/W⌉` landmarks of up
    /// to two Philox calls each.
    fn sights_cost(&self, threads: u32) -> u64 {
        div_ceil(u64::from(self.landmarks), u64::from(threads)) * (1 + 2 * PHILOX_LOOP)
    }

    /// Loop iterations of `visible_word` (thread 0 packs up to 32 flags).
    fn pack_cost(&self) -> u64 {
        u64::from(self.landmarks.min(32))
    }

    /// Loop iterations of one dispatch of `kernel` outside its units: loading and storing the
    /// rollout's state and the terminal trace (`tcm`), and in sampled TCM the step's sights
    /// again when the dispatch starts inside a step.
    pub fn fixed_cost(&self, kernel: Kernel) -> u64 {
        let resume = if kernel == Kernel::Rollout && self.tcm() && self.sampled() {
            self.sights_cost(self.rollout_threads())
        } else {
            0
        };
        resume + self.io_cost(kernel)
    }

    fn io_cost(&self, kernel: Kernel) -> u64 {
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
            (Kernel::Rollout, CostKind::Tcm) if self.p_global() => {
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
}
