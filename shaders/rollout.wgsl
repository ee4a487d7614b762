// rollout.wgsl: batched rollouts of one sector's CE candidates (MODEL.md §8-9; paper Eqs. 14,
// 18-20, 24-26, 30, 34). The CPU twin is `src/eval/rollout.rs` (its `f32` instance performs the
// same operations in the same order, `fma` where this file has `fma`); the host side is
// `src/eval/gpu/`, the equivalence test `tests/gpu_rollout.rs`.
//
// The host prepends a generated header of constants (`src/eval/gpu/layout.rs`,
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
//   the EKF mean `wx[X_WG]`, the step's visibility flags `wvis[VIS_WG]` and measurements
//   `wz[Z_WG]` (sampled TCM), the landmark's H rows `wh[24]`, the innovations `wnu`, the φ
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

struct Sight {
    d: vec3<f32>,
    r: f32,
    bearing: f32,
    e: f32,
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
// Sampled TCM: the truth's visibility of each landmark at the current step (1/0) and the
// noisy measurements of the visible ones, (r, a, e) at 3·lm (`sampled_sights`).
var<workgroup> wvis: array<u32, VIS_WG>;
var<workgroup> wz: array<f32, Z_WG>;
var<workgroup> wt: array<f32, WT_WG>;
var<workgroup> wnu: array<f32, NU_WG>;
var<workgroup> wflag: u32;
var<workgroup> whead: vec4<f32>;

// Where the covariance of the current rollout lives: `wp` (TCM kernel variant "workgroup"),
// or, with P_GLOBAL (variant "global", any state dimension), the rollout's state slot from
// `pbase` on, shared by the workgroup through device memory.
var<private> pbase: u32;

// The part of the current invocation's candidate: an index into `sectors`.
var<private> sid: u32;

fn pget(e: u32) -> f32 {
    if (P_GLOBAL) {
        return state[pbase + e];
    }
    return wp[e];
}

fn pset(e: u32, v: f32) {
    if (P_GLOBAL) {
        state[pbase + e] = v;
    } else {
        wp[e] = v;
    }
}

// A barrier after writes to P: with P_GLOBAL also over device memory.
fn pbarrier() {
    if (P_GLOBAL) {
        storageBarrier();
    }
    workgroupBarrier();
}

// ---------------------------------------------------------------------------------------------
// Indexing, angles and the model's pieces (src/model/{filter,params,orbit,sensor}.rs).

fn row(i: u32) -> u32 {
    return i * (i + 1u) / 2u;
}

fn at(i: u32, j: u32) -> u32 {
    if (i >= j) {
        return row(i) + j;
    }
    return row(j) + i;
}

// The row i of packed index e: the largest i with row(i) <= e (f32 estimate, then fixed up).
fn row_of(e: u32) -> u32 {
    var i = u32((sqrt(f32(8u * e + 1u)) - 1.0) * 0.5);
    if (row(i + 1u) <= e) {
        i = i + 1u;
    }
    if (row(i) > e) {
        i = i - 1u;
    }
    return i;
}

// Column of entry k of a sparse H row: the pose [0, 5), then the landmark at `base`.
fn hcol(k: u32, base: u32) -> u32 {
    return select(base + k - 5u, k, k < 5u);
}

fn wrap(x: f32) -> f32 {
    return x - TAU_F32 * ceil((x - PI_F32) / TAU_F32);
}

fn in_azimuth(bearing: f32, theta: f32) -> bool {
    return abs(wrap(bearing - theta)) <= sectors[sid].half_az;
}

fn q_of(j: u32) -> f32 {
    if (j < 4u) {
        return sectors[sid].q_lo[j];
    }
    return sectors[sid].q_hi.x;
}

fn q_sigma_of(j: u32) -> f32 {
    if (j < 4u) {
        return sectors[sid].q_sigma_lo[j];
    }
    return sectors[sid].q_sigma_hi.x;
}

// d = p − c in {H}, range, bearing (azimuth before θ) and elevation (Eqs. 18-20).
fn sight(pose: vec4<f32>, lm: vec3<f32>) -> Sight {
    let dg = lm - pose.xyz;
    let d0 = dg.x * sectors[sid].i_h.x + dg.y * sectors[sid].i_h.y + dg.z * sectors[sid].i_h.z;
    let d1 = dg.x * sectors[sid].j_h.x + dg.y * sectors[sid].j_h.y + dg.z * sectors[sid].j_h.z;
    let d2 = dg.x * sectors[sid].k_h.x + dg.y * sectors[sid].k_h.y + dg.z * sectors[sid].k_h.z;
    let rho = sqrt(d0 * d0 + d1 * d1);
    let r = sqrt(d0 * d0 + d1 * d1 + d2 * d2);
    return Sight(vec3<f32>(d0, d1, d2), r, atan2(d1, d0) - pose.w - sectors[sid].psi0, atan2(d2, rho));
}

fn in_range(s: Sight) -> bool {
    return s.r <= sectors[sid].range && abs(s.e) <= sectors[sid].half_el;
}

// Component k of the gradient of measurement c with respect to d (src/model/sensor.rs).
fn jac(c: u32, s: Sight, ih: f32, jh: f32, kh: f32) -> f32 {
    let u = s.d.x;
    let v = s.d.y;
    let w = s.d.z;
    let rho2 = u * u + v * v;
    if (c == 0u) {
        return (u * ih + v * jh + w * kh) / s.r;
    }
    if (c == 1u) {
        return (u * jh - v * ih) / rho2;
    }
    let rho = sqrt(rho2);
    let r2 = s.r * s.r;
    return (rho * kh) / r2 - (w * (u * ih + v * jh)) / (rho * r2);
}

// ---------------------------------------------------------------------------------------------
// Philox4x32-10 and Box-Muller (src/rng.rs).

// (hi, lo) of the 64-bit product a·b.
fn mulhilo(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(hi, a * b);
}

fn philox(ctr: vec4<u32>) -> vec4<u32> {
    var c = ctr;
    var k = vec2<u32>(sectors[sid].key_lo, sectors[sid].key_hi);
    for (var rnd = 0u; rnd < PHILOX_ROUNDS; rnd = rnd + 1u) {
        if (rnd > 0u) {
            k = k + vec2<u32>(PHILOX_W0, PHILOX_W1);
        }
        let p0 = mulhilo(PHILOX_M0, c.x);
        let p1 = mulhilo(PHILOX_M1, c.z);
        c = vec4<u32>(p1.x ^ c.y ^ k.x, p1.y, p0.x ^ c.w ^ k.y, p0.y);
    }
    return c;
}

fn uniform_co(w: u32) -> f32 {
    return f32(w >> UNIFORM_SHIFT) * TWO_M24;
}

fn uniform_oc(w: u32) -> f32 {
    return f32((w >> UNIFORM_SHIFT) + 1u) * TWO_M24;
}

// The four normals of one block: Box-Muller on (w0, w1) and (w2, w3).
fn normals4(c0: u32, c1: u32, c2: u32, stream: u32, block: u32) -> vec4<f32> {
    let w = philox(vec4<u32>(c0, c1, c2, (stream << STREAM_SHIFT) | (block & MAX_BLOCK)));
    let rho0 = sqrt(-2.0 * log(uniform_oc(w.x)));
    let ang0 = TAU_F32 * uniform_co(w.y);
    let rho1 = sqrt(-2.0 * log(uniform_oc(w.z)));
    let ang1 = TAU_F32 * uniform_co(w.w);
    return vec4<f32>(rho0 * cos(ang0), rho0 * sin(ang0), rho1 * cos(ang1), rho1 * sin(ang1));
}

fn lane(v: vec4<f32>, l: u32) -> f32 {
    if (l == 0u) {
        return v.x;
    }
    if (l == 1u) {
        return v.y;
    }
    if (l == 2u) {
        return v.z;
    }
    return v.w;
}

fn word_c1() -> u32 {
    return ((sectors[sid].sector & MAX_FIELD) << FIELD_SHIFT) | (sectors[sid].iteration & MAX_FIELD);
}

fn word_c2(sample: u32, step: u32) -> u32 {
    return ((sample & MAX_FIELD) << FIELD_SHIFT) | (step & MAX_FIELD);
}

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

// ---------------------------------------------------------------------------------------------
// Motion model (Eq. 14) on a pose held in four scalars plus θ.

fn step_xyz(pose: vec4<f32>, ndt: f32) -> vec4<f32> {
    let s = sin(pose.w);
    let c = cos(pose.w);
    return vec4<f32>(
        pose.x + sectors[sid].alpha * c * ndt,
        pose.y - (sectors[sid].alpha + sectors[sid].alpha) * s * ndt,
        pose.z + sectors[sid].beta * c * ndt,
        pose.w + ndt,
    );
}

// ---------------------------------------------------------------------------------------------
// Cooperative pieces: one workgroup per rollout, P in `wp`.

// Entry j of F's φ column at step k: from the tables (expected) or from `wg` (sampled).
fn gcol(j: u32, k: u32) -> f32 {
    if (SAMPLED) {
        return wg[j];
    }
    return tables[sectors[sid].off_g + G_ROW * k + j];
}

// Entry k of H row c of the current landmark: from the tables at `hb` (expected) or from `wh`
// (sampled, published by the linearising threads).
fn hval(c: u32, k: u32, hb: u32) -> f32 {
    if (SAMPLED) {
        return wh[H_ROW * c + k];
    }
    return tables[hb + H_ROW * c + k];
}

// P ← F P Fᵀ + Q with F = I + g e_φᵀ on the position rows (filter.rs `predict_cov`), in one
// pass without a barrier: thread 0 updates the position block first (it reads row φ before
// row φ changes) and then row 3 (φ), its first row; the other rows i ≥ 4 touch only their own
// entries. Q of rows 0-3 is added by thread 0, of row 4 by the thread of that row.
fn predict_cov(t: u32, k: u32) {
    if (t == 0u) {
        let p33 = pget(row(3u) + 3u);
        for (var e = 0u; e < 6u; e = e + 1u) {
            let i = row_of(e);
            let j = e - row(i);
            let gi = gcol(i, k);
            let gj = gcol(j, k);
            let upd = gi * pget(at(3u, j)) + gj * pget(at(i, 3u)) + gi * gj * p33;
            pset(row(i) + j, pget(row(i) + j) + upd);
        }
    }
    for (var i = 3u + t; i < N; i = i + WORKGROUP_SIZE) {
        let ri = row(i);
        let pi3 = pget(ri + 3u);
        for (var j = 0u; j < 3u; j = j + 1u) {
            pset(ri + j, pget(ri + j) + gcol(j, k) * pi3);
        }
    }
    if (t == 0u) {
        for (var j = 0u; j < 4u; j = j + 1u) {
            pset(row(j) + j, pget(row(j) + j) + q_of(j));
        }
    }
    if (4u < N && t == (4u - 3u) % WORKGROUP_SIZE) {
        pset(row(4u) + 4u, pget(row(4u) + 4u) + q_of(4u));
    }
}

// `Σ_k h_c,k · b_l[idx_k]` over the 8 entries of H row c (filter.rs `dot8`).
fn dot8(c: u32, l: u32, base: u32, hb: u32) -> f32 {
    var acc = 0.0;
    for (var k = 0u; k < H_ROW; k = k + 1u) {
        acc = fma(hval(c, k, hb), wb[l * N + hcol(k, base)], acc);
    }
    return acc;
}

// One landmark's joint update (filter.rs `joint_update`) with its three H rows (`hval`):
// b_c = P h_cᵀ − Σ_{l<c} b_l (h_c·b_l)/s_l, s_c = h_c·b_c + σ_c², then one pass over the
// triangle P ← P − Σ_c b_c b_cᵀ/s_c (fma in the order c = 0, 1, 2) and, with `mean`,
// x ← x + Σ_c b_c ν'_c/s_c with ν in `wnu`. Starts after a barrier (in sampled mode the one
// that published `wh` and `wnu`), ends with one. b_c lives in `wb[c·N ..]`.
fn joint_update(t: u32, base: u32, hb: u32, mean: bool) {
    for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
        var b0 = 0.0;
        var b1 = 0.0;
        var b2 = 0.0;
        for (var k = 0u; k < H_ROW; k = k + 1u) {
            let v = pget(at(i, hcol(k, base)));
            b0 = fma(hval(0u, k, hb), v, b0);
            b1 = fma(hval(1u, k, hb), v, b1);
            b2 = fma(hval(2u, k, hb), v, b2);
        }
        wb[i] = b0;
        wb[N + i] = b1;
        wb[2u * N + i] = b2;
    }
    pbarrier();
    let s0 = dot8(0u, 0u, base, hb) + sectors[sid].r.x;
    let coef10 = dot8(1u, 0u, base, hb) / s0;
    let coef20 = dot8(2u, 0u, base, hb) / s0;
    for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
        let b0 = wb[i];
        wb[N + i] = fma(-coef10, b0, wb[N + i]);
        wb[2u * N + i] = fma(-coef20, b0, wb[2u * N + i]);
    }
    pbarrier();
    let s1 = dot8(1u, 1u, base, hb) + sectors[sid].r.y;
    let coef21 = dot8(2u, 1u, base, hb) / s1;
    for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
        wb[2u * N + i] = fma(-coef21, wb[N + i], wb[2u * N + i]);
    }
    pbarrier();
    let s2 = dot8(2u, 2u, base, hb) + sectors[sid].r.z;
    let inv0 = 1.0 / s0;
    let inv1 = 1.0 / s1;
    let inv2 = 1.0 / s2;
    for (var e = t; e < PACKED; e = e + WORKGROUP_SIZE) {
        let i = row_of(e);
        let j = e - row(i);
        let c0 = -(wb[i] * inv0);
        let c1 = -(wb[N + i] * inv1);
        let c2 = -(wb[2u * N + i] * inv2);
        pset(e, fma(c2, wb[2u * N + j], fma(c1, wb[N + j], fma(c0, wb[j], pget(e)))));
    }
    if (mean) {
        let nu0 = wnu[0];
        let nu1 = fma(-coef10, nu0, wnu[1]);
        let nu2 = fma(-coef21, nu1, fma(-coef20, nu0, wnu[2]));
        let g0 = nu0 * inv0;
        let g1 = nu1 * inv1;
        let g2 = nu2 * inv2;
        for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
            wx[i] = fma(wb[2u * N + i], g2, fma(wb[N + i], g1, fma(wb[i], g0, wx[i])));
        }
    }
    pbarrier();
}

