//! NIS-triggered inflation of the pose's covariance before an update (MODEL-DECISIONS.md,
//! "Filter variants"): when a measurement's NIS says the prior is too narrow, the pose rows
//! and columns of `P` are scaled, `P ← D P D` with `D = diag(μ on the pose, 1 on the map)`,
//! by the smallest `μ ≥ 1` that brings the NIS down to a target.
//!
//! `D P D` is a congruence, so `P` stays positive semi-definite and the correlation
//! coefficients are kept: the pose variances grow by `μ²`, the pose-map covariances by `μ`.

use super::filter::at;
use super::orbit::POSE;

/// Largest scale `μ` of the pose's standard deviations (σ × 100).
pub const MAX_SCALE: f64 = 100.0;

/// `νᵀ S(μ)⁻¹ ν` with `S(μ) = H D P D Hᵀ + R` over the 8 states `idx` a landmark's `H` touches
/// (the first [`POSE`] of them the pose); `+∞` when `S` is not positive definite.
fn nis_scaled(
    p: &[f64],
    idx: &[usize; 8],
    h: &[[f64; 8]; 3],
    r: &[f64; 3],
    nu: [f64; 3],
    mu: f64,
) -> f64 {
    let d = |a: usize| if a < POSE { mu } else { 1.0 };
    let mut s = nalgebra::Matrix3::<f64>::zeros();
    for c in 0..3 {
        for e in 0..3 {
            let mut v = 0.0;
            for a in 0..8 {
                for b in 0..8 {
                    v += h[c][a] * d(a) * p[at(idx[a], idx[b])] * d(b) * h[e][b];
                }
            }
            s[(c, e)] = v;
        }
        s[(c, c)] += r[c];
    }
    let nu = nalgebra::Vector3::from(nu);
    match s.cholesky() {
        Some(ch) => nu.dot(&ch.solve(&nu)),
        None => f64::INFINITY,
    }
}

/// The scale `μ ∈ [1, MAX_SCALE]` of the pose's σ that makes the measurement's NIS `target`
/// (by bisection on `ln μ`, 60 halvings), `Some(1.0)` when the NIS is already at most
/// `trigger`, `None` when even [`MAX_SCALE`] leaves it above `trigger` (the gate decides then).
pub fn pose_scale(
    p: &[f64],
    idx: &[usize; 8],
    h: &[[f64; 8]; 3],
    r: &[f64; 3],
    nu: [f64; 3],
    trigger: f64,
    target: f64,
) -> Option<f64> {
    let nis = |mu: f64| nis_scaled(p, idx, h, r, nu, mu);
    if nis(1.0) <= trigger {
        return Some(1.0);
    }
    if nis(MAX_SCALE) > trigger {
        return None;
    }
    if nis(MAX_SCALE) > target {
        return Some(MAX_SCALE);
    }
    let (mut lo, mut hi) = (0.0f64, crate::math::ln(MAX_SCALE));
    for _ in 0..60 {
        let mid = 0.5 * (lo + hi);
        if nis(crate::math::exp(mid)) > target {
            lo = mid;
        } else {
            hi = mid;
        }
    }
    Some(crate::math::exp(hi))
}

/// `P ← D P D`, `D = diag(μ` on the pose, `1` on the map`)`, on the packed triangle of an
/// `n`-dimensional state.
pub fn scale_pose(p: &mut [f64], n: usize, mu: f64) {
    for i in 0..n {
        for j in 0..=i {
            let f = match (i < POSE, j < POSE) {
                (true, true) => mu * mu,
                (false, false) => continue,
                _ => mu,
            };
            p[at(i, j)] *= f;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::filter::{packed_len, row, unpack};
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};

    /// The packed scaling equals the dense `D P D`; the scale found brings the dense NIS
    /// `νᵀ (H D P D Hᵀ + R)⁻¹ ν` to its target.
    #[test]
    fn scale_is_the_dense_congruence_and_meets_the_target() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let n = 11;
        let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-0.1..0.1));
        let pm = &a * a.transpose() + DMatrix::identity(n, n) * 1e-3;
        let mut p = vec![0.0; packed_len(n)];
        for i in 0..n {
            for j in 0..=i {
                p[row(i) + j] = pm[(i, j)];
            }
        }
        let idx = [0, 1, 2, 3, 4, 8, 9, 10];
        let h: [[f64; 8]; 3] =
            std::array::from_fn(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
        let r = [1e-4; 3];
        // An innovation with NIS 100 before the scaling.
        let nu0 = [0.3, -0.2, 0.25];
        let k = (100.0 / nis_scaled(&p, &idx, &h, &r, nu0, 1.0)).sqrt();
        let nu = nu0.map(|v| v * k);
        let mu = pose_scale(&p, &idx, &h, &r, nu, 30.0, 11.0).expect("reachable");
        assert!(mu > 1.0);
        let d =
            DMatrix::from_diagonal(&DVector::from_fn(n, |i, _| if i < POSE { mu } else { 1.0 }));
        let mut scaled = p.clone();
        scale_pose(&mut scaled, n, mu);
        let dense = &d * &pm * &d;
        assert!((unpack(&scaled, n) - &dense).amax() < 1e-15);
        let mut hm = DMatrix::zeros(3, n);
        for c in 0..3 {
            for k in 0..8 {
                hm[(c, idx[k])] = h[c][k];
            }
        }
        let s =
            &hm * &dense * hm.transpose() + DMatrix::from_diagonal(&DVector::from_column_slice(&r));
        let v = DVector::from_column_slice(&nu);
        let nis = (v.transpose() * s.try_inverse().unwrap() * &v)[(0, 0)];
        assert!((nis - 11.0).abs() < 1e-9, "{nis}");
        // Below the trigger nothing is scaled; out of reach, None.
        assert_eq!(
            pose_scale(&p, &idx, &h, &r, [1e-4; 3], 30.0, 11.0),
            Some(1.0)
        );
        // NIS 1e9: scaling σ by 100 divides it by at most 1e4.
        let far = nu.map(|v| v * 1e4);
        assert_eq!(pose_scale(&p, &idx, &h, &r, far, 30.0, 11.0), None);
    }
}
