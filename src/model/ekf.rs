//! The mission's EKF-SLAM: state augmentation and bookkeeping of mapped landmarks
//! (MODEL.md §6), and the variants of its measurement update (`filter.variant`,
//! MODEL-DECISIONS.md, "Filter variants"). Predict and update are the shared kernels of
//! [`super::filter`].

use serde::{Deserialize, Serialize};

use super::filter::{
    joint_update, landmark_scratch, measurement_update, packed_len, predict, predict_cov, row,
    slot_base, Layout,
};
use super::inflate::{pose_scale, scale_pose, MAX_SCALE};
use super::iterated::{iterated_update, Work, MAX_ITERATIONS};
use super::orbit::{motion_jacobian, step_pose, POSE};
use super::params::wrap;
use super::params::Params;
use super::sensor::{inverse, jacobian_of, sight};
use super::stacked::{stacked_update, Iterate, Limits, ITERATE_PROBABILITY};

/// How the mission's filter linearises (`filter.variant`). The rollouts always run the
/// paper's EKF (MODEL-DECISIONS.md, "Filter variants").
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Variant {
    /// The paper's EKF: `F` and `H` at the current estimate.
    #[default]
    Ekf,
    /// Iterated EKF: each landmark's update re-linearised by Gauss-Newton at the updated
    /// estimate ([`iterated_update`]), the covariance from the last linearisation.
    Iekf,
    /// First-estimate Jacobians: `H`'s landmark part at the landmark's estimate when it was
    /// mapped, its pose part and `F` at the pose's prediction (its first estimate at that step).
    Fej,
    /// The iterated EKF after a NIS-triggered inflation of the pose's covariance
    /// ([`super::inflate`]): a measurement whose NIS exceeds [`INFLATE_TRIGGER_PROBABILITY`]'s
    /// χ²(3) quantile first scales the pose rows and columns of `P` until its NIS is
    /// [`INFLATE_TARGET_PROBABILITY`]'s.
    #[serde(rename = "iekf-inflate")]
    IekfInflate,
    /// Every measurement of a step stacked into one update
    /// ([`super::stacked`]): one Gauss-Newton step (the EKF's mean) when the step's joint NIS
    /// agrees with the prior, iterated when it does not, the covariance and the gate at the
    /// final estimate.
    #[serde(rename = "iekf-stacked")]
    IekfStacked,
    /// [`Variant::IekfStacked`] that also iterates a step whose one Gauss-Newton step has a
    /// linearisation error above [`NONLINEARITY_LEVEL`] ([`Limits::nonlinearity`]).
    #[serde(rename = "iekf-nonlinear")]
    IekfNonlinear,
    /// [`Variant::IekfNonlinear`] whose iterated steps update the pose alone, the map's mean
    /// and covariance kept: the Schmidt ("consider") update ([`Limits::schmidt`]); a step
    /// whose gate rejects half its measurements or more widens the pose's covariance and is
    /// rerun ([`Limits::relocalise`]).
    #[serde(rename = "iekf-schmidt")]
    IekfSchmidt,
}

crate::named::named!(Variant, "unknown filter variant", Variant::Ekf => "ekf", Variant::Iekf => "iekf", Variant::Fej => "fej", Variant::IekfInflate => "iekf-inflate", Variant::IekfStacked => "iekf-stacked", Variant::IekfNonlinear => "iekf-nonlinear", Variant::IekfSchmidt => "iekf-schmidt");

/// The linearisation error, `Σ e_i² / R_i` over the step's rows, above which
/// [`Variant::IekfNonlinear`] iterates a step whose joint NIS did not ask for it.
pub const NONLINEARITY_LEVEL: f64 = 1.0;

/// χ²(3) probability above whose quantile a measurement's NIS triggers the inflation
/// ([`Variant::IekfInflate`]): the default gate's, 30.66.
pub const INFLATE_TRIGGER_PROBABILITY: f64 = 0.999_999;
/// χ²(3) probability whose quantile the inflation brings the NIS to: 11.34.
pub const INFLATE_TARGET_PROBABILITY: f64 = 0.99;

/// The χ²(3) quantiles of [`INFLATE_TRIGGER_PROBABILITY`] and [`INFLATE_TARGET_PROBABILITY`].
fn inflation_levels() -> (f64, f64) {
    static LEVELS: std::sync::OnceLock<(f64, f64)> = std::sync::OnceLock::new();
    *LEVELS.get_or_init(|| {
        (
            super::chi2::quantile(INFLATE_TRIGGER_PROBABILITY, 3.0),
            super::chi2::quantile(INFLATE_TARGET_PROBABILITY, 3.0),
        )
    })
}

