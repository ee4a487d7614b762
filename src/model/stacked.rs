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
//! **Also iterated when the one step is nonlinear** ([`Limits::nonlinearity`],
//! `filter.variant = "iekf-nonlinear"`): after a long sector without landmarks the prior can
//! be so wide (σ of the angles 0.2-0.3 rad, wider than the field of view; several length units
//! along the track) that the measurements agree with it to first order (joint NIS under the
//! level) while the one step's linearisation is wrong by far more than the noise. The step is
//! iterated when its linearisation error, the residuals at the one step's mean less their
//! linear prediction from the prior, exceeds the level in units of `R`.
//!
//! **The Schmidt update of an iterated step** ([`Limits::schmidt`], `filter.variant =
//! "iekf-schmidt"`): a step that is iterated (its prior is off, or its one step nonlinear)
//! moves the pose alone: it is the full update, then the map rolled back. The pose's mean is
//! the full update's, the map's mean stays, and the covariance is the full update's (linearised
//! at the full update's final estimate) in every entry with a pose index and the prior's in the
//! map block. That is the covariance of the estimator's error for the gain with its map rows
//! zeroed (the Schmidt-Kalman "consider" filter, in Joseph form `(I − K₀H) P (I − K₀H)ᵀ +
//! K₀RK₀ᵀ`; with the optimal pose rows the cross terms reduce to the full update's), so it stays
//! consistent in the linear case while it discards what the step says about the map. Why: the
//! long-sector map is lost in its common mode at a re-sighting whose pose prior is several σ
//! off (MODEL-DECISIONS.md, "Where the remaining long-sector twins fail"), and a common
//! translation of chaser and map is not observable afterwards.
//!
//! **Relocalising a lost pose** ([`Limits::relocalise`], with the Schmidt update in
//! `filter.variant = "iekf-schmidt"`): when the gate rejects half a step's measurements or
//! more (two at least), it is the pose that is lost, not the measurements. In the long-sector
//! twins that `"iekf-schmidt"` lost without it (seeds 36 and 38), a re-sighting after 1,600 to
//! 2,800 blind steps found the heading 2.9σ off; within a few iterated steps the pose's σ fell
//! to 0.07 with its error still above 1 length unit, and the gate then refused the landmarks
//! that would have brought it back (57 % of them on seed 38, with up to 30 in view). Such a
//! step widens the pose's block of `P` (its covariance; the cross-covariance with the map is
//! kept, so `P` grows by a positive semi-definite term) by the factor that brings the step's
//! joint NIS at the prior towards χ²(3m)'s [`RELOCALISE_PROBABILITY`] quantile, and reruns
//! with every measurement, iterated (so, with `schmidt`, against the map held), once per step.
//!
//! **Turns.** The positions depend on φ through its cosine and sine, and the azimuth on
//! `φ + θ` wrapped, so a pose with φ or θ a whole turn away gives the same measurements. An
//! update that moves either angle by more than π (only a widened prior lets it: seed 38's
//! relocalised step moved φ by +5.6 and θ by −6.0 rad, to within 0.7 rad of the truth's
//! angles plus and minus 2π) keeps the prior's turn: the angle is moved by whole turns to within π
//! of the prior's.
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

/// The heading's and the sensor angle's entries of the state.
const PHI: usize = 3;
const THETA: usize = 4;

/// What [`stacked_update`] did.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct Outcome {
    /// Whether each measurement (in the order given) was applied; `false`: the gate rejected it.
    pub kept: Vec<bool>,
    /// Linearisations run, over every rerun, the final covariance's included.
    pub linearisations: usize,
    /// Whether the pose's prior was widened ([`Limits::relocalise`]).
    pub relocalised: bool,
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
    0.5 * u.dot(dk) + 0.5 * weighted_squares(params, r.iter().copied())
}

