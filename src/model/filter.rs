//! EKF predict and update on a packed symmetric covariance (MODEL.md §6).
//!
//! The covariance of an `n`-dimensional state is kept as its lower triangle, row-major:
//! entry `(i, j)`, `i ≥ j`, sits at `i(i+1)/2 + j`, `n(n+1)/2` numbers in all (4,560 for the
//! paper's 95-dimensional state). Appending a landmark appends three rows.
//!
//! **Update order** (the project's choice, used by every path): the visible, mapped landmarks
//! of a step are processed one at a time in slot order (the order in which they were first
//! mapped), and each landmark's `(r, a, e)` as three scalar updates in that order, each
//! linearised at the current estimate. A scalar update is
//! `b = P hᵀ`, `s = h b + σ²`, `x ← x + b ν / s`, `P ← P − b bᵀ / s`.

use super::orbit::{motion_jacobian, step_pose, POSE};
use super::params::{wrap, Params, Real};
use super::sensor::{jacobian_of, sight};

/// Offset of row `i` in the packed triangle.
#[inline]
pub fn row(i: usize) -> usize {
    i * (i + 1) / 2
}

/// Packed index of `(i, j)`, either order.
#[inline]
pub fn at(i: usize, j: usize) -> usize {
    if i >= j {
        row(i) + j
    } else {
        row(j) + i
    }
}

/// Numbers in a packed `n × n` triangle.
#[inline]
pub fn packed_len(n: usize) -> usize {
    n * (n + 1) / 2
}

/// State index of the first coordinate of landmark slot `slot`.
#[inline]
pub fn slot_base(slot: usize) -> usize {
    POSE + 3 * slot
}

/// `P ← F P Fᵀ + Q` with `F = I + g e_φᵀ` on the position rows (Eq. 30); only pose rows and
/// columns change. `g` is [`motion_jacobian`] at the heading before the step.
pub fn predict_cov<T: Real>(p: &mut [T], n: usize, g: [T; 3], q: &[T; 5]) {
    let p33 = p[row(3) + 3];
    // The position block first: it reads row φ before row φ changes.
    for i in 0..3 {
        for j in 0..=i {
            let upd = g[i] * p[at(3, j)] + g[j] * p[at(i, 3)] + g[i] * g[j] * p33;
            p[row(i) + j] = p[row(i) + j] + upd;
        }
    }
    // Rows φ, θ and the landmarks against the position columns.
    for i in 3..n {
        let pi3 = p[row(i) + 3];
        for j in 0..3 {
            p[row(i) + j] = p[row(i) + j] + g[j] * pi3;
        }
    }
    for (k, &qk) in q.iter().enumerate() {
        p[row(k) + k] = p[row(k) + k] + qk;
    }
}

/// The mean and covariance prediction of one step (MODEL.md §6).
pub fn predict<T: Real>(params: &Params<T>, x: &mut [T], p: &mut [T], omega: T) {
    let g = motion_jacobian(params, x[3]);
    step_pose(params, x, omega);
    predict_cov(p, x.len(), g, &params.q);
}

/// One scalar update with the sparse row `h` over the pose and landmark slot `base..base+3`.
/// `b` is scratch of length `n`. Returns the gain direction scale `ν / s` applied to the mean
/// when `x` is given.
#[inline]
pub fn scalar_update<T: Real>(p: &mut [T], n: usize, base: usize, h: &[T; 8], var: T, b: &mut [T], x: Option<(&mut [T], T)>) {
    let idx = [0, 1, 2, 3, 4, base, base + 1, base + 2];
    // b = P hᵀ, accumulated over the eight columns in order.
    b[..n].fill(T::zero());
    for (k, &c) in idx.iter().enumerate() {
        let hk = h[k];
        let rc = row(c);
        for (i, bi) in b[..c].iter_mut().enumerate() {
            *bi = hk.mul_add(p[rc + i], *bi);
        }
        for (i, bi) in b[c..n].iter_mut().enumerate() {
            *bi = hk.mul_add(p[row(c + i) + c], *bi);
        }
    }
    let mut s = T::zero();
    for (k, &c) in idx.iter().enumerate() {
        s = h[k].mul_add(b[c], s);
    }
    let s = s + var;
    let inv = T::one() / s;
    for i in 0..n {
        let ci = -(b[i] * inv);
        let r = row(i);
        for (pj, &bj) in p[r..=r + i].iter_mut().zip(&b[..=i]) {
            *pj = ci.mul_add(bj, *pj);
        }
    }
    if let Some((x, nu)) = x {
        let gain = nu * inv;
        for (xi, &bi) in x.iter_mut().zip(&b[..n]) {
            *xi = bi.mul_add(gain, *xi);
        }
    }
}

