//! The loop count of each kernel's units and the cut of a sector's units into dispatches
//! within the loop budget ([`LOOP_BUDGET`]: some drivers end an invocation's loops after a
//! fixed number of iterations in total), derived from the kernel shape without a device.

use super::shape::div_ceil;
use super::*;
use crate::error::{Error, Result};
use crate::eval::kinds::{CostKind, RolloutMode};

impl KernelLayout {
    /// Worst-case loop iterations of one invocation of `kernel` for one unit of each kind,
    /// `(predict unit, landmark unit)`, every landmark taken as visible. For [`Kernel::Init`] the
    /// whole kernel is the first entry; for `Prepare` and `Finish` a unit is one iteration.
    ///
    /// Counted per loop of the shaders, each inner loop fully (`W` threads, `⌈n/W⌉`
    /// rows per thread, `⌈n(n+1)/2 / W⌉` packed entries per thread):
    /// - `tcm` predict unit: the unit loop (1); the step's sights (sampled: two Philox calls
    ///   (2·10) and `sampled_sights`, `⌈Ñ/W⌉` landmarks, each up to two Philox calls,
    ///   `⌈Ñ/W⌉·(1+20)`; expected: `expected_sights`, `⌈Ñ/W⌉`); thread 0's position block
    ///   and `Q` loops (6 + 4); the row loop with its 3-column inner loop (`⌈(n−3)/W⌉·4`).
    /// - `tcm` landmark unit: the unit loop (1); `b_c = P h_cᵀ` (`⌈n/W⌉·(1+8)`);
    ///   five `dot8` and the last `s` (`6·8`); the two corrections of `b_1, b_2` (`2⌈n/W⌉`);
    ///   the triangle pass (`⌈n(n+1)/2 / W⌉`); sampled the mean (`⌈n/W⌉`).
    /// - `tcm_tiles`: straight-line tile code; the unit loop, the same sights with `W` its
    ///   own thread count, and in sampled mode the Philox calls.
    ///
    /// Thread 0's packing of the step's visibility flags (`visible_word`) is not in the
    /// landmark unit: it runs on the units of landmarks 0, 32, 64, ... ([`Self::pack_cost`]
    /// iterations each, `Ñ` over a whole step).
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
                    // Straight-line tile, gain and chain code: only the unit loop and the
                    // sights, and in sampled mode the Philox rounds.
                    let noise = self.sights_cost(self.rollout_threads())
                        + if sampled { 2 * PHILOX_LOOP } else { 0 };
                    (1 + noise, 1)
                }
                (CostKind::Tcm, _) if self.panel() => {
                    let noise = self.sights_cost(WORKGROUP_SIZE)
                        + if sampled { 2 * PHILOX_LOOP } else { 0 };
                    let predict = 1 + noise + 10 + div_ceil(n.saturating_sub(3), w) * 4;
                    (predict, 1 + super::tcm_panel::landmark_cost(self))
                }
                (CostKind::Tcm, _) => {
                    let noise = self.sights_cost(WORKGROUP_SIZE)
                        + if sampled { 2 * PHILOX_LOOP } else { 0 };
                    let predict = 1 + noise + 10 + div_ceil(n.saturating_sub(3), w) * 4;
                    let update = rows_n * 9
                        + 6 * 8
                        + 2 * rows_n
                        + div_ceil(np, w)
                        + if sampled { rows_n } else { 0 };
                    (predict, 1 + update)
                }
                (CostKind::Tuo, RolloutMode::Expected) => (1, 1),
                (CostKind::Tuo, RolloutMode::Sampled) => (1 + 2 * PHILOX_LOOP, 1),
            },
        }
    }

    /// Loop iterations of a TCM step's sights with `threads` threads: `⌈Ñ/W⌉` landmarks,
    /// in sampled mode (`sampled_sights`) of up to two Philox calls each, in expected mode
    /// (`expected_sights`) one iteration each.
    fn sights_cost(&self, threads: u32) -> u64 {
        let per = if self.sampled() {
            1 + 2 * PHILOX_LOOP
        } else {
            1
        };
        div_ceil(u64::from(self.landmarks), u64::from(threads)) * per
    }

    /// Worst-case loop iterations of one `visible_word` (thread 0 packs up to 32 flags) in a
    /// TCM rollout: run on the landmark units of landmarks 0, 32, 64, ... of each step, and
    /// once more by a dispatch that starts inside a step. 0 for every other kernel.
    pub fn pack_cost(&self, kernel: Kernel) -> u64 {
        if kernel == Kernel::Rollout && self.tcm() {
            u64::from(self.landmarks.min(32))
        } else {
            0
        }
    }

    /// Worst-case loop iterations of one whole step of `kernel`'s units: the predict unit,
    /// the landmark units, and the packing of the step's flags (`Ñ` flags in all).
    pub fn step_cost(&self, kernel: Kernel) -> u64 {
        let (predict, landmark) = self.unit_cost(kernel);
        let landmarks = u64::from(self.landmarks);
        let pack = if self.pack_cost(kernel) > 0 {
            landmarks
        } else {
            0
        };
        predict + landmark * landmarks + pack
    }

    /// Loop iterations of one dispatch of `kernel` outside its units: loading and storing the
    /// rollout's state and the terminal trace (`tcm`), and in TCM the step's sights and its
    /// first flag word again when the dispatch starts inside a step.
    pub fn fixed_cost(&self, kernel: Kernel) -> u64 {
        let resume = if kernel == Kernel::Rollout && self.tcm() {
            self.sights_cost(self.rollout_threads()) + self.pack_cost(kernel)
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
    /// Rollout units are cut at step boundaries when a whole step fits the budget
    /// ([`Self::step_cost`]); otherwise every unit is taken at its worst case, a landmark
    /// unit with a flag word packed.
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
        let step = self.step_cost(kernel);
        let worst_unit = predict.max(landmark + self.pack_cost(kernel));
        let per_chunk = if kernel == Kernel::Rollout && step <= room {
            (room / step) * ups
        } else {
            room / worst_unit
        };
        if per_chunk == 0 {
            return Err(Error::Gpu(format!(
                "one work unit of the {:?} kernel needs {} loop iterations, more than the per-dispatch loop budget of {budget} \
                 (state dimension {}): the covariance is too large for this evaluator",
                kernel,
                worst_unit + self.fixed_cost(kernel),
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
