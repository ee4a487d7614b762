// tuo_expected.wgsl: the expected TUO kernel (src/eval/rollout.rs).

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
