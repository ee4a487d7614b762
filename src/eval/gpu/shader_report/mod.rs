//! The shader report (`ceslam bench --shader-report`): what one landmark update of each TCM
//! kernel issues, estimated from naga's SPIR-V without a GPU (method in `docs/PERFORMANCE.md`).
//!
//! Each kernel is translated by naga for its rollout entry point as wgpu's Vulkan backend
//! would, trusted (no runtime checks: what the evaluator creates off GL) or checked (index
//! clamps and loop counters). Per function the executed instructions are counted: every
//! instruction of a block once, loop bodies times their trip count (given per kernel, in the
//! order the loops appear), both sides of a branch (the worst warp), callees expanded. What a
//! GPU compiles away is not counted: labels and merges, unconditional branches, returns and
//! calls of inlined functions, `OpPhi`, composite extracts and constructs, bitcasts, and loads,
//! stores and access chains of function and private variables (registers). A landmark update
//! then costs, in warp instructions, each part's count times the warps that run it (the tile
//! roles are known: tile column 0, the landmark's tile column and row, the gain rows, the one
//! chain thread). The useful work is `3·n(n+1)/2 + 24n` FMAs; issue-bound, the fraction of the
//! f32 FMA peak is useful warp FMAs over issued warp instructions.
//!
//! Sampled mode adds, per visible landmark, the linearisation (three threads of one warp, one
//! H row each) and in the `workgroup` and `global` kernels the barrier that publishes it; and
//! per step the truth's sights, which every landmark-step pays whether it is seen or not:
//! thread 0's step of the truth and the EKF mean, the sights and measurement noise of all
//! landmarks in parallel (`sampled_sights`, the warps holding the first `min(Ñ, W)` threads,
//! `⌈Ñ/W⌉` landmarks each, both Philox calls counted). Expected mode's sights are the sight
//! table's flags at θ (`expected_sights`, in the same warps). In both modes, per 32 landmarks,
//! thread 0 packs the visibility flags and a `workgroupUniformLoad` (two barriers) publishes
//! them. These are reported per landmark-step (the step's cost over `Ñ`).
//!
//! The rollout loop outside the update (`unit_loop.rs`: the visibility test, the loop's index
//! arithmetic, the predict's share) is counted per landmark-step and added to the update with
//! the sights (every landmark seen). Peak live registers are estimated on the same SPIR-V
//! (`live.rs`), and an H100 model (`machine.rs`) turns them, the threads and the workgroup
//! bytes into resident rollouts per SM and its limit, and the bytes each update moves into a
//! bandwidth bound; the report gives the least of the issue-bound, occupancy-adjusted and
//! bandwidth-bound fractions of the FMA peak and names the one that binds.

mod live;
pub mod machine;
mod spirv;
mod unit_loop;

use self::machine::{bandwidth_bound, h100, issue_share, occupancy, Limit};
use self::spirv::{spirv, spirv_with_subgroups, Spirv};
use self::unit_loop::loop_cost;
use super::tcm_panel::fit_block;
use super::{KernelLayout, TcmVariant, PANEL_BLOCK, WORKGROUP_SIZE};
use crate::error::{Error, Result};
use crate::eval::kinds::{CostKind, RolloutMode};

use self::live::liveness;
pub use self::live::Liveness;
pub use self::spirv::Count;

