// bindings.wgsl: the structs, bindings and workgroup arrays every kernel shares, and the part
// of an invocation's candidate; joined first after the generated header.
//
// The rollout kernels score batched rollouts of one sector's CE candidates (MODEL.md §8-9; paper
// Eqs. 14, 18-20, 24-26, 30, 34). The CPU twin is `src/eval/rollout.rs` (its `f32` instance
// performs the same operations in the same order, `fma` where the shaders have `fma`); the
// host side is `src/eval/gpu/`, the equivalence test `tests/gpu_rollout.rs`.
//
// # Modules
// A pipeline's WGSL is this module and the others under `shaders/`, each named after its Rust
// twin where it has one, joined by the host in one fixed order (`src/eval/gpu/source.rs`,
// `PIPELINES`): bindings, philox4x32_10 (src/rng.rs), sensor (src/model/sensor.rs), step_pose
// (src/model/orbit.rs), filter (src/model/filter.rs), sampled (src/eval/sampled.rs; TCM only),
// stopping (src/eval/stopping.rs), prepare, init, the rollout kernel, finish. A TCM pipeline's
// rollout kernel is the step loop `tcm_steps` (written once) and exactly one TCM kernel module,
// `tcm`, `tcm_tiles` (after the generated tile code, `src/eval/gpu/tcm_tiles.rs`) or
// `tcm_panel`, which defines the loop's kernel-specific functions under the same names; a TUO
// pipeline's is `tuo_expected` or `tuo_sample`.
//
// The host prepends a generated header of constants (`src/eval/gpu/source.rs`,
// `KernelLayout::header`; a constant defined in Rust keeps its Rust name): the workgroup sizes
// `WORKGROUP_SIZE` and `SINGLE_WORKGROUP_SIZE`, the state dimension `N`, the landmark count
// `NL`, the packed covariance length `PACKED = N(N+1)/2`, the sizes of the workgroup arrays,
// the per-rollout state stride and offsets, `UNITS` (work units per step), the mode flags `TCM`
// and `SAMPLED`, the H row width and stride (`H_ROW`, `H_STRIDE`), the padded sizes of the
// small workgroup arrays (`G_ROW`, `WT_WG`, `NU_WG`, `Z_WG`, `VIS_WG`), the Philox rounds and
// the counter layout's shifts (`PHILOX_ROUNDS`, `FIELD_SHIFT`, `STREAM_SHIFT`,
// `UNIFORM_SHIFT`), and the bit patterns of π, 2π, 2⁻²⁴, +∞ and the Philox constants. Nothing
// numeric that the host also knows is typed here (the literals left are the model's own
// indices: φ = 3, θ = 4, the three measurement components).
//
// # What a rollout computes
// Per step k of the sector, with η the box's acceleration (Eq. 34, then Eq. 14):
//   ω ← fma(η, δt, ω);  θ ← fma(ω, δt, θ)  (expected: θ is the nominal sensor angle)
//   predict  P ← F P Fᵀ + Q, F = I + g e_φᵀ on the position rows (Eq. 30)
//   for each mapped landmark in slot order, if visible: one joint update of (r, a, e)
//     linearised once, as three sequential scalar updates b_c = P_{c−1} h_cᵀ,
//     s_c = h_c b_c + σ_c², fused into one pass P ← P − Σ_c b_c b_cᵀ/s_c and (sampled)
//     x ← x + Σ_c b_c ν'_c/s_c (src/model/filter.rs, `joint_update`).
// Expected mode takes g, each landmark's bearing, its range/elevation test and its H rows from
// the sector's tables; sampled mode draws the truth x = x̂ + L z from the belief, drives it and
// the EKF with Philox4x32-10 noise keyed as in `src/rng.rs`, and decides visibility on the
// truth. TCM's terminal cost is trace(P), TUO's −(landmark-steps seen); the cost is the mean
// terminal over the samples plus ½ R Σ_k η_k² (Eqs. 24-26), +∞ when θ leaves ±θ_max or ends
// the sector unable to stop inside it (`stop_point`).
//
// # Work units, dispatches and the loop budget
// The steps of a sector are cut into units: unit u = k·UNITS + i is the predict of step k
// (i = 0) or the update of landmark i − 1 at step k. One dispatch runs units [begin, end) of
// every rollout of a batch; the host picks the cut so that no invocation runs more than
// LOOP_BUDGET loop iterations in a dispatch (Mesa's llvmpipe stops every loop of an invocation
// after 65,535 iterations in total). Between dispatches a rollout's state lives in `state`.
//
// # Memory layout
// - `tables` (read-only, f32, offsets in `Sector`): x0 [N], p0 [PACKED], chol [PACKED]
//   (sampled), g [4·steps] (expected TCM: the φ column of F per step, padded to 4),
//   sight [2·steps·NL] (expected: bearing, in_range as 1/0 per (k, landmark)),
//   h [24·steps·NL] (expected TCM: H row c of (k, i) at ((k·NL + i)·3 + c)·8).
// - `eta` (read-only): the batch's candidates, `boxes` accelerations each.
// - `cand` (read-write): one `CandState` per candidate: actuation, feasibility, sample sums.
// - `state` (read-write): one slot of STRIDE f32 per rollout of the batch:
//   [0] ω, [1] θ, [2] landmark-steps seen (u32 bits), [3] terminal cost, then P at OFF_P
//   (TCM), the EKF mean at OFF_X (sampled TCM), the truth at OFF_TRUTH (sampled).
// - `costs` (read-write): the cost of each candidate of the batch.
// - Workgroup memory of a cooperative kernel (one workgroup per rollout): the packed P
//   `wp[P_WG]`, the three gain directions `wb[B_WG]` (b_c at c·N; also the init's normals),
//   the EKF mean `wx[X_WG]`, the step's visibility flags `wvis[VIS_WG]` (TCM) and
//   measurements `wz[Z_WG]` (sampled TCM), the landmark's H rows `wh[24]`, the innovations `wnu`, the φ
//   column `wg`, the truth pose `wt` and two scalars.
//
// # Sampled TCM: the step's work shared by the workgroup
// At a step's predict thread 0 moves the truth and the mean (`sampled_step`); then every
// thread takes landmarks t, t + W, ...: the truth's sight, the visibility test and, when seen,
// the measurement noise and the noisy measurement (`sampled_sights`), published by the
// predict's barrier. At landmark 32·w of the step thread 0 packs the next 32 flags into one
// word, made uniform by `workgroupUniformLoad`: an unseen landmark costs no barrier. A seen one
// is linearised at the current estimate (which the previous update moved) by three threads, one
// H row each, and published by a barrier (`tiles`: by its barrier 1). A dispatch that starts
// inside a step rebuilds the step's sights from the truth stored with the rollout, which that
// step's predict, in an earlier dispatch, has already moved.
//
// # Precision
// All f32. Packed covariance: entry (i, j), i ≥ j, at i(i+1)/2 + j. No function-local array is
// indexed dynamically (the GL backend miscompiles them); workgroup arrays and buffers are.