/// Belief over `[pose, mapped landmarks]`, with the landmark identity of each slot.
#[derive(Clone, Debug)]
pub struct Ekf {
    /// Mean, `5 + 3Ñ`.
    pub x: Vec<f64>,
    /// Packed covariance (see [`super::filter`]).
    pub p: Vec<f64>,
    /// Landmark id of each slot, in mapping order.
    pub ids: Vec<usize>,
    /// Slot of each landmark id, `None` while unmapped.
    pub slot_of: Vec<Option<usize>>,
    layout: Layout,
    scratch: Vec<f64>,
    /// The update's linearisation (`filter.variant`).
    variant: Variant,
    /// First estimate of each slot's landmark: its mean when it was mapped ([`Variant::Fej`]).
    first: Vec<[f64; 3]>,
    /// First estimate of the current step's pose: the prior mean, then each step's
    /// prediction ([`Variant::Fej`]).
    pose_first: [f64; POSE],
    work: Work,
    /// Linearisations of the measurement updates run (one per update but with
    /// [`Variant::Iekf`] and [`Variant::IekfInflate`]).
    pub linearisations: u64,
    /// Updates that inflated the pose's covariance first ([`Variant::IekfInflate`]).
    pub inflations: u64,
    /// Steps whose pose prior was widened because the gate rejected half their measurements
    /// or more ([`Variant::IekfSchmidt`]; [`Limits::relocalise`]).
    pub relocalisations: u64,
}

impl Ekf {
    /// The initial belief: `pose` with covariance `diag(sigma²)`, no landmarks, room for
    /// `landmarks` ids.
    pub fn new(pose: [f64; POSE], sigma: [f64; POSE], landmarks: usize) -> Self {
        let mut p = vec![0.0; packed_len(POSE)];
        for k in 0..POSE {
            p[row(k) + k] = sigma[k] * sigma[k];
        }
        Ekf {
            x: pose.to_vec(),
            p,
            ids: Vec::new(),
            slot_of: vec![None; landmarks],
            layout: Layout::canonical(POSE),
            scratch: Vec::new(),
            variant: Variant::Ekf,
            first: Vec::new(),
            pose_first: pose,
            work: Work::default(),
            linearisations: 0,
            inflations: 0,
            relocalisations: 0,
        }
    }

    /// This belief with the update linearised as `variant` says (before any step).
    pub fn with_variant(mut self, variant: Variant) -> Self {
        self.variant = variant;
        self
    }

    /// The update's linearisation.
    pub fn variant(&self) -> Variant {
        self.variant
    }

    /// State dimension.
    pub fn dim(&self) -> usize {
        self.x.len()
    }

    /// One prediction with sensor rate `omega`.
    /// `F` at the current heading; with [`Variant::Fej`] at the heading's first estimate (the
    /// step's prediction), the mean moved from the current estimate in either case.
    pub fn predict(&mut self, params: &Params<f64>, omega: f64) {
        if self.variant == Variant::Fej {
            let g = motion_jacobian(params, self.pose_first[3]);
            step_pose(params, &mut self.x, omega);
            predict_cov(&mut self.p, &self.layout, g, &params.q);
            self.pose_first.copy_from_slice(&self.x[..POSE]);
        } else {
            predict(params, &mut self.x, &mut self.p, &self.layout, omega);
        }
    }

    /// Update with a measurement of a mapped landmark, linearised as the variant says.
    pub fn update(&mut self, params: &Params<f64>, slot: usize, z: [f64; 3]) {
        self.scratch.resize(landmark_scratch(&self.layout), 0.0);
        match self.variant {
            Variant::Ekf => {
                measurement_update(
                    params,
                    &mut self.x,
                    &mut self.p,
                    &self.layout,
                    slot,
                    z,
                    &mut self.scratch,
                );
                self.linearisations += 1;
            }
            Variant::Iekf
            | Variant::IekfInflate
            | Variant::IekfStacked
            | Variant::IekfNonlinear
            | Variant::IekfSchmidt => {
                let used = iterated_update(
                    params,
                    &mut self.x,
                    &mut self.p,
                    &self.layout,
                    slot,
                    z,
                    &mut self.scratch,
                    &mut self.work,
                    MAX_ITERATIONS,
                );
                self.linearisations += used as u64;
            }
            Variant::Fej => {
                let (h, nu) = self.linearised(params, slot, z);
                joint_update(
                    &mut self.p,
                    &self.layout,
                    slot_base(slot),
                    &h,
                    &params.r,
                    &mut self.scratch,
                    Some((&mut self.x, nu)),
                );
                self.linearisations += 1;
            }
        }
    }

