// sampled.wgsl: the sampled TCM rollout's per-step work (src/eval/sampled.rs): the truth's and the
// mean's move, the truth's sights and measurement noise, the visibility words and the
// linearisation of a seen landmark.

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
    let g0 = jacobian_of(c, s, sectors[sid].i_h.x, sectors[sid].j_h.x, sectors[sid].k_h.x);
    let g1 = jacobian_of(c, s, sectors[sid].i_h.y, sectors[sid].j_h.y, sectors[sid].k_h.y);
    let g2 = jacobian_of(c, s, sectors[sid].i_h.z, sectors[sid].j_h.z, sectors[sid].k_h.z);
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
// TCM kernels.
fn sampled_step(c0: u32, c1: u32, c2: u32, omega: f32, ndt: f32) {
    let n0 = normals4(c0, c1, c2, STREAM_STEP, 0u);
    let n1 = normals4(c0, c1, c2, STREAM_STEP, 1u);
    let tp = step_pose(wt_pose(), ndt);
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
    let xp = step_pose(wx_pose(), ndt);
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
// else 0. Published by the barrier that follows. Shared by every TCM kernel.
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