fn trace_wp() -> f32 {
    var tr = 0.0;
    for (var i = 0u; i < N; i = i + 1u) {
        tr = tr + pget(row(i) + i);
    }
    return tr;
}

fn wx_pose() -> vec4<f32> {
    return vec4<f32>(wx[0], wx[1], wx[2], wx[3]);
}

fn wt_pose() -> vec4<f32> {
    return vec4<f32>(wt[0], wt[1], wt[2], wt[3]);
}

// Thread `LIN_T + c` (c < 3) of a sampled TCM rollout: row c of the measurement's H at the
// current estimate of the landmark at state slot `base` (number `lm`) into `wh`, and its
// innovation c into `wnu` (filter.rs `measurement_update`), from the step's measurement in `wz`.
// The three rows are `linearise`'s of before, one per thread: the same operations on the same
// values, so the same bits.
fn linearise_row(c: u32, base: u32, lm: u32) {
    let s = sight(wx_pose(), vec3<f32>(wx[base], wx[base + 1u], wx[base + 2u]));
    let g0 = jac(c, s, sectors[sid].i_h.x, sectors[sid].j_h.x, sectors[sid].k_h.x);
    let g1 = jac(c, s, sectors[sid].i_h.y, sectors[sid].j_h.y, sectors[sid].k_h.y);
    let g2 = jac(c, s, sectors[sid].i_h.z, sectors[sid].j_h.z, sectors[sid].k_h.z);
    let ang = select(0.0, -1.0, c == 1u);
    wh[H_ROW * c] = -g0;
    wh[H_ROW * c + 1u] = -g1;
    wh[H_ROW * c + 2u] = -g2;
    wh[H_ROW * c + 3u] = ang;
    wh[H_ROW * c + 4u] = ang;
    wh[H_ROW * c + 5u] = g0;
    wh[H_ROW * c + 6u] = g1;
    wh[H_ROW * c + 7u] = g2;
    let z = wz[3u * lm + c];
    if (c == 0u) {
        wnu[0] = z - s.r;
    } else if (c == 1u) {
        wnu[1] = wrap(z - wrap(s.bearing - wx[4]));
    } else {
        wnu[2] = z - s.e;
    }
}

