//! The iterated EKF update of one landmark measurement on the packed covariance
//! (MODEL-DECISIONS.md, "Filter variants"): Gauss-Newton on the measurement's MAP cost
//! `V(x) = ½ |x − x̂|²_{P⁻¹} + ½ |z − h(x)|²_{R⁻¹}`, re-linearised at each new estimate, with
//! a step-halving line search on `V` (the damped IEKF of Skoglund, Hendeby and Axehill 2015),
//! the covariance linearised at the final estimate.
//!
//! With `x̂`, `P` the belief before the update and `x_i` the current estimate (`x_0 = x̂`),
//! iteration `i` is the EKF update of `x̂`, `P` with `H_i = ∂h/∂x (x_i)` and the innovation
//! `ν_i = z − h(x_i) − H_i (x̂ − x_i)` (azimuth of `z − h(x_i)` wrapped): the Gauss-Newton point
//! `x_GN = x̂ + P H_iᵀ S_i⁻¹ ν_i`. The next estimate is `x_i + α (x_GN − x_i)` with the largest
//! `α ∈ {1, ½, ¼, …}` that lowers `V`. Undamped, Gauss-Newton oscillates when the innovation is
//! many σ and `P` is wide along the measurement's curvature (measured: a landmark moving ±7
//! length units from iteration to iteration, `converged_iterate_is_the_map_estimate`), the
//! case the IEKF is meant for. `V` is cheap: every `x − x̂` is `P u` with `u` non-zero only in
//! the 8 entries `H` touches, so `|x − x̂|²_{P⁻¹} = u·(x − x̂)` over those 8.
//!
//! Every Gauss-Newton point is the shared kernel [`joint_update`] on a copy of `P`; one
//! iteration is the EKF update bit for bit.

use super::filter::{at, joint_update, slot_base, Layout};
use super::params::{wrap, Params};
use super::sensor::{jacobian_of, measure, sight};

/// Most Gauss-Newton iterations per measurement (linearisations, the final covariance's not
/// counted).
pub const MAX_ITERATIONS: usize = 10;

/// The iteration stops when no entry the measurement depends on moved by more than this
/// times `1 + |entry|` (lengths are O(1 to 30), angles O(1): well under σ_v = 0.005).
pub const STEP_TOLERANCE: f64 = 1e-6;

/// Most halvings of a step in the line search.
pub const MAX_HALVINGS: usize = 20;

/// Reusable buffers of [`iterated_update`].
#[derive(Clone, Debug, Default)]
pub struct Work {
    p: Vec<f64>,
    x: Vec<f64>,
    at: Vec<f64>,
}

/// `V` over the 8 entries `idx` (see the module docs): `u` the 8 multipliers with
/// `x − x̂ = P u`, `x8` the 8 entries of `x`.
fn cost(
    params: &Params<f64>,
    x0: &[f64],
    idx: &[usize; 8],
    u: &[f64; 8],
    x8: &[f64; 8],
    z: [f64; 3],
) -> f64 {
    let prior: f64 = (0..8).map(|k| u[k] * (x8[k] - x0[idx[k]])).sum();
    let h = measure(params, &x8[..5], [x8[5], x8[6], x8[7]]);
    let r = [z[0] - h[0], wrap(z[1] - h[1]), z[2] - h[2]];
    0.5 * prior + 0.5 * (0..3).map(|c| r[c] * r[c] / params.r[c]).sum::<f64>()
}