/// Updates the filter with measurement `z = (r, a, e)` of the landmark in `slot`: three scalar
/// updates, each linearised at the current estimate, azimuth innovation wrapped to `(−π, π]`.
pub fn update_landmark<T: Real>(params: &Params<T>, x: &mut [T], p: &mut [T], slot: usize, z: [T; 3], b: &mut [T]) {
    let n = x.len();
    let base = slot_base(slot);
    for c in 0..3 {
        let lm = [x[base], x[base + 1], x[base + 2]];
        let s = sight(params, x, lm);
        let h = jacobian_of(params, &s)[c];
        let zhat = s.z(x[4])[c];
        let nu = if c == 1 { wrap(z[c] - zhat) } else { z[c] - zhat };
        scalar_update(p, n, base, &h, params.r[c], b, Some((x, nu)));
    }
}

/// `trace(P)`, summed in index order.
pub fn trace<T: Real>(p: &[T], n: usize) -> T {
    let mut t = T::zero();
    for i in 0..n {
        t = t + p[row(i) + i];
    }
    t
}

/// Unpacks to a dense symmetric matrix (tests, NEES, Cholesky).
pub fn unpack(p: &[f64], n: usize) -> nalgebra::DMatrix<f64> {
    nalgebra::DMatrix::from_fn(n, n, |i, j| p[at(i, j)])
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{DMatrix, DVector};
    use rand::{Rng, SeedableRng};

    fn random_spd(n: usize, rng: &mut impl Rng) -> DMatrix<f64> {
        let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
        &a * a.transpose() + DMatrix::identity(n, n) * 0.5
    }

    fn pack(m: &DMatrix<f64>) -> Vec<f64> {
        let n = m.nrows();
        let mut v = vec![0.0; packed_len(n)];
        for i in 0..n {
            for j in 0..=i {
                v[row(i) + j] = m[(i, j)];
            }
        }
        v
    }

    /// The packed predict equals the dense `F P Fᵀ + Q`.
    #[test]
    fn packed_predict_equals_dense() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        let n = 14;
        let pm = random_spd(n, &mut rng);
        let g = [0.3, -0.2, 0.7];
        let q = [0.1, 0.2, 0.3, 0.4, 0.5];
        let mut f = DMatrix::identity(n, n);
        for i in 0..3 {
            f[(i, 3)] = g[i];
        }
        let mut qm = DMatrix::zeros(n, n);
        for k in 0..5 {
            qm[(k, k)] = q[k];
        }
        let dense = &f * &pm * f.transpose() + qm;
        let mut packed = pack(&pm);
        predict_cov(&mut packed, n, g, &q);
        assert!((unpack(&packed, n) - dense).amax() < 1e-12);
    }

    /// The packed scalar update equals the dense Kalman update for a sparse row.
    #[test]
    fn packed_update_equals_dense() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(4);
        let n = 17;
        let pm = random_spd(n, &mut rng);
        let base = 11;
        let h8: [f64; 8] = std::array::from_fn(|_| rng.random_range(-1.0..1.0));
        let mut h = DVector::zeros(n);
        for (k, &c) in [0, 1, 2, 3, 4, base, base + 1, base + 2].iter().enumerate() {
            h[c] = h8[k];
        }
        let var = 0.3;
        let nu = 0.7;
        let x0 = DVector::from_fn(n, |i, _| i as f64);
        let s = (h.transpose() * &pm * &h)[(0, 0)] + var;
        let k = &pm * &h / s;
        let dense_p = &pm - &k * k.transpose() * s;
        let dense_x = &x0 + &k * nu;
        let mut packed = pack(&pm);
        let mut x: Vec<f64> = x0.iter().copied().collect();
        let mut b = vec![0.0; n];
        scalar_update(&mut packed, n, base, &h8, var, &mut b, Some((&mut x, nu)));
        assert!((unpack(&packed, n) - dense_p).amax() < 1e-12);
        for i in 0..n {
            assert!((x[i] - dense_x[i]).abs() < 1e-12);
        }
    }
}
