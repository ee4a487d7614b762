// init.wgsl: the `init` kernel: the start state of each rollout.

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