/// The iterated update of `x`, `p` by measurement `z` of the landmark in `slot`, at most
/// `max_iterations` Gauss-Newton linearisations (at least one; with one it is the EKF update).
/// `scratch` is [`joint_update`]'s. Returns the number of linearisations used, the final
/// covariance's included.
#[allow(
    clippy::too_many_arguments,
    reason = "the shared kernel's arguments (measurement_update's) and the iteration's buffers and cap"
)]
pub fn iterated_update(
    params: &Params<f64>,
    x: &mut [f64],
    p: &mut [f64],
    layout: &Layout,
    slot: usize,
    z: [f64; 3],
    scratch: &mut [f64],
    work: &mut Work,
    max_iterations: usize,
) -> usize {
    let base = slot_base(slot);
    let idx = [0, 1, 2, 3, 4, base, base + 1, base + 2];
    let p8: [[f64; 8]; 8] = std::array::from_fn(|a| std::array::from_fn(|b| p[at(idx[a], idx[b])]));
    work.at.clear();
    work.at.extend_from_slice(x);
    let mut u = [0.0; 8];
    let pick = |v: &[f64]| -> [f64; 8] { std::array::from_fn(|k| v[idx[k]]) };
    let mut v_now = cost(params, x, &idx, &u, &pick(x), z);
    let last = max_iterations.max(1);
    let mut used = 0;
    while used < last {
        let xi = &work.at;
        let s = sight(params, xi, [xi[base], xi[base + 1], xi[base + 2]]);
        let h = jacobian_of(params, &s);
        let zhat = s.z(xi[4]);
        let mut nu = [z[0] - zhat[0], wrap(z[1] - zhat[1]), z[2] - zhat[2]];
        if used > 0 {
            for (c, hc) in h.iter().enumerate() {
                let shift: f64 = (0..8).map(|k| hc[k] * (x[idx[k]] - xi[idx[k]])).sum();
                nu[c] -= shift;
            }
        }
        work.p.clear();
        work.p.extend_from_slice(p);
        work.x.clear();
        work.x.extend_from_slice(x);
        joint_update(
            &mut work.p,
            layout,
            base,
            &h,
            &params.r,
            scratch,
            Some((&mut work.x, nu)),
        );
        used += 1;
        if last == 1 {
            // The EKF update itself.
            p.copy_from_slice(&work.p);
            x.copy_from_slice(&work.x);
            return 1;
        }
        // The Gauss-Newton point's multipliers: u_GN = H_iᵀ S_i⁻¹ ν_i.
        let mut sm = nalgebra::Matrix3::<f64>::zeros();
        for c in 0..3 {
            for d in 0..3 {
                sm[(c, d)] = (0..8)
                    .map(|a| h[c][a] * (0..8).map(|b| p8[a][b] * h[d][b]).sum::<f64>())
                    .sum();
            }
            sm[(c, c)] += params.r[c];
        }
        let Some(w) = sm
            .cholesky()
            .map(|ch| ch.solve(&nalgebra::Vector3::from(nu)))
        else {
            break;
        };
        let u_gn: [f64; 8] = std::array::from_fn(|k| (0..3).map(|c| h[c][k] * w[c]).sum());
        let (x8_i, x8_gn) = (pick(xi), pick(&work.x));
        let mut alpha = 1.0;
        let mut accepted = None;
        for _ in 0..=MAX_HALVINGS {
            let u_a: [f64; 8] = std::array::from_fn(|k| u[k] + alpha * (u_gn[k] - u[k]));
            let x8_a: [f64; 8] = std::array::from_fn(|k| x8_i[k] + alpha * (x8_gn[k] - x8_i[k]));
            let v_a = cost(params, x, &idx, &u_a, &x8_a, z);
            if v_a < v_now {
                accepted = Some((alpha, u_a, v_a));
                break;
            }
            alpha *= 0.5;
        }
        let Some((alpha, u_a, v_a)) = accepted else {
            break;
        };
        // x_{i+1} = x_i + α (x_GN − x_i), over the whole state; kept in `work.x`.
        let mut moved = false;
        for (j, (next, &now)) in work.x.iter_mut().zip(work.at.iter()).enumerate() {
            if alpha != 1.0 {
                *next = now + alpha * (*next - now);
            }
            if idx.contains(&j) && (*next - now).abs() > STEP_TOLERANCE * (1.0 + now.abs()) {
                moved = true;
            }
        }
        std::mem::swap(&mut work.at, &mut work.x);
        u = u_a;
        v_now = v_a;
        if !moved {
            break;
        }
    }
    // The covariance linearised at the final estimate.
    let xf = &work.at;
    let h = jacobian(params, xf, base);
    x.copy_from_slice(xf);
    joint_update(p, layout, base, &h, &params.r, scratch, None);
    used + 1
}

