//! The WGSL a pipeline is created from: the generated header (every constant the shaders
//! share with the host, from the Rust constants that define it) joined with the shader
//! modules under `shaders/`, each named after its Rust twin where it has one, in the one
//! order of [`PIPELINES`]: the structs and bindings (`bindings`), Philox
//! (`philox4x32_10`), the sensor (`sensor`), the motion model (`step_pose`), the covariance
//! (`filter`), the sampled step (`sampled`, TCM only), the braking screen (`stopping`), the
//! kernels `prepare` and `init`, the rollout kernel, and `finish`. A TCM pipeline's rollout
//! kernel is the step loop (`tcm_steps`, written once) and exactly one TCM kernel module
//! (`tcm`, `tcm_tiles` after the generated tile code, or `tcm_panel`) that defines the
//! loop's kernel-specific functions under the same names; a TUO pipeline's is `tuo_expected`
//! or `tuo_sample`.

use super::abi::OWN_PATHS;
use super::shape::{G_ROW, NU_WG, WT_WG};
use super::*;
use crate::eval::kinds::{CostKind, RolloutMode};
use crate::eval::problem::{H_ROW, H_STRIDE};
use crate::model::orbit::POSE;
use crate::rng::{
    Stream, FIELD_SHIFT, MAX_BLOCK, MAX_FIELD, PHILOX_M0, PHILOX_M1, PHILOX_ROUNDS, PHILOX_W0,
    PHILOX_W1, STREAM_SHIFT, TWO_M24, UNIFORM_SHIFT,
};

/// A piece of a pipeline's WGSL after the generated header: a shader module under `shaders/`
/// or the generated code of the register-tiled kernel ([`tcm_tiles::source`]).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Piece {
    /// `shaders/<name>.wgsl`: its name (without `.wgsl`) and its text.
    Module(&'static str, &'static str),
    /// The tile registers and straight-line tile code ([`tcm_tiles::source`]).
    TileCode,
    /// The step loop's `flag_word`: `shaders/flag_word.wgsl`, or in a module built with
    /// subgroup operations ([`KernelLayout::source_with`]) `shaders/flag_word_subgroups.wgsl`.
    FlagWord,
}

macro_rules! module {
    ($name:literal) => {
        Piece::Module(
            $name,
            include_str!(concat!("../../../shaders/", $name, ".wgsl")),
        )
    };
}

/// The structs, bindings, workgroup arrays and the part of an invocation's candidate.
const BINDINGS: Piece = module!("bindings");
/// Philox4x32-10, Box-Muller and the counter words (`src/rng.rs`).
const PHILOX4X32_10: Piece = module!("philox4x32_10");
/// The sight of a landmark, the field of view, `jacobian_of` (`src/model/sensor.rs`).
const SENSOR: Piece = module!("sensor");
/// The motion model (`src/model/orbit.rs`).
const STEP_POSE: Piece = module!("step_pose");
/// Packed P, the predict and the joint update (`src/model/filter.rs`).
const FILTER: Piece = module!("filter");
/// The sampled TCM rollout's per-step work (`src/eval/sampled.rs`).
const SAMPLED: Piece = module!("sampled");
/// The braking screen (`src/eval/stopping.rs`).
const STOPPING: Piece = module!("stopping");
/// The `prepare` kernel.
const PREPARE: Piece = module!("prepare");
/// The `init` kernel.
const INIT: Piece = module!("init");
/// A step's 32 visibility flags as one mask, without subgroup operations ([`Piece::FlagWord`]).
const FLAG_WORD: &str = include_str!("../../../shaders/flag_word.wgsl");
/// The same mask with subgroup operations (the twin of [`FLAG_WORD`]).
const FLAG_WORD_SUBGROUPS: &str = include_str!("../../../shaders/flag_word_subgroups.wgsl");
/// The TCM step loop, written once; each TCM kernel module defines its pieces.
const TCM_STEPS: Piece = module!("tcm_steps");
/// The `tcm` kernel (TCM variants `workgroup` and `global`).
const TCM: Piece = module!("tcm");
/// The `tcm_tiles` kernel, after [`Piece::TileCode`].
const TCM_TILES: Piece = module!("tcm_tiles");
/// The `tcm_panel` kernel.
const TCM_PANEL: Piece = module!("tcm_panel");
/// The `tuo_expected` kernel.
const TUO_EXPECTED: Piece = module!("tuo_expected");
/// The `tuo_sample` kernel.
const TUO_SAMPLE: Piece = module!("tuo_sample");
/// The `finish` kernel.
const FINISH: Piece = module!("finish");

