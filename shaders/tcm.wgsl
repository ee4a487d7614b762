// tcm.wgsl: the TCM kernel with the covariance in workgroup memory (`wp`, TCM kernel variant
// "workgroup") or, with P_GLOBAL (variant "global", any state dimension), in the rollout's
// state slot in device memory; one workgroup of WORKGROUP_SIZE threads per rollout, one
// landmark update at a time (`joint_update`). The step loop is tcm_steps.wgsl's; this module
// defines its kernel-specific pieces.

const TCM_THREADS = WORKGROUP_SIZE;

fn tcm_load(t: u32, base: u32) {
    pbase = base + OFF_P;
    if (!P_GLOBAL) {
        for (var e = t; e < PACKED; e = e + WORKGROUP_SIZE) {
            wp[e] = state[base + OFF_P + e];
        }
    }
}

fn tcm_predict(t: u32, k: u32, base: u32, c0: u32, c1: u32, c2: u32) {
    predict_packed(t, k, base, c0, c1, c2);
}

fn tcm_update(t: u32, slot: u32, hb: u32, lm: u32) {
    if (SAMPLED) {
        if (t >= LIN_T && t < LIN_T + 3u) {
            linearise_row(t - LIN_T, slot, lm);
        }
        // Publishes `wh` and `wnu`.
        workgroupBarrier();
    }
    joint_update(t, slot, hb, SAMPLED);
}

fn tcm_landmark_done(t: u32, u: u32, k: u32, lm: u32) {}

fn tcm_store(t: u32, base: u32) {
    pbarrier();
    if (!P_GLOBAL) {
        for (var e = t; e < PACKED; e = e + WORKGROUP_SIZE) {
            state[base + OFF_P + e] = wp[e];
        }
    }
}

fn tcm_end(t: u32, last: bool) {}

fn tcm_trace() -> f32 {
    return trace_wp();
}

// TCM rollouts, expected or sampled, units [begin, end) of each rollout of the batch.
@compute @workgroup_size(TCM_THREADS)
fn tcm(@builtin(workgroup_id) wid: vec3<u32>, @builtin(local_invocation_index) t: u32) {
    tcm_steps(wid.x, t);
}
