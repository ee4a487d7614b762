// tcm_steps.wgsl: the TCM rollout's step loop, written once for every TCM kernel: units
// [begin, end) of rollout `r` of the batch, expected or sampled (the work units and the
// sampled step of bindings.wgsl's header comment). Every pipeline joins exactly one TCM kernel
// module after this one (`tcm.wgsl`, `tcm_tiles.wgsl` or `tcm_panel.wgsl`), which defines where
// the covariance lives and how it is worked on, under the same names:
//   - `TCM_THREADS`: the workgroup size of its entry point (threads per rollout);
//   - `tcm_load(t, base)`: the covariance of the rollout with state slot `base` into its place;
//   - `tcm_predict(t, k, base, c0, c1, c2)`: after the truth's and the mean's move (sampled,
//     thread 0, published by a barrier) or θ's and the step's visibility flags (expected,
//     `expected_sights`), the predict of step k, in sampled mode with the step's sights
//     (`sampled_sights`, counter word `c2`), ending with the barrier that publishes the
//     predict and the step's flags in `wvis` (both modes);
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

// Expected mode, every thread, once per step (step k, at θ after the step's move): for
// landmarks t, t + W, ... (W = TCM_THREADS), 1 in `wvis` when the sight table says the
// landmark is in range and elevation and it lies inside the azimuth window at θ, else 0
// (the test every landmark unit made before, now once per landmark-step in parallel).
// Published by the barrier that ends `tcm_predict`; `flag_word` packs 32 flags at a time,
// as in sampled mode.
fn expected_sights(t: u32, k: u32, theta: f32) {
    for (var lm = t; lm < NL; lm = lm + TCM_THREADS) {
        let e = sectors[sid].off_sight + 2u * (k * NL + lm);
        wvis[lm] = select(0u, 1u, tables[e + 1u] != 0.0 && in_azimuth(tables[e], theta));
    }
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
    // The unit u = k·UNITS + i: step k, the predict (i = 0) or landmark i − 1, counted along
    // (the loop's index arithmetic without a division per unit), and the landmark-step's H
    // rows at `hb` (expected mode; landmark-step k·NL + lm of the table).
    var k = chunk.begin / UNITS;
    var i = chunk.begin % UNITS;
    var hb = sectors[sid].off_h + H_STRIDE * (k * NL + max(i, 1u) - 1u);
    let end = chunk.end;
    // The step's visibility flags of 32 landmarks, uniform across the workgroup.
    var mask = 0u;
    if (i != 0u) {
        // The dispatch starts inside a step whose predict (and, sampled, the truth's move) an
        // earlier dispatch ran: θ and the truth in `wt` are the moved ones; the step's
        // sights again, and the flags of the first landmark's word.
        if (SAMPLED) {
            sampled_sights(t, TCM_THREADS, base, c0, c1, word_c2(sample, k + 1u));
        } else {
            expected_sights(t, k, theta);
        }
        workgroupBarrier();
        mask = flag_word(t, (i - 1u) / 32u);
    }
    for (var u = chunk.begin; u < end; u = u + 1u) {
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
                expected_sights(t, k, theta);
            }
            tcm_predict(t, k, base, c0, c1, word_c2(sample, k + 1u));
        } else {
            let lm = i - 1u;
            if (lm % 32u == 0u) {
                mask = flag_word(t, lm / 32u);
            }
            if (((mask >> (lm % 32u)) & 1u) != 0u) {
                seen = seen + 1u;
                tcm_update(t, POSE + 3u * lm, hb, lm);
            }
            tcm_landmark_done(t, u, k, lm);
            hb = hb + H_STRIDE;
        }
        i = i + 1u;
        if (i == UNITS) {
            i = 0u;
            k = k + 1u;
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
