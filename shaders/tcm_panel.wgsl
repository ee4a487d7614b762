// tcm_panel.wgsl: the panel TCM kernel, for maps the register tiles cannot hold (P in device
// memory, a block of visible landmarks in workgroup memory), joined after the shared modules
// and the step loop `tcm_steps.wgsl` (bindings.wgsl's header comment describes the work units,
// the state slot and the bindings; the shared pieces used here are filter.wgsl's
// `predict_cov`, `hval`, `hcol`, `row_of`, `at`, `trace_wp` and sampled.wgsl's
// `sampled_step`, `sampled_sights`, `linearise_row`). The host side is
// `src/eval/gpu/tcm_panel.rs`.
//
// # What it does
// One workgroup of WORKGROUP_SIZE threads per rollout, like `global`: P stays in the rollout's
// state slot in device memory (packed lower triangle, P_GLOBAL is true, so `pget`/`pset` and
// the predict are `global`'s). The visible landmarks of a step go in *blocks* of up to PB
// consecutive ones of the slot order, in the order of docs/MODEL-DECISIONS.md §6 ("Blocked
// landmark updates: one order for every kernel"):
//   1. the panel: the block's PANEL columns of P (the 5 pose columns, then each landmark's 3)
//      for every row are copied into `wb`, column cc at `wb[cc·N ..]` (a symmetric entry read
//      from its stored place, `at`);
//   2. for each landmark p of the block in order: (sampled) its H rows at the current mean;
//      the projection b_c = Π h_cᵀ over the panel, written over the landmark's own three panel
//      columns (they are not read again in this block); the scalar chain of `joint_update`;
//      (sampled) the mean; then every panel entry of a pose column or of a later landmark's
//      column gets p's rank-3 step, computed on its stored entry (q, j), q ≥ j;
//   3. one pass over the packed triangle in device memory applies the block's rank-3 steps in
//      the order p = 0 … m−1, each the three fused multiply-adds of `joint_update`.
// Every entry of P sees the operations `global` gives it, with the same operands, in the same
// order; every projection reads the values `global`'s would read. So the bits are `global`'s
// for any block size (PB, chosen by the host from the workgroup memory, and any shorter block:
// a block also ends at the step's last landmark and at the dispatch's last unit).
//
// # Loops and the loop budget
// Per block of m landmarks: the copy (⌈N(5+3m)/W⌉), per landmark the projection (⌈N/W⌉·9),
// six `pdot8` (48), the two corrections (2⌈N/W⌉), the mean (sampled, ⌈N/W⌉) and, but for the
// last, the panel update (⌈N·(5+3(m−1−p))/W⌉), then the triangle pass (⌈PACKED/W⌉: the block's
// steps are straight-line code). The host declares per landmark unit the largest per-landmark
// share of a block, max over m ≤ PB of cost(m)/m (`tcm_panel.rs`), which bounds every dispatch.
//
// # Memory
// `wb` holds the panel: PANEL = 5 + 3·PB columns of N entries (B_WG = PANEL·N); no other
// array beyond bindings.wgsl's small ones (`wx`, `wvis`, `wz`, `wh`, `wnu`, `wg`, `wt`).
// Every index is in range: rows i < N, panel columns cc < 5 + 3m ≤ PANEL, packed entries
// e < PACKED; a column of block landmark p ≥ m is never touched.

// Lane l (< 4) of a u32 vector, by selects (no dynamic index into a function-local value).
fn lane_u(v: vec4<u32>, l: u32) -> u32 {
    return select(select(select(v.w, v.z, l == 2u), v.y, l == 1u), v.x, l == 0u);
}

// `v` with lane l set to x.
fn with_lane_u(v: vec4<u32>, l: u32, x: u32) -> vec4<u32> {
    return select(v, vec4<u32>(x), vec4<bool>(l == 0u, l == 1u, l == 2u, l == 3u));
}

fn with_lane_f(v: vec4<f32>, l: u32, x: f32) -> vec4<f32> {
    return select(v, vec4<f32>(x), vec4<bool>(l == 0u, l == 1u, l == 2u, l == 3u));
}

// The state column of panel column cc of the block `blk` (landmark numbers, in block order).
fn panel_col(cc: u32, blk: vec4<u32>) -> u32 {
    if (cc < POSE) {
        return cc;
    }
    let q = (cc - POSE) / 3u;
    return POSE + 3u * lane_u(blk, q) + (cc - POSE) % 3u;
}

