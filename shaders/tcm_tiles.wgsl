// tcm_tiles.wgsl: the TCM rollouts with the covariance in registers (MODEL.md §8-9), the same
// arithmetic as the `tcm` kernel (tcm.wgsl; and so as the CPU f32 mirror,
// `src/eval/rollout.rs`) with a different distribution of the work. Joined after the shared
// modules (helpers, bindings and small workgroup arrays), the step loop tcm_steps.wgsl and the
// generated tile code (`src/eval/gpu/tcm_tiles.rs`: the registers `pAB` and `tile_load`,
// `tile_store`, `tile_publish_*`, `tile_rank3`, `tile_predict`, `tile_diagonal`). Host side:
// `src/eval/gpu/` (`TcmVariant::Tiles`); equivalence test: `tests/gpu_rollout.rs`.
//
// # Work distribution (one workgroup of ROLLOUT_THREADS threads per rollout)
// - Thread t < TILES holds tile t of the padded covariance (see tcm_tiles.rs); the predict is
//   local to tile column 0 (F changes only the position rows, and column φ lies in the same
//   tile) and needs no barrier.
// - A landmark update: the tiles that hold the 8 columns H touches publish them to `wcol`
//   (barrier 1); threads q < NP form the raw gains b_c(q) = Σ_k h_c,k P(q, col_k) into `wbt`
//   (barrier 2); thread CHAIN_T alone runs the scalar chain (s_c, the corrections, 1/s_c) on
//   the gains at the 8 H columns and publishes six coefficients to `wcoef` (barrier 3);
//   threads q < NP then form index q's corrected gains once, (b_0, b_1', b_2') into `wbt[q]`
//   and the row coefficients −(b_c'·(1/s_c)) into `wcc[q]` (barrier 4); every tile then
//   applies its rank-3 update from them (no barrier: the next update's writes to `wcol`,
//   `wbt`, `wcoef` and `wcc` all follow its barrier 1). The chain's thread loads H's first
//   row before barrier 2. Sampled mode: threads LIN_T .. LIN_T+2 linearise the landmark's
//   measurement (one H row each) before barrier 1, which publishes it with the columns; the
//   update ends with the mean (threads i < N) and a barrier, since the next landmark is
//   linearised on that mean.
// - Sampled mode, per step: thread 0 moves the truth and the mean (`sampled_step`), then every
//   thread takes a share of the landmarks' sights and measurement noise (`sampled_sights`),
//   published by the predict's closing barrier; thread 0 packs 32 visibility flags at a time
//   into one word that `workgroupUniformLoad` makes uniform, so an unseen landmark costs no
//   barrier (expected mode packs the flags of `expected_sights` the same way). A dispatch
//   that starts inside a step rebuilds the sights first.
//
// # Memory
// Workgroup: `wcol` 2·NP × vec4, `wbt` and `wcc` NP × vec4 each, `wcoef` 2 × vec4, and the
// small arrays of bindings.wgsl.
// All indices are in range by construction: r0, q0 < NP for owners (t < TILES), pb + 2 < NP
// for every landmark slot, q < NP in the gain step, lm < NL for `wvis` and `wz` (3 per
// landmark), c < 3 in `linearise_row`; the host may create this module without
// runtime bounds checks (`docs/PERFORMANCE.md`).

// Row q's entries in the 8 columns H touches: `wcol[2q]` columns 0-3 of H, `wcol[2q + 1]`
// columns 4-7 (so that a gain row reads two vectors).
var<workgroup> wcol: array<vec4<f32>, WCOL_WG>;
// Index q's raw gains (b_0, b_1, b_2) from the gain step, then its corrected gains
// (b_0, b_1', b_2') from the correction step.
var<workgroup> wbt: array<vec4<f32>, NP>;
// Index q's row coefficients −(b_0·(1/s_0)), −(b_1'·(1/s_1)), −(b_2'·(1/s_2)).
var<workgroup> wcc: array<vec4<f32>, NP>;
// −coef10, −coef20, −coef21, −1/s0; −1/s1, −1/s2.
var<workgroup> wcoef: array<vec4<f32>, 2>;

var<private> ti: u32;
var<private> tj: u32;
var<private> r0: u32;
var<private> q0: u32;
var<private> w0: u32;
var<private> wq: u32;
var<private> diag: bool;

// State index of padded index q (the pose 0-4, pad 5, then landmarks), or N for a pad.
fn unpad(q: u32) -> u32 {
    if (q < POSE) {
        return q;
    }
    if (q == POSE) {
        return N;
    }
    return min(q - 1u, N);
}

// Padded index of state index i.
fn pad(i: u32) -> u32 {
    return select(i + 1u, i, i < POSE);
}