/// One row of the report: one kernel at one map size.
#[derive(Clone, Debug, PartialEq, serde::Serialize)]
pub struct ShaderRow {
    /// Kernel variant.
    pub kernel: String,
    /// Rollout mode.
    pub mode: String,
    /// Trusted (no runtime checks) or checked module.
    pub checked: bool,
    /// Mapped landmarks.
    pub landmarks: u32,
    /// State dimension.
    pub n: u32,
    /// Threads per rollout.
    pub threads: u32,
    /// Warp instructions issued per landmark update.
    pub warp_instructions: f64,
    /// Useful warp FMAs per update: `(3·n(n+1)/2 + 24n) / 32`.
    pub useful_warp_fmas: f64,
    /// Barriers per update.
    pub barriers: f64,
    /// Workgroup memory per rollout, bytes.
    pub workgroup_bytes: u64,
    /// Covariance registers per rollout (tiles × 36), 0 where P is in memory.
    pub p_registers: u32,
    /// Issue-bound estimate of the fraction of the f32 FMA peak.
    pub fma_fraction: f64,
    /// Warp instructions of the step's shared sights per landmark-step, seen or not (sampled:
    /// the truth's move, sights and noise; expected: the sight table's flags at θ; both: the
    /// packing of the flags).
    pub sight_warp_instructions: f64,
    /// Barriers of the step's sights per landmark-step, seen or not.
    pub sight_barriers: f64,
    /// `sight_warp_instructions` of the module built with subgroup operations (the flag
    /// words by `subgroupOr`, 32 lanes a subgroup), which a device with them runs; every
    /// other column is the module without them.
    pub sight_warp_instructions_subgroups: f64,
    /// Warp instructions per update by part (function, warps running it).
    pub parts: Vec<(String, f64)>,
    /// The rollout loop outside the update, per landmark-step, seen or not: the landmark's
    /// unit (the visibility test, the loop's own index arithmetic) in every warp, and the
    /// step's predict unit shared by its `Ñ` landmarks, less the sights, which
    /// `sight_warp_instructions` holds.
    pub loop_warp_instructions: f64,
    /// Per update with the loop counted: the update, the loop and the sights of one
    /// landmark-step (every landmark seen; at a share `f` seen the last two count `1/f` times).
    pub total_warp_instructions: f64,
    /// Issue-bound fraction of the FMA peak with the loop counted.
    pub issue_fraction: f64,
    /// Peak live 32-bit registers per thread (estimate on naga's SPIR-V, `live.rs`).
    pub live_registers: u32,
    /// The function the peak is in.
    pub live_at: String,
    /// Of the peak, registers held in function and private variables.
    pub live_in_variables: u32,
    /// H100: registers per thread the compiler may use.
    pub register_cap: u32,
    /// H100: registers allocated per thread.
    pub registers_allocated: u32,
    /// The estimate exceeds the cap: spills.
    pub spills: bool,
    /// H100: rollouts resident per SM.
    pub rollouts_per_sm: u32,
    /// The limit that sets them.
    pub rollout_limit: Limit,
    /// Resident warps per SM.
    pub resident_warps: u32,
    /// The issue-bound fraction times the share of the issue rate the resident warps keep.
    pub occupancy_fraction: f64,
    /// Bytes each update reads and writes through L2 (P where it is in device memory, the
    /// tables), and of those the bytes that go to device memory (P when the resident
    /// rollouts' covariances do not fit the L2).
    pub l2_bytes: f64,
    /// Of those, the bytes to device memory.
    pub device_bytes: f64,
    /// Bytes of P held in device memory by all resident rollouts of the chip (0 where P is in
    /// registers or workgroup memory), against the L2's 50 MB.
    pub resident_p_bytes: u64,
    /// The fraction of the FMA peak the memory traffic allows (L2 and device memory, the
    /// smaller).
    pub bandwidth_fraction: f64,
    /// The fraction of the FMA peak of the binding limit, and which binds: `issue`,
    /// `occupancy (<limit>)`, `bandwidth (L2)` or `bandwidth (HBM)` (with `; spills, an
    /// upper bound` where the estimate exceeds the register cap), or `does not fit an SM`
    /// (0).
    pub binding_fraction: f64,
    /// Which limit binds.
    pub binds: String,
}

/// Warps (of 32) that hold at least one of `threads`.
fn warps(threads: impl Iterator<Item = u32>) -> f64 {
    let mut w: Vec<u32> = threads.map(|t| t / 32).collect();
    w.sort_unstable();
    w.dedup();
    w.len() as f64
}