// Thread 0 of a sampled TCM rollout, at the predict of a step (counter word `c2`): the truth
// by the motion model and process noise (normals 0-4 of the step), F's φ column at the
// heading before the step into `wg`, and the EKF mean by the motion model. Shared by both
// TCM entry points.
fn sampled_step(c0: u32, c1: u32, c2: u32, omega: f32, ndt: f32) {
    let n0 = normals4(c0, c1, c2, STREAM_STEP, 0u);
    let n1 = normals4(c0, c1, c2, STREAM_STEP, 1u);
    let tp = step_xyz(wt_pose(), ndt);
    let t4 = wt[4] + omega * sectors[sid].dt;
    wt[0] = fma(sectors[sid].q_sigma_lo.x, n0.x, tp.x);
    wt[1] = fma(sectors[sid].q_sigma_lo.y, n0.y, tp.y);
    wt[2] = fma(sectors[sid].q_sigma_lo.z, n0.z, tp.z);
    wt[3] = fma(sectors[sid].q_sigma_lo.w, n0.w, tp.w);
    wt[4] = fma(sectors[sid].q_sigma_hi.x, n1.x, t4);
    let phi = wx[3];
    let s = sin(phi);
    let c = cos(phi);
    wg[0] = -(sectors[sid].alpha * s * ndt);
    wg[1] = -((sectors[sid].alpha + sectors[sid].alpha) * c * ndt);
    wg[2] = -(sectors[sid].beta * s * ndt);
    let xp = step_xyz(wx_pose(), ndt);
    wx[0] = xp.x;
    wx[1] = xp.y;
    wx[2] = xp.z;
    wx[3] = xp.w;
    wx[4] = wx[4] + omega * sectors[sid].dt;
}

