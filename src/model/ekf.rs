//! The mission's EKF-SLAM: state augmentation and bookkeeping of mapped landmarks
//! (MODEL.md §6). Predict and update are the shared kernels of [`super::filter`].

use super::filter::{
    landmark_scratch, measurement_update, packed_len, predict, row, slot_base, Layout,
};
use super::orbit::POSE;
use super::params::wrap;
use super::params::Params;
use super::sensor::{inverse, jacobian_of, sight};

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
        }
    }

    /// State dimension.
    pub fn dim(&self) -> usize {
        self.x.len()
    }

    /// One prediction with sensor rate `omega`.
    pub fn predict(&mut self, params: &Params<f64>, omega: f64) {
        predict(params, &mut self.x, &mut self.p, &self.layout, omega);
    }

    /// Update with a measurement of a mapped landmark.
    pub fn update(&mut self, params: &Params<f64>, slot: usize, z: [f64; 3]) {
        self.scratch.resize(landmark_scratch(&self.layout), 0.0);
        measurement_update(
            params,
            &mut self.x,
            &mut self.p,
            &self.layout,
            slot,
            z,
            &mut self.scratch,
        );
    }

    /// The normalised innovation squared `νᵀ S⁻¹ ν`, `S = H P Hᵀ + R`, of measurement `z` of
    /// the landmark in `slot`, linearised where [`Ekf::update`] linearises (read only: the
    /// update's arithmetic is not touched). `+∞` when `S` is not positive definite.
    pub fn nis(&self, params: &Params<f64>, slot: usize, z: [f64; 3]) -> f64 {
        let base = slot_base(slot);
        let x = &self.x;
        let s = sight(params, x, [x[base], x[base + 1], x[base + 2]]);
        let h = jacobian_of(params, &s);
        let zhat = s.z(x[4]);
        let nu = [z[0] - zhat[0], wrap(z[1] - zhat[1]), z[2] - zhat[2]];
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
    /// whether it ran.
    pub fn update_gated(
        &mut self,
        params: &Params<f64>,
        slot: usize,
        z: [f64; 3],
        threshold: f64,
    ) -> bool {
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
