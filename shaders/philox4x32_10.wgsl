// philox4x32_10.wgsl: Philox4x32-10 and Box-Muller (src/rng.rs, `philox4x32_10`, `box_muller`),
// and the counter words of a rollout (MODEL.md §9).

// (hi, lo) of the 64-bit product a·b.
fn mulhilo(a: u32, b: u32) -> vec2<u32> {
    let a0 = a & 0xffffu;
    let a1 = a >> 16u;
    let b0 = b & 0xffffu;
    let b1 = b >> 16u;
    let p00 = a0 * b0;
    let p01 = a0 * b1;
    let p10 = a1 * b0;
    let p11 = a1 * b1;
    let mid = (p00 >> 16u) + (p01 & 0xffffu) + (p10 & 0xffffu);
    let hi = p11 + (p01 >> 16u) + (p10 >> 16u) + (mid >> 16u);
    return vec2<u32>(hi, a * b);
}

fn philox4x32_10(ctr: vec4<u32>) -> vec4<u32> {
    var c = ctr;
    var k = vec2<u32>(sectors[sid].key_lo, sectors[sid].key_hi);
    for (var rnd = 0u; rnd < PHILOX_ROUNDS; rnd = rnd + 1u) {
        if (rnd > 0u) {
            k = k + vec2<u32>(PHILOX_W0, PHILOX_W1);
        }
        let p0 = mulhilo(PHILOX_M0, c.x);
        let p1 = mulhilo(PHILOX_M1, c.z);
        c = vec4<u32>(p1.x ^ c.y ^ k.x, p1.y, p0.x ^ c.w ^ k.y, p0.y);
    }
    return c;
}

fn uniform_co(w: u32) -> f32 {
    return f32(w >> UNIFORM_SHIFT) * TWO_M24;
}

fn uniform_oc(w: u32) -> f32 {
    return f32((w >> UNIFORM_SHIFT) + 1u) * TWO_M24;
}

// The four normals of one block: Box-Muller on (w0, w1) and (w2, w3).
fn normals4(c0: u32, c1: u32, c2: u32, stream: u32, block: u32) -> vec4<f32> {
    let w = philox4x32_10(vec4<u32>(c0, c1, c2, (stream << STREAM_SHIFT) | (block & MAX_BLOCK)));
    let rho0 = sqrt(-2.0 * log(uniform_oc(w.x)));
    let ang0 = TAU_F32 * uniform_co(w.y);
    let rho1 = sqrt(-2.0 * log(uniform_oc(w.z)));
    let ang1 = TAU_F32 * uniform_co(w.w);
    return vec4<f32>(rho0 * cos(ang0), rho0 * sin(ang0), rho1 * cos(ang1), rho1 * sin(ang1));
}

fn lane(v: vec4<f32>, l: u32) -> f32 {
    if (l == 0u) {
        return v.x;
    }
    if (l == 1u) {
        return v.y;
    }
    if (l == 2u) {
        return v.z;
    }
    return v.w;
}

fn word_c1() -> u32 {
    return ((sectors[sid].sector & MAX_FIELD) << FIELD_SHIFT) | (sectors[sid].iteration & MAX_FIELD);
}

fn word_c2(sample: u32, step: u32) -> u32 {
    return ((sample & MAX_FIELD) << FIELD_SHIFT) | (step & MAX_FIELD);
}
