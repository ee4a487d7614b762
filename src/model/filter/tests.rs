//! Tests of the packed filter kernels against dense nalgebra arithmetic.

use super::*;
use nalgebra::{DMatrix, DVector};
use rand::{Rng, SeedableRng};

fn random_spd(n: usize, rng: &mut impl Rng) -> DMatrix<f64> {
    let a = DMatrix::from_fn(n, n, |_, _| rng.random_range(-1.0..1.0));
    &a * a.transpose() + DMatrix::identity(n, n) * 0.5
}

/// `is_padded` says whether every row's width is a multiple of `PAD`, as the rows say.
#[test]
fn layouts_know_whether_they_are_padded() {
    for n in [0, 1, 5, 8, 9, 95, 305] {
        let rows = |l: &Layout| (0..n).all(|i| l.width(i).is_multiple_of(PAD));
        let (c, p) = (Layout::canonical(n), Layout::padded(n));
        assert_eq!(c.is_padded(), rows(&c), "canonical {n}");
        assert_eq!(c.is_padded(), n == 0, "canonical {n}");
        assert!(p.is_padded() && rows(&p), "padded {n}");
    }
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
    predict_cov(&mut packed, &Layout::canonical(n), g, &q);
    assert!((unpack(&packed, n) - dense).amax() < 1e-12);
}

/// The fused landmark update equals the dense joint Kalman update with `S = H P Hᵀ + R`.
#[test]
fn joint_update_equals_the_dense_kalman_update() {
    let mut rng = rand::rngs::StdRng::seed_from_u64(4);
    for n in [8usize, 17, 29] {
        let pm = random_spd(n, &mut rng);
        let base = n - 3;
        let h8: [[f64; 8]; 3] =
            std::array::from_fn(|_| std::array::from_fn(|_| rng.random_range(-1.0..1.0)));
        let mut hm = DMatrix::zeros(3, n);
        for c in 0..3 {
            for (k, &col) in [0, 1, 2, 3, 4, base, base + 1, base + 2].iter().enumerate() {
                hm[(c, col)] += h8[c][k];
            }
        }
        let var = [0.3, 0.2, 0.5];
        let nu = [0.7, -0.1, 0.4];
        let x0 = DVector::from_fn(n, |i, _| i as f64);
        let s =
            &hm * &pm * hm.transpose() + DMatrix::from_diagonal(&DVector::from_column_slice(&var));
        let k = &pm * hm.transpose() * s.clone().try_inverse().unwrap();
        let dense_p = &pm - &k * &s * k.transpose();
        let dense_x = &x0 + &k * DVector::from_column_slice(&nu);
        for layout in [Layout::canonical(n), Layout::padded(n)] {
            let mut packed = vec![0.0; layout.len()];
            layout.load(&pack(&pm), &mut packed);
            let mut x: Vec<f64> = x0.iter().copied().collect();
            let mut scratch = vec![0.0; landmark_scratch(&layout)];
            joint_update(
                &mut packed,
                &layout,
                base,
                &h8,
                &var,
                &mut scratch,
                Some((&mut x, nu)),
            );
            let got = DMatrix::from_fn(n, n, |i, j| packed[layout.at(i, j)]);
            assert!((got - &dense_p).amax() < 1e-12, "n = {n}, {layout:?}");
            for i in 0..n {
                assert!((x[i] - dense_x[i]).abs() < 1e-12);
            }
        }
    }
}

/// The update as first written (column by column, then row by row, no blocking, no
/// vector kernels): the operation order `shaders/filter.wgsl` mirrors.
fn reference_update<T: Real>(
    p: &mut [T],
    layout: &Layout,
    base: usize,
    h: &[[T; 8]; 3],
    var: &[T; 3],
    x: &mut [T],
    nu: [T; 3],
) {
    let n = layout.n();
    let idx = [0, 1, 2, 3, 4, base, base + 1, base + 2];
    let cols: Vec<Vec<T>> = idx
        .iter()
        .map(|&c| (0..n).map(|i| p[layout.at(i, c)]).collect())
        .collect();
    let mut nu = nu;
    let mut b = vec![vec![T::zero(); n]; 3];
    let mut s = [T::zero(); 3];
    for c in 0..3 {
        let mut bc = vec![T::zero(); n];
        for k in 0..8 {
            for i in 0..n {
                bc[i] = h[c][k].mul_add(cols[k][i], bc[i]);
            }
        }
        for l in 0..c {
            let coef = dot8(&h[c], &idx, &b[l]) / s[l];
            for i in 0..n {
                bc[i] = (-coef).mul_add(b[l][i], bc[i]);
            }
            nu[c] = (-coef).mul_add(nu[l], nu[c]);
        }
        s[c] = dot8(&h[c], &idx, &bc) + var[c];
        b[c] = bc;
    }
    let inv = s.map(|v| T::one() / v);
    for i in 0..n {
        let cf = [
            -(b[0][i] * inv[0]),
            -(b[1][i] * inv[1]),
            -(b[2][i] * inv[2]),
        ];
        for j in 0..=i {
            let e = &mut p[layout.at(i, j)];
            *e = cf[2].mul_add(b[2][j], cf[1].mul_add(b[1][j], cf[0].mul_add(b[0][j], *e)));
        }
    }
    for c in 0..3 {
        let gain = nu[c] * inv[c];
        for i in 0..n {
            x[i] = b[c][i].mul_add(gain, x[i]);
        }
    }
}

fn same_bits_as_reference<T: Real>(of: impl Fn(f64) -> T) {
    let mut rng = rand::rngs::StdRng::seed_from_u64(5);
    for n in [8usize, 11, 20, 29, 65, 95] {
        let pm = random_spd(n, &mut rng);
        let canonical: Vec<T> = pack(&pm).into_iter().map(&of).collect();
        let h: [[T; 8]; 3] =
            std::array::from_fn(|_| std::array::from_fn(|_| of(rng.random_range(-1.0..1.0))));
        let var = [of(0.3), of(0.2), of(0.5)];
        let nu = [of(0.7), of(-0.1), of(0.4)];
        let slots = (n - POSE) / 3;
        for base in [0, slots / 2, slots - 1].map(slot_base) {
            for layout in [Layout::canonical(n), Layout::padded(n)] {
                let mut fast = crate::model::kernel::Aligned::zeroed(layout.len());
                layout.load(&canonical, &mut fast);
                let mut slow = fast.to_vec();
                let mut x_fast: Vec<T> = (0..n).map(|i| of(i as f64)).collect();
                let mut x_slow = x_fast.clone();
                let mut scratch = vec![T::zero(); landmark_scratch(&layout)];
                joint_update(
                    &mut fast,
                    &layout,
                    base,
                    &h,
                    &var,
                    &mut scratch,
                    Some((&mut x_fast, nu)),
                );
                reference_update(&mut slow, &layout, base, &h, &var, &mut x_slow, nu);
                for i in 0..n {
                    for j in 0..=i {
                        let (a, b) = (fast[layout.at(i, j)], slow[layout.at(i, j)]);
                        assert!(
                            a.f64().to_bits() == b.f64().to_bits(),
                            "P({i},{j}), n {n}, base {base}"
                        );
                    }
                }
                assert_eq!(x_fast, x_slow, "mean, n {n}, base {base}");
            }
        }
    }
}

/// Blocking and the vector kernels change no bit of the update, in either precision:
/// the `f32` instance stays the mirror of the shader.
#[test]
fn blocked_update_has_the_reference_bits() {
    same_bits_as_reference::<f64>(|v| v);
    same_bits_as_reference::<f32>(|v| v as f32);
}
