//! The stacked update (`filter.variant = "iekf-stacked"`, MODEL-DECISIONS.md, "Filter
//! variants"): every measurement of mapped landmarks at a step in one update: one
//! Gauss-Newton step (the EKF's mean) when the step's measurements agree with the prior, a
//! damped Gauss-Newton iteration on the step's MAP cost
//! `V(x) = ½ |x − x̂|²_{P⁻¹} + ½ Σ_j |z_j − h_j(x)|²_{R⁻¹}` when they do not; the covariance
//! linearised at the final estimate, the innovation gate judged there.
//!
//! **Stacked.** The step's `m` measurements form one of `3m` rows. After a sector without
//! landmarks the pose's prior can be several σ off along the ellipse's curvature; one
//! landmark's range and bearings fix only 3 of the pose's 5 entries, so a sequential update
//! settles on a wrong compromise with the prior and every later landmark of the step is then
//! judged against that overconfident estimate, while the step's landmarks together fix the
//! chaser's position and `φ + θ` against the map.
//!
//! **Iterated only when the prior is off.** The step is iterated when the joint NIS of its
//! measurements at the prior, `νᵀ (H P Hᵀ + R)⁻¹ ν` over all `3m` rows, exceeds χ²(3m)'s
//! [`ITERATE_PROBABILITY`] quantile ([`Iterate::Above`]).
//! Otherwise it is one Gauss-Newton step: the stacked EKF's mean `x̂ + K ν`, `K` at the prior.
//! Either way the covariance is linearised at the final estimate (measured: with the EKF's
//! covariance at the prior in the steps not iterated, 14 of the first 38 twins of the
//! long-sector set ended inside both intervals, against 24 of 40 with it at the final
//! estimate).
//! Why not always: iterating every step biased the map (measured: the map's mean error along
//! `j_H` −0.04 over 20 twins at the default timing, t = −5.9, against the EKF's +0.002; with
//! measurement noise alone −0.031, t = −7.8), while iterating only the steps whose joint NIS
//! says the prior is off leaves it unbiased (−0.005, t = −0.9).
//!
//! **The iteration** is [`super::iterated`]'s over the stacked rows: iteration `i` is the
//! stacked EKF update of `x̂`, `P` with `H_i = ∂h/∂x (x_i)` and
//! `ν_i = z − h(x_i) − H_i (x̂ − x_i)`, so `x_GN = x̂ + P H_iᵀ S_i⁻¹ ν_i`, and the next estimate
//! is `x_i + α (x_GN − x_i)` with the largest `α ∈ {1, ½, ¼, …}` that lowers `V`.
//!
//! **The gate**: measurement `j` is kept when its NIS against the prior, linearised at the
//! final estimate `x*`, `(z_j − h_j(x*) − H_j (x̂ − x*))ᵀ (H_j P H_jᵀ + R)⁻¹ (…)`, is at most
//! the threshold. Measurements that fail are dropped and the update rerun on the rest from the
//! prior, until every kept one passes (at most `m` reruns). With one measurement and no
//! iteration the mean is the EKF's (to rounding: dense arithmetic, not the packed kernel).

use nalgebra::{DMatrix, DVector};

use super::filter::{at, row, slot_base};
use super::iterated::{MAX_HALVINGS, STEP_TOLERANCE};
use super::orbit::POSE;
use super::params::{wrap, Params};
use super::sensor::{jacobian_of, sight};

/// What [`stacked_update`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outcome {
    /// Whether each measurement (in the order given) was applied; `false`: the gate rejected it.
    pub kept: Vec<bool>,
    /// Linearisations run, over every rerun, the final covariance's included.
    pub linearisations: usize,
}

/// The entries of the state the step's measurements touch: the pose, then each slot's three.
fn touched(slots: &[usize]) -> Vec<usize> {
    let mut idx: Vec<usize> = (0..POSE).collect();
    for &s in slots {
        let b = slot_base(s);
        idx.extend([b, b + 1, b + 2]);
    }
    idx
}

