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
//! `⌈Ñ/W⌉` landmarks each, both Philox calls counted), and per 32 landmarks thread 0's packing of
//! the visibility flags and the `workgroupUniformLoad` (two barriers) that publishes them. These
//! are reported per landmark-step (the step's cost over `Ñ`).

mod live;
pub mod machine;
mod spirv;

use self::machine::{bandwidth_bound, h100, issue_share, occupancy, Limit};
use self::spirv::{spirv, Inst, Spirv, OP_FUNCTION_CALL, OP_LOOP_MERGE};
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
    /// Sampled mode: warp instructions of the step's shared sights per landmark-step, seen or
    /// not (0 in expected mode).
    pub sight_warp_instructions: f64,
    /// Sampled mode: barriers of the step's sights per landmark-step, seen or not.
    pub sight_barriers: f64,
    /// Warp instructions per update by part (function, warps running it).
    pub parts: Vec<(String, f64)>,
    /// The rollout loop outside the update, per landmark-step, seen or not: the landmark's
    /// unit (the visibility test, the loop's own index arithmetic) in every warp, and the
    /// step's predict unit shared by its `Ñ` landmarks (sampled mode: less the sights, which
    /// `sight_warp_instructions` holds).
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
                "scalar_chain",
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
            if sampled {
                add(
                    "mean_row",
                    m.count("mean_row", &trips, &[])? * warps(0..layout.n),
                );
            }
            add("scalar_chain", m.count("scalar_chain", &trips, &[])?);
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
    let (sight_warp_instructions, sight_barriers) = if sampled {
        sights(&m, layout)?
    } else {
        (0.0, 0.0)
    };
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

/// The update function of `layout`'s kernel, called once per visible landmark (per block in
/// the panel kernel), and the covariance predict, called once per step.
fn update_and_predict(layout: &KernelLayout) -> (&'static str, &'static str) {
    match layout.variant {
        TcmVariant::Tiles => ("tiles_update", "tile_predict"),
        TcmVariant::Panel => ("panel_block", "predict_cov"),
        TcmVariant::Workgroup | TcmVariant::Global => ("joint_update", "predict_cov"),
    }
}

/// Warp instructions of the rollout loop outside the update, per landmark-step, seen or not
/// (see [`ShaderRow::loop_warp_instructions`]). In the entry function: the loop over the work
/// units is the innermost loop around the call of the update; its `if (i == 0u)` is the
/// outermost selection in it whose true side calls the predict. Counted once, in every warp:
/// the loop's code without that true side, without the update and (sampled) without the
/// true sides that call `visible_word` or `linearise_row` (the sights and the update count
/// them); and the predict's side (its callee's loops by their trips) over `Ñ`.
fn loop_cost(m: &Spirv, layout: &KernelLayout) -> Result<f64> {
    let entry = layout.rollout_entry();
    let body = m.alive(m.body(entry)?);
    let (update, predict) = update_and_predict(layout);
    let calls = |name: &str| -> Vec<usize> {
        body.iter()
            .enumerate()
            .filter(|(_, i)| i.op == OP_FUNCTION_CALL && m.callee(i) == name)
            .map(|(k, _)| k)
            .collect()
    };
    let missing = |what: &str| Error::Gpu(format!("shader report: `{entry}`: {what}"));
    let &up = calls(update)
        .first()
        .ok_or_else(|| missing(&format!("no call of `{update}`")))?;
    let (_, merge_at, end) = Spirv::loops(&body)
        .into_iter()
        .filter(|&(h, _, e)| h < up && up < e)
        .max_by_key(|&(h, _, _)| h)
        .ok_or_else(|| missing("no loop around the update"))?;
    let sels = Spirv::selections(&body);
    // The outermost selection inside the loop whose true side holds a call of `name`.
    let outer_then = |name: &str| -> Vec<(usize, usize)> {
        let mut out: Vec<(usize, usize)> = Vec::new();
        for c in calls(name) {
            if let Some(s) = sels
                .iter()
                .filter(|s| s.at > merge_at && s.end <= end && s.then <= c && c < s.other)
                .min_by_key(|s| s.at)
            {
                if !out.contains(&(s.then, s.other)) {
                    out.push((s.then, s.other));
                }
            }
        }
        out
    };
    let predict_side = outer_then(predict)
        .into_iter()
        .filter(|&(a, _)| a > merge_at && a < end)
        .min_by_key(|&(a, _)| a)
        .ok_or_else(|| missing(&format!("no branch around the call of `{predict}`")))?;
    let mut dropped = vec![predict_side];
    if layout.mode == RolloutMode::Sampled {
        dropped.extend(outer_then("visible_word"));
        dropped.extend(outer_then("linearise_row"));
    }
    let keep = |k: usize| !dropped.iter().any(|&(a, b)| a <= k && k < b);
    let unit: Vec<&Inst> = (merge_at + 1..end)
        .filter(|&k| keep(k))
        .map(|k| body[k])
        .collect();
    let no_loops = |_: &str, _: usize| 1.0;
    let skip = [
        update,
        "linearise_row",
        "visible_word",
        "sampled_step",
        "sampled_sights",
    ];
    let own = m.count_insts(entry, &unit, &no_loops, &skip)?;
    if unit.iter().any(|i| i.op == OP_LOOP_MERGE) {
        return Err(missing(
            "a loop in the landmark unit (the report has no trips for it)",
        ));
    }
    let w = f64::from(layout.rollout_threads() / 32);
    let n = layout.n;
    let rows = f64::from((n.saturating_sub(3)).div_ceil(WORKGROUP_SIZE));
    let trips = move |f: &str, k: usize| match (f, k) {
        ("predict_cov", 0) => 6.0,
        ("predict_cov", 1) => rows,
        ("predict_cov", 2) => 3.0,
        ("predict_cov", 3) => 4.0,
        _ => 1.0,
    };
    let side: Vec<&Inst> = (predict_side.0..predict_side.1).map(|k| body[k]).collect();
    let step = m.count_insts(entry, &side, &trips, &skip)?;
    Ok(w * (own.instructions + step.instructions / f64::from(layout.landmarks.max(1))))
}

