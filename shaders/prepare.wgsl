// prepare.wgsl: the `prepare` kernel (src/eval/rollout.rs `actuation`).

// Actuation ½ R Σ η² and feasibility of the nominal θ path (rollout.rs `actuation`), over steps
// [begin, end); one thread per candidate: inside ±θ_max at every step and, at the sector's end,
// able to come to rest inside (`stop_point`). Also clears the candidate's sample sums.
@compute @workgroup_size(SINGLE_WORKGROUP_SIZE)
fn prepare(@builtin(global_invocation_id) gid: vec3<u32>) {
    let c = gid.x;
    if (c >= chunk.candidates) {
        return;
    }
    select_part(c);
    var cs: CandState;
    if (chunk.begin == 0u) {
        cs = CandState(sectors[sid].omega0, sectors[sid].theta0, 0.0, 1u, 0.0, 0.0, 0.0, 0u);
    } else {
        cs = cand[c];
    }
    if (cs.feasible != 0u) {
        for (var k = chunk.begin; k < chunk.end; k = k + 1u) {
            let e = eta[c * sectors[sid].boxes + k / sectors[sid].steps_per_box];
            cs.sum = fma(e, e, cs.sum);
            cs.omega = fma(e, sectors[sid].dt, cs.omega);
            cs.theta = fma(cs.omega, sectors[sid].dt, cs.theta);
            if (abs(cs.theta) > sectors[sid].theta_max) {
                cs.feasible = 0u;
                break;
            }
        }
        if (chunk.end == sectors[sid].steps && cs.feasible != 0u) {
            if (abs(stop_point(cs.theta, cs.omega)) > sectors[sid].theta_max) {
                cs.feasible = 0u;
            } else {
                cs.act = 0.5 * sectors[sid].actuation_weight * cs.sum;
            }
        }
    }
    cand[c] = cs;
}