/// The stacked `H` (`3m × k`, over the touched entries) at `x` and the residuals
/// `z − h(x)` (azimuth wrapped).
fn linearise(
    params: &Params<f64>,
    x: &[f64],
    slots: &[usize],
    zs: &[[f64; 3]],
) -> (DMatrix<f64>, DVector<f64>) {
    let m = slots.len();
    let k = POSE + 3 * m;
    let mut h = DMatrix::zeros(3 * m, k);
    let mut r = DVector::zeros(3 * m);
    for (j, (&s, z)) in slots.iter().zip(zs).enumerate() {
        let b = slot_base(s);
        let sg = sight(params, x, [x[b], x[b + 1], x[b + 2]]);
        let hj = jacobian_of(params, &sg);
        let zhat = sg.z(x[4]);
        let res = [z[0] - zhat[0], wrap(z[1] - zhat[1]), z[2] - zhat[2]];
        for c in 0..3 {
            for a in 0..POSE {
                h[(3 * j + c, a)] = hj[c][a];
            }
            for a in 0..3 {
                h[(3 * j + c, POSE + 3 * j + a)] = hj[c][POSE + a];
            }
            r[3 * j + c] = res[c];
        }
    }
    (h, r)
}

/// `R` repeated along the diagonal of a `3m × 3m` matrix, added to `s`.
fn add_noise(params: &Params<f64>, s: &mut DMatrix<f64>) {
    for i in 0..s.nrows() {
        s[(i, i)] += params.r[i % 3];
    }
}

/// The MAP cost at `x`: `u` the multipliers with `x − x̂ = P u`, `dk` the touched entries of
/// `x − x̂`.
fn cost(
    params: &Params<f64>,
    x: &[f64],
    slots: &[usize],
    zs: &[[f64; 3]],
    u: &DVector<f64>,
    dk: &DVector<f64>,
) -> f64 {
    let (_, r) = linearise(params, x, slots, zs);
    let fit: f64 = r
        .iter()
        .enumerate()
        .map(|(i, v)| v * v / params.r[i % 3])
        .sum();
    0.5 * u.dot(dk) + 0.5 * fit
}

/// One damped Gauss-Newton run over the measurements `slots`/`zs` from the prior `x0`, `p`
/// (packed). Returns the final estimate and the linearisations used (the covariance's not
/// counted).
fn iterate(
    params: &Params<f64>,
    x0: &[f64],
    p: &[f64],
    slots: &[usize],
    zs: &[[f64; 3]],
    max_iterations: usize,
) -> (Vec<f64>, usize) {
    let n = x0.len();
    let idx = touched(slots);
    let k = idx.len();
    let pnk = DMatrix::from_fn(n, k, |i, a| p[at(i, idx[a])]);
    let pkk = DMatrix::from_fn(k, k, |a, b| p[at(idx[a], idx[b])]);
    let mut xi = x0.to_vec();
    let mut u = DVector::zeros(k);
    let mut v_now = cost(params, &xi, slots, zs, &u, &DVector::zeros(k));
    let mut used = 0;
    while used < max_iterations.max(1) {
        let (h, res) = linearise(params, &xi, slots, zs);
        let shift = DVector::from_fn(k, |a, _| x0[idx[a]] - xi[idx[a]]);
        let nu = res - &h * shift;
        let mut s = &h * &pkk * h.transpose();
        add_noise(params, &mut s);
        used += 1;
        let Some(ch) = s.cholesky() else { break };
        let u_gn = h.transpose() * ch.solve(&nu);
        let gn = DVector::from_column_slice(x0) + &pnk * &u_gn;
        let mut alpha = 1.0;
        let mut accepted = None;
        for _ in 0..=MAX_HALVINGS {
            let xa: Vec<f64> = (0..n).map(|j| xi[j] + alpha * (gn[j] - xi[j])).collect();
            let ua = &u + (&u_gn - &u) * alpha;
            let dk = DVector::from_fn(k, |a, _| xa[idx[a]] - x0[idx[a]]);
            let va = cost(params, &xa, slots, zs, &ua, &dk);
            if va < v_now {
                accepted = Some((xa, ua, va));
                break;
            }
            alpha *= 0.5;
        }
        let Some((xa, ua, va)) = accepted else { break };
        let moved = idx
            .iter()
            .any(|&j| (xa[j] - xi[j]).abs() > STEP_TOLERANCE * (1.0 + xi[j].abs()));
        xi = xa;
        u = ua;
        v_now = va;
        if !moved {
            break;
        }
    }
    (xi, used)
}