struct Sector {
    steps: u32,
    steps_per_box: u32,
    boxes: u32,
    samples: u32,
    key_lo: u32,
    key_hi: u32,
    sector: u32,
    total_units: u32,
    off_g: u32,
    off_sight: u32,
    off_h: u32,
    off_x0: u32,
    off_p0: u32,
    off_chol: u32,
    risk: u32,
    chance_threshold: u32,
    dt: f32,
    mean_motion: f32,
    alpha: f32,
    beta: f32,
    range: f32,
    half_az: f32,
    half_el: f32,
    psi0: f32,
    theta_max: f32,
    omega0: f32,
    theta0: f32,
    actuation_weight: f32,
    i_h: vec4<f32>,
    j_h: vec4<f32>,
    k_h: vec4<f32>,
    q_lo: vec4<f32>,
    q_hi: vec4<f32>,
    q_sigma_lo: vec4<f32>,
    q_sigma_hi: vec4<f32>,
    r: vec4<f32>,
    r_sigma: vec4<f32>,
    cvar_worst: u32,
    iteration: u32,
    part_first: u32,
    common_word: u32,
    brake_step: f32,
    brake_box: f32,
    inv_brake_box: f32,
    brake_tail: f32,
}

struct Chunk {
    parts: u32,
    cand_base: u32,
    candidates: u32,
    first_rollout: u32,
    rollouts: u32,
    begin: u32,
    end: u32,
    cand_first: u32,
    samples: u32,
    pad0: u32,
    pad1: u32,
    pad2: u32,
}

