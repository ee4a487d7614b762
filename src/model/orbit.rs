//! Clohessy-Wiltshire relative orbit and the discrete motion model (MODEL.md §1-3; paper
//! Eqs. 13, 14, 30).
//!
//! The pose is `[x, y, z, φ, θ]` in the global CW frame {G}; the closed orbit is
//! `x = α sin u`, `y = 2α cos u`, `z = β sin u` with `u = n t`.

use super::params::{Params, Real};
use crate::math;

/// Length of the pose block of the state.
pub const POSE: usize = 5;

/// The exact CW orbit at time `t`: position and velocity in {G}.
pub fn closed_form(p: &Params<f64>, t: f64) -> ([f64; 3], [f64; 3]) {
    let u = p.n * t;
    let (s, c) = math::sin_cos(u);
    (
        [p.alpha * s, 2.0 * p.alpha * c, p.beta * s],
        [
            p.alpha * p.n * c,
            -2.0 * p.alpha * p.n * s,
            p.beta * p.n * c,
        ],
    )
}

/// The true initial pose, `u = 0`: `(0, 2α, 0)`, `φ = θ = 0`.
pub fn initial_pose(p: &Params<f64>) -> [f64; POSE] {
    [0.0, 2.0 * p.alpha, 0.0, 0.0, 0.0]
}

/// One step of Eq. 14 without noise: the first five entries of `pose` move, with the sensor
/// rate `omega` (already advanced by this step's `η δt`, Eq. 34).
#[inline]
pub fn step_pose<T: Real>(p: &Params<T>, pose: &mut [T], omega: T) {
    let (s, c) = math::sin_cos(pose[3]);
    let ndt = p.n * p.dt;
    pose[0] = pose[0] + p.alpha * c * ndt;
    pose[1] = pose[1] - (p.alpha + p.alpha) * s * ndt;
    pose[2] = pose[2] + p.beta * c * ndt;
    pose[3] = pose[3] + ndt;
    pose[4] = pose[4] + omega * p.dt;
}

/// The only non-trivial column of `F_mot` (Eq. 30): `∂(x', y', z')/∂φ` at heading `phi`.
#[inline]
pub fn motion_jacobian<T: Real>(p: &Params<T>, phi: T) -> [T; 3] {
    let (s, c) = math::sin_cos(phi);
    let ndt = p.n * p.dt;
    [
        -(p.alpha * s * ndt),
        -((p.alpha + p.alpha) * c * ndt),
        -(p.beta * s * ndt),
    ]
}

#[cfg(test)]
#[expect(
    clippy::needless_range_loop,
    reason = "index loops mirror the matrix formulas they check"
)]
mod tests {
    use super::*;
    use crate::config::Config;

    fn params() -> Params<f64> {
        Params::from_config(&Config::default()).unwrap()
    }

    /// Hill's equations with no forcing: ẍ = 2nẏ + 3n²x (radial), ÿ = −2nẋ (along track),
    /// z̈ = −n²z, in the (radial, along-track, cross-track) ordering x, y, z of MODEL.md.
    /// The closed form is checked by central second differences.
    #[test]
    fn closed_form_satisfies_hills_equations() {
        let p = params();
        let n = p.n;
        let h = 1e-3;
        for k in 0..50 {
            let t = 0.37 * f64::from(k);
            let (x0, v0) = closed_form(&p, t);
            let (xm, _) = closed_form(&p, t - h);
            let (xp, _) = closed_form(&p, t + h);
            let acc: Vec<f64> = (0..3)
                .map(|i| (xp[i] - 2.0 * x0[i] + xm[i]) / (h * h))
                .collect();
            // The MODEL's orbit: x = α sin u, y = 2α cos u. With x radial this is the closed
            // (drift-free, centred) CW solution: ẍ = −n² x, and 3n²x + 2nẏ = 3n²x − 4n²x = −n²x.
            let hill = [
                3.0 * n * n * x0[0] + 2.0 * n * v0[1],
                -2.0 * n * v0[0],
                -n * n * x0[2],
            ];
            for i in 0..3 {
                assert!(
                    (acc[i] - hill[i]).abs() < 1e-5,
                    "t={t} axis {i}: {} vs {}",
                    acc[i],
                    hill[i]
                );
            }
            // Velocity matches the derivative of the position.
            for i in 0..3 {
                assert!(((xp[i] - xm[i]) / (2.0 * h) - v0[i]).abs() < 1e-5);
            }
        }
    }