/// The report row of `layout` (a TCM layout).
pub fn row(layout: &KernelLayout, checked: bool) -> Result<ShaderRow> {
    let words = spirv(layout, checked)?;
    let m = Spirv::parse(&words)?;
    let n = f64::from(layout.n);
    let packed = f64::from(layout.packed());
    let sampled = layout.mode == RolloutMode::Sampled;
    let per = |items: f64, threads: u32| (items / f64::from(threads)).ceil();
    let mut breakdown = Vec::new();
    let update = match layout.variant {
        TcmVariant::Tiles => {
            let trips = |_f: &str, _k: usize| 1.0;
            let parts = [
                "tile_publish_pose",
                "tile_publish_lower",
                "tile_publish_upper",
                "tile_publish_diag",
                "gain_row",
                "preload_h0",
                "scalar_chain",
                "correct_row",
                "tile_rank3",
                "mean_row",
                "linearise_row",
            ];
            let w_all = f64::from(layout.rollout_threads() / 32);
            let mut total = Count::default();
            let mut add = |name: &str, c: Count| {
                breakdown.push((name.to_string(), c.instructions));
                total += c;
            };
            add(
                "tiles_update",
                m.count("tiles_update", &trips, &parts)? * w_all,
            );
            let s = layout.tiles_per_side();
            let first = |c: u32| (0..c).map(|k| s - k).sum::<u32>();
            // Average over the landmarks' tile columns.
            // The diagonal tile (jc, jc) is first in its tile column.
            let mut lower = 0.0;
            let mut upper = 0.0;
            for l in 0..layout.landmarks {
                let jc = (5 + 3 * l + 1) / 6;
                lower += warps(first(jc) + 1..first(jc) + s - jc);
                upper += warps((0..jc).map(|c| first(c) + jc - c));
            }
            let nl = f64::from(layout.landmarks.max(1));
            add(
                "tile_publish_pose",
                m.count("tile_publish_pose", &trips, &[])? * warps(0..s),
            );
            add(
                "tile_publish_lower",
                m.count("tile_publish_lower", &trips, &[])? * (lower / nl),
            );
            add(
                "tile_publish_upper",
                m.count("tile_publish_upper", &trips, &[])? * (upper / nl),
            );
            add(
                "tile_publish_diag",
                m.count("tile_publish_diag", &trips, &[])?,
            );
            add(
                "gain_row",
                m.count("gain_row", &trips, &[])? * warps(0..layout.padded()),
            );
            let chain = layout.chain_thread();
            add(
                "preload_h0",
                m.count("preload_h0", &trips, &[])? * warps(chain..chain + 1),
            );
            if sampled {
                add(
                    "mean_row",
                    m.count("mean_row", &trips, &[])? * warps(0..layout.n),
                );
            }
            add("scalar_chain", m.count("scalar_chain", &trips, &[])?);
            add(
                "correct_row",
                m.count("correct_row", &trips, &[])? * warps(0..layout.padded()),
            );
            add(
                "tile_rank3",
                m.count("tile_rank3", &trips, &[])? * warps(0..layout.tile_count()),
            );
            if sampled {
                let lin = layout.linearise_thread();
                add(
                    "linearise_row",
                    m.count("linearise_row", &trips, &[])? * warps(lin..lin + 3),
                );
            }
            total
        }
        TcmVariant::Panel => {
            // One full block of B landmarks (`panel_block`), per landmark: its loops in order
            // the copy, the landmarks, the projection's rows and H entries, the two
            // corrections, (sampled) the mean, the panel update (its trips averaged over the
            // block's landmarks: the last has none) and the triangle pass.
            let w = WORKGROUP_SIZE;
            let rows = per(n, w);
            let b = layout.block.max(1);
            let cols = |m: u32| f64::from(5 + 3 * m);
            let panel_avg =
                (0..b - 1).map(|p| per(n * cols(b - 1 - p), w)).sum::<f64>() / f64::from(b);
            let mut kinds = vec![per(n * cols(b), w), f64::from(b), rows, 8.0, rows, rows];
            if sampled {
                kinds.push(rows);
            }
            kinds.push(panel_avg);
            kinds.push(per(packed, w));
            let trips = move |f: &str, k: usize| match f {
                "panel_block" => kinds.get(k).copied().unwrap_or(1.0),
                "pdot8" => 8.0,
                _ => 1.0,
            };
            let mut c = m.count("panel_block", &trips, &["linearise_row"])?
                * (f64::from(w / 32) / f64::from(b));
            breakdown.push(("panel_block".to_string(), c.instructions));
            if sampled {
                let lin = layout.linearise_thread();
                let l = m.count("linearise_row", &trips, &[])? * warps(lin..lin + 3);
                breakdown.push(("linearise_row".to_string(), l.instructions));
                c += l;
            }
            c
        }
        TcmVariant::Workgroup | TcmVariant::Global => {
            let w = WORKGROUP_SIZE;
            let rows = per(n, w);
            let trips = move |f: &str, k: usize| match (f, k) {
                ("joint_update", 0) => rows,
                ("joint_update", 1) | ("dot8", _) => 8.0,
                ("joint_update", 2) | ("joint_update", 3) => rows,
                ("joint_update", 4) => per(packed, w),
                ("joint_update", 5) => {
                    if sampled {
                        rows
                    } else {
                        0.0
                    }
                }
                _ => 1.0,
            };
            let mut c = m.count("joint_update", &trips, &[])? * f64::from(w / 32);
            breakdown.push(("joint_update".to_string(), c.instructions));
            if sampled {
                let lin = layout.linearise_thread();
                let l = m.count("linearise_row", &trips, &[])? * warps(lin..lin + 3);
                breakdown.push(("linearise_row".to_string(), l.instructions));
                c += l;
                // The barrier that publishes H and the innovations, in every warp.
                c += Count {
                    instructions: f64::from(w / 32),
                    fmas: 0.0,
                    barriers: f64::from(w / 32),
                };
            }
            c
        }
    };
    let (sight_warp_instructions, sight_barriers) = sights(&m, layout)?;
    let with_subgroups = Spirv::parse(&spirv_with_subgroups(layout, checked)?)?;
    let (sight_warp_instructions_subgroups, _) = sights(&with_subgroups, layout)?;
    let useful = (3.0 * packed + 24.0 * n) / 32.0;
    let p_registers = if layout.variant == TcmVariant::Tiles {
        36 * layout.tile_count()
    } else {
        0
    };
    let loop_warp_instructions = loop_cost(&m, layout)?;
    let total = update.instructions + loop_warp_instructions + sight_warp_instructions;
    let issue_fraction = useful / total;
    let live = liveness(&m, layout.rollout_entry())?;
    let occ = occupancy(
        layout.rollout_threads(),
        live.peak,
        layout.workgroup_bytes(),
    );
    let occupancy_fraction = issue_fraction * issue_share(occ.warps);
    let traffic = traffic(layout);
    let resident_p_bytes = if traffic.p_bytes > 0.0 {
        u64::from(h100::SMS) * u64::from(occ.rollouts) * 4 * u64::from(layout.packed())
    } else {
        0
    };
    let device_bytes = if resident_p_bytes > h100::L2_BYTES {
        traffic.p_bytes
    } else {
        0.0
    };
    let fmas = 32.0 * useful;
    let by_l2 = bandwidth_bound(fmas, traffic.l2_bytes(), h100::L2_BYTES_PER_S);
    let by_hbm = bandwidth_bound(fmas, device_bytes, h100::HBM_BYTES_PER_S);
    let bandwidth_fraction = by_l2.min(by_hbm);
    let (binding_fraction, binds) = if occ.rollouts == 0 {
        (0.0, format!("does not fit an SM ({})", occ.limit))
    } else if bandwidth_fraction < occupancy_fraction {
        let level = if by_hbm <= by_l2 { "HBM" } else { "L2" };
        (bandwidth_fraction, format!("bandwidth ({level})"))
    } else if occupancy_fraction < issue_fraction {
        (occupancy_fraction, format!("occupancy ({})", occ.limit))
    } else {
        (issue_fraction, "issue".to_string())
    };
    // Spilled registers go to local memory: the estimate then holds only as an upper bound.
    let binds = if occ.spills && occ.rollouts > 0 {
        format!("{binds}; spills, an upper bound")
    } else {
        binds
    };
    Ok(ShaderRow {
        kernel: if layout.panel() {
            format!("panel/{}", layout.block)
        } else {
            layout.variant.to_string()
        },
        mode: layout.mode.to_string(),
        checked,
        landmarks: layout.landmarks,
        n: layout.n,
        threads: layout.rollout_threads(),
        warp_instructions: update.instructions,
        useful_warp_fmas: useful,
        barriers: update.barriers / f64::from(layout.rollout_threads() / 32),
        workgroup_bytes: layout.workgroup_bytes(),
        p_registers,
        fma_fraction: useful / update.instructions,
        sight_warp_instructions,
        sight_barriers,
        sight_warp_instructions_subgroups,
        parts: breakdown,
        loop_warp_instructions,
        total_warp_instructions: total,
        issue_fraction,
        live_registers: live.peak,
        live_at: live.at,
        live_in_variables: live.in_variables,
        register_cap: occ.cap,
        registers_allocated: occ.allocated,
        spills: occ.spills,
        rollouts_per_sm: occ.rollouts,
        rollout_limit: occ.limit,
        resident_warps: occ.warps,
        occupancy_fraction,
        l2_bytes: traffic.l2_bytes(),
        device_bytes,
        resident_p_bytes,
        bandwidth_fraction,
        binding_fraction,
        binds,
    })
}