/// The joint NIS of the stacked measurements at the prior.
fn joint_nis(params: &Params<f64>, x0: &[f64], p: &[f64], slots: &[usize], zs: &[[f64; 3]]) -> f64 {
    let idx = touched(slots);
    let k = idx.len();
    let pkk = DMatrix::from_fn(k, k, |a, b| p[at(idx[a], idx[b])]);
    let (h, res) = linearise(params, x0, slots, zs);
    let mut s = &h * &pkk * h.transpose();
    add_noise(params, &mut s);
    match s.cholesky() {
        Some(ch) => res.dot(&ch.solve(&res)),
        None => f64::INFINITY,
    }
}

/// Each measurement's NIS against the prior `x0`, `p`, linearised at `xf` (module docs).
fn nis_at(
    params: &Params<f64>,
    x0: &[f64],
    p: &[f64],
    xf: &[f64],
    slots: &[usize],
    zs: &[[f64; 3]],
) -> Vec<f64> {
    let idx = touched(slots);
    let k = idx.len();
    let pkk = DMatrix::from_fn(k, k, |a, b| p[at(idx[a], idx[b])]);
    let (h, res) = linearise(params, xf, slots, zs);
    let shift = DVector::from_fn(k, |a, _| x0[idx[a]] - xf[idx[a]]);
    let nu = res - &h * shift;
    (0..slots.len())
        .map(|j| {
            let hj = h.rows(3 * j, 3).into_owned();
            let mut sj = &hj * &pkk * hj.transpose();
            add_noise(params, &mut sj);
            let nuj = nu.rows(3 * j, 3).into_owned();
            match sj.cholesky() {
                Some(ch) => nuj.dot(&ch.solve(&nuj)),
                None => f64::INFINITY,
            }
        })
        .collect()
}

/// When [`stacked_update`] iterates, and what it gates.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Limits {
    /// The innovation gate's NIS threshold per measurement (`+∞`: no gate).
    pub gate: f64,
    /// When a step is iterated.
    pub iterate: Iterate,
    /// Most Gauss-Newton linearisations of an iterated run (at least one).
    pub max_iterations: usize,
}

/// When [`stacked_update`] iterates a step.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Iterate {
    /// Every step.
    Always,
    /// No step: one Gauss-Newton step, the stacked EKF's mean.
    Never,
    /// When the joint NIS of the step's `m` measurements at the prior exceeds this
    /// probability's χ²(3m) quantile (the mission: [`ITERATE_PROBABILITY`]).
    Above(f64),
}

/// The χ²(3m) probability above whose quantile a step's joint NIS at the prior makes the
/// step iterated (module docs).
pub const ITERATE_PROBABILITY: f64 = 0.9;