    /// `H`'s rows over the pose and the landmark in `slot`, where the update (its first
    /// iteration) linearises, and the innovation `z − h(x̂)` at the current estimate, azimuth
    /// wrapped.
    fn linearised(
        &self,
        params: &Params<f64>,
        slot: usize,
        z: [f64; 3],
    ) -> ([[f64; 8]; 3], [f64; 3]) {
        let base = slot_base(slot);
        let x = &self.x;
        let s = sight(params, x, [x[base], x[base + 1], x[base + 2]]);
        let h = match self.variant {
            Variant::Fej => jacobian_of(params, &sight(params, &self.pose_first, self.first[slot])),
            Variant::Ekf
            | Variant::Iekf
            | Variant::IekfInflate
            | Variant::IekfStacked
            | Variant::IekfNonlinear
            | Variant::IekfSchmidt => jacobian_of(params, &s),
        };
        let zhat = s.z(x[4]);
        (h, [z[0] - zhat[0], wrap(z[1] - zhat[1]), z[2] - zhat[2]])
    }

    /// First estimate of the landmark in `slot` (its mean when mapped).
    pub fn first_estimate(&self, slot: usize) -> [f64; 3] {
        self.first[slot]
    }

    /// The normalised innovation squared `νᵀ S⁻¹ ν`, `S = H P Hᵀ + R`, of measurement `z` of
    /// the landmark in `slot`, linearised where [`Ekf::update`] (its first iteration)
    /// linearises (read only: the update's arithmetic is not touched). `+∞` when `S` is not
    /// positive definite.
    pub fn nis(&self, params: &Params<f64>, slot: usize, z: [f64; 3]) -> f64 {
        let base = slot_base(slot);
        let (h, nu) = self.linearised(params, slot, z);
        let idx = [0, 1, 2, 3, 4, base, base + 1, base + 2];
        let p = |a: usize, b: usize| self.p[super::filter::at(idx[a], idx[b])];
        let mut sm = nalgebra::Matrix3::<f64>::zeros();
        for c in 0..3 {
            for d in 0..3 {
                let mut v = 0.0;
                for a in 0..8 {
                    for b in 0..8 {
                        v += h[c][a] * p(a, b) * h[d][b];
                    }
                }
                sm[(c, d)] = v;
            }
            sm[(c, c)] += params.r[c];
        }
        let nu = nalgebra::Vector3::from(nu);
        match sm.cholesky() {
            Some(ch) => nu.dot(&ch.solve(&nu)),
            None => f64::INFINITY,
        }
    }

    /// [`Ekf::update`] behind the innovation gate: the update runs only if the measurement's
    /// [`Ekf::nis`] is at most `threshold` (`+∞`: no gate, and no NIS computed). Returns
    /// whether it ran. With [`Variant::IekfInflate`] the NIS is the one after the inflation
    /// (computed whatever the gate), and a rejected measurement leaves `P` uninflated.
    pub fn update_gated(
        &mut self,
        params: &Params<f64>,
        slot: usize,
        z: [f64; 3],
        threshold: f64,
    ) -> bool {
        if self.variant == Variant::IekfInflate {
            let base = slot_base(slot);
            let idx = [0, 1, 2, 3, 4, base, base + 1, base + 2];
            let (h, nu) = self.linearised(params, slot, z);
            let (trigger, target) = inflation_levels();
            let mu = match pose_scale(&self.p, &idx, &h, &params.r, nu, trigger, target) {
                Some(mu) => mu,
                None if threshold.is_finite() => return false,
                None => MAX_SCALE,
            };
            if mu > 1.0 {
                let before = std::mem::take(&mut self.p);
                self.p = before.clone();
                let n = self.dim();
                scale_pose(&mut self.p, n, mu);
                let nis = self.nis(params, slot, z);
                if threshold.is_finite() && (nis.is_nan() || nis > threshold) {
                    self.p = before;
                    return false;
                }
                self.inflations += 1;
                self.update(params, slot, z);
                return true;
            }
        }
        if threshold.is_finite() {
            let nis = self.nis(params, slot, z);
            // A NaN NIS is rejected too.
            if nis.is_nan() || nis > threshold {
                return false;
            }
        }
        self.update(params, slot, z);
        true
    }