/// `H`'s rows at `x` for the landmark whose first coordinate is `base`.
fn jacobian(params: &Params<f64>, x: &[f64], base: usize) -> [[f64; 8]; 3] {
    jacobian_of(
        params,
        &sight(params, x, [x[base], x[base + 1], x[base + 2]]),
    )
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::model::ekf::Ekf;
    use crate::model::filter::{landmark_scratch, measurement_update, unpack};
    use crate::model::sensor::measure;
    use nalgebra::{DMatrix, DVector};

    /// A belief with two landmarks, correlated through a few predictions and updates.
    fn belief(params: &Params<f64>) -> Ekf {
        let mut ekf = Ekf::new([0.0, 29.2, 0.0, 0.0, 0.0], [0.5, 0.5, 0.3, 0.1, 0.1], 2);
        ekf.augment(params, 0, [28.0, 0.01, -0.02]);
        ekf.augment(params, 1, [27.5, -0.03, 0.05]);
        for _ in 0..3 {
            ekf.predict(params, 0.01);
        }
        ekf
    }

    fn dense_h(params: &Params<f64>, x: &[f64], slot: usize) -> DMatrix<f64> {
        let b = slot_base(slot);
        let h = crate::model::sensor::jacobian(params, x, [x[b], x[b + 1], x[b + 2]]);
        let idx = [0, 1, 2, 3, 4, b, b + 1, b + 2];
        let mut m = DMatrix::zeros(3, x.len());
        for c in 0..3 {
            for k in 0..8 {
                m[(c, idx[k])] = h[c][k];
            }
        }
        m
    }

    /// The MAP cost `V` with the dense `P⁻¹`.
    fn dense_cost(
        params: &Params<f64>,
        pinv: &DMatrix<f64>,
        x0: &DVector<f64>,
        x: &DVector<f64>,
        z: [f64; 3],
        b: usize,
    ) -> f64 {
        let d = x - x0;
        let zx = measure(params, x.as_slice(), [x[b], x[b + 1], x[b + 2]]);
        let r = [z[0] - zx[0], wrap(z[1] - zx[1]), z[2] - zx[2]];
        0.5 * (d.transpose() * pinv * &d)[(0, 0)]
            + 0.5 * (0..3).map(|c| r[c] * r[c] / params.r[c]).sum::<f64>()
    }

    /// The packed iterated update equals a dense damped Gauss-Newton IEKF written with nalgebra
    /// (`K = P Hᵀ (H P Hᵀ + R)⁻¹`, `x_GN = x̂ + K (z − h(x_i) − H (x̂ − x_i))`, step halved
    /// until the MAP cost with the dense `P⁻¹` falls, `P⁺ = (I − K H) P` with `H` at the final
    /// estimate), on a small innovation and on one where undamped Gauss-Newton oscillates.
    #[test]
    fn iterated_update_equals_the_dense_damped_gauss_newton_iekf() {
        let params = Params::from_config(&Config::default()).unwrap();
        let ekf = belief(&params);
        let n = ekf.dim();
        let b = slot_base(1);
        let zhat = measure(&params, &ekf.x, [ekf.x[b], ekf.x[b + 1], ekf.x[b + 2]]);
        let layout = crate::model::filter::Layout::canonical(n);
        for (dz, max) in [
            ([0.05, 0.01, -0.005], MAX_ITERATIONS),
            ([1.0, 0.15, -0.05], 3),
            ([1.0, 0.15, -0.05], MAX_ITERATIONS),
        ] {
            let z = [zhat[0] + dz[0], zhat[1] + dz[1], zhat[2] + dz[2]];
            let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
            let mut scratch = vec![0.0; landmark_scratch(&layout)];
            let used = iterated_update(
                &params,
                &mut x,
                &mut p,
                &layout,
                1,
                z,
                &mut scratch,
                &mut Work::default(),
                max,
            );
            let p0 = unpack(&ekf.p, n);
            let pinv = p0.clone().try_inverse().unwrap();
            let x0 = DVector::from_column_slice(&ekf.x);
            let r = DMatrix::from_diagonal(&DVector::from_column_slice(&params.r));
            let gain = |xi: &DVector<f64>| {
                let hm = dense_h(&params, xi.as_slice(), 1);
                let s = &hm * &p0 * hm.transpose() + &r;
                (&p0 * hm.transpose() * s.try_inverse().unwrap(), hm)
            };
            let mut xi = x0.clone();
            let mut v = dense_cost(&params, &pinv, &x0, &xi, z, b);
            let mut iterations = 0;
            while iterations < max {
                let (k, hm) = gain(&xi);
                let zi = measure(&params, xi.as_slice(), [xi[b], xi[b + 1], xi[b + 2]]);
                let mut nu =
                    DVector::from_vec(vec![z[0] - zi[0], wrap(z[1] - zi[1]), z[2] - zi[2]]);
                nu -= &hm * (&x0 - &xi);
                let gn = &x0 + &k * nu;
                iterations += 1;
                let mut alpha = 1.0;
                let mut next = None;
                for _ in 0..=MAX_HALVINGS {
                    let cand = &xi + (&gn - &xi) * alpha;
                    let vc = dense_cost(&params, &pinv, &x0, &cand, z, b);
                    if vc < v {
                        next = Some((cand, vc));
                        break;
                    }
                    alpha *= 0.5;
                }
                let Some((cand, vc)) = next else { break };
                let moved = [0, 1, 2, 3, 4, b, b + 1, b + 2]
                    .iter()
                    .any(|&j| (cand[j] - xi[j]).abs() > STEP_TOLERANCE * (1.0 + xi[j].abs()));
                xi = cand;
                v = vc;
                if !moved {
                    break;
                }
            }
            let (k, hm) = gain(&xi);
            let pd = (DMatrix::identity(n, n) - &k * &hm) * &p0;
            assert_eq!(used, iterations + 1, "{dz:?} {max}");
            let dx = (DVector::from_column_slice(&x) - &xi).amax();
            let dp = (unpack(&p, n) - &pd).amax();
            assert!(dx < 1e-8 && dp < 1e-10, "{dz:?} {max}: dx {dx}, dp {dp}");
        }
    }

    /// The iterations lower the MAP cost `V = ½|x − x̂|²_P⁻¹ + ½|z − h(x)|²_R⁻¹` (with the dense
    /// `P⁻¹`) below the EKF's single step, on a 3σ and on an 8σ azimuth innovation (where
    /// undamped Gauss-Newton oscillated, the landmark moving ±7 from iteration to iteration).
    #[test]
    fn iterations_lower_the_map_cost_below_the_ekf_step() {
        let params = Params::from_config(&Config::default()).unwrap();
        let ekf = belief(&params);
        let n = ekf.dim();
        let b = slot_base(0);
        let zhat = measure(&params, &ekf.x, [ekf.x[b], ekf.x[b + 1], ekf.x[b + 2]]);
        let layout = crate::model::filter::Layout::canonical(n);
        let pinv = unpack(&ekf.p, n).try_inverse().unwrap();
        let x0 = DVector::from_column_slice(&ekf.x);
        for dz in [[-0.3, -0.04, 0.015], [-0.8, -0.12, 0.04]] {
            let z = [zhat[0] + dz[0], zhat[1] + dz[1], zhat[2] + dz[2]];
            let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
            let mut scratch = vec![0.0; landmark_scratch(&layout)];
            iterated_update(
                &params,
                &mut x,
                &mut p,
                &layout,
                0,
                z,
                &mut scratch,
                &mut Work::default(),
                MAX_ITERATIONS,
            );
            let mut one = ekf.clone();
            one.update(&params, 0, z);
            let v =
                |v: &[f64]| dense_cost(&params, &pinv, &x0, &DVector::from_column_slice(v), z, b);
            let (v_iekf, v_ekf) = (v(&x), v(&one.x));
            assert!(v_iekf < v_ekf, "{dz:?}: {v_iekf} against the EKF's {v_ekf}");
        }
    }

    /// One iteration is the EKF update, bit for bit.
    #[test]
    fn one_iteration_is_the_ekf_update_bit_for_bit() {
        let params = Params::from_config(&Config::default()).unwrap();
        let ekf = belief(&params);
        let n = ekf.dim();
        let b = slot_base(1);
        let zhat = measure(&params, &ekf.x, [ekf.x[b], ekf.x[b + 1], ekf.x[b + 2]]);
        let z = [zhat[0] + 0.3, zhat[1] + 0.05, zhat[2] - 0.02];
        let layout = crate::model::filter::Layout::canonical(n);
        let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
        let mut scratch = vec![0.0; landmark_scratch(&layout)];
        let used = iterated_update(
            &params,
            &mut x,
            &mut p,
            &layout,
            1,
            z,
            &mut scratch,
            &mut Work::default(),
            1,
        );
        assert_eq!(used, 1);
        let (mut xe, mut pe) = (ekf.x.clone(), ekf.p.clone());
        measurement_update(&params, &mut xe, &mut pe, &layout, 1, z, &mut scratch);
        assert_eq!((x, p), (xe, pe));
    }
}
