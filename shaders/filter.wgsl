// filter.wgsl: the EKF's covariance (src/model/filter.rs): packed P access, the predict and one
// landmark's joint update, cooperative (one workgroup per rollout).

// Where the covariance of the current rollout lives: `wp` (TCM kernel variant "workgroup"),
// or, with P_GLOBAL (variant "global", any state dimension), the rollout's state slot from
// `pbase` on, shared by the workgroup through device memory.
var<private> pbase: u32;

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