    /// Every measurement `(slot, z)` of mapped landmarks at one step (slots distinct, in
    /// slot order), behind the gate `threshold` (`+∞`: none): one after the other through
    /// [`Ekf::update_gated`], or with [`Variant::IekfStacked`] stacked into one iterated
    /// update ([`stacked_update`]). Returns the measurements applied and those the gate
    /// rejected.
    pub fn update_step(
        &mut self,
        params: &Params<f64>,
        measurements: &[(usize, [f64; 3])],
        threshold: f64,
    ) -> (u64, u64) {
        if !matches!(
            self.variant,
            Variant::IekfStacked | Variant::IekfNonlinear | Variant::IekfSchmidt
        ) {
            let applied = measurements
                .iter()
                .filter(|&&(slot, z)| self.update_gated(params, slot, z, threshold))
                .count() as u64;
            return (applied, measurements.len() as u64 - applied);
        }
        let (slots, zs): (Vec<usize>, Vec<[f64; 3]>) = measurements.iter().copied().unzip();
        let limits = Limits {
            gate: threshold,
            iterate: Iterate::Above(ITERATE_PROBABILITY),
            max_iterations: MAX_ITERATIONS,
            nonlinearity: if matches!(self.variant, Variant::IekfNonlinear | Variant::IekfSchmidt) {
                NONLINEARITY_LEVEL
            } else {
                f64::INFINITY
            },
            schmidt: self.variant == Variant::IekfSchmidt,
            relocalise: self.variant == Variant::IekfSchmidt,
        };
        let done = stacked_update(params, &mut self.x, &mut self.p, &slots, &zs, limits);
        self.linearisations += done.linearisations as u64;
        self.relocalisations += u64::from(done.relocalised);
        let applied = done.kept.iter().filter(|&&k| k).count() as u64;
        (applied, measurements.len() as u64 - applied)
    }

    /// Maps landmark `id` from its first measurement `z` by the inverse model at the current
    /// pose: `P_pp = G_x P_xx G_xᵀ + G_z R G_zᵀ`, `P_px = G_x P_x·`.
    pub fn augment(&mut self, params: &Params<f64>, id: usize, z: [f64; 3]) {
        let n = self.dim();
        let (lm, gx, gz) = inverse(params, &self.x, z);
        let pose_row = |k: usize, j: usize, p: &[f64]| p[super::filter::at(k, j)];
        let mut new_rows = vec![[0.0; 3]; n];
        for (j, out) in new_rows.iter_mut().enumerate() {
            for a in 0..3 {
                out[a] = (0..POSE).map(|k| gx[a][k] * pose_row(k, j, &self.p)).sum();
            }
        }
        let mut ppp = [[0.0; 3]; 3];
        for a in 0..3 {
            for b in 0..3 {
                let mut v: f64 = (0..POSE).map(|k| gx[a][k] * new_rows[k][b]).sum();
                v += (0..3)
                    .map(|k| gz[a][k] * params.r[k] * gz[b][k])
                    .sum::<f64>();
                ppp[a][b] = v;
            }
        }
        for a in 0..3 {
            self.p.extend(new_rows.iter().map(|r| r[a]));
            for (b, v) in ppp[a].iter().enumerate().take(a + 1) {
                let sym = 0.5 * (v + ppp[b][a]);
                self.p.push(sym);
            }
        }
        self.x.extend(lm);
        self.first.push(lm);
        self.layout = Layout::canonical(self.dim());
        self.slot_of[id] = Some(self.ids.len());
        self.ids.push(id);
        debug_assert_eq!(self.p.len(), packed_len(self.dim()));
        debug_assert_eq!(slot_base(self.ids.len() - 1), n);
    }

    /// Estimate of landmark slot `slot`.
    pub fn landmark(&self, slot: usize) -> [f64; 3] {
        let b = slot_base(slot);
        [self.x[b], self.x[b + 1], self.x[b + 2]]
    }

    /// Marginal σ of state entry `i`.
    pub fn sigma(&self, i: usize) -> f64 {
        self.p[row(i) + i].max(0.0).sqrt()
    }

