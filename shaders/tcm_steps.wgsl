// tcm_steps.wgsl: the TCM rollout's step loop, written once for every TCM kernel: units
// [begin, end) of rollout `r` of the batch, expected or sampled (the work units and the
// sampled step of bindings.wgsl's header comment). Every pipeline joins exactly one TCM kernel
// module after this one (`tcm.wgsl`, `tcm_tiles.wgsl` or `tcm_panel.wgsl`), which defines where
// the covariance lives and how it is worked on, under the same names:
//   - `TCM_THREADS`: the workgroup size of its entry point (threads per rollout);
//   - `tcm_load(t, base)`: the covariance of the rollout with state slot `base` into its place;
//   - `tcm_predict(t, k, base, c0, c1, c2)`: after the truth's and the mean's move (sampled,
//     thread 0, published by a barrier) or θ's (expected), the predict of step k, in sampled
//     mode with the step's sights (`sampled_sights`, counter word `c2`), ending with the
//     barrier that publishes both;
//   - `tcm_update(t, slot, hb, lm)`: the update of a visible landmark `lm` (state slot `slot`,
//     H rows at `hb` in expected mode), or its place in a block of updates;
//   - `tcm_landmark_done(t, u, k, lm)`: after each landmark unit u (landmark lm, step k),
//     visible or not;
//   - `tcm_store(t, base)`: the covariance back into the state slot;
//   - `tcm_end(t, last)`: every thread, after the stores, `last` when the dispatch ends the
//     sector;
//   - `tcm_trace() -> f32`: thread 0, at the sector's end: trace(P).

// Predict of the kernels that keep the packed P (`pget`/`pset`: `tcm` and `tcm_panel`): the
// step's sights, then P ← F P Fᵀ + Q, published by one barrier.
fn predict_packed(t: u32, k: u32, base: u32, c0: u32, c1: u32, c2: u32) {
    if (SAMPLED) {
        // Published, with the predict, by its barrier.
        sampled_sights(t, TCM_THREADS, base, c0, c1, c2);
    }
    predict_cov(t, k);
    pbarrier();
}

fn tcm_steps(r: u32, t: u32) {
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
    tcm_load(t, base);
    if (SAMPLED) {
        for (var i = t; i < N; i = i + TCM_THREADS) {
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
            sampled_sights(t, TCM_THREADS, base, c0, c1, word_c2(sample, chunk.begin / UNITS + 1u));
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
            } else {
                theta = fma(omega, sectors[sid].dt, theta);
            }
            tcm_predict(t, k, base, c0, c1, word_c2(sample, k + 1u));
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
            } else {
                visible = tables[sectors[sid].off_sight + 2u * j + 1u] != 0.0 && in_azimuth(tables[sectors[sid].off_sight + 2u * j], theta);
            }
            if (visible) {
                seen = seen + 1u;
                tcm_update(t, slot, sectors[sid].off_h + H_STRIDE * j, lm);
            }
            tcm_landmark_done(t, u, k, lm);
        }
    }
    tcm_store(t, base);
    if (SAMPLED) {
        for (var i = t; i < N; i = i + TCM_THREADS) {
            state[base + OFF_X + i] = wx[i];
        }
        if (t < POSE) {
            state[base + OFF_TRUTH + t] = wt[t];
        }
    }
    let last = chunk.end == sectors[sid].total_units;
    tcm_end(t, last);
    if (t == 0u) {
        state[base] = omega;
        state[base + 1u] = theta;
        state[base + 2u] = bitcast<f32>(seen);
        if (last) {
            state[base + 3u] = tcm_trace();
        }
    }
}