fn load_padded(base: u32, qi: u32, qj: u32) -> f32 {
    let i = unpad(qi);
    let j = unpad(qj);
    if (i >= N || j >= N) {
        return 0.0;
    }
    return state[base + at(i, j)];
}

// Entries k .. k+3 of H row c (sampled: `wh`; expected: the tables at `hb`). Both sides of a
// branch on the mode are written as `if`/`else`, so that the shader report drops the dead one.
fn hrow(c: u32, k: u32, hb: u32) -> vec4<f32> {
    if (SAMPLED) {
        let w = H_ROW * c + k;
        return vec4<f32>(wh[w], wh[w + 1u], wh[w + 2u], wh[w + 3u]);
    } else {
        let e = hb + H_ROW * c + k;
        return vec4<f32>(tables[e], tables[e + 1u], tables[e + 2u], tables[e + 3u]);
    }
}

// One of the landmark's three H rows as two vectors (entries 0-3 and 4-7), loaded where it is
// used; expected mode reads it as two vectors of `tables4` (the H table starts on a multiple
// of 4 entries, and each landmark-step's rows take 24).
struct Hrow {
    a: vec4<f32>,
    b: vec4<f32>,
}

fn load_hrow(c: u32, hb: u32) -> Hrow {
    if (SAMPLED) {
        return Hrow(hrow(c, 0u, hb), hrow(c, 4u, hb));
    } else {
        let v = hb / 4u + 2u * c;
        return Hrow(tables4[v], tables4[v + 1u]);
    }
}

// Σ_k h_k · b_k over one H row (`dot8`'s order, k = 0..7).
fn hdot(a: vec4<f32>, b: vec4<f32>, b0: f32, b1: f32, b2: f32, b3: f32, b4: f32, b5: f32, b6: f32, b7: f32) -> f32 {
    var acc = fma(a.x, b0, 0.0);
    acc = fma(a.y, b1, acc);
    acc = fma(a.z, b2, acc);
    acc = fma(a.w, b3, acc);
    acc = fma(b.x, b4, acc);
    acc = fma(b.y, b5, acc);
    acc = fma(b.z, b6, acc);
    acc = fma(b.w, b7, acc);
    return acc;
}

// The three raw gains at padded row q: b_c(q) = Σ_k h_c,k P(q, col_k) (the first loop of
// `joint_update`, k = 0..7; each gain its own chain of fused multiply-adds, so the three
// may be formed one after the other), each H row loaded where it is used, so that one row
// and the row's eight entries are live at a time.
fn gains_at(q: u32, hb: u32) -> vec4<f32> {
    let va = wcol[2u * q];
    let vb = wcol[2u * q + 1u];
    let h0 = load_hrow(0u, hb);
    let b0 = hdot(h0.a, h0.b, va.x, va.y, va.z, va.w, vb.x, vb.y, vb.z, vb.w);
    let h1 = load_hrow(1u, hb);
    let b1 = hdot(h1.a, h1.b, va.x, va.y, va.z, va.w, vb.x, vb.y, vb.z, vb.w);
    let h2 = load_hrow(2u, hb);
    let b2 = hdot(h2.a, h2.b, va.x, va.y, va.z, va.w, vb.x, vb.y, vb.z, vb.w);
    return vec4<f32>(b0, b1, b2, 0.0);
}

