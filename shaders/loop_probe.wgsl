// loop_probe.wgsl: measures how many iterations of one loop a single invocation really runs.
//
// Mesa's llvmpipe/lavapipe (22.x) ends every loop of an invocation after 65,535 iterations in
// total and carries on with wrong values, without an error. `ceslam::eval::gpu::probe_loop`
// runs this kernel with `data[0]` iterations requested and reads back the count actually run
// (`data[1]`) and a hash of the loop's work (`data[2]`, so the loop cannot be folded away).
// The rollout kernels stay within `LOOP_BUDGET` iterations per invocation per dispatch; the
// GPU tests check with this probe that the budget holds on the adapter at hand.
//
// Layout: `data` = [requested, executed, hash], u32.

@group(0) @binding(0) var<storage, read_write> data: array<u32>;

@compute @workgroup_size(1)
fn probe() {
    let requested = data[0];
    var executed = 0u;
    var hash = 0u;
    for (var i = 0u; i < requested; i = i + 1u) {
        executed = executed + 1u;
        hash = hash * 1664525u + 1013904223u + i;
    }
    data[1] = executed;
    data[2] = hash;
}