    /// Euler integration of Eq. 14 approaches the closed form with first-order error in δt.
    #[test]
    fn discrete_model_converges_to_closed_form() {
        let base = params();
        let mut errors = Vec::new();
        for refine in [1.0, 2.0, 4.0, 8.0] {
            let mut p = base.clone();
            p.dt = base.dt / refine;
            let steps = (300.0 * refine) as usize;
            let mut pose = initial_pose(&p);
            let mut worst: f64 = 0.0;
            for k in 1..=steps {
                step_pose(&p, &mut pose, 0.0);
                let (x, _) = closed_form(&p, k as f64 * p.dt);
                for i in 0..3 {
                    worst = worst.max((pose[i] - x[i]).abs());
                }
                assert!((pose[3] - p.n * k as f64 * p.dt).abs() < 1e-9);
            }
            errors.push(worst);
        }
        for w in errors.windows(2) {
            let ratio = w[0] / w[1];
            assert!(
                (1.8..2.2).contains(&ratio),
                "error ratio {ratio} in {errors:?}"
            );
        }
        assert!(errors[3] < 0.1, "{errors:?}");
    }

    #[test]
    fn motion_jacobian_matches_finite_differences() {
        let p = params();
        for k in 0..20 {
            let phi = -3.0 + 0.31 * f64::from(k);
            let g = motion_jacobian(&p, phi);
            let h = 1e-6;
            let mut a = [1.0, 2.0, 3.0, phi + h, 0.1];
            let mut b = [1.0, 2.0, 3.0, phi - h, 0.1];
            step_pose(&p, &mut a, 0.2);
            step_pose(&p, &mut b, 0.2);
            for i in 0..3 {
                let fd = (a[i] - b[i]) / (2.0 * h);
                assert!((fd - g[i]).abs() < 1e-8, "{fd} vs {}", g[i]);
            }
        }
    }

    #[test]
    fn frame_is_orthonormal_and_orbit_is_counter_clockwise_in_h() {
        use crate::model::params::{cross, dot};
        let p = params();
        let (x0, v0) = closed_form(&p, 0.0);
        let nrm = cross(x0, v0);
        let len = dot(nrm, nrm).sqrt();
        for i in 0..3 {
            assert!((nrm[i] / len - p.k_h[i]).abs() < 1e-12);
        }
        assert!(dot(p.i_h, p.j_h).abs() < 1e-12 && (dot(p.j_h, p.j_h) - 1.0).abs() < 1e-12);
        let s = (p.alpha * p.alpha + p.beta * p.beta).sqrt();
        for k in 0..10 {
            let t = 1.3 * f64::from(k);
            let (x, _) = closed_form(&p, t);
            let u = p.n * t;
            assert!((dot(x, p.i_h) - 2.0 * p.alpha * math::cos(u)).abs() < 1e-12);
            assert!((dot(x, p.j_h) - s * math::sin(u)).abs() < 1e-12);
            assert!(dot(x, p.k_h).abs() < 1e-12);
        }
        assert!((p.alpha - 14.6).abs() < 1e-12 && (p.beta - 5.773).abs() < 1e-3);
        assert!((p.dt - 0.055116).abs() < 1e-6);
    }

    /// The model allows `d_min = d_max/2` (`d_max/2 ≤ d_min ≤ d_max`): β = 0, the flat ellipse
    /// in the radial/along-track plane, with the same frame construction (normal −z) and the
    /// chaser on it at every time; a smaller `d_min` has no such orbit and is refused.
    #[test]
    fn the_flat_ellipse_at_d_min_half_d_max_is_allowed() {
        use crate::model::params::{cross, dot};
        let mut c = crate::config::Config::default();
        c.orbit.d_min = c.orbit.d_max / 2.0;
        c.validate().unwrap();
        let p = Params::from_config(&c).unwrap();
        assert_eq!(p.beta, 0.0);
        assert_eq!(p.k_h, [0.0, 0.0, -1.0]);
        let (x0, v0) = closed_form(&p, 0.0);
        let nrm = cross(x0, v0);
        let len = dot(nrm, nrm).sqrt();
        for i in 0..3 {
            assert!((nrm[i] / len - p.k_h[i]).abs() < 1e-12);
        }
        for k in 0..10 {
            let (x, _) = closed_form(&p, 1.3 * f64::from(k));
            assert!(dot(x, p.k_h).abs() < 1e-12 && x[2] == 0.0);
        }
        c.orbit.d_min = c.orbit.d_max / 2.0 - 1e-9;
        let e = c.validate().unwrap_err().to_string();
        assert!(
            e.contains("orbit.d_min") && e.contains("d_min >= d_max/2"),
            "{e}"
        );
    }
}