struct CandState {
    omega: f32,
    theta: f32,
    sum: f32,
    feasible: u32,
    total: f32,
    observed: f32,
    act: f32,
    pad: u32,
}

// One `Sector` per part of the dispatch (a part: one sector problem's candidates at one CE
// iteration), sorted by `part_first`; `sid` is the part of the invocation's candidate
// (`select_part`). Parts of one dispatch share the generated constants, `samples`, `boxes`
// and `steps`.
@group(0) @binding(0) var<storage, read> sectors: array<Sector>;
@group(0) @binding(1) var<uniform> chunk: Chunk;
@group(0) @binding(2) var<storage, read> tables: array<f32>;
@group(0) @binding(3) var<storage, read> eta: array<f32>;
@group(0) @binding(4) var<storage, read_write> cand: array<CandState>;
@group(0) @binding(5) var<storage, read_write> state: array<f32>;
@group(0) @binding(6) var<storage, read_write> costs: array<f32>;
// `finish` with CVaR: the batch's terminal costs, one per rollout (batch-local index).
@group(0) @binding(7) var<storage, read_write> terminals: array<f32>;
// `tables` again, four entries at a time (the register-tiled kernel's H rows).
@group(0) @binding(8) var<storage, read> tables4: array<vec4<f32>>;

var<workgroup> wp: array<f32, P_WG>;
var<workgroup> wb: array<f32, B_WG>;
var<workgroup> wx: array<f32, X_WG>;
var<workgroup> wh: array<f32, H_STRIDE>;
var<workgroup> wg: array<f32, G_ROW>;
// TCM: each landmark's visibility at the current step (1/0: sampled, the truth's,
// `sampled_sights`; expected, the sight table's at θ, `expected_sights`); sampled TCM: the
// noisy measurements of the visible ones, (r, a, e) at 3·lm.
var<workgroup> wvis: array<u32, VIS_WG>;
var<workgroup> wz: array<f32, Z_WG>;
var<workgroup> wt: array<f32, WT_WG>;
var<workgroup> wnu: array<f32, NU_WG>;
var<workgroup> wflag: u32;
var<workgroup> whead: vec4<f32>;

// The part of the current invocation's candidate: an index into `sectors`.
var<private> sid: u32;

// Selects the part of batch candidate `lc` into `sid`: the last part whose first candidate
// (`part_first`, counted among the dispatch's candidates like `chunk.cand_base`) is at or
// before it, by bisection over the `chunk.parts` parts.
fn select_part(lc: u32) {
    let c = chunk.cand_base + lc;
    var lo = 0u;
    var hi = chunk.parts;
    while (hi - lo > 1u) {
        let mid = (lo + hi) / 2u;
        if (sectors[mid].part_first <= c) {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    sid = lo;
}

// The Philox candidate word of batch candidate `lc` (MODEL.md §9): its index among its own
// part's candidates, or the part's common word when all its candidates draw the same paths
// (`src/eval/mod.rs`, `Paths`); the part must be selected.
fn key_candidate(lc: u32) -> u32 {
    if (sectors[sid].common_word != OWN_PATHS) {
        return sectors[sid].common_word;
    }
    return chunk.cand_base + lc - sectors[sid].part_first;
}