// The scalar chain of `joint_update` from the raw gains at the H columns (pose 0-4 and
// the landmark's pb..pb+2, read from `wbt`), published negated to `wcoef`: −coef10, −coef20,
// −coef21, −1/s0, −1/s1, −1/s2. The same operations in the same order as before, arranged so
// that few values are live at once (the peak of the kernel's registers lies here): the first
// gains' eight first components `x` and the corrected second ones `e` stay, each H row is
// loaded where it is used (`h0` given, loaded before barrier 2), the second
// and third components are read as they are consumed, and the last row's dot product takes
// the corrected third gains as they are formed; each coefficient is published once it is
// no longer needed.
fn scalar_chain(pb: u32, hb: u32, h0: Hrow) {
    let x0 = wbt[0].x;
    let x1 = wbt[1].x;
    let x2 = wbt[2].x;
    let x3 = wbt[3].x;
    let x4 = wbt[4].x;
    let x5 = wbt[pb].x;
    let x6 = wbt[pb + 1u].x;
    let x7 = wbt[pb + 2u].x;
    let s0 = hdot(h0.a, h0.b, x0, x1, x2, x3, x4, x5, x6, x7) + sectors[sid].r.x;
    let h1 = load_hrow(1u, hb);
    let coef10 = hdot(h1.a, h1.b, x0, x1, x2, x3, x4, x5, x6, x7) / s0;
    let h2 = load_hrow(2u, hb);
    let coef20 = hdot(h2.a, h2.b, x0, x1, x2, x3, x4, x5, x6, x7) / s0;
    wcoef[0].w = -(1.0 / s0);
    let e0 = fma(-coef10, x0, wbt[0].y);
    let e1 = fma(-coef10, x1, wbt[1].y);
    let e2 = fma(-coef10, x2, wbt[2].y);
    let e3 = fma(-coef10, x3, wbt[3].y);
    let e4 = fma(-coef10, x4, wbt[4].y);
    let e5 = fma(-coef10, x5, wbt[pb].y);
    let e6 = fma(-coef10, x6, wbt[pb + 1u].y);
    let e7 = fma(-coef10, x7, wbt[pb + 2u].y);
    wcoef[0].x = -coef10;
    let k1 = load_hrow(1u, hb);
    let s1 = hdot(k1.a, k1.b, e0, e1, e2, e3, e4, e5, e6, e7) + sectors[sid].r.y;
    let k2 = load_hrow(2u, hb);
    let coef21 = hdot(k2.a, k2.b, e0, e1, e2, e3, e4, e5, e6, e7) / s1;
    wcoef[1].x = -(1.0 / s1);
    // s2 = hdot(h2, f) with f_k = fma(−coef21, e_k, fma(−coef20, x_k, z_k)), in hdot's order.
    let l2 = load_hrow(2u, hb);
    var acc = fma(l2.a.x, fma(-coef21, e0, fma(-coef20, x0, wbt[0].z)), 0.0);
    acc = fma(l2.a.y, fma(-coef21, e1, fma(-coef20, x1, wbt[1].z)), acc);
    acc = fma(l2.a.z, fma(-coef21, e2, fma(-coef20, x2, wbt[2].z)), acc);
    acc = fma(l2.a.w, fma(-coef21, e3, fma(-coef20, x3, wbt[3].z)), acc);
    acc = fma(l2.b.x, fma(-coef21, e4, fma(-coef20, x4, wbt[4].z)), acc);
    acc = fma(l2.b.y, fma(-coef21, e5, fma(-coef20, x5, wbt[pb].z)), acc);
    acc = fma(l2.b.z, fma(-coef21, e6, fma(-coef20, x6, wbt[pb + 1u].z)), acc);
    acc = fma(l2.b.w, fma(-coef21, e7, fma(-coef20, x7, wbt[pb + 2u].z)), acc);
    let s2 = acc + sectors[sid].r.z;
    wcoef[0].y = -coef20;
    wcoef[0].z = -coef21;
    wcoef[1].y = -(1.0 / s2);
}

// The chain's thread: H's first row, loaded before barrier 2 (both modes; zeros elsewhere).
fn preload_h0(t: u32, hb: u32) -> Hrow {
    if (t != CHAIN_T) {
        return Hrow();
    } else {
        return load_hrow(0u, hb);
    }
}

// Thread q's raw gains into `wbt[q]`.
fn gain_row(q: u32, hb: u32) {
    wbt[q] = gains_at(q, hb);
}

// The chain's six coefficients as published in `wcoef`, negated (exact): `fma(n10, x, y)` is
// `fma(-coef10, x, y)`.
struct Coefs {
    n10: f32,
    n20: f32,
    n21: f32,
    ninv0: f32,
    ninv1: f32,
    ninv2: f32,
}

fn coefficients() -> Coefs {
    let ca = wcoef[0];
    let cb = wcoef[1];
    return Coefs(ca.x, ca.y, ca.z, ca.w, cb.x, cb.y);
}

// Thread q, after the chain: index q's corrected gains b_1' = fma(−coef10, b_0, b_1) and
// b_2' = fma(−coef21, b_1', fma(−coef20, b_0, b_2)) into `wbt[q]` beside b_0, and its row
// coefficients b_c'·(−1/s_c) into `wcc[q]` (from the negated coefficients: `fma(n10, x, y)`
// is `fma(-coef10, x, y)` and `b · ninv` is `−(b · inv)` bit for bit), once per index
// instead of once per tile that reads it.
fn correct_row(q: u32) {
    let c = coefficients();
    let n10 = c.n10;
    let n20 = c.n20;
    let n21 = c.n21;
    let ninv0 = c.ninv0;
    let ninv1 = c.ninv1;
    let ninv2 = c.ninv2;
    let b = wbt[q];
    let b1 = fma(n10, b.x, b.y);
    let b2 = fma(n21, b1, fma(n20, b.x, b.z));
    wbt[q] = vec4<f32>(b.x, b1, b2, 0.0);
    wcc[q] = vec4<f32>(b.x * ninv0, b1 * ninv1, b2 * ninv2, 0.0);
}

