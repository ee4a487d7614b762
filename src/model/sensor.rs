//! Sensor: range, azimuth and elevation of a landmark, visibility, and the inverse model
//! (MODEL.md §4 and §6; paper Eqs. 18-20).

use super::orbit::POSE;
use super::params::{dot, wrap, Params, Real};
use crate::math;

/// Where a landmark lies as seen from the chaser, before the sensor angle θ is applied.
#[derive(Clone, Copy, Debug)]
pub struct Sight<T> {
    /// `d = p − c` in {H}: `(d·i_H, d·j_H, d·n̂)`.
    pub d: [T; 3],
    /// Range `r = |d|`.
    pub r: T,
    /// `atan2(d⊥·j_H, d⊥·i_H) − φ − ψ0`: the azimuth is `wrap(bearing − θ)`.
    pub bearing: T,
    /// Elevation `e = atan2(d·n̂, |d⊥|)`.
    pub e: T,
}

/// The geometry of landmark `lm` from the pose `[x, y, z, φ, …]`.
#[inline]
pub fn sight<T: Real>(p: &Params<T>, pose: &[T], lm: [T; 3]) -> Sight<T> {
    let dg = [lm[0] - pose[0], lm[1] - pose[1], lm[2] - pose[2]];
    let d = [dot(dg, p.i_h), dot(dg, p.j_h), dot(dg, p.k_h)];
    let rho = (d[0] * d[0] + d[1] * d[1]).sqrt();
    let r = (d[0] * d[0] + d[1] * d[1] + d[2] * d[2]).sqrt();
    Sight {
        d,
        r,
        bearing: math::atan2(d[1], d[0]) - pose[3] - p.psi0,
        e: math::atan2(d[2], rho),
    }
}

impl<T: Real> Sight<T> {
    /// Range and elevation limits, which do not depend on θ.
    #[inline]
    pub fn in_range(&self, p: &Params<T>) -> bool {
        self.r <= p.range && self.e.abs() <= p.half_el
    }
    /// The measurement `(r, a, e)` for sensor angle `theta`.
    #[inline]
    pub fn z(&self, theta: T) -> [T; 3] {
        [self.r, wrap(self.bearing - theta), self.e]
    }
}

/// The azimuth limit, given the bearing and θ.
#[inline]
pub fn in_azimuth<T: Real>(p: &Params<T>, bearing: T, theta: T) -> bool {
    wrap(bearing - theta).abs() <= p.half_az
}

/// Visibility: `r ≤ range`, `|a| ≤ half_az`, `|e| ≤ half_el` (MODEL.md §4).
#[inline]
pub fn visible<T: Real>(p: &Params<T>, pose: &[T], lm: [T; 3]) -> Option<[T; 3]> {
    let s = sight(p, pose, lm);
    (s.in_range(p) && in_azimuth(p, s.bearing, pose[4])).then(|| s.z(pose[4]))
}

/// The measurement `h(x)` of landmark `lm` from `pose` (Eq. 20, read as MODEL.md §4).
pub fn measure<T: Real>(p: &Params<T>, pose: &[T], lm: [T; 3]) -> [T; 3] {
    sight(p, pose, lm).z(pose[4])
}

/// Rows of `H` for `(r, a, e)` over the 8 entries it touches: the pose `[x, y, z, φ, θ]` and
/// the landmark `[p_x, p_y, p_z]`.
pub fn jacobian_of<T: Real>(p: &Params<T>, s: &Sight<T>) -> [[T; 8]; 3] {
    let [u, v, w] = s.d;
    let rho2 = u * u + v * v;
    let rho = rho2.sqrt();
    let r2 = s.r * s.r;
    let mut rows = [[T::zero(); 8]; 3];
    for k in 0..3 {
        // ∂/∂d in {G}, from the {H} components.
        let dr = (u * p.i_h[k] + v * p.j_h[k] + w * p.k_h[k]) / s.r;
        let da = (u * p.j_h[k] - v * p.i_h[k]) / rho2;
        let de = (rho * p.k_h[k]) / r2 - (w * (u * p.i_h[k] + v * p.j_h[k])) / (rho * r2);
        for (row, g) in rows.iter_mut().zip([dr, da, de]) {
            row[k] = -g;
            row[POSE + k] = g;
        }
    }
    rows[1][3] = -T::one();
    rows[1][4] = -T::one();
    rows
}

/// `H` rows of landmark `lm` at `pose` (see [`jacobian_of`]).
pub fn jacobian<T: Real>(p: &Params<T>, pose: &[T], lm: [T; 3]) -> [[T; 8]; 3] {
    jacobian_of(p, &sight(p, pose, lm))
}