// Panel column of entry k of the sparse H row of block landmark p: the pose, then its three.
fn pcol(k: u32, p: u32) -> u32 {
    return select(POSE + 3u * p + k - 5u, k, k < 5u);
}

// `Σ_k h_c,k · b_l[idx_k]` of block landmark p (b_l in panel column 5 + 3p + l; `dot8`).
fn pdot8(c: u32, l: u32, p: u32, slot: u32, hb: u32) -> f32 {
    let col = (POSE + 3u * p + l) * N;
    var acc = 0.0;
    for (var k = 0u; k < H_ROW; k = k + 1u) {
        acc = fma(hval(c, k, hb), wb[col + hcol(k, slot)], acc);
    }
    return acc;
}

// Block landmark p's rank-3 step on the value v of stored entry (q, j), q ≥ j: the three fused
// multiply-adds of `joint_update`'s triangle pass, with its b_c in panel column 5 + 3p + c.
fn rank3(v: f32, p: u32, q: u32, j: u32, inv: vec3<f32>) -> f32 {
    let b = (POSE + 3u * p) * N;
    let c0 = -(wb[b + q] * inv.x);
    let c1 = -(wb[b + N + q] * inv.y);
    let c2 = -(wb[b + 2u * N + q] * inv.z);
    return fma(c2, wb[b + 2u * N + j], fma(c1, wb[b + N + j], fma(c0, wb[b + j], v)));
}

// The updates of block `blk` (m ≥ 1 landmarks, at step k) on P in device memory. Starts after
// a barrier over device memory (the predict's or the previous block's), ends with one.
fn panel_block(t: u32, blk: vec4<u32>, m: u32, k: u32) {
    // 1. The panel.
    let cols = POSE + 3u * m;
    for (var e = t; e < cols * N; e = e + WORKGROUP_SIZE) {
        let cc = e / N;
        let i = e % N;
        wb[e] = state[pbase + at(i, panel_col(cc, blk))];
    }
    workgroupBarrier();
    // 2. The landmarks in order; the inverses 1/s_c of landmark p in lane p.
    var inv0 = vec4<f32>(0.0);
    var inv1 = vec4<f32>(0.0);
    var inv2 = vec4<f32>(0.0);
    for (var p = 0u; p < m; p = p + 1u) {
        let lm = lane_u(blk, p);
        let slot = POSE + 3u * lm;
        let hb = sectors[sid].off_h + H_STRIDE * (k * NL + lm);
        if (SAMPLED) {
            // At the mean the previous landmarks moved; publishes `wh` and `wnu`.
            if (t >= LIN_T && t < LIN_T + 3u) {
                linearise_row(t - LIN_T, slot, lm);
            }
            workgroupBarrier();
        }
        let own = (POSE + 3u * p) * N;
        for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
            var b0 = 0.0;
            var b1 = 0.0;
            var b2 = 0.0;
            for (var h = 0u; h < H_ROW; h = h + 1u) {
                let v = wb[pcol(h, p) * N + i];
                b0 = fma(hval(0u, h, hb), v, b0);
                b1 = fma(hval(1u, h, hb), v, b1);
                b2 = fma(hval(2u, h, hb), v, b2);
            }
            // Row i of the landmark's own columns, read above by this thread only.
            wb[own + i] = b0;
            wb[own + N + i] = b1;
            wb[own + 2u * N + i] = b2;
        }
        workgroupBarrier();
        let s0 = pdot8(0u, 0u, p, slot, hb) + sectors[sid].r.x;
        let coef10 = pdot8(1u, 0u, p, slot, hb) / s0;
        let coef20 = pdot8(2u, 0u, p, slot, hb) / s0;
        for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
            let b0 = wb[own + i];
            wb[own + N + i] = fma(-coef10, b0, wb[own + N + i]);
            wb[own + 2u * N + i] = fma(-coef20, b0, wb[own + 2u * N + i]);
        }
        workgroupBarrier();
        let s1 = pdot8(1u, 1u, p, slot, hb) + sectors[sid].r.y;
        let coef21 = pdot8(2u, 1u, p, slot, hb) / s1;
        for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
            wb[own + 2u * N + i] = fma(-coef21, wb[own + N + i], wb[own + 2u * N + i]);
        }
        workgroupBarrier();
        let s2 = pdot8(2u, 2u, p, slot, hb) + sectors[sid].r.z;
        let inv = vec3<f32>(1.0 / s0, 1.0 / s1, 1.0 / s2);
        inv0 = with_lane_f(inv0, p, inv.x);
        inv1 = with_lane_f(inv1, p, inv.y);
        inv2 = with_lane_f(inv2, p, inv.z);
        if (SAMPLED) {
            let nu0 = wnu[0];
            let nu1 = fma(-coef10, nu0, wnu[1]);
            let nu2 = fma(-coef21, nu1, fma(-coef20, nu0, wnu[2]));
            let g0 = nu0 * inv.x;
            let g1 = nu1 * inv.y;
            let g2 = nu2 * inv.z;
            for (var i = t; i < N; i = i + WORKGROUP_SIZE) {
                wx[i] = fma(wb[own + 2u * N + i], g2, fma(wb[own + N + i], g1, fma(wb[own + i], g0, wx[i])));
            }
        }
        if (p + 1u < m) {
            // The pose columns and the later landmarks' get this landmark's step.
            let later = POSE + 3u * (m - 1u - p);
            for (var e = t; e < later * N; e = e + WORKGROUP_SIZE) {
                let q = e / N;
                let i = e % N;
                let cc = select(q + 3u * (p + 1u), q, q < POSE);
                let col = panel_col(cc, blk);
                let at_p = cc * N + i;
                wb[at_p] = rank3(wb[at_p], p, max(i, col), min(i, col), inv);
            }
        }
        // Publishes the panel (and the mean) to the next landmark.
        workgroupBarrier();
    }
    // 3. One pass over the stored triangle: the block's steps in order.
    for (var e = t; e < PACKED; e = e + WORKGROUP_SIZE) {
        let i = row_of(e);
        let j = e - row(i);
        var v = state[pbase + e];
        // The steps a block of PB cannot have are dead code (a branch on a constant).
        v = rank3(v, 0u, i, j, vec3<f32>(inv0.x, inv1.x, inv2.x));
        if (PB > 1u) {
            if (m > 1u) {
                v = rank3(v, 1u, i, j, vec3<f32>(inv0.y, inv1.y, inv2.y));
            }
        }
        if (PB > 2u) {
            if (m > 2u) {
                v = rank3(v, 2u, i, j, vec3<f32>(inv0.z, inv1.z, inv2.z));
            }
        }
        if (PB > 3u) {
            if (m > 3u) {
                v = rank3(v, 3u, i, j, vec3<f32>(inv0.w, inv1.w, inv2.w));
            }
        }
        state[pbase + e] = v;
    }
    pbarrier();
}

