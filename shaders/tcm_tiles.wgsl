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
//   the gains at the 8 H columns and publishes six coefficients to `wcoef` (barrier 3); every
//   tile then applies its rank-3 update (no barrier: the next update's writes to `wcol`, `wbt`
//   and `wcoef` all follow its barrier 1). Sampled mode: threads LIN_T .. LIN_T+2 linearise
//   the landmark's measurement (one H row each) before barrier 1, which publishes it with the
//   columns; the update ends with the mean (threads i < N) and a barrier, since the next
//   landmark is linearised on that mean.
// - Sampled mode, per step: thread 0 moves the truth and the mean (`sampled_step`), then every
//   thread takes a share of the landmarks' sights and measurement noise (`sampled_sights`),
//   published by the predict's closing barrier; thread 0 packs 32 visibility flags at a time
//   into one word that `workgroupUniformLoad` makes uniform, so an unseen landmark costs no
//   barrier. A dispatch that starts inside a step rebuilds the sights first.
//
// # Memory
// Workgroup: `wcol` 2·NP × vec4, `wbt` NP × vec4, `wcoef` 2 × vec4, and the small arrays of
// bindings.wgsl.
// All indices are in range by construction: r0, q0 < NP for owners (t < TILES), pb + 2 < NP
// for every landmark slot, q < NP in the gain step, lm < NL for `wvis` and `wz` (3 per
// landmark), c < 3 in `linearise_row`; the host may create this module without
// runtime bounds checks (`docs/PERFORMANCE.md`).

// Row q's entries in the 8 columns H touches: `wcol[2q]` columns 0-3 of H, `wcol[2q + 1]`
// columns 4-7 (so that a gain row reads two vectors).
var<workgroup> wcol: array<vec4<f32>, WCOL_WG>;
var<workgroup> wbt: array<vec4<f32>, NP>;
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

// The landmark's three H rows (8 entries each), loaded once per update.
struct Hrows {
    c0a: vec4<f32>,
    c0b: vec4<f32>,
    c1a: vec4<f32>,
    c1b: vec4<f32>,
    c2a: vec4<f32>,
    c2b: vec4<f32>,
}

fn hrow(c: u32, k: u32, hb: u32) -> vec4<f32> {
    if (SAMPLED) {
        let w = H_ROW * c + k;
        return vec4<f32>(wh[w], wh[w + 1u], wh[w + 2u], wh[w + 3u]);
    }
    let e = hb + H_ROW * c + k;
    return vec4<f32>(tables[e], tables[e + 1u], tables[e + 2u], tables[e + 3u]);
}