/// What each pipeline joins after the generated header, in one fixed order, by its rollout
/// entry point ([`KernelLayout::rollout_entry`]): the shared modules, `prepare` and `init`,
/// the rollout kernel (exactly one TCM kernel module after the step loop, or one TUO kernel),
/// then `finish`.
pub const PIPELINES: [(&str, &[Piece]); 5] = [
    (
        "tcm",
        &[
            BINDINGS,
            PHILOX4X32_10,
            SENSOR,
            STEP_POSE,
            FILTER,
            SAMPLED,
            STOPPING,
            PREPARE,
            INIT,
            Piece::FlagWord,
            TCM_STEPS,
            TCM,
            FINISH,
        ],
    ),
    (
        "tcm_tiles",
        &[
            BINDINGS,
            PHILOX4X32_10,
            SENSOR,
            STEP_POSE,
            FILTER,
            SAMPLED,
            STOPPING,
            PREPARE,
            INIT,
            Piece::FlagWord,
            TCM_STEPS,
            Piece::TileCode,
            TCM_TILES,
            FINISH,
        ],
    ),
    (
        "tcm_panel",
        &[
            BINDINGS,
            PHILOX4X32_10,
            SENSOR,
            STEP_POSE,
            FILTER,
            SAMPLED,
            STOPPING,
            PREPARE,
            INIT,
            Piece::FlagWord,
            TCM_STEPS,
            TCM_PANEL,
            FINISH,
        ],
    ),
    (
        "tuo_expected",
        &[
            BINDINGS,
            PHILOX4X32_10,
            SENSOR,
            STEP_POSE,
            FILTER,
            STOPPING,
            PREPARE,
            INIT,
            TUO_EXPECTED,
            FINISH,
        ],
    ),
    (
        "tuo_sample",
        &[
            BINDINGS,
            PHILOX4X32_10,
            SENSOR,
            STEP_POSE,
            FILTER,
            STOPPING,
            PREPARE,
            INIT,
            TUO_SAMPLE,
            FINISH,
        ],
    ),
];

/// `(name, WGSL value)` of a Rust constant for [`KernelLayout::header`], under the constant's
/// own name, so that the shader and the host spell it alike: `u32_const!(WORKGROUP_SIZE)` is
/// `const WORKGROUP_SIZE = 128u;`, `u32_const!(hex PHILOX_M0)` writes the value in hex.
macro_rules! u32_const {
    ($name:ident) => {
        (stringify!($name), format!("{}u", $name))
    };
    (hex $name:ident) => {
        (stringify!($name), format!("{:#x}u", $name))
    };
}

