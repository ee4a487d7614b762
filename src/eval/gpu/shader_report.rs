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

use std::collections::HashMap;

use super::tcm_panel::fit_block;
use super::{KernelLayout, TcmVariant, PANEL_BLOCK, WORKGROUP_SIZE};
use crate::error::{Error, Result};
use crate::eval::kinds::{CostKind, RolloutMode};

// SPIR-V opcodes read here.
const OP_NAME: u32 = 5;
const OP_LINE: u32 = 8;
const OP_EXT_INST: u32 = 12;
const OP_FUNCTION: u32 = 54;
const OP_FUNCTION_PARAMETER: u32 = 55;
const OP_FUNCTION_END: u32 = 56;
const OP_FUNCTION_CALL: u32 = 57;
const OP_VARIABLE: u32 = 59;
const OP_LOAD: u32 = 61;
const OP_STORE: u32 = 62;
const OP_ACCESS_CHAIN: u32 = 65;
const OP_IN_BOUNDS_ACCESS_CHAIN: u32 = 66;
const OP_COMPOSITE_CONSTRUCT: u32 = 80;
const OP_COMPOSITE_EXTRACT: u32 = 81;
const OP_COPY_OBJECT: u32 = 83;
const OP_BITCAST: u32 = 124;
const OP_CONTROL_BARRIER: u32 = 224;
const OP_PHI: u32 = 245;
const OP_LOOP_MERGE: u32 = 246;
const OP_SELECTION_MERGE: u32 = 247;
const OP_LABEL: u32 = 248;
const OP_BRANCH: u32 = 249;
const OP_RETURN: u32 = 253;
const OP_RETURN_VALUE: u32 = 254;
const OP_NO_LINE: u32 = 317;
const OP_CONSTANT_TRUE: u32 = 41;
const OP_CONSTANT_FALSE: u32 = 42;
const OP_CONSTANT_NULL: u32 = 46;
const OP_BRANCH_CONDITIONAL: u32 = 250;
const GLSL_FMA: u32 = 50;
const STORAGE_PRIVATE: u32 = 6;
const STORAGE_FUNCTION: u32 = 7;

/// Executed instructions of one function call (callees included).
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Count {
    /// Instructions a GPU issues.
    pub instructions: f64,
    /// Of which fused multiply-adds.
    pub fmas: f64,
    /// Workgroup barriers.
    pub barriers: f64,
}

impl std::ops::AddAssign for Count {
    fn add_assign(&mut self, o: Count) {
        self.instructions += o.instructions;
        self.fmas += o.fmas;
        self.barriers += o.barriers;
    }
}

impl std::ops::Mul<f64> for Count {
    type Output = Count;
    fn mul(self, k: f64) -> Count {
        Count {
            instructions: self.instructions * k,
            fmas: self.fmas * k,
            barriers: self.barriers * k,
        }
    }
}

struct Inst {
    op: u32,
    words: Vec<u32>,
}

/// A SPIR-V module cut into named functions.
struct Spirv {
    functions: HashMap<String, Vec<Inst>>,
    names: HashMap<u32, String>,
    register_ptrs: std::collections::HashSet<u32>,
    constants: HashMap<u32, bool>,
    glsl: u32,
}

