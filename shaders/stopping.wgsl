// stopping.wgsl: the braking screen (src/eval/stopping.rs).

// Where θ comes to rest from (theta, omega) at a box boundary under the least-travel braking
// profile with η held per box, |η| ≤ a_max (stopping.rs `Braking::stop_point`, the same
// operations in the same order): m whole boxes of full braking, s = K m steps, then the box that
// leaves ω = 0; θ + sgn(ω) δt (s|ω| − a_max δt s(s+1)/2 + r (K−1)/2), r = |ω| − m a_max K δt.
fn stop_point(theta: f32, omega: f32) -> f32 {
    let w = abs(omega);
    let m = max(ceil(w * sectors[sid].inv_brake_box) - 1.0, 0.0);
    let s = m * f32(sectors[sid].steps_per_box);
    let r = fma(-m, sectors[sid].brake_box, w);
    let full = fma(-sectors[sid].brake_step, 0.5 * s * (s + 1.0), s * w);
    let steps = fma(r, sectors[sid].brake_tail, full);
    return fma(select(steps, -steps, omega < 0.0), sectors[sid].dt, theta);
}