/// The stacked update of `x`, `p` (packed, canonical) by the measurements `zs` of the
/// landmarks in `slots` (distinct), as `limits` say (module docs).
pub fn stacked_update(
    params: &Params<f64>,
    x: &mut [f64],
    p: &mut [f64],
    slots: &[usize],
    zs: &[[f64; 3]],
    limits: Limits,
) -> Outcome {
    let threshold = limits.gate;
    debug_assert_eq!(slots.len(), zs.len());
    let mut kept = vec![true; slots.len()];
    let mut linearisations = 0;
    let x0 = x.to_vec();
    let (xf, active_slots, active_z) = loop {
        let (s, z): (Vec<usize>, Vec<[f64; 3]>) = slots
            .iter()
            .zip(zs)
            .zip(&kept)
            .filter(|(_, &k)| k)
            .map(|((&s, &z), _)| (s, z))
            .unzip();
        if s.is_empty() {
            return Outcome {
                kept,
                linearisations,
            };
        }
        let iterated = limits.max_iterations > 1
            && match limits.iterate {
                Iterate::Always => true,
                Iterate::Never => false,
                Iterate::Above(prob) => {
                    let level = crate::model::chi2::quantile(prob, 3.0 * s.len() as f64);
                    joint_nis(params, &x0, p, &s, &z) > level
                }
            };
        let cap = if iterated { limits.max_iterations } else { 1 };
        let (xf, used) = iterate(params, &x0, p, &s, &z, cap);
        linearisations += used;
        if !threshold.is_finite() {
            break (xf, s, z);
        }
        let nis = nis_at(params, &x0, p, &xf, &s, &z);
        let failed: Vec<usize> = (0..s.len())
            .filter(|&j| nis[j].is_nan() || nis[j] > threshold)
            .collect();
        if failed.is_empty() {
            break (xf, s, z);
        }
        let positions: Vec<usize> = (0..slots.len()).filter(|&i| kept[i]).collect();
        for j in failed {
            kept[positions[j]] = false;
        }
    };
    // P ← P − (P Hᵀ) S⁻¹ (H P), linearised at the final estimate, iterated or not.
    let n = x.len();
    let idx = touched(&active_slots);
    let k = idx.len();
    let pnk = DMatrix::from_fn(n, k, |i, a| p[at(i, idx[a])]);
    let pkk = DMatrix::from_fn(k, k, |a, b| p[at(idx[a], idx[b])]);
    let (h, _) = linearise(params, &xf, &active_slots, &active_z);
    let mut s = &h * &pkk * h.transpose();
    add_noise(params, &mut s);
    linearisations += 1;
    x.copy_from_slice(&xf);
    let Some(ch) = s.cholesky() else {
        return Outcome {
            kept,
            linearisations,
        };
    };
    // B = L⁻¹ (H Pₖₙ): P ← P − Bᵀ B.
    let a = &h * pnk.transpose();
    let Some(b) = ch.l().solve_lower_triangular(&a) else {
        return Outcome {
            kept,
            linearisations,
        };
    };
    for i in 0..n {
        for j in 0..=i {
            p[row(i) + j] -= b.column(i).dot(&b.column(j));
        }
    }
    Outcome {
        kept,
        linearisations,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::model::ekf::Ekf;
    use crate::model::filter::{landmark_scratch, measurement_update, unpack, Layout};
    use crate::model::iterated::MAX_ITERATIONS;
    use crate::model::sensor::measure;

    /// Gate `gate`, iterated as `iterate` says.
    fn limits(gate: f64, iterate: Iterate) -> Limits {
        Limits {
            gate,
            iterate,
            max_iterations: MAX_ITERATIONS,
        }
    }

    /// Gate `gate`, every step iterated.
    fn always(gate: f64) -> Limits {
        limits(gate, Iterate::Always)
    }

    /// A belief with three landmarks, correlated through predictions, and wide on the pose.
    fn belief(params: &Params<f64>) -> Ekf {
        let mut ekf = Ekf::new([0.0, 29.2, 0.0, 0.0, 0.0], [0.5, 0.5, 0.3, 0.1, 0.1], 3);
        ekf.augment(params, 0, [28.0, 0.01, -0.02]);
        ekf.augment(params, 1, [27.5, -0.03, 0.05]);
        ekf.augment(params, 2, [29.1, 0.06, 0.01]);
        for _ in 0..3 {
            ekf.predict(params, 0.01);
        }
        ekf
    }

    /// `h` of the landmark in `slot` at `x`.
    fn h_of(params: &Params<f64>, x: &[f64], slot: usize) -> [f64; 3] {
        let b = slot_base(slot);
        measure(params, x, [x[b], x[b + 1], x[b + 2]])
    }

    /// The stacked `H` over the whole state, from the sensor's Jacobian (checked against
    /// finite differences in `sensor.rs`).
    fn dense_h(params: &Params<f64>, x: &[f64], slots: &[usize]) -> DMatrix<f64> {
        let mut m = DMatrix::zeros(3 * slots.len(), x.len());
        for (k, &s) in slots.iter().enumerate() {
            let b = slot_base(s);
            let h = crate::model::sensor::jacobian(params, x, [x[b], x[b + 1], x[b + 2]]);
            let idx = [0, 1, 2, 3, 4, b, b + 1, b + 2];
            for c in 0..3 {
                for a in 0..8 {
                    m[(3 * k + c, idx[a])] = h[c][a];
                }
            }
        }
        m
    }

    /// The MAP cost with the dense `P⁻¹`.
    fn dense_cost(
        params: &Params<f64>,
        pinv: &DMatrix<f64>,
        x0: &DVector<f64>,
        x: &DVector<f64>,
        slots: &[usize],
        zs: &[[f64; 3]],
    ) -> f64 {
        let d = x - x0;
        let mut fit = 0.0;
        for (&s, z) in slots.iter().zip(zs) {
            let zx = h_of(params, x.as_slice(), s);
            let r = [z[0] - zx[0], wrap(z[1] - zx[1]), z[2] - zx[2]];
            fit += (0..3).map(|c| r[c] * r[c] / params.r[c]).sum::<f64>();
        }
        0.5 * (d.transpose() * pinv * &d)[(0, 0)] + 0.5 * fit
    }

    /// Measurements of `slots` offset from the prediction by `dz` each.
    fn offsets(params: &Params<f64>, x: &[f64], slots: &[usize], dz: [f64; 3]) -> Vec<[f64; 3]> {
        slots
            .iter()
            .enumerate()
            .map(|(k, &s)| {
                let z = h_of(params, x, s);
                let f = 1.0 + 0.3 * k as f64;
                [z[0] + f * dz[0], z[1] + f * dz[1], z[2] - f * dz[2]]
            })
            .collect()
    }

    /// One measurement, not iterated, has the EKF update's mean (to rounding: dense
    /// arithmetic against the packed kernel) and the covariance `(I − K H) P` with `H` at that
    /// mean (dense).
    #[test]
    fn one_measurement_not_iterated_has_the_ekf_mean() {
        let params = Params::from_config(&Config::default()).unwrap();
        let ekf = belief(&params);
        let n = ekf.dim();
        let z = offsets(&params, &ekf.x, &[1], [0.2, 0.03, 0.01]);
        let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
        let done = stacked_update(
            &params,
            &mut x,
            &mut p,
            &[1],
            &z,
            limits(f64::INFINITY, Iterate::Never),
        );
        assert_eq!(done.kept, vec![true]);
        let layout = Layout::canonical(n);
        let (mut xe, mut pe) = (ekf.x.clone(), ekf.p.clone());
        let mut scratch = vec![0.0; landmark_scratch(&layout)];
        measurement_update(&params, &mut xe, &mut pe, &layout, 1, z[0], &mut scratch);
        // The mean only: the covariance below is linearised at the updated mean.
        let dx = x
            .iter()
            .zip(&xe)
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        let p0 = unpack(&ekf.p, n);
        let hm = dense_h(&params, &x, &[1]);
        let r = DMatrix::from_diagonal(&DVector::from_column_slice(&params.r));
        let k = &p0 * hm.transpose() * (&hm * &p0 * hm.transpose() + r).try_inverse().unwrap();
        let pd = (DMatrix::identity(n, n) - &k * &hm) * &p0;
        let dp = (unpack(&p, n) - pd).amax();
        assert!(dx < 1e-10 && dp < 1e-10 * p0.amax(), "dx {dx}, dp {dp}");
    }

    /// The stacked update equals a dense damped Gauss-Newton over the whole state written
    /// with nalgebra (`x_GN = x̂ + K (z − h(x_i) − H (x̂ − x_i))`,
    /// step halved until the dense MAP cost falls, `P⁺ = (I − K H) P` at the final estimate),
    /// on small innovations and on large ones where the iteration matters; and its MAP cost
    /// is below the single stacked EKF step's.
    #[test]
    fn stacked_update_equals_the_dense_damped_gauss_newton() {
        let params = Params::from_config(&Config::default()).unwrap();
        let ekf = belief(&params);
        let n = ekf.dim();
        let slots = [0, 1, 2];
        let p0 = unpack(&ekf.p, n);
        let pinv = p0.clone().try_inverse().unwrap();
        let x0 = DVector::from_column_slice(&ekf.x);
        let r = DMatrix::from_diagonal(&DVector::from_fn(9, |i, _| params.r[i % 3]));
        for dz in [[0.02, 0.004, 0.003], [0.8, 0.12, 0.04]] {
            let zs = offsets(&params, &ekf.x, &slots, dz);
            let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
            let done = stacked_update(&params, &mut x, &mut p, &slots, &zs, always(f64::INFINITY));
            let gain = |xi: &DVector<f64>| {
                let hm = dense_h(&params, xi.as_slice(), &slots);
                let s = &hm * &p0 * hm.transpose() + &r;
                (&p0 * hm.transpose() * s.try_inverse().unwrap(), hm)
            };
            let mut xi = x0.clone();
            let mut v = dense_cost(&params, &pinv, &x0, &xi, &slots, &zs);
            let mut used = 0;
            let mut one_step = None;
            while used < MAX_ITERATIONS {
                let (k, hm) = gain(&xi);
                let mut nu = DVector::zeros(9);
                for (j, &s) in slots.iter().enumerate() {
                    let zi = h_of(&params, xi.as_slice(), s);
                    let z = zs[j];
                    let res = [z[0] - zi[0], wrap(z[1] - zi[1]), z[2] - zi[2]];
                    for c in 0..3 {
                        nu[3 * j + c] = res[c];
                    }
                }
                nu -= &hm * (&x0 - &xi);
                let gn = &x0 + &k * nu;
                one_step.get_or_insert_with(|| gn.clone());
                used += 1;
                let mut alpha = 1.0;
                let mut next = None;
                for _ in 0..=MAX_HALVINGS {
                    let cand = &xi + (&gn - &xi) * alpha;
                    let vc = dense_cost(&params, &pinv, &x0, &cand, &slots, &zs);
                    if vc < v {
                        next = Some((cand, vc));
                        break;
                    }
                    alpha *= 0.5;
                }
                let Some((cand, vc)) = next else { break };
                let moved =
                    (0..n).any(|j| (cand[j] - xi[j]).abs() > STEP_TOLERANCE * (1.0 + xi[j].abs()));
                xi = cand;
                v = vc;
                if !moved {
                    break;
                }
            }
            assert_eq!(done.linearisations, used + 1, "{dz:?}");
            // Near the optimum the line search compares costs that differ in their last
            // bits (measured: 1e-13 of V), so the two arithmetics may stop one accepted
            // fraction of a step apart: the estimates agree to the iteration's own stopping
            // tolerance, and the covariance is checked at the estimate returned.
            for j in 0..n {
                let d = (x[j] - xi[j]).abs();
                assert!(
                    d <= STEP_TOLERANCE * (1.0 + xi[j].abs()),
                    "{dz:?}: entry {j} off by {d}"
                );
            }
            let (k, hm) = gain(&DVector::from_column_slice(&x));
            let pd = (DMatrix::identity(n, n) - &k * &hm) * &p0;
            let dp = (unpack(&p, n) - &pd).amax();
            assert!(dp < 1e-10 * p0.amax(), "{dz:?}: dp {dp}");
            let v_stacked = dense_cost(
                &params,
                &pinv,
                &x0,
                &DVector::from_column_slice(&x),
                &slots,
                &zs,
            );
            let v_ekf = dense_cost(&params, &pinv, &x0, &one_step.unwrap(), &slots, &zs);
            assert!(
                v_stacked <= v_ekf,
                "{dz:?}: {v_stacked} against one step's {v_ekf}"
            );
        }
    }

    /// The gate drops a measurement that does not fit the others and the prior (its NIS at
    /// the final estimate over the threshold), and the result is the stacked update of the
    /// rest; with no gate every measurement is applied.
    #[test]
    fn the_gate_drops_the_outlier_and_keeps_the_rest() {
        let params = Params::from_config(&Config::default()).unwrap();
        let ekf = belief(&params);
        let slots = [0, 1, 2];
        let mut zs = offsets(&params, &ekf.x, &slots, [0.01, 0.002, 0.001]);
        zs[1][0] += 5.0;
        let threshold = crate::model::chi2::quantile(0.999_999, 3.0);
        let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
        let done = stacked_update(&params, &mut x, &mut p, &slots, &zs, always(threshold));
        assert_eq!(done.kept, vec![true, false, true]);
        let (mut xr, mut pr) = (ekf.x.clone(), ekf.p.clone());
        stacked_update(
            &params,
            &mut xr,
            &mut pr,
            &[0, 2],
            &[zs[0], zs[2]],
            always(f64::INFINITY),
        );
        assert_eq!((&x, &p), (&xr, &pr));
        let (mut xa, mut pa) = (ekf.x.clone(), ekf.p.clone());
        let all = stacked_update(
            &params,
            &mut xa,
            &mut pa,
            &slots,
            &zs,
            always(f64::INFINITY),
        );
        assert_eq!(all.kept, vec![true; 3]);
        assert_ne!(xa, x);
        // Nothing passes: the belief is left as it was.
        let (mut xn, mut pn) = (ekf.x.clone(), ekf.p.clone());
        let none = stacked_update(&params, &mut xn, &mut pn, &slots, &zs, always(0.0));
        assert_eq!(none.kept, vec![false; 3]);
        assert_eq!((&xn, &pn), (&ekf.x, &ekf.p));
    }

    /// Below the joint NIS level the step is one Gauss-Newton step: `x̂ + K ν` with `K` at the
    /// prior, `(I − K H) P` with `H` at that mean, over all rows (dense); above it, the
    /// iterated update.
    #[test]
    fn the_joint_nis_decides_between_the_stacked_ekf_and_the_iteration() {
        let params = Params::from_config(&Config::default()).unwrap();
        let ekf = belief(&params);
        let n = ekf.dim();
        let slots = [0, 1, 2];
        let p0 = unpack(&ekf.p, n);
        let r = DMatrix::from_diagonal(&DVector::from_fn(9, |i, _| params.r[i % 3]));
        // Small: a joint NIS of about 2 over 9 rows.
        let small = offsets(&params, &ekf.x, &slots, [0.002, 0.0004, 0.0003]);
        let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
        let done = stacked_update(
            &params,
            &mut x,
            &mut p,
            &slots,
            &small,
            limits(f64::INFINITY, Iterate::Above(ITERATE_PROBABILITY)),
        );
        assert_eq!(done.linearisations, 2);
        let hm = dense_h(&params, &ekf.x, &slots);
        let k = &p0 * hm.transpose() * (&hm * &p0 * hm.transpose() + &r).try_inverse().unwrap();
        let mut nu = DVector::zeros(9);
        for (j, &sl) in slots.iter().enumerate() {
            let zi = h_of(&params, &ekf.x, sl);
            nu[3 * j] = small[j][0] - zi[0];
            nu[3 * j + 1] = wrap(small[j][1] - zi[1]);
            nu[3 * j + 2] = small[j][2] - zi[2];
        }
        let xd = DVector::from_column_slice(&ekf.x) + &k * nu;
        let hf = dense_h(&params, xd.as_slice(), &slots);
        let kf = &p0 * hf.transpose() * (&hf * &p0 * hf.transpose() + &r).try_inverse().unwrap();
        let pd = (DMatrix::identity(n, n) - &kf * &hf) * &p0;
        let dx = (DVector::from_column_slice(&x) - xd).amax();
        let dp = (unpack(&p, n) - pd).amax();
        assert!(dx < 1e-10 && dp < 1e-10 * p0.amax(), "dx {dx}, dp {dp}");
        // Large: iterated, the same as always iterating.
        let large = offsets(&params, &ekf.x, &slots, [0.8, 0.12, 0.04]);
        let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
        let done = stacked_update(
            &params,
            &mut x,
            &mut p,
            &slots,
            &large,
            limits(f64::INFINITY, Iterate::Above(ITERATE_PROBABILITY)),
        );
        assert!(done.linearisations > 3, "{done:?}");
        let (mut xa, mut pa) = (ekf.x.clone(), ekf.p.clone());
        stacked_update(
            &params,
            &mut xa,
            &mut pa,
            &slots,
            &large,
            always(f64::INFINITY),
        );
        assert_eq!((x, p), (xa, pa));
    }
}