impl Spirv {
    fn parse(words: &[u32]) -> Spirv {
        let mut names = HashMap::new();
        let mut functions = HashMap::new();
        let mut register_ptrs = std::collections::HashSet::new();
        let mut constants = HashMap::new();
        let mut glsl = u32::MAX;
        let mut current: Option<(u32, Vec<Inst>)> = None;
        let mut ids = Vec::new();
        let mut i = 5;
        while i < words.len() {
            let op = words[i] & 0xffff;
            let len = (words[i] >> 16).max(1) as usize;
            let w = words[i + 1..(i + len).min(words.len())].to_vec();
            match op {
                OP_NAME => {
                    let bytes: Vec<u8> = w[1..].iter().flat_map(|x| x.to_le_bytes()).collect();
                    let end = bytes.iter().position(|&b| b == 0).unwrap_or(bytes.len());
                    names.insert(w[0], String::from_utf8_lossy(&bytes[..end]).into_owned());
                }
                11 => glsl = w[0], // OpExtInstImport
                OP_CONSTANT_TRUE => {
                    constants.insert(w[1], true);
                }
                // A bool OpConstantNull is false (a branch condition is a bool).
                OP_CONSTANT_FALSE | OP_CONSTANT_NULL => {
                    constants.insert(w[1], false);
                }
                OP_VARIABLE if matches!(w[2], STORAGE_PRIVATE | STORAGE_FUNCTION) => {
                    register_ptrs.insert(w[1]);
                }
                OP_ACCESS_CHAIN | OP_IN_BOUNDS_ACCESS_CHAIN if register_ptrs.contains(&w[2]) => {
                    register_ptrs.insert(w[1]);
                }
                _ => {}
            }
            match op {
                OP_FUNCTION => current = Some((w[1], Vec::new())),
                OP_FUNCTION_END => {
                    if let Some((id, body)) = current.take() {
                        ids.push(id);
                        functions.insert(id.to_string(), body);
                    }
                }
                _ => {
                    if let Some((_, body)) = current.as_mut() {
                        body.push(Inst { op, words: w });
                    }
                }
            }
            i += len;
        }
        let functions = functions
            .into_iter()
            .map(|(id, body)| {
                let id: u32 = id.parse().expect("an id");
                (names.get(&id).cloned().unwrap_or(id.to_string()), body)
            })
            .collect();
        Spirv {
            functions,
            names,
            register_ptrs,
            constants,
            glsl,
        }
    }

    fn free(&self, inst: &Inst) -> bool {
        match inst.op {
            OP_LABEL
            | OP_LOOP_MERGE
            | OP_SELECTION_MERGE
            | OP_BRANCH
            | OP_RETURN
            | OP_RETURN_VALUE
            | OP_FUNCTION_PARAMETER
            | OP_VARIABLE
            | OP_LINE
            | OP_NO_LINE
            | OP_PHI
            | OP_COMPOSITE_CONSTRUCT
            | OP_COMPOSITE_EXTRACT
            | OP_COPY_OBJECT
            | OP_BITCAST
            | OP_FUNCTION_CALL => true,
            OP_LOAD => self.register_ptrs.contains(&inst.words[2]),
            OP_STORE => self.register_ptrs.contains(&inst.words[0]),
            OP_ACCESS_CHAIN | OP_IN_BOUNDS_ACCESS_CHAIN => {
                self.register_ptrs.contains(&inst.words[1])
            }
            _ => false,
        }
    }