/// Bytes one landmark update moves through L2 (see [`traffic`]).
#[derive(Clone, Copy, Debug, PartialEq)]
struct Traffic {
    /// The covariance's reads and writes in device memory.
    p_bytes: f64,
    /// The tables: the landmark's H rows (24 f32) and its sight entry (2 f32).
    table_bytes: f64,
}

impl Traffic {
    fn l2_bytes(&self) -> f64 {
        self.p_bytes + self.table_bytes
    }
}

/// Bytes one landmark update moves through L2: `global` reads the 8 columns H touches
/// (`8n` f32) and reads and writes the packed triangle (`2·n(n+1)/2`); the panel kernel reads
/// its panel (`(5 + 3B)·n`) and reads and writes the triangle once per block of `B`; `tiles`
/// and `workgroup` keep P on the chip (read and written once per dispatch, not counted). All
/// read the tables' 26 f32.
fn traffic(layout: &KernelLayout) -> Traffic {
    let n = f64::from(layout.n);
    let packed = f64::from(layout.packed());
    let p_bytes = match layout.variant {
        TcmVariant::Global => 4.0 * (2.0 * packed + 8.0 * n),
        TcmVariant::Panel => {
            let b = f64::from(layout.block.max(1));
            4.0 * (2.0 * packed + f64::from(layout.panel_columns()) * n) / b
        }
        TcmVariant::Tiles | TcmVariant::Workgroup => 0.0,
    };
    Traffic {
        p_bytes,
        table_bytes: 4.0 * 26.0,
    }
}