/// Sampled mode: warp instructions and barriers of one step's shared sights, per landmark
/// (see the module docs): thread 0's `sampled_step`, `sampled_sights` in the warps of its first
/// `min(Ñ, W)` threads, and per 32 landmarks `visible_word` and one `workgroupUniformLoad`
/// (two barriers, in every warp). The barrier that publishes the sights is the predict's own.
fn sights(m: &Spirv, layout: &KernelLayout) -> Result<(f64, f64)> {
    let threads = layout.rollout_threads();
    let nl = layout.landmarks;
    let words = nl.div_ceil(32);
    let trips = move |f: &str, k: usize| match (f, k) {
        ("philox", 0) => 10.0,
        ("sampled_sights", 0) => f64::from(nl.div_ceil(threads)),
        ("visible_word", 0) => f64::from(nl) / f64::from(words.max(1)),
        _ => 1.0,
    };
    let all = f64::from(threads / 32);
    let mut step = m.count("sampled_step", &trips, &[])?;
    step += m.count("sampled_sights", &trips, &[])? * warps(0..nl.min(threads));
    step += m.count("visible_word", &trips, &[])? * f64::from(words);
    step += Count {
        instructions: 2.0 * all,
        fmas: 0.0,
        barriers: 2.0 * all,
    } * f64::from(words);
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
mod tests {
    use super::*;

    fn layout(landmarks: u32, variant: TcmVariant) -> KernelLayout {
        KernelLayout {
            n: 5 + 3 * landmarks,
            landmarks,
            cost: CostKind::Tcm,
            mode: RolloutMode::Expected,
            variant,
            block: PANEL_BLOCK,
        }
    }

    /// The counter against closed forms: a tile's rank-3 update is 36 entries × 3 FMAs plus
    /// the corrected gains of its 6 rows and 6 columns (3 FMAs each); one gain row is 24 FMAs.
    #[test]
    fn counts_match_the_closed_forms() {
        let l = layout(30, TcmVariant::Tiles);
        let m = Spirv::parse(&spirv(&l, false).unwrap()).unwrap();
        let one = |_: &str, _: usize| 1.0;
        let rank3 = m.count("tile_rank3", &one, &[]).unwrap();
        assert_eq!(rank3.fmas, 36.0 * 3.0 + 12.0 * 3.0);
        assert_eq!(m.count("gain_row", &one, &[]).unwrap().fmas, 24.0);
        // The chain on the published gains: 6 dot products of 8, 8 + 16 corrections.
        let chain = m.count("scalar_chain", &one, &[]).unwrap();
        assert_eq!(chain.fmas, 6.0 * 8.0 + 8.0 + 16.0);
    }

    /// Sampled mode: a visible landmark's update has one barrier more than in expected mode
    /// in both kernels (`tiles`: the closing one, before the next linearisation reads the mean;
    /// `workgroup`: the one that publishes H), and the step's sights cost two barriers per 32
    /// landmarks (one `workgroupUniformLoad`), not two per landmark as when thread 0 ran them.
    #[test]
    fn sampled_sights_cost_two_barriers_per_32_landmarks() {
        for variant in [TcmVariant::Tiles, TcmVariant::Workgroup] {
            let expected = row(&layout(30, variant), false).unwrap();
            let mut l = layout(30, variant);
            l.mode = RolloutMode::Sampled;
            let sampled = row(&l, false).unwrap();
            assert_eq!(sampled.barriers, expected.barriers + 1.0, "{variant}");
            assert_eq!(sampled.sight_barriers, 2.0 / 30.0, "{variant}");
            assert!(sampled.sight_warp_instructions > 0.0, "{variant}");
            assert_eq!(expected.sight_warp_instructions, 0.0);
            let mut l = layout(40, variant);
            l.mode = RolloutMode::Sampled;
            assert_eq!(
                row(&l, false).unwrap().sight_barriers,
                4.0 / 40.0,
                "{variant}"
            );
        }
    }

    /// At 100 landmarks the panel kernel issues about the instructions of `global` per update
    /// (the same arithmetic, on workgroup memory instead of device memory) and touches device
    /// memory far less: its copy and triangle pass read each packed entry once per block.
    #[test]
    fn panel_rows_are_reported() {
        let panel = fit_block(layout(100, TcmVariant::Panel), REPORT_WORKGROUP_BYTES);
        assert_eq!(panel.block, 4);
        let p = row(&panel, false).unwrap();
        let g = row(&layout(100, TcmVariant::Global), false).unwrap();
        assert_eq!(p.kernel, "panel/4");
        assert!(p.workgroup_bytes <= REPORT_WORKGROUP_BYTES);
        assert!(p.workgroup_bytes > 4 * 17 * 305);
        assert!(p.fma_fraction > 0.0 && p.fma_fraction < 1.0);
        assert!(
            p.warp_instructions < 1.5 * g.warp_instructions,
            "panel {} vs global {}",
            p.warp_instructions,
            g.warp_instructions
        );
    }

    /// The register-tiled kernel issues fewer instructions and barriers per update than the
    /// workgroup-memory kernel, and trusted modules fewer than checked ones.
    #[test]
    fn tiles_beat_the_workgroup_kernel() {
        let tiles = row(&layout(30, TcmVariant::Tiles), false).unwrap();
        let checked = row(&layout(30, TcmVariant::Tiles), true).unwrap();
        let shared = row(&layout(30, TcmVariant::Workgroup), false).unwrap();
        assert_eq!(tiles.barriers, 3.0);
        assert_eq!(shared.barriers, 4.0);
        assert!(tiles.warp_instructions * 3.0 < shared.warp_instructions);
        assert!(tiles.warp_instructions < checked.warp_instructions);
        assert!(tiles.fma_fraction > 0.1 && tiles.fma_fraction < 1.0);
    }
    /// Peak live registers against hand counts on small modules. Straight code: four loaded
    /// scalars are live at the first add. A loop: `a`, read first in the body, stays live round
    /// the back edge, so at `x + y` the live values are `x`, `y`, `z`, the store's index
    /// `i + 20` (naga computes it before the stored value), `a`, `b` (used after the loop) and
    /// the counter `i` (a variable): 7, of which 1 in variables; without the loop rule `a`
    /// would end at its last use in the body (6). A `vec4` is 4 registers and its
    /// components none of their own.
    #[test]
    fn liveness_matches_hand_counts() {
        let head = "@group(0) @binding(0) var<storage, read_write> buf: array<f32>;\n\
                    @compute @workgroup_size(1)\nfn main() {\n";
        let peak = |body: &str| {
            let src = format!("{head}{body}}}\n");
            let m = Spirv::parse(&spirv::spirv_of(&src, "main", false).unwrap()).unwrap();
            liveness(&m, "main").unwrap()
        };
        let straight = peak(
            "let a = buf[0]; let b = buf[1]; let c = buf[2]; let d = buf[3];\n\
             buf[4] = a + b + c + d;\n",
        );
        assert_eq!((straight.peak, straight.in_variables), (4, 0));
        assert_eq!(straight.at, "main");
        let looped = peak(
            "let a = buf[0]; let b = buf[1];\n\
             for (var i = 0u; i < 8u; i = i + 1u) {\n\
               let x = buf[i] * a; let y = buf[i + 1u]; let z = buf[i + 2u];\n\
               buf[i + 20u] = x + y + z;\n\
             }\n\
             buf[30] = b;\n",
        );
        assert_eq!((looped.peak, looped.in_variables), (7, 1));
        let vector = peak(
            "let v = vec4<f32>(buf[0], buf[1], buf[2], buf[3]); let s = buf[4];\n\
             buf[5] = v.x * s + v.y * s + v.z * s + v.w * s;\n",
        );
        // At the first partial sum: `v` (needed for `v.z`, `v.w`), `s`, and the two products.
        assert_eq!(vector.peak, 4 + 1 + 2);
    }

    /// Callees are expanded at their calls with their own values: a function holding three
    /// values live, called where two of the caller's are live, peaks at 2 + 3 (+ its argument).
    #[test]
    fn liveness_expands_callees() {
        let src = "@group(0) @binding(0) var<storage, read_write> buf: array<f32>;\n\
                   fn f(k: u32) -> f32 {\n\
                     let p = buf[k]; let q = buf[k + 1u]; let r = buf[k + 2u];\n\
                     return p * q + r;\n\
                   }\n\
                   @compute @workgroup_size(1)\nfn main() {\n\
                     let a = buf[0]; let b = buf[1];\n\
                     buf[9] = f(4u) + a + b;\n\
                   }\n";
        let m = Spirv::parse(&spirv::spirv_of(src, "main", false).unwrap()).unwrap();
        let l = liveness(&m, "main").unwrap();
        assert_eq!((l.peak, l.at.as_str()), (5, "f"));
    }

    /// The landmark loop is counted, and more than the update alone: at 30 landmarks the tiles
    /// kernel's loop outside the update costs every warp its visibility test each
    /// landmark-step; the report's columns agree with each other.
    #[test]
    fn the_loop_and_the_binding_limit_are_reported() {
        let r = row(&layout(30, TcmVariant::Tiles), false).unwrap();
        assert!(
            r.loop_warp_instructions > 5.0 * 20.0,
            "{}",
            r.loop_warp_instructions
        );
        assert_eq!(
            r.total_warp_instructions,
            r.warp_instructions + r.loop_warp_instructions
        );
        assert_eq!(
            r.issue_fraction,
            r.useful_warp_fmas / r.total_warp_instructions
        );
        assert!(r.issue_fraction < r.fma_fraction);
        assert!(
            r.live_registers > 36 && r.live_registers <= 255,
            "{}",
            r.live_registers
        );
        let o = occupancy(r.threads, r.live_registers, r.workgroup_bytes);
        assert_eq!(r.rollouts_per_sm, o.rollouts);
        assert!(r.binding_fraction <= r.issue_fraction);
        assert_eq!(r.device_bytes, 0.0);
        // `global` at 100 landmarks: P beyond the L2 for the resident rollouts, HBM binds.
        let g = row(&layout(100, TcmVariant::Global), false).unwrap();
        assert!(g.resident_p_bytes > machine::h100::L2_BYTES);
        assert_eq!(g.device_bytes, 4.0 * (2.0 * 46_665.0 + 8.0 * 305.0));
        assert_eq!(g.binds, "bandwidth (HBM)");
        assert!(g.binding_fraction < 0.05);
    }

    #[test]
    fn bad_landmark_counts_are_errors() {
        for l in [0, MAX_REPORT_LANDMARKS + 1] {
            let e = report(&[l]).unwrap_err().to_string();
            assert!(e.contains("the report takes 1 to"), "{e}");
        }
    }
}