/// Inverse measurement model (MODEL.md §6): the landmark at `z = (r, a, e)` from `pose`,
/// with its Jacobians `G_x` (3×5, over the pose) and `G_z` (3×3, over `(r, a, e)`).
pub fn inverse(
    p: &Params<f64>,
    pose: &[f64],
    z: [f64; 3],
) -> ([f64; 3], [[f64; 5]; 3], [[f64; 3]; 3]) {
    let [r, a, e] = z;
    let psi = pose[3] + pose[4] + p.psi0;
    let (sa, ca) = math::sin_cos(a + psi);
    let (se, ce) = math::sin_cos(e);
    let mut lm = [0.0; 3];
    let mut gx = [[0.0; 5]; 3];
    let mut gz = [[0.0; 3]; 3];
    for k in 0..3 {
        let dir = ce * ca * p.i_h[k] + ce * sa * p.j_h[k] + se * p.k_h[k];
        let d_ang = r * ce * (-sa * p.i_h[k] + ca * p.j_h[k]);
        let d_e = r * (-se * ca * p.i_h[k] - se * sa * p.j_h[k] + ce * p.k_h[k]);
        lm[k] = pose[k] + r * dir;
        gx[k][k] = 1.0;
        gx[k][3] = d_ang;
        gx[k][4] = d_ang;
        gz[k] = [dir, d_ang, d_e];
    }
    (lm, gx, gz)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use rand::{Rng, SeedableRng};

    fn params() -> Params<f64> {
        Params::from_config(&Config::default()).unwrap()
    }

    fn random_pose(rng: &mut impl Rng) -> [f64; 5] {
        let u: f64 = rng.random_range(0.0..std::f64::consts::TAU);
        let p = params();
        [
            p.alpha * math::sin(u),
            2.0 * p.alpha * math::cos(u),
            p.beta * math::sin(u),
            u + rng.random_range(-0.1..0.1),
            rng.random_range(-1.0..1.0),
        ]
    }

    /// Central differences with step 1e-6 agree with `H` to 1e-6: the truncation error is
    /// O(h²·h''') ~ 1e-12 and the rounding error ~ 1e-16·|h|/1e-6 ~ 1e-9.
    #[test]
    fn measurement_jacobian_matches_finite_differences() {
        let p = params();
        let mut rng = rand::rngs::StdRng::seed_from_u64(7);
        for _ in 0..200 {
            let pose = random_pose(&mut rng);
            let lm = [
                rng.random_range(-1.6..1.6),
                rng.random_range(-1.6..1.6),
                rng.random_range(-1.6..1.6),
            ];
            let h = jacobian(&p, &pose, lm);
            let mut vars: Vec<f64> = pose.to_vec();
            vars.extend(lm);
            for j in 0..8 {
                let eps = 1e-6;
                let mut plus = vars.clone();
                let mut minus = vars.clone();
                plus[j] += eps;
                minus[j] -= eps;
                let zp = measure(&p, &plus[..5], [plus[5], plus[6], plus[7]]);
                let zm = measure(&p, &minus[..5], [minus[5], minus[6], minus[7]]);
                for c in 0..3 {
                    let mut diff = zp[c] - zm[c];
                    if c == 1 {
                        diff = wrap(diff);
                    }
                    let fd = diff / (2.0 * eps);
                    assert!(
                        (fd - h[c][j]).abs() < 1e-6,
                        "row {c} col {j}: fd {fd} vs {}",
                        h[c][j]
                    );
                }
            }
        }
    }

    #[test]
    fn inverse_after_measure_returns_the_point_and_its_jacobians_match() {
        let p = params();
        let mut rng = rand::rngs::StdRng::seed_from_u64(8);
        let mut checked = 0;
        while checked < 200 {
            let pose = random_pose(&mut rng);
            let lm = [
                rng.random_range(-1.6..1.6),
                rng.random_range(-1.6..1.6),
                rng.random_range(-1.6..1.6),
            ];
            let Some(z) = visible(&p, &pose, lm).or_else(|| {
                // Point the sensor at the landmark so that it is in view.
                let s = sight(&p, &pose, lm);
                let mut q = pose;
                q[4] = s.bearing;
                visible(&p, &q, lm).map(|_| measure(&p, &pose, lm))
            }) else {
                continue;
            };
            let (back, gx, gz) = inverse(&p, &pose, z);
            for k in 0..3 {
                assert!((back[k] - lm[k]).abs() < 1e-10, "{back:?} vs {lm:?}");
            }
            let eps = 1e-6;
            for j in 0..5 {
                let (mut a, mut b) = (pose, pose);
                a[j] += eps;
                b[j] -= eps;
                let (pa, _, _) = inverse(&p, &a, z);
                let (pb, _, _) = inverse(&p, &b, z);
                for k in 0..3 {
                    assert!(((pa[k] - pb[k]) / (2.0 * eps) - gx[k][j]).abs() < 1e-6);
                }
            }
            for j in 0..3 {
                let (mut a, mut b) = (z, z);
                a[j] += eps;
                b[j] -= eps;
                let (pa, _, _) = inverse(&p, &pose, a);
                let (pb, _, _) = inverse(&p, &pose, b);
                for k in 0..3 {
                    assert!(((pa[k] - pb[k]) / (2.0 * eps) - gz[k][j]).abs() < 1e-6);
                }
            }
            checked += 1;
        }
    }

    /// At t = 0, uncontrolled, the sensor looks at the target; over the orbit the pointing
    /// error to the centre reaches about ±17.5° (MODEL.md §4).
    #[test]
    fn uncontrolled_pointing_error_swings_about_17_degrees() {
        let p = params();
        let mut worst: f64 = 0.0;
        for k in 0..300 {
            let t = p.dt * f64::from(k);
            let (x, _) = crate::model::orbit::closed_form(&p, t);
            let pose = [x[0], x[1], x[2], p.n * t, 0.0];
            let a = measure(&p, &pose, [0.0, 0.0, 0.0])[1];
            if k == 0 {
                assert!(a.abs() < 1e-12);
            }
            worst = worst.max(a.abs());
        }
        assert!(
            (worst.to_degrees() - 17.5).abs() < 1.0,
            "{}",
            worst.to_degrees()
        );
    }
}