// Every thread of a sampled TCM rollout, at a step (counter word `c2`) once the truth has
// moved (`wt`): for landmarks t, t + W, ... (W threads), 1 in `wvis` if the truth sees it and
// then its noisy measurement (r, a, e) in `wz[3·lm ..]` (measurement normals `slot .. slot+2`
// of the step: lanes of one or two Philox blocks, the numbers `normal` gave one at a time);
// else 0. Published by the barrier that follows. Shared by both TCM entry points.
fn sampled_sights(t: u32, w: u32, base: u32, c0: u32, c1: u32, c2: u32) {
    for (var lm = t; lm < NL; lm = lm + w) {
        let slot = POSE + 3u * lm;
        let tb = base + OFF_TRUTH + slot;
        let s = sight(wt_pose(), vec3<f32>(state[tb], state[tb + 1u], state[tb + 2u]));
        var seen = 0u;
        if (in_range(s) && in_azimuth(s.bearing, wt[4])) {
            seen = 1u;
            let b0 = slot / 4u;
            let l0 = slot % 4u;
            let v0 = normals4(c0, c1, c2, STREAM_STEP, b0);
            var v1 = v0;
            if (l0 >= 2u) {
                v1 = normals4(c0, c1, c2, STREAM_STEP, b0 + 1u);
            }
            let n0 = lane(v0, l0);
            let n1 = select(lane(v0, l0 + 1u), lane(v1, l0 + 1u - 4u), l0 + 1u >= 4u);
            let n2 = select(lane(v0, l0 + 2u), lane(v1, l0 + 2u - 4u), l0 + 2u >= 4u);
            wz[3u * lm] = fma(sectors[sid].r_sigma.x, n0, s.r);
            wz[3u * lm + 1u] = fma(sectors[sid].r_sigma.y, n1, wrap(s.bearing - wt[4]));
            wz[3u * lm + 2u] = fma(sectors[sid].r_sigma.z, n2, s.e);
        }
        wvis[lm] = seen;
    }
}