impl KernelLayout {
    /// The WGSL header generated for this layout: every constant the shader shares with the
    /// host, from the Rust constants that define it.
    pub fn header(&self) -> String {
        let pi = std::f32::consts::PI;
        let consts: Vec<(&str, String)> = vec![
            u32_const!(WORKGROUP_SIZE),
            u32_const!(SINGLE_WORKGROUP_SIZE),
            ("N", format!("{}u", self.n)),
            ("NL", format!("{}u", self.landmarks)),
            u32_const!(POSE),
            ("PACKED", format!("{}u", self.packed())),
            ("P_WG", format!("{}u", self.p_wg())),
            ("B_WG", format!("{}u", self.b_wg())),
            ("X_WG", format!("{}u", self.x_wg())),
            ("VIS_WG", format!("{}u", self.vis_wg())),
            ("Z_WG", format!("{}u", self.z_wg())),
            ("LIN_T", format!("{}u", self.linearise_thread())),
            ("STRIDE", format!("{}u", self.stride())),
            ("OFF_P", format!("{}u", self.off_p())),
            ("OFF_X", format!("{}u", self.off_x())),
            ("OFF_TRUTH", format!("{}u", self.off_truth())),
            ("UNITS", format!("{}u", self.units_per_step())),
            ("TCM", format!("{}", self.tcm())),
            ("SAMPLED", format!("{}", self.sampled())),
            ("P_GLOBAL", format!("{}", self.p_global())),
            ("PB", format!("{}u", self.block.clamp(1, PANEL_BLOCK))),
            ("TILE", format!("{}u", super::tcm_tiles::TILE)),
            ("TS", format!("{}u", self.tiles_per_side())),
            ("NP", format!("{}u", self.padded())),
            ("TILES", format!("{}u", self.tile_count())),
            ("ROLLOUT_THREADS", format!("{}u", self.rollout_threads())),
            ("CHAIN_T", format!("{}u", self.chain_thread())),
            ("WCOL_WG", format!("{}u", self.wcol_wg())),
            u32_const!(H_ROW),
            u32_const!(H_STRIDE),
            u32_const!(G_ROW),
            u32_const!(WT_WG),
            u32_const!(NU_WG),
            u32_const!(PHILOX_ROUNDS),
            u32_const!(FIELD_SHIFT),
            u32_const!(STREAM_SHIFT),
            u32_const!(UNIFORM_SHIFT),
            u32_const!(MAX_FIELD),
            u32_const!(MAX_BLOCK),
            u32_const!(hex OWN_PATHS),
            ("STREAM_STEP", format!("{}u", Stream::RolloutStep as u32)),
            ("STREAM_INIT", format!("{}u", Stream::RolloutInit as u32)),
            u32_const!(hex PHILOX_M0),
            u32_const!(hex PHILOX_M1),
            u32_const!(hex PHILOX_W0),
            u32_const!(hex PHILOX_W1),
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

    /// The pieces this layout's pipeline joins after the header ([`PIPELINES`], by
    /// [`KernelLayout::rollout_entry`]).
    pub fn pieces(&self) -> &'static [Piece] {
        let entry = self.rollout_entry();
        PIPELINES
            .iter()
            .find(|(e, _)| *e == entry)
            .map(|(_, pieces)| *pieces)
            .expect("every rollout entry point has a pipeline")
    }

    /// The complete WGSL module without subgroup operations: the header and the
    /// [`pieces`](KernelLayout::pieces) of this layout, joined in order.
    pub fn source(&self) -> String {
        self.source_with(false)
    }

    /// The complete WGSL module, with subgroup operations (`subgroups`, for a device with
    /// `Features::SUBGROUP`: the step's flag words by `subgroupOr`) or without: the same
    /// numbers either way.
    pub fn source_with(&self, subgroups: bool) -> String {
        let mut s = self.header();
        for piece in self.pieces() {
            s.push('\n');
            match piece {
                Piece::Module(_, text) => s.push_str(text),
                Piece::TileCode => s.push_str(&super::tcm_tiles::source()),
                Piece::FlagWord => s.push_str(if subgroups {
                    FLAG_WORD_SUBGROUPS
                } else {
                    FLAG_WORD
                }),
            }
        }
        s
    }

    /// Name of the rollout entry point of this layout.
    pub fn rollout_entry(&self) -> &'static str {
        match (self.cost, self.mode) {
            (CostKind::Tcm, _) if self.tiles() => "tcm_tiles",
            (CostKind::Tcm, _) if self.panel() => "tcm_panel",
            (CostKind::Tcm, _) => "tcm",
            (CostKind::Tuo, RolloutMode::Expected) => "tuo_expected",
            (CostKind::Tuo, RolloutMode::Sampled) => "tuo_sample",
        }
    }
}

/// A WGSL `f32` literal that parses back to exactly `x` (Rust's shortest round-trip form;
/// `tests/gpu_layout.rs` checks the bits naga reads).
pub(super) fn f32_literal(x: f32) -> String {
    format!("{x:e}f")
}