/// `Σ eᵢ² / R_(i mod 3)` of stacked residuals `e` (range, azimuth, elevation of each
/// measurement in turn), summed in order.
fn weighted_squares(params: &Params<f64>, e: impl Iterator<Item = f64>) -> f64 {
    e.enumerate().map(|(i, v)| v * v / params.r[i % 3]).sum()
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

/// The linearisation error of the step from `x0` to `x1`: the residuals at `x1` less their
/// linear prediction from `x0`, `e = r(x1) − (r(x0) − H(x0) (x1 − x0))` (azimuth wrapped),
/// as `Σ e_i² / R_i`.
fn nonlinearity(
    params: &Params<f64>,
    x0: &[f64],
    x1: &[f64],
    slots: &[usize],
    zs: &[[f64; 3]],
) -> f64 {
    let idx = touched(slots);
    let (h0, r0) = linearise(params, x0, slots, zs);
    let (_, r1) = linearise(params, x1, slots, zs);
    let dk = DVector::from_fn(idx.len(), |a, _| x1[idx[a]] - x0[idx[a]]);
    let predicted = r0 - h0 * dk;
    let errors = (0..r1.len()).map(|i| {
        let e = r1[i] - predicted[i];
        if i % 3 == 1 {
            wrap(e)
        } else {
            e
        }
    });
    weighted_squares(params, errors)
}

/// An angle of `x` (φ or θ) more than π from the prior's `x0` is moved by whole turns to
/// within π of it (module docs); an angle within π is left as it is, bit for bit.
fn keep_turns(x0: &[f64], x: &mut [f64]) {
    for i in [PHI, THETA] {
        if (x[i] - x0[i]).abs() > std::f64::consts::PI {
            x[i] = x0[i] + wrap(x[i] - x0[i]);
        }
    }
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
    /// A step not iterated by [`Limits::iterate`] is iterated when the linearisation error of
    /// its one Gauss-Newton step (module docs) exceeds this (`+∞`: never).
    pub nonlinearity: f64,
    /// An iterated step updates the pose alone (`filter.variant = "iekf-schmidt"`): the pose's
    /// mean, its covariance and its cross-covariance with the map as the full update gives
    /// them, the map's mean and covariance as they were (module docs).
    pub schmidt: bool,
    /// A step whose gate rejects half its measurements or more (two at least) widens the
    /// pose's prior and is rerun (module docs).
    pub relocalise: bool,
}

/// The χ²(3m) probability whose quantile [`Limits::relocalise`] brings a step's joint NIS to.
pub const RELOCALISE_PROBABILITY: f64 = 0.99;
/// Rounds of the relocalisation's search for its scale.
const RELOCALISE_ROUNDS: usize = 4;
/// The largest factor on the variances of a relocalised pose (σ × 100).
pub const RELOCALISE_MAX: f64 = 1e4;

/// Widens the pose's block of `p` (its covariance, not its cross-covariance with the map) by
/// the factor `λ ≥ 1` that brings the step's joint NIS at the prior `x0` towards χ²(3m)'s
/// [`RELOCALISE_PROBABILITY`] quantile: `λ ← λ·NIS(λ)/level`, from `λ = 1`, at most
/// [`RELOCALISE_ROUNDS`] times and at most [`RELOCALISE_MAX`] (module docs). `P + (λ − 1)·P_pp`
/// (on the pose block) is a sum of positive semi-definite matrices, so `p` stays a covariance.
fn relocalise(params: &Params<f64>, x0: &[f64], p: &mut [f64], slots: &[usize], zs: &[[f64; 3]]) {
    let level = crate::model::chi2::quantile(RELOCALISE_PROBABILITY, 3.0 * slots.len() as f64);
    let entries: Vec<usize> = (0..POSE)
        .flat_map(|i| (0..=i).map(move |j| row(i) + j))
        .collect();
    let pose: Vec<f64> = entries.iter().map(|&e| p[e]).collect();
    let mut scale = 1.0_f64;
    for _ in 0..RELOCALISE_ROUNDS {
        let nis = joint_nis(params, x0, p, slots, zs);
        // A NaN NIS (no Cholesky factor is `+∞`) stops the search where it is.
        if nis.is_nan() || nis <= level || scale >= RELOCALISE_MAX {
            break;
        }
        scale = (scale * nis / level).min(RELOCALISE_MAX);
        for (&e, &v) in entries.iter().zip(&pose) {
            p[e] = scale * v;
        }
    }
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
    let mut relocalised = false;
    let (mut xf, active_slots, active_z, iterated) = loop {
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
                relocalised,
            };
        }
        // A relocalised step is iterated (a widened prior is the one-step linearisation's
        // worst case) and, with `schmidt`, keeps the map.
        let iterated = limits.max_iterations > 1
            && (relocalised
                || match limits.iterate {
                    Iterate::Always => true,
                    Iterate::Never => false,
                    Iterate::Above(prob) => {
                        let level = crate::model::chi2::quantile(prob, 3.0 * s.len() as f64);
                        joint_nis(params, &x0, p, &s, &z) > level
                    }
                });
        let cap = if iterated { limits.max_iterations } else { 1 };
        let (mut xf, used) = iterate(params, &x0, p, &s, &z, cap);
        linearisations += used;
        let mut iterated = iterated;
        if !iterated
            && limits.max_iterations > 1
            && limits.nonlinearity.is_finite()
            && nonlinearity(params, &x0, &xf, &s, &z) > limits.nonlinearity
        {
            let (x2, used) = iterate(params, &x0, p, &s, &z, limits.max_iterations);
            linearisations += used;
            xf = x2;
            iterated = true;
        }
        if !threshold.is_finite() {
            break (xf, s, z, iterated);
        }
        let nis = nis_at(params, &x0, p, &xf, &s, &z);
        let failed: Vec<usize> = (0..s.len())
            .filter(|&j| nis[j].is_nan() || nis[j] > threshold)
            .collect();
        if failed.is_empty() {
            break (xf, s, z, iterated);
        }
        // Half the step's measurements or more disagree with the prior: the pose is lost, not
        // the measurements. Widen the pose's prior until the step agrees with it, once, and
        // rerun with every measurement.
        if limits.relocalise && !relocalised && s.len() >= 2 && 2 * failed.len() >= s.len() {
            relocalised = true;
            relocalise(params, &x0, p, &s, &z);
            kept.iter_mut().for_each(|k| *k = true);
            continue;
        }
        let positions: Vec<usize> = (0..slots.len()).filter(|&i| kept[i]).collect();
        for j in failed {
            kept[positions[j]] = false;
        }
    };
    keep_turns(&x0, &mut xf);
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
    // The Schmidt update keeps the map's mean (and below its covariance).
    let schmidt = limits.schmidt && iterated;
    if schmidt {
        xf[POSE..].copy_from_slice(&x0[POSE..]);
    }
    x.copy_from_slice(&xf);
    let Some(ch) = s.cholesky() else {
        return Outcome {
            kept,
            linearisations,
            relocalised,
        };
    };
    // B = L⁻¹ (H Pₖₙ): P ← P − Bᵀ B.
    let a = &h * pnk.transpose();
    let Some(b) = ch.l().solve_lower_triangular(&a) else {
        return Outcome {
            kept,
            linearisations,
            relocalised,
        };
    };
    for i in 0..n {
        // The Schmidt update: only the entries with a pose index (`j ≤ i`, so `j < POSE`).
        let cols = if schmidt { (i + 1).min(POSE) } else { i + 1 };
        for j in 0..cols {
            p[row(i) + j] -= b.column(i).dot(&b.column(j));
        }
    }
    Outcome {
        kept,
        linearisations,
        relocalised,
    }
}

#[cfg(test)]
mod tests;