// Thread 0: the visibility flags of landmarks 32·word .. 32·word + 31 of the step as one mask
// (bit j for landmark 32·word + j), for `workgroupUniformLoad`.
fn visible_word(word: u32) -> u32 {
    var mask = 0u;
    let first = 32u * word;
    for (var j = 0u; j < 32u && first + j < NL; j = j + 1u) {
        mask = mask | (wvis[first + j] << j);
    }
    return mask;
}

// ---------------------------------------------------------------------------------------------
// Entry points.

// Where θ comes to rest from (theta, omega) at a box boundary under the least-travel braking
// profile with η held per box, |η| ≤ a_max (stopping.rs `Braking::stop_point`, the same
// operations in the same order): m whole boxes of full braking, s = K m steps, then the box that
// leaves ω = 0; θ + sgn(ω) δt (s|ω| − a_max δt s(s+1)/2 + r (K−1)/2), r = |ω| − m a_max K δt.
fn stop_point(theta: f32, omega: f32) -> f32 {
    let w = abs(omega);
    let m = max(ceil(w * sectors[sid].inv_brake_box) - 1.0, 0.0);
    let s = m * f32(sectors[sid].steps_per_box);
    let r = fma(-m, sectors[sid].brake_box, w);
    let full = fma(-sectors[sid].brake_step, 0.5 * s * (s + 1.0), s * w);
    let steps = fma(r, sectors[sid].brake_tail, full);
    return fma(select(steps, -steps, omega < 0.0), sectors[sid].dt, theta);
}

// Actuation ½ R Σ η² and feasibility of the nominal θ path (rollout.rs `actuation`), over steps
// [begin, end); one thread per candidate: inside ±θ_max at every step and, at the sector's end,
// able to come to rest inside (`stop_point`). Also clears the candidate's sample sums.
@compute @workgroup_size(SINGLE_WORKGROUP_SIZE)
fn prepare(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if (c >= chunk.candidates) {
        return;
    }
    select_part(c);
    var cs: CandState;
    if (chunk.begin == 0u) {
        cs = CandState(sectors[sid].omega0, sectors[sid].theta0, 0.0, 1u, 0.0, 0.0, 0.0, 0u);
    } else {
        cs = cand[c];
    }
    if (cs.feasible != 0u) {
        for (var k = chunk.begin; k < chunk.end; k = k + 1u) {
            let e = eta[c * sectors[sid].boxes + k / sectors[sid].steps_per_box];
            cs.sum = fma(e, e, cs.sum);
            cs.omega = fma(e, sectors[sid].dt, cs.omega);
            cs.theta = fma(cs.omega, sectors[sid].dt, cs.theta);
            if (abs(cs.theta) > sectors[sid].theta_max) {
                cs.feasible = 0u;
                break;
            }
        }
        if (chunk.end == sectors[sid].steps && cs.feasible != 0u) {
            if (abs(stop_point(cs.theta, cs.omega)) > sectors[sid].theta_max) {
                cs.feasible = 0u;
            } else {
                cs.act = 0.5 * sectors[sid].actuation_weight * cs.sum;
            }
        }
    }
    cand[c] = cs;
}