const TCM_THREADS = WORKGROUP_SIZE;

// The block being gathered: its landmark numbers in lanes 0 .. pm−1.
var<private> pblk: vec4<u32>;
var<private> pm: u32;

fn tcm_load(t: u32, base: u32) {
    pbase = base + OFF_P;
    pblk = vec4<u32>(0u);
    pm = 0u;
}

fn tcm_predict(t: u32, k: u32, base: u32, c0: u32, c1: u32, c2: u32) {
    predict_packed(t, k, base, c0, c1, c2);
}

fn tcm_update(t: u32, slot: u32, hb: u32, lm: u32) {
    pblk = with_lane_u(pblk, pm, lm);
    pm = pm + 1u;
}

// A block ends when full, at the step's last landmark and at the dispatch's last unit.
fn tcm_landmark_done(t: u32, u: u32, k: u32, lm: u32) {
    if (pm > 0u && (pm == PB || lm + 1u == NL || u + 1u == chunk.end)) {
        panel_block(t, pblk, pm, k);
        pm = 0u;
    }
}

fn tcm_store(t: u32, base: u32) {
    pbarrier();
}

fn tcm_end(t: u32, last: bool) {}

fn tcm_trace() -> f32 {
    return trace_wp();
}

// TCM rollouts on the panel kernel, expected or sampled, units [begin, end) of each rollout
// of the batch: the step loop of tcm_steps.wgsl with P_GLOBAL, the landmark updates gathered
// into blocks.
@compute @workgroup_size(TCM_THREADS)
fn tcm_panel(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    tcm_steps(wid.x, t);
}
