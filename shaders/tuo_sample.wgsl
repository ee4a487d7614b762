// tuo_sample.wgsl: the sampled TUO kernel (src/eval/sampled.rs, `tuo_sample`).

// TUO rollouts, sampled: the truth alone (no EKF), visibility on the truth, one thread each.
@compute @workgroup_size(SINGLE_WORKGROUP_SIZE)
fn tuo_sample(@builtin(global_invocation_id) gid: vec3<u32>) {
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
            let tp = step_pose(pose, ndt);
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