// The start of each rollout of a batch: header, P = p0 (TCM), x = x0 (sampled TCM) and the
// truth x0 + L z, z ~ N(0, I) from the rollout's init stream (sampled).
@compute @workgroup_size(WORKGROUP_SIZE)
fn init(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    let r = wid.x;
    if (r >= chunk.rollouts) {
        return;
    }
    let g = chunk.first_rollout + r;
    let lc = g / chunk.samples;
    let sample = g % chunk.samples;
    select_part(lc);
    if (t == 0u) {
        wflag = cand[lc].feasible;
    }
    if (workgroupUniformLoad(&wflag) == 0u) {
        return;
    }
    let base = r * STRIDE;
    if (t == 0u) {
        state[base] = sectors[sid].omega0;
        state[base + 1u] = sectors[sid].theta0;
        state[base + 2u] = bitcast<f32>(0u);
        state[base + 3u] = 0.0;
    }
    if (TCM) {
        for (var e = t; e < PACKED; e = e + WORKGROUP_SIZE) {
            state[base + OFF_P + e] = tables[sectors[sid].off_p0 + e];
        }
        if (SAMPLED) {
            for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
                state[base + OFF_X + i] = tables[sectors[sid].off_x0 + i];
            }
        }
    }
    if (SAMPLED) {
        let c0 = key_candidate(lc);
        let c2 = word_c2(sample, 0u);
        for (var b = t; 4u * b < N; b = b + WORKGROUP_SIZE) {
            let v = normals4(c0, word_c1(), c2, STREAM_INIT, b);
            for (var l = 0u; l < 4u; l = l + 1u) {
                if (4u * b + l < N) {
                    wb[4u * b + l] = lane(v, l);
                }
            }
        }
        workgroupBarrier();
        for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
            var v = tables[sectors[sid].off_x0 + i];
            let ri = row(i);
            for (var j = 0u; j <= i; j = j + 1u) {
                v = fma(tables[sectors[sid].off_chol + ri + j], wb[j], v);
            }
            state[base + OFF_TRUTH + i] = v;
        }
    }
}

// TCM rollouts, expected or sampled, units [begin, end) of each rollout of the batch.
@compute @workgroup_size(WORKGROUP_SIZE)
fn tcm(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    let r = wid.x;
    if (r >= chunk.rollouts) {
        return;
    }
    let g = chunk.first_rollout + r;
    let lc = g / chunk.samples;
    let sample = g % chunk.samples;
    select_part(lc);
    if (t == 0u) {
        wflag = cand[lc].feasible;
    }
    if (workgroupUniformLoad(&wflag) == 0u) {
        return;
    }
    let base = r * STRIDE;
    pbase = base + OFF_P;
    if (!P_GLOBAL) {
        for (var e = t; e < PACKED; e = e + WORKGROUP_SIZE) {
            wp[e] = state[base + OFF_P + e];
        }
    }
    if (SAMPLED) {
        for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
            wx[i] = state[base + OFF_X + i];
        }
        if (t < POSE) {
            wt[t] = state[base + OFF_TRUTH + t];
        }
    }
    if (t == 0u) {
        whead = vec4<f32>(state[base], state[base + 1u], state[base + 2u], state[base + 3u]);
    }
    let head = workgroupUniformLoad(&whead);
    var omega = head.x;
    var theta = head.y;
    var seen = bitcast<u32>(head.z);
    let c0 = key_candidate(lc);
    let c1 = word_c1();
    let ndt = sectors[sid].mean_motion * sectors[sid].dt;
    if (SAMPLED) {
        if (chunk.begin % UNITS != 0u) {
            // The dispatch starts inside a step whose predict (and the truth's move) an
            // earlier dispatch ran: the truth in `wt` is the moved one; its sights again.
            sampled_sights(t, WORKGROUP_SIZE, base, c0, c1, word_c2(sample, chunk.begin / UNITS + 1u));
            workgroupBarrier();
        }
    }
    // Sampled: the step's visibility flags of 32 landmarks, uniform across the workgroup.
    var mask = 0u;
    for (var u = chunk.begin; u < chunk.end; u = u + 1u) {
        let k = u / UNITS;
        let i = u % UNITS;
        if (i == 0u) {
            let e = eta[lc * sectors[sid].boxes + k / sectors[sid].steps_per_box];
            omega = fma(e, sectors[sid].dt, omega);
            if (SAMPLED) {
                if (t == 0u) {
                    sampled_step(c0, c1, word_c2(sample, k + 1u), omega, ndt);
                }
                workgroupBarrier();
                // Published, with the predict, by its barrier.
                sampled_sights(t, WORKGROUP_SIZE, base, c0, c1, word_c2(sample, k + 1u));
            } else {
                theta = fma(omega, sectors[sid].dt, theta);
            }
            predict_cov(t, k);
            pbarrier();
        } else {
            let lm = i - 1u;
            let slot = POSE + 3u * lm;
            let j = k * NL + lm;
            var visible = false;
            if (SAMPLED) {
                if (lm % 32u == 0u || u == chunk.begin) {
                    if (t == 0u) {
                        wflag = visible_word(lm / 32u);
                    }
                    mask = workgroupUniformLoad(&wflag);
                }
                visible = ((mask >> (lm % 32u)) & 1u) != 0u;
                if (visible) {
                    if (t >= LIN_T && t < LIN_T + 3u) {
                        linearise_row(t - LIN_T, slot, lm);
                    }
                    // Publishes `wh` and `wnu`.
                    workgroupBarrier();
                }
            } else {
                visible = tables[sectors[sid].off_sight + 2u * j + 1u] != 0.0 && in_azimuth(tables[sectors[sid].off_sight + 2u * j], theta);
            }
            if (visible) {
                seen = seen + 1u;
                joint_update(t, slot, sectors[sid].off_h + H_STRIDE * j, SAMPLED);
            }
        }
    }
    pbarrier();
    if (!P_GLOBAL) {
        for (var e = t; e < PACKED; e = e + WORKGROUP_SIZE) {
            state[base + OFF_P + e] = wp[e];
        }
    }
    if (SAMPLED) {
        for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
            state[base + OFF_X + i] = wx[i];
        }
        if (t < POSE) {
            state[base + OFF_TRUTH + t] = wt[t];
        }
    }
    if (t == 0u) {
        state[base] = omega;
        state[base + 1u] = theta;
        state[base + 2u] = bitcast<f32>(seen);
        if (chunk.end == sectors[sid].total_units) {
            state[base + 3u] = trace_wp();
        }
    }
}

