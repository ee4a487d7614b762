// finish.wgsl: the `finish` kernel: a candidate's cost from its samples (src/eval/risk.rs).

// Folds the terminal costs of rollouts [begin, end) (batch-local rollout indices, in sample
// order) into their candidates' sums; writes a candidate's cost once its last sample is in.
// One thread per candidate, from candidate `cand_first`. The fold is `sectors[sid].risk`
// (src/eval/risk.rs): 0 the mean of the terminal costs; 1 the CVaR, the mean of the worst
// `sectors[sid].cvar_worst` samples (larger cost, ties to the lower sample index), summed in sample
// order, from the batch's copy of the terminal costs in `terminals` (K² + 2K loop iterations,
// which the host keeps within the loop budget); 2 the lexicographic chance form,
// −(w · hits + Σ seen / K) with hits the samples whose landmark-steps reach
// `sectors[sid].chance_threshold` (counted in `cs.pad`, which `prepare` clears) and
// w = steps · landmarks + 1 = total_units − steps + 1.
@compute @workgroup_size(SINGLE_WORKGROUP_SIZE)
fn finish(@builtin(global_invocation_id) gid: vec3<u32>) {
    let lc = chunk.cand_first + gid.x;
    if (lc >= chunk.candidates) {
        return;
    }
    select_part(lc);
    let first = lc * sectors[sid].samples;
    let last = first + sectors[sid].samples;
    let lo = max(chunk.begin, first);
    let hi = min(chunk.end, last);
    if (lo >= hi) {
        return;
    }
    var cs = cand[lc];
    if (cs.feasible != 0u) {
        for (var g = lo; g < hi; g = g + 1u) {
            let base = (g - chunk.first_rollout) * STRIDE;
            let seen = bitcast<u32>(state[base + 2u]);
            cs.observed = cs.observed + f32(seen);
            cs.total = cs.total + state[base + 3u];
            if (seen >= sectors[sid].chance_threshold) {
                cs.pad = cs.pad + 1u;
            }
            if (sectors[sid].risk == 1u) {
                terminals[g] = state[base + 3u];
            }
        }
    }
    if (hi == last) {
        if (cs.feasible == 0u) {
            costs[lc] = bitcast<f32>(F32_INF_BITS);
        } else if (sectors[sid].risk == 1u) {
            var sum = 0.0;
            for (var s = first; s < last; s = s + 1u) {
                let ts = terminals[s];
                var rank = 0u;
                for (var u = first; u < last; u = u + 1u) {
                    let tu = terminals[u];
                    if (tu > ts || (tu == ts && u < s)) {
                        rank = rank + 1u;
                    }
                }
                if (rank < sectors[sid].cvar_worst) {
                    sum = sum + ts;
                }
            }
            costs[lc] = sum / f32(sectors[sid].cvar_worst) + cs.act;
        } else if (sectors[sid].risk == 2u) {
            let per_hit = f32(sectors[sid].total_units - sectors[sid].steps + 1u);
            costs[lc] = -(per_hit * f32(cs.pad) + cs.observed / f32(sectors[sid].samples)) + cs.act;
        } else {
            costs[lc] = cs.total / f32(sectors[sid].samples) + cs.act;
        }
    }
    cand[lc] = cs;
}
