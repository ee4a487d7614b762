//! Tests of the stacked update against a dense nalgebra calculation over the whole state.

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
        nonlinearity: f64::INFINITY,
        schmidt: false,
        relocalise: false,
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

/// The dense gain `K = P Hᵀ (H P Hᵀ + R)⁻¹`.
fn dense_gain(p0: &DMatrix<f64>, hm: &DMatrix<f64>, r: &DMatrix<f64>) -> DMatrix<f64> {
    p0 * hm.transpose() * (hm * p0 * hm.transpose() + r).try_inverse().unwrap()
}

/// The dense posterior covariance `(I − K H) P`.
fn dense_posterior(p0: &DMatrix<f64>, k: &DMatrix<f64>, hm: &DMatrix<f64>) -> DMatrix<f64> {
    let n = p0.nrows();
    (DMatrix::identity(n, n) - k * hm) * p0
}

/// The measurement noise of `m` stacked measurements, dense.
fn dense_r(params: &Params<f64>, m: usize) -> DMatrix<f64> {
    DMatrix::from_diagonal(&DVector::from_fn(3 * m, |i, _| params.r[i % 3]))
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
    let k = dense_gain(&p0, &hm, &dense_r(&params, 1));
    let pd = dense_posterior(&p0, &k, &hm);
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
    let r = dense_r(&params, 3);
    for dz in [[0.02, 0.004, 0.003], [0.8, 0.12, 0.04]] {
        let zs = offsets(&params, &ekf.x, &slots, dz);
        let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
        let done = stacked_update(&params, &mut x, &mut p, &slots, &zs, always(f64::INFINITY));
        let gain = |xi: &DVector<f64>| {
            let hm = dense_h(&params, xi.as_slice(), &slots);
            (dense_gain(&p0, &hm, &r), hm)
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
        let pd = dense_posterior(&p0, &k, &hm);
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
    let r = dense_r(&params, 3);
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
    let k = dense_gain(&p0, &hm, &r);
    let mut nu = DVector::zeros(9);
    for (j, &sl) in slots.iter().enumerate() {
        let zi = h_of(&params, &ekf.x, sl);
        nu[3 * j] = small[j][0] - zi[0];
        nu[3 * j + 1] = wrap(small[j][1] - zi[1]);
        nu[3 * j + 2] = small[j][2] - zi[2];
    }
    let xd = DVector::from_column_slice(&ekf.x) + &k * nu;
    let hf = dense_h(&params, xd.as_slice(), &slots);
    let kf = dense_gain(&p0, &hf, &r);
    let pd = dense_posterior(&p0, &kf, &hf);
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

/// A well-mapped landmark and a wide pose prior (σ 3 on the position, 0.3 rad on the
/// angles: a long sector without landmarks), measured 1σ off along the track: the joint NIS is
/// under χ²(3)'s 90% quantile, so `iekf-stacked` takes the one Gauss-Newton step, but that
/// step's linearisation error is above [`NONLINEARITY_LEVEL`]; with the nonlinearity level the
/// step is iterated (the same mean and covariance as always iterating), with a lower MAP cost
/// than the one step's.
#[test]
fn a_nonlinear_step_is_iterated_though_its_joint_nis_is_small() {
    use crate::model::ekf::NONLINEARITY_LEVEL;
    let params = Params::from_config(&Config::default()).unwrap();
    let mut ekf = Ekf::new([0.0, 29.2, 0.0, 0.0, 0.0], [0.01; 5], 1);
    ekf.augment(&params, 0, [28.0, 0.01, -0.02]);
    let wide = [9.0, 9.0, 9.0, 0.09, 0.09];
    for (i, v) in wide.iter().enumerate() {
        ekf.p[at(i, i)] += v;
    }
    let n = ekf.dim();
    let mut truth = ekf.x.clone();
    truth[0] += 3.0;
    truth[3] += 0.3;
    let z = vec![h_of(&params, &truth, 0)];
    let nis = joint_nis(&params, &ekf.x, &ekf.p, &[0], &z);
    assert!(
        nis < crate::model::chi2::quantile(ITERATE_PROBABILITY, 3.0),
        "NIS {nis}"
    );
    let run = |lim: Limits| {
        let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
        let done = stacked_update(&params, &mut x, &mut p, &[0], &z, lim);
        (x, p, done)
    };
    let above = limits(f64::INFINITY, Iterate::Above(ITERATE_PROBABILITY));
    let (x1, _, one) = run(above);
    assert_eq!(one.linearisations, 2, "one step and the covariance");
    let error = nonlinearity(&params, &ekf.x, &x1, &[0], &z);
    assert!(error > NONLINEARITY_LEVEL, "linearisation error {error}");
    let (xn, pn, done) = run(Limits {
        nonlinearity: NONLINEARITY_LEVEL,
        ..above
    });
    assert!(done.linearisations > 3, "{done:?}");
    let (xa, pa, _) = run(always(f64::INFINITY));
    assert_eq!((&xn, &pn), (&xa, &pa));
    let pinv = unpack(&ekf.p, n).try_inverse().unwrap();
    let x0 = DVector::from_column_slice(&ekf.x);
    let map_cost = |x: &[f64]| {
        dense_cost(
            &params,
            &pinv,
            &x0,
            &DVector::from_column_slice(x),
            &[0],
            &z,
        )
    };
    let (v1, vn) = (map_cost(&x1), map_cost(&xn));
    assert!(vn < v1, "MAP cost iterated {vn}, one step {v1}");
    // The error is below the level at a prior of the usual width: the one step stands.
    let narrow = belief(&params);
    let zs = offsets(&params, &narrow.x, &[1], [0.01, 0.002, 0.001]);
    let (mut x, mut p) = (narrow.x.clone(), narrow.p.clone());
    let lim = Limits {
        nonlinearity: NONLINEARITY_LEVEL,
        ..above
    };
    let done = stacked_update(&params, &mut x, &mut p, &[1], &zs, lim);
    assert_eq!(done.linearisations, 2, "{done:?}");
    let (mut xs, mut ps) = (narrow.x.clone(), narrow.p.clone());
    stacked_update(&params, &mut xs, &mut ps, &[1], &zs, above);
    assert_eq!((x, p), (xs, ps));
}

/// The Schmidt update of an iterated step: the full update, then the map rolled back. The
/// pose's mean and every covariance entry with a pose index are the full update's bits, the
/// map's mean and covariance the prior's; and the covariance equals the Joseph form of the
/// gain with its map rows zeroed, `(I − K₀ H) P (I − K₀ H)ᵀ + K₀ R K₀ᵀ` with `H` at the full
/// update's estimate (dense: the covariance of that estimator's error). A step not iterated is
/// the full update.
#[test]
fn the_schmidt_update_keeps_the_map() {
    let params = Params::from_config(&Config::default()).unwrap();
    let ekf = belief(&params);
    let n = ekf.dim();
    let slots = [0, 2];
    let z = offsets(&params, &ekf.x, &slots, [0.4, 0.05, 0.03]);
    let run = |lim: Limits| {
        let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
        let done = stacked_update(&params, &mut x, &mut p, &slots, &z, lim);
        (x, p, done)
    };
    let (xf, pf, _) = run(always(f64::INFINITY));
    let (xs, ps, done) = run(Limits {
        schmidt: true,
        ..always(f64::INFINITY)
    });
    assert!(done.linearisations > 2, "{done:?}");
    assert_eq!(&xs[..POSE], &xf[..POSE], "the pose as the full update's");
    assert_eq!(&xs[POSE..], &ekf.x[POSE..], "the map's mean kept");
    assert!(
        xf[POSE..].iter().zip(&ekf.x[POSE..]).any(|(a, b)| a != b),
        "the full update moves the map"
    );
    let (p0, got, full) = (unpack(&ekf.p, n), unpack(&ps, n), unpack(&pf, n));
    for i in 0..n {
        for j in 0..=i {
            let want = if j < POSE { full[(i, j)] } else { p0[(i, j)] };
            assert_eq!(got[(i, j)], want, "P({i}, {j})");
        }
    }
    // Dense: H at the full update's estimate, where its covariance is linearised.
    let hm = dense_h(&params, &xf, &slots);
    let r = dense_r(&params, slots.len());
    let mut k0 = dense_gain(&p0, &hm, &r);
    for i in POSE..n {
        k0.row_mut(i).fill(0.0);
    }
    let a = DMatrix::identity(n, n) - &k0 * &hm;
    let joseph = &a * &p0 * a.transpose() + &k0 * &r * k0.transpose();
    let dp = (&got - &joseph).amax();
    assert!(dp < 1e-10 * p0.amax(), "dp {dp}");
    assert!(got.clone().cholesky().is_some(), "positive definite");
    // Not iterated: the full update.
    let never = Limits {
        schmidt: true,
        ..limits(f64::INFINITY, Iterate::Never)
    };
    let (xn, pn, _) = run(never);
    let (xe, pe, _) = run(limits(f64::INFINITY, Iterate::Never));
    assert_eq!((xn, pn), (xe, pe));
}

/// A map known tightly and a pose prior 30σ off it (along the observable directions: `θ − φ`
/// is in the null space of every `H`): every measurement fails the gate, so the step widens
/// the pose's prior, relocalises the pose against the map and keeps the map; a
/// step where fewer than half fail is the update without relocalisation, bit for bit.
#[test]
fn a_lost_pose_is_relocalised_against_the_map() {
    let params = Params::from_config(&Config::default()).unwrap();
    let mut ekf = Ekf::new([0.0, 29.2, 0.0, 0.0, 0.0], [0.01; POSE], 3);
    ekf.augment(&params, 0, [28.0, 0.01, -0.02]);
    ekf.augment(&params, 1, [27.5, -0.03, 0.05]);
    ekf.augment(&params, 2, [29.1, 0.06, 0.01]);
    let n = ekf.dim();
    let slots = [0, 1, 2];
    let mut truth = ekf.x.clone();
    for (t, d) in truth.iter_mut().zip([0.3, -0.3, 0.2, 0.02, 0.02]) {
        *t += d;
    }
    let z: Vec<[f64; 3]> = slots.iter().map(|&s| h_of(&params, &truth, s)).collect();
    let gate = crate::model::chi2::quantile(1.0 - 1e-6, 3.0);
    let schmidt = Limits {
        schmidt: true,
        nonlinearity: crate::model::ekf::NONLINEARITY_LEVEL,
        ..limits(gate, Iterate::Above(ITERATE_PROBABILITY))
    };
    let run = |lim: Limits, z: &[[f64; 3]]| {
        let (mut x, mut p) = (ekf.x.clone(), ekf.p.clone());
        let done = stacked_update(&params, &mut x, &mut p, &slots, z, lim);
        (x, p, done)
    };
    let (x0, p0, lost) = run(schmidt, &z);
    assert_eq!(lost.kept, [false; 3], "{lost:?}");
    assert!(!lost.relocalised);
    assert_eq!((&x0, &p0), (&ekf.x, &ekf.p), "nothing applied");
    let relocalise = Limits {
        relocalise: true,
        ..schmidt
    };
    let (x, p, done) = run(relocalise, &z);
    assert!(done.relocalised, "{done:?}");
    assert_eq!(done.kept, [true; 3], "{done:?}");
    let error = |x: &[f64]| {
        (0..POSE)
            .map(|i| (x[i] - truth[i]).powi(2))
            .sum::<f64>()
            .sqrt()
    };
    let (before, after) = (error(&ekf.x), error(&x));
    assert!(after < before / 3.0, "pose error {before} → {after}");
    assert_eq!(&x[POSE..], &ekf.x[POSE..], "the map's mean kept");
    let (pm, pr) = (unpack(&p, n), unpack(&ekf.p, n));
    for i in POSE..n {
        for j in POSE..=i {
            assert_eq!(pm[(i, j)], pr[(i, j)], "P({i}, {j}) of the map kept");
        }
    }
    assert!(pm.clone().cholesky().is_some(), "positive definite");
    let nees = {
        let e = DVector::from_fn(POSE, |i, _| x[i] - truth[i]);
        let pp = pm.view((0, 0), (POSE, POSE)).into_owned();
        (e.transpose() * pp.try_inverse().unwrap() * &e)[(0, 0)]
    };
    let bound = crate::model::chi2::quantile(0.999, POSE as f64);
    assert!(
        nees < bound,
        "pose NEES {nees} against the relocalised covariance, χ²(5)'s 99.9% quantile {bound}"
    );
    // One measurement of three off (a third fail): no relocalisation, the same bits.
    let mut one_off = offsets(&params, &ekf.x, &slots, [0.0; 3]);
    one_off[1] = z[1];
    let (xa, pa, a) = run(relocalise, &one_off);
    let (xb, pb, b) = run(schmidt, &one_off);
    assert_eq!(a.kept, [true, false, true], "{a:?}");
    assert!(!a.relocalised);
    assert_eq!((xa, pa, a), (xb, pb, b));
}

/// An angle an update moved by more than π goes back by whole turns to within π of the
/// prior's; one moved by less, and every other entry, keeps its bits.
#[test]
fn an_angle_keeps_the_prior_turn() {
    let x0 = [1.0, 29.0, 0.5, 40.0, 0.3, 2.0];
    let mut x = [1.5, 28.0, 0.4, 40.0 + 5.6, 0.3 - 6.05, 9.0];
    keep_turns(&x0, &mut x);
    let tau = std::f64::consts::TAU;
    assert!((x[3] - (40.0 + 5.6 - tau)).abs() < 1e-12, "{x:?}");
    assert!((x[4] - (0.3 - 6.05 + tau)).abs() < 1e-12, "{x:?}");
    assert_eq!([x[0], x[1], x[2], x[5]], [1.5, 28.0, 0.4, 9.0]);
    let near = [1.5, 28.0, 0.4, 40.0 + 3.1, 0.3 - 3.1, 9.0];
    let mut y = near;
    keep_turns(&x0, &mut y);
    assert_eq!(y, near);
}