// TUO rollouts, expected (visibility on the nominal path from the tables), one thread each.
@compute @workgroup_size(SINGLE_WORKGROUP_SIZE)
fn tuo_expected(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if (r >= chunk.rollouts) {
        return;
    }
    let lc = (chunk.first_rollout + r) / chunk.samples;
    select_part(lc);
    if (cand[lc].feasible == 0u) {
        return;
    }
    let base = r * STRIDE;
    var omega = state[base];
    var theta = state[base + 1u];
    var seen = bitcast<u32>(state[base + 2u]);
    for (var u = chunk.begin; u < chunk.end; u = u + 1u) {
        let k = u / UNITS;
        let i = u % UNITS;
        if (i == 0u) {
            let e = eta[lc * sectors[sid].boxes + k / sectors[sid].steps_per_box];
            omega = fma(e, sectors[sid].dt, omega);
            theta = fma(omega, sectors[sid].dt, theta);
        } else {
            let j = k * NL + i - 1u;
            if (tables[sectors[sid].off_sight + 2u * j + 1u] != 0.0 && in_azimuth(tables[sectors[sid].off_sight + 2u * j], theta)) {
                seen = seen + 1u;
            }
        }
    }
    state[base] = omega;
    state[base + 1u] = theta;
    state[base + 2u] = bitcast<f32>(seen);
    if (chunk.end == sectors[sid].total_units) {
        state[base + 3u] = -f32(seen);
    }
}

