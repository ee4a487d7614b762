// step_pose.wgsl: the motion model (Eq. 14; src/model/orbit.rs, `step_pose`) on a pose held in
// four scalars (x, y, z, φ); θ moves by ω δt at the caller.

fn step_pose(pose: vec4<f32>, ndt: f32) -> vec4<f32> {
    let s = sin(pose.w);
    let c = cos(pose.w);
    return vec4<f32>(
        pose.x + sectors[sid].alpha * c * ndt,
        pose.y - (sectors[sid].alpha + sectors[sid].alpha) * s * ndt,
        pose.z + sectors[sid].beta * c * ndt,
        pose.w + ndt,
    );
}