    /// Trace of the landmark block of `P`.
    pub fn landmark_trace(&self) -> f64 {
        (POSE..self.dim()).map(|i| self.p[row(i) + i]).sum()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use crate::model::filter::unpack;

    /// The gate's NIS equals the dense `νᵀ (H P Hᵀ + R)⁻¹ ν` with `H` by central differences
    /// of the measurement over the whole state; an update the gate passes is bit-identical to
    /// the ungated one, and one it rejects leaves the belief untouched.
    #[test]
    fn nis_equals_dense_and_gate_passes_or_leaves_untouched() {
        use crate::model::sensor::measure;
        let params = Params::from_config(&Config::default()).unwrap();
        let mut ekf = Ekf::new([0.0, 29.2, 0.0, 0.0, 0.0], [0.1, 0.2, 0.3, 0.01, 0.02], 2);
        ekf.augment(&params, 0, [28.0, 0.01, -0.02]);
        ekf.augment(&params, 1, [27.5, -0.03, 0.05]);
        let n = ekf.dim();
        let slot = 1;
        let b = slot_base(slot);
        let h_of = |x: &[f64]| measure(&params, x, [x[b], x[b + 1], x[b + 2]]);
        let mut hm = nalgebra::DMatrix::zeros(3, n);
        for j in 0..n {
            let (mut up, mut dn) = (ekf.x.clone(), ekf.x.clone());
            up[j] += 1e-6;
            dn[j] -= 1e-6;
            let (zu, zd) = (h_of(&up), h_of(&dn));
            for c in 0..3 {
                hm[(c, j)] = (zu[c] - zd[c]) / 2e-6;
            }
        }
        let pm = unpack(&ekf.p, n);
        let sm = &hm * pm * hm.transpose()
            + nalgebra::DMatrix::from_diagonal(&nalgebra::DVector::from_column_slice(&params.r));
        let zhat = h_of(&ekf.x);
        let z = [zhat[0] + 0.02, zhat[1] - 0.01, zhat[2] + 0.015];
        let nu = nalgebra::DVector::from_vec(vec![z[0] - zhat[0], z[1] - zhat[1], z[2] - zhat[2]]);
        let dense = (nu.transpose() * sm.try_inverse().unwrap() * &nu)[(0, 0)];
        let got = ekf.nis(&params, slot, z);
        assert!((got - dense).abs() < 1e-6 * dense, "{got} {dense}");
        let mut plain = ekf.clone();
        plain.update(&params, slot, z);
        let mut gated = ekf.clone();
        assert!(gated.update_gated(&params, slot, z, got * 1.001));
        assert_eq!((&gated.x, &gated.p), (&plain.x, &plain.p));
        let mut rejected = ekf.clone();
        assert!(!rejected.update_gated(&params, slot, z, got * 0.999));
        assert_eq!((&rejected.x, &rejected.p), (&ekf.x, &ekf.p));
    }

    /// Augmentation equals the dense `J P Jᵀ` with `J = [I; G_x 0] ` plus `G_z R G_zᵀ`.
    #[test]
    fn augment_equals_dense_linearised_transform() {
        let params = Params::from_config(&Config::default()).unwrap();
        let mut ekf = Ekf::new([0.0, 29.2, 0.0, 0.0, 0.0], [0.1, 0.2, 0.3, 0.01, 0.02], 2);
        let z0 = [28.0, 0.01, -0.02];
        ekf.augment(&params, 0, z0);
        let before = unpack(&ekf.p, ekf.dim());
        let n = ekf.dim();
        let z1 = [27.5, -0.03, 0.05];
        let (_, gx, gz) = inverse(&params, &ekf.x, z1);
        ekf.augment(&params, 1, z1);
        let mut j = nalgebra::DMatrix::zeros(n + 3, n);
        for i in 0..n {
            j[(i, i)] = 1.0;
        }
        for a in 0..3 {
            for k in 0..POSE {
                j[(n + a, k)] = gx[a][k];
            }
        }
        let mut extra = nalgebra::DMatrix::zeros(n + 3, n + 3);
        for a in 0..3 {
            for b in 0..3 {
                extra[(n + a, n + b)] = (0..3).map(|k| gz[a][k] * params.r[k] * gz[b][k]).sum();
            }
        }
        let dense = &j * before * j.transpose() + extra;
        assert!((unpack(&ekf.p, n + 3) - dense).amax() < 1e-12);
        assert_eq!(ekf.slot_of, vec![Some(0), Some(1)]);
    }
}