// TUO rollouts, sampled: the truth alone (no EKF), visibility on the truth, one thread each.
@compute @workgroup_size(SINGLE_WORKGROUP_SIZE)
fn tuo_sampled(@builtin(global_invocation_id) gid: vec3<u32>) {
    let r = gid.x;
    if (r >= chunk.rollouts) {
        return;
    }
    let g = chunk.first_rollout + r;
    let lc = g / chunk.samples;
    let sample = g % chunk.samples;
    select_part(lc);
    if (cand[lc].feasible == 0u) {
        return;
    }
    let base = r * STRIDE;
    let tb = base + OFF_TRUTH;
    var omega = state[base];
    var seen = bitcast<u32>(state[base + 2u]);
    var pose = vec4<f32>(state[tb], state[tb + 1u], state[tb + 2u], state[tb + 3u]);
    var theta = state[tb + 4u];
    let c0 = key_candidate(lc);
    let c1 = word_c1();
    let ndt = sectors[sid].mean_motion * sectors[sid].dt;
    for (var u = chunk.begin; u < chunk.end; u = u + 1u) {
        let k = u / UNITS;
        let i = u % UNITS;
        if (i == 0u) {
            let e = eta[lc * sectors[sid].boxes + k / sectors[sid].steps_per_box];
            omega = fma(e, sectors[sid].dt, omega);
            let c2 = word_c2(sample, k + 1u);
            let n0 = normals4(c0, c1, c2, STREAM_STEP, 0u);
            let n1 = normals4(c0, c1, c2, STREAM_STEP, 1u);
            let tp = step_xyz(pose, ndt);
            let t4 = theta + omega * sectors[sid].dt;
            pose = vec4<f32>(
                fma(sectors[sid].q_sigma_lo.x, n0.x, tp.x),
                fma(sectors[sid].q_sigma_lo.y, n0.y, tp.y),
                fma(sectors[sid].q_sigma_lo.z, n0.z, tp.z),
                fma(sectors[sid].q_sigma_lo.w, n0.w, tp.w),
            );
            theta = fma(sectors[sid].q_sigma_hi.x, n1.x, t4);
        } else {
            let lb = tb + POSE + 3u * (i - 1u);
            let s = sight(pose, vec3<f32>(state[lb], state[lb + 1u], state[lb + 2u]));
            if (in_range(s) && in_azimuth(s.bearing, theta)) {
                seen = seen + 1u;
            }
        }
    }
    state[base] = omega;
    state[base + 2u] = bitcast<f32>(seen);
    state[tb] = pose.x;
    state[tb + 1u] = pose.y;
    state[tb + 2u] = pose.z;
    state[tb + 3u] = pose.w;
    state[tb + 4u] = theta;
    if (chunk.end == sectors[sid].total_units) {
        state[base + 3u] = -f32(seen);
    }
}

// Folds the terminal costs of rollouts [begin, end) (batch-local rollout indices, in sample
// order) into their candidates' sums; writes a candidate's cost once its last sample is in.
// One thread per candidate, from candidate `cand_first`. The fold is `sectors[sid].risk`
// (src/eval/risk.rs): 0 the mean of the terminal costs; 1 the CVaR, the mean of the worst
// `sectors[sid].cvar_worst` samples (larger cost, ties to the lower sample index), summed in sample
// order, from the batch's copy of the terminal costs in `terminals` (K² + 2K loop iterations,
// which the host keeps within the loop budget); 2 the lexicographic chance form,
// −(w · hits + Σ seen / K) with hits the samples whose landmark-steps reach
// `sectors[sid].chance_threshold` (counted in `cs.pad`, which `prepare` clears) and
// w = steps · landmarks + 1 = total_units − steps + 1.
@compute @workgroup_size(SINGLE_WORKGROUP_SIZE)
fn finish(@builtin(global_invocation_id) gid: vec3<u32>) {
    let lc = chunk.cand_first + gid.x;
    if (lc >= chunk.candidates) {
        return;
    }
    select_part(lc);
    let first = lc * sectors[sid].samples;
    let last = first + sectors[sid].samples;
    let lo = max(chunk.begin, first);
    let hi = min(chunk.end, last);
    if (lo >= hi) {
        return;
    }
    var cs = cand[lc];
    if (cs.feasible != 0u) {
        for (var g = lo; g < hi; g = g + 1u) {
            let base = (g - chunk.first_rollout) * STRIDE;
            let seen = bitcast<u32>(state[base + 2u]);
            cs.observed = cs.observed + f32(seen);
            cs.total = cs.total + state[base + 3u];
            if (seen >= sectors[sid].chance_threshold) {
                cs.pad = cs.pad + 1u;
            }
            if (sectors[sid].risk == 1u) {
                terminals[g] = state[base + 3u];
            }
        }
    }
    if (hi == last) {
        if (cs.feasible == 0u) {
            costs[lc] = bitcast<f32>(F32_INF_BITS);
        } else if (sectors[sid].risk == 1u) {
            var sum = 0.0;
            for (var s = first; s < last; s = s + 1u) {
                let ts = terminals[s];
                var rank = 0u;
                for (var u = first; u < last; u = u + 1u) {
                    let tu = terminals[u];
                    if (tu > ts || (tu == ts && u < s)) {
                        rank = rank + 1u;
                    }
                }
                if (rank < sectors[sid].cvar_worst) {
                    sum = sum + ts;
                }
            }
            costs[lc] = sum / f32(sectors[sid].cvar_worst) + cs.act;
        } else if (sectors[sid].risk == 2u) {
            let per_hit = f32(sectors[sid].total_units - sectors[sid].steps + 1u);
            costs[lc] = -(per_hit * f32(cs.pad) + cs.observed / f32(sectors[sid].samples)) + cs.act;
        } else {
            costs[lc] = cs.total / f32(sectors[sid].samples) + cs.act;
        }
    }
    cand[lc] = cs;
}