// The EKF mean's entry i (sampled): x_i ← x_i + Σ_c b_c'(i) ν'_c / s_c, with the corrected
// innovations of `joint_update` from the negated coefficients and the corrected gains of
// `correct_row`. The coefficients are read from `wcoef` here, not kept from `correct_row`
// (they would stay live across the rank-3 update, the sampled kernel's register peak).
fn mean_row(i: u32) {
    let c = coefficients();
    let n10 = c.n10;
    let n20 = c.n20;
    let n21 = c.n21;
    let ninv0 = c.ninv0;
    let ninv1 = c.ninv1;
    let ninv2 = c.ninv2;
    let nu0 = wnu[0];
    let nu1 = fma(n10, nu0, wnu[1]);
    let nu2 = fma(n21, nu1, fma(n20, nu0, wnu[2]));
    // −(ν · (−1/s)) is ν · (1/s) exactly.
    let g0 = -(nu0 * ninv0);
    let g1 = -(nu1 * ninv1);
    let g2 = -(nu2 * ninv2);
    let b = wbt[pad(i)];
    wx[i] = fma(b.z, g2, fma(b.y, g1, fma(b.x, g0, wx[i])));
}

// One landmark's joint update (`joint_update` of filter.wgsl) on the tiles; `base` is the
// landmark's state slot, `hb` its H rows in the tables (expected; sampled: `wh`).
fn tiles_update(t: u32, base: u32, hb: u32, lm: u32) {
    let pb = base + 1u;
    let jc = pb / TILE;
    if (SAMPLED) {
        if (t >= LIN_T && t < LIN_T + 3u) {
            // H and the innovations at the estimate, published by barrier 1 (the last
            // update's readers of `wh`, `wnu` and writers of `wx` are all before its closing
            // barrier).
            linearise_row(t - LIN_T, base, lm);
        }
    }
    if (t < TILES) {
        if (tj == 0u) {
            tile_publish_pose();
        }
        if (ti == jc && tj == jc) {
            tile_publish_diag(pb);
        } else if (tj == jc) {
            tile_publish_lower(pb);
        } else if (ti == jc) {
            tile_publish_upper(pb);
        }
    }
    workgroupBarrier();
    if (t < NP) {
        gain_row(t, hb);
    }
    let h0 = preload_h0(t, hb);
    workgroupBarrier();
    if (t == CHAIN_T) {
        scalar_chain(pb, hb, h0);
    }
    workgroupBarrier();
    if (t < NP) {
        correct_row(t);
    }
    workgroupBarrier();
    if (t < TILES) {
        tile_rank3();
    }
    if (SAMPLED) {
        if (t < N) {
            mean_row(t);
        }
        workgroupBarrier();
    }
}

const TCM_THREADS = ROLLOUT_THREADS;

// Tile t, column by column: tile column c holds the TS − c tiles of rows c..TS−1.
fn tcm_load(t: u32, base: u32) {
    var col = 0u;
    var first = 0u;
    for (var c = 0u; c < TS; c = c + 1u) {
        if (col == c && t >= first + TS - c) {
            first = first + TS - c;
            col = c + 1u;
        }
    }
    tj = col;
    ti = col + t - first;
    r0 = TILE * ti;
    q0 = TILE * tj;
    w0 = 2u * r0;
    wq = 2u * q0;
    diag = ti == tj;
    if (t < TILES) {
        tile_load(base + OFF_P);
    }
}

fn tcm_predict(t: u32, k: u32, base: u32, c0: u32, c1: u32, c2: u32) {
    if (t < TILES) {
        tile_predict(gcol(0u, k), gcol(1u, k), gcol(2u, k));
    }
    if (SAMPLED) {
        sampled_sights(t, ROLLOUT_THREADS, base, c0, c1, c2);
    }
    // Publishes the step's sights (both modes); and in sampled mode the next step's thread 0
    // overwrites `wg`, which the tiles have just read.
    workgroupBarrier();
}

fn tcm_update(t: u32, slot: u32, hb: u32, lm: u32) {
    tiles_update(t, slot, hb, lm);
}

fn tcm_landmark_done(t: u32, u: u32, k: u32, lm: u32) {}

fn tcm_store(t: u32, base: u32) {
    if (t < TILES) {
        tile_store(base + OFF_P);
    }
}

fn tcm_end(t: u32, last: bool) {
    if (last) {
        // `wcol` is free once every thread is past its last update.
        workgroupBarrier();
        if (t < TILES) {
            tile_diagonal();
        }
        workgroupBarrier();
    }
}

fn tcm_trace() -> f32 {
    var tr = 0.0;
    for (var i = 0u; i < N; i = i + 1u) {
        tr = tr + wcol[2u * pad(i)].x;
    }
    return tr;
}

// TCM rollouts, expected or sampled, units [begin, end) of each rollout of the batch (the
// step loop of tcm_steps.wgsl); the twin of `tcm`.
@compute @workgroup_size(TCM_THREADS)
fn tcm_tiles(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    tcm_steps(wid.x, t);
}
