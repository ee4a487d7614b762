// sensor.wgsl: the sensor model (src/model/sensor.rs): the sight of a landmark, the field of
// view and the measurement's Jacobian (`jacobian_of`).

struct Sight {
    d: vec3<f32>,
    r: f32,
    bearing: f32,
    e: f32,
}

fn wrap(x: f32) -> f32 {
    return x - TAU_F32 * ceil((x - PI_F32) / TAU_F32);
}

fn in_azimuth(bearing: f32, theta: f32) -> bool {
    return abs(wrap(bearing - theta)) <= sectors[sid].half_az;
}

// d = p − c in {H}, range, bearing (azimuth before θ) and elevation (Eqs. 18-20).
fn sight(pose: vec4<f32>, lm: vec3<f32>) -> Sight {
    let dg = lm - pose.xyz;
    let d0 = dg.x * sectors[sid].i_h.x + dg.y * sectors[sid].i_h.y + dg.z * sectors[sid].i_h.z;
    let d1 = dg.x * sectors[sid].j_h.x + dg.y * sectors[sid].j_h.y + dg.z * sectors[sid].j_h.z;
    let d2 = dg.x * sectors[sid].k_h.x + dg.y * sectors[sid].k_h.y + dg.z * sectors[sid].k_h.z;
    let rho = sqrt(d0 * d0 + d1 * d1);
    let r = sqrt(d0 * d0 + d1 * d1 + d2 * d2);
    return Sight(vec3<f32>(d0, d1, d2), r, atan2(d1, d0) - pose.w - sectors[sid].psi0, atan2(d2, rho));
}

fn in_range(s: Sight) -> bool {
    return s.r <= sectors[sid].range && abs(s.e) <= sectors[sid].half_el;
}

// Component k of the gradient of measurement c with respect to d (src/model/sensor.rs).
fn jacobian_of(c: u32, s: Sight, ih: f32, jh: f32, kh: f32) -> f32 {
    let u = s.d.x;
    let v = s.d.y;
    let w = s.d.z;
    let rho2 = u * u + v * v;
    if (c == 0u) {
        return (u * ih + v * jh + w * kh) / s.r;
    }
    if (c == 1u) {
        return (u * jh - v * ih) / rho2;
    }
    let rho = sqrt(rho2);
    let r2 = s.r * s.r;
    return (rho * kh) / r2 - (w * (u * ih + v * jh)) / (rho * r2);
}