    /// Executed instructions of one call of `name`; `trips(function, k)` is the trip count of
    /// the k-th loop of a function, and `skip` the callees left out (counted apart).
    fn count(
        &self,
        name: &str,
        trips: &dyn Fn(&str, usize) -> f64,
        skip: &[&str],
    ) -> Result<Count> {
        let body = self.functions.get(name).ok_or_else(|| {
            Error::Gpu(format!("shader report: no function `{name}` in the SPIR-V"))
        })?;
        let mut total = Count::default();
        // Open loops: (merge label, multiplier inside).
        let mut stack: Vec<(u32, f64)> = Vec::new();
        let mut mult = 1.0;
        let mut loops = 0;
        // Branches on a constant (`if (SAMPLED)`): the dead side, from its first label up to
        // the label that ends it, is not executed.
        let mut dead: HashMap<u32, u32> = HashMap::new();
        let mut skipping: Option<u32> = None;
        let mut merge = 0;
        for inst in body {
            if let Some(end) = skipping {
                if inst.op == OP_LABEL && inst.words[0] == end {
                    skipping = None;
                } else {
                    continue;
                }
            }
            if inst.op == OP_LABEL {
                if let Some(&end) = dead.get(&inst.words[0]) {
                    skipping = Some(end);
                    continue;
                }
            }
            if inst.op == OP_SELECTION_MERGE {
                merge = inst.words[0];
            }
            if inst.op == OP_BRANCH_CONDITIONAL {
                if let Some(&c) = self.constants.get(&inst.words[0]) {
                    let (then, other) = (inst.words[1], inst.words[2]);
                    if c && other != merge {
                        dead.insert(other, merge);
                    } else if !c && then != merge {
                        dead.insert(then, other);
                    }
                    continue;
                }
            }
            if inst.op == OP_LABEL {
                while stack.last().is_some_and(|&(m, _)| m == inst.words[0]) {
                    stack.pop();
                    mult = stack.last().map_or(1.0, |&(_, m)| m);
                }
                continue;
            }
            if inst.op == OP_LOOP_MERGE {
                mult *= trips(name, loops);
                loops += 1;
                stack.push((inst.words[0], mult));
                continue;
            }
            if inst.op == OP_FUNCTION_CALL {
                let callee = self
                    .names
                    .get(&inst.words[2])
                    .cloned()
                    .unwrap_or_else(|| inst.words[2].to_string());
                if !skip.contains(&callee.as_str()) {
                    total += self.count(&callee, trips, skip)? * mult;
                }
                continue;
            }
            if self.free(inst) {
                continue;
            }
            total.instructions += mult;
            if inst.op == OP_EXT_INST && inst.words[2] == self.glsl && inst.words[3] == GLSL_FMA {
                total.fmas += mult;
            }
            if inst.op == OP_CONTROL_BARRIER {
                total.barriers += mult;
            }
        }
        Ok(total)
    }
}

/// naga's SPIR-V of `layout`'s rollout entry point, trusted or checked as wgpu would make it.
fn spirv(layout: &KernelLayout, checked: bool) -> Result<Vec<u32>> {
    spirv_of(&layout.source(), layout.rollout_entry(), checked)
}

/// naga's SPIR-V of entry point `entry` of the WGSL module `source`.
fn spirv_of(source: &str, entry: &str, checked: bool) -> Result<Vec<u32>> {
    use naga::back::spv;
    use naga::proc::{BoundsCheckPolicies, BoundsCheckPolicy};
    let module = naga::front::wgsl::parse_str(source)
        .map_err(|e| Error::Gpu(format!("shader report: {}", e.emit_to_string(source))))?;
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .map_err(|e| Error::Gpu(format!("shader report: {}", e.emit_to_string(source))))?;
    let policy = if checked {
        BoundsCheckPolicy::Restrict
    } else {
        BoundsCheckPolicy::Unchecked
    };
    let options = spv::Options {
        flags: spv::WriterFlags::DEBUG,
        bounds_check_policies: BoundsCheckPolicies {
            index: policy,
            buffer: policy,
            image_load: policy,
            binding_array: policy,
        },
        force_loop_bounding: checked,
        ..Default::default()
    };
    let pipeline = spv::PipelineOptions {
        shader_stage: naga::ShaderStage::Compute,
        entry_point: entry.to_string(),
    };
    spv::write_vec(&module, &info, &options, Some(&pipeline))
        .map_err(|e| Error::Gpu(format!("shader report: SPIR-V: {e}")))
}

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
    let m = Spirv::parse(&words);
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
    })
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
        ("philox4x32_10", 0) => 10.0,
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

/// The report: every TCM kernel, trusted and checked, expected and sampled, at `landmarks`
/// (the panel kernel, named `panel/B`, with the largest block `B` whose panel fits
/// [`REPORT_WORKGROUP_BYTES`]).
pub fn report(landmarks: &[u32]) -> Result<Vec<ShaderRow>> {
    let mut rows = Vec::new();
    for &l in landmarks {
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
        let m = Spirv::parse(&spirv(&l, false).unwrap());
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
}