/// Warp instructions and barriers of one step's shared sights, per landmark (see the module
/// docs): sampled, thread 0's `sampled_step` and `sampled_sights` in the warps of its first
/// `min(Ñ, W)` threads; expected, `expected_sights` in those warps; both, per 32 landmarks
/// `flag_word` (without subgroups: its test of thread 0, the store and the
/// `workgroupUniformLoad`'s two barriers in every warp, and thread 0's `visible_word` in one
/// warp; with them, all of it in every warp, each lane packing one flag of 32 lanes). The
/// barrier that publishes the sights is the predict's own.
fn sights(m: &Spirv, layout: &KernelLayout) -> Result<(f64, f64)> {
    let threads = layout.rollout_threads();
    let nl = layout.landmarks;
    let words = nl.div_ceil(32);
    let trips = move |f: &str, k: usize| match (f, k) {
        ("philox4x32_10", 0) => 10.0,
        ("sampled_sights", 0) | ("expected_sights", 0) => f64::from(nl.div_ceil(threads)),
        ("visible_word", 0) => f64::from(nl) / f64::from(words.max(1)),
        // One flag a lane of a 32-lane subgroup.
        ("flag_word", 0) => 1.0,
        _ => 1.0,
    };
    let all = f64::from(threads / 32);
    let mut step = Count::default();
    if layout.mode == RolloutMode::Sampled {
        step += m.count("sampled_step", &trips, &[])?;
        step += m.count("sampled_sights", &trips, &[])? * warps(0..nl.min(threads));
    } else {
        step += m.count("expected_sights", &trips, &[])? * warps(0..nl.min(threads));
    }
    step += m.count("flag_word", &trips, &["visible_word"])? * all * f64::from(words);
    if m.functions.contains_key("visible_word") {
        step += m.count("visible_word", &trips, &[])? * f64::from(words);
    }
    let per = f64::from(nl.max(1));
    Ok((step.instructions / per, step.barriers / all / per))
}

/// Workgroup memory the report sizes the panel kernel's block for (lavapipe's
/// `max_compute_workgroup_storage_size`, and the Vulkan minimum of many desktop GPUs).
pub const REPORT_WORKGROUP_BYTES: u64 = 32768;

/// The most landmarks the report takes (a state of 3,005, well past any kernel's limit).
pub const MAX_REPORT_LANDMARKS: u32 = 1000;

/// The report: every TCM kernel, trusted and checked, expected and sampled, at `landmarks`
/// (the panel kernel, named `panel/B`, with the largest block `B` whose panel fits
/// [`REPORT_WORKGROUP_BYTES`]).
pub fn report(landmarks: &[u32]) -> Result<Vec<ShaderRow>> {
    let mut rows = Vec::new();
    for &l in landmarks {
        if l == 0 || l > MAX_REPORT_LANDMARKS {
            return Err(Error::Gpu(format!(
                "shader report: --landmarks {l}: the report takes 1 to {MAX_REPORT_LANDMARKS} landmarks"
            )));
        }
        for mode in [RolloutMode::Expected, RolloutMode::Sampled] {
            for variant in TcmVariant::ALL {
                for checked in [false, true] {
                    let layout = KernelLayout {
                        n: 5 + 3 * l,
                        landmarks: l,
                        cost: CostKind::Tcm,
                        mode,
                        variant,
                        block: PANEL_BLOCK,
                    };
                    let layout = if layout.panel() {
                        fit_block(layout, REPORT_WORKGROUP_BYTES)
                    } else {
                        layout
                    };
                    rows.push(row(&layout, checked)?);
                }
            }
        }
    }
    Ok(rows)
}

#[cfg(test)]
mod tests;