// Expected mode reads them as six vectors of `tables4` (the H table starts on a multiple of
// 4 entries, and each landmark-step's rows take 24).
fn load_h(hb: u32) -> Hrows {
    if (SAMPLED) {
        return Hrows(hrow(0u, 0u, hb), hrow(0u, 4u, hb), hrow(1u, 0u, hb), hrow(1u, 4u, hb), hrow(2u, 0u, hb), hrow(2u, 4u, hb));
    }
    let v = hb / 4u;
    return Hrows(tables4[v], tables4[v + 1u], tables4[v + 2u], tables4[v + 3u], tables4[v + 4u], tables4[v + 5u]);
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
// `joint_update`, k = 0..7, the three rows interleaved as there).
fn gains_at(q: u32, h: Hrows) -> vec4<f32> {
    let va = wcol[2u * q];
    let vb = wcol[2u * q + 1u];
    return vec4<f32>(
        hdot(h.c0a, h.c0b, va.x, va.y, va.z, va.w, vb.x, vb.y, vb.z, vb.w),
        hdot(h.c1a, h.c1b, va.x, va.y, va.z, va.w, vb.x, vb.y, vb.z, vb.w),
        hdot(h.c2a, h.c2b, va.x, va.y, va.z, va.w, vb.x, vb.y, vb.z, vb.w),
        0.0,
    );
}

// The scalar chain of `joint_update` from the raw gains at the H columns (pose 0-4 and
// the landmark's pb..pb+2, read from `wbt`), published negated to `wcoef`: −coef10, −coef20, −coef21, −1/s0,
// −1/s1, −1/s2.
fn scalar_chain(pb: u32, hb: u32) {
    let h = load_h(hb);
    let g0 = wbt[0];
    let g1 = wbt[1];
    let g2 = wbt[2];
    let g3 = wbt[3];
    let g4 = wbt[4];
    let g5 = wbt[pb];
    let g6 = wbt[pb + 1u];
    let g7 = wbt[pb + 2u];
    let s0 = hdot(h.c0a, h.c0b, g0.x, g1.x, g2.x, g3.x, g4.x, g5.x, g6.x, g7.x) + sectors[sid].r.x;
    let coef10 = hdot(h.c1a, h.c1b, g0.x, g1.x, g2.x, g3.x, g4.x, g5.x, g6.x, g7.x) / s0;
    let coef20 = hdot(h.c2a, h.c2b, g0.x, g1.x, g2.x, g3.x, g4.x, g5.x, g6.x, g7.x) / s0;
    let e0 = fma(-coef10, g0.x, g0.y);
    let e1 = fma(-coef10, g1.x, g1.y);
    let e2 = fma(-coef10, g2.x, g2.y);
    let e3 = fma(-coef10, g3.x, g3.y);
    let e4 = fma(-coef10, g4.x, g4.y);
    let e5 = fma(-coef10, g5.x, g5.y);
    let e6 = fma(-coef10, g6.x, g6.y);
    let e7 = fma(-coef10, g7.x, g7.y);
    let s1 = hdot(h.c1a, h.c1b, e0, e1, e2, e3, e4, e5, e6, e7) + sectors[sid].r.y;
    let coef21 = hdot(h.c2a, h.c2b, e0, e1, e2, e3, e4, e5, e6, e7) / s1;
    let f0 = fma(-coef21, e0, fma(-coef20, g0.x, g0.z));
    let f1 = fma(-coef21, e1, fma(-coef20, g1.x, g1.z));
    let f2 = fma(-coef21, e2, fma(-coef20, g2.x, g2.z));
    let f3 = fma(-coef21, e3, fma(-coef20, g3.x, g3.z));
    let f4 = fma(-coef21, e4, fma(-coef20, g4.x, g4.z));
    let f5 = fma(-coef21, e5, fma(-coef20, g5.x, g5.z));
    let f6 = fma(-coef21, e6, fma(-coef20, g6.x, g6.z));
    let f7 = fma(-coef21, e7, fma(-coef20, g7.x, g7.z));
    let s2 = hdot(h.c2a, h.c2b, f0, f1, f2, f3, f4, f5, f6, f7) + sectors[sid].r.z;
    wcoef[0] = vec4<f32>(-coef10, -coef20, -coef21, -(1.0 / s0));
    wcoef[1] = vec4<f32>(-(1.0 / s1), -(1.0 / s2), 0.0, 0.0);
}

// Thread q's raw gains into `wbt[q]`.
fn gain_row(q: u32, hb: u32) {
    wbt[q] = gains_at(q, load_h(hb));
}

// The EKF mean's entry i (sampled): x_i ← x_i + Σ_c b_c(i) ν'_c / s_c, with the corrected
// innovations and gains of `joint_update`, from the negated coefficients.
fn mean_row(i: u32, n10: f32, n20: f32, n21: f32, ninv0: f32, ninv1: f32, ninv2: f32) {
    let nu0 = wnu[0];
    let nu1 = fma(n10, nu0, wnu[1]);
    let nu2 = fma(n21, nu1, fma(n20, nu0, wnu[2]));
    // −(ν · (−1/s)) is ν · (1/s) exactly.
    let g0 = -(nu0 * ninv0);
    let g1 = -(nu1 * ninv1);
    let g2 = -(nu2 * ninv2);
    let b = wbt[pad(i)];
    let b1 = fma(n10, b.x, b.y);
    let b2 = fma(n21, b1, fma(n20, b.x, b.z));
    wx[i] = fma(b2, g2, fma(b1, g1, fma(b.x, g0, wx[i])));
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
    workgroupBarrier();
    if (t == CHAIN_T) {
        scalar_chain(pb, hb);
    }
    workgroupBarrier();
    // The coefficients negated (exact): fma(n10, x, y) is fma(-coef10, x, y).
    let ca = wcoef[0];
    let cb = wcoef[1];
    let n10 = ca.x;
    let n20 = ca.y;
    let n21 = ca.z;
    let ninv0 = ca.w;
    let ninv1 = cb.x;
    let ninv2 = cb.y;
    if (t < TILES) {
        tile_rank3(n10, n20, n21, ninv0, ninv1, ninv2);
    }
    if (SAMPLED) {
        if (t < N) {
            mean_row(t, n10, n20, n21, ninv0, ninv1, ninv2);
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
        // Publishes the sights; and the next step's thread 0 overwrites `wg`, which the tiles
        // have just read.
        workgroupBarrier();
    }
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
