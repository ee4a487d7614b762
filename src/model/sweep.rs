//! The blocked update's lazy sweep for `f64` with AVX2 and FMA ([`super::blocked`], the module
//! docs' paragraph on the lazy schedule): landmark `K`'s one pass over the rows, eight rows at
//! a time in two `ymm` registers per column.
//!
//! Per row `i` (for `K = 0` the steps are absent):
//! - each pose column `m < 5`: `e = P(i, m)` at `K = 0` (from the covariance), else the
//!   panel's, then landmark `K − 1`'s step `e ← fma(c₂, u₂, fma(c₁, u₁, fma(c₀, u₀, e)))`,
//!   stored back in the panel;
//! - each of the landmark's columns `sc = base + r`: `e = P(i, sc)` from the covariance, then
//!   the steps of landmarks `j = 0 … K − 1` in order;
//! - the projection `b_c[i] = fma(h_c7, e_7, … fma(h_c0, e_0, 0))` over the five and three
//!   values.
//!
//! Each step is computed for the *stored* entry `(q, j) = (max(i, sc), min(i, sc))` of the
//! pass, with `c_c = c_c[q]` and `u_c = b_c[j]`: below the column's diagonal (`i ≥ sc`) the
//! coefficients vary with the row and the gains are the column's scalars, above it the other way
//! round. A chunk of eight rows is *above* (every landmark column above the rows, the pose's
//! below), *below* (all below), or *mixed*, where each lane picks its operands by a blend (the
//! chunk of rows 0-7 and the one or two around `base`). The covariance is read below the
//! diagonal by four-wide loads of eight rows and a transpose, above it as row `sc`'s run of
//! entries `i … i + 8`, and entry by entry in mixed chunks; rows at or past `n` read zeros,
//! and their lanes (the padding of the panel and of the gains) are never used.

#[cfg(target_arch = "x86_64")]
use std::arch::x86_64::*;

use super::filter::Layout;
use super::orbit::POSE;

/// The operands of landmark `K`'s sweep (the block's `K`-th, counting from 0): the vectors are
/// indexed by the state row and at least as long as the rows swept.
pub struct Rows<'a, T, const K: usize> {
    /// The landmark's `H` rows (pose, then its three columns).
    pub h: &'a [[T; 8]; 3],
    /// The landmark's first state column.
    pub base: usize,
    /// The gains `b_j[c]` of landmarks `j < K`.
    pub bj: &'a [[&'a [T]; 3]; K],
    /// The coefficients `c_j[c]` of landmarks `j < K`.
    pub cj: &'a [[&'a [T]; 3]; K],
    /// Per pose column `m`: `b_{K−1}[c][m]` (zeros at `K = 0`).
    pub pu: &'a [[T; 3]; POSE],
    /// Per pose column `m`: `c_{K−1}[c][m]` (zeros at `K = 0`).
    pub pq: &'a [[T; 3]; POSE],
    /// Per landmark `j < K` and column `base + r`: `b_j[c][base + r]`.
    pub lu: &'a [[[T; 3]; 3]; K],
    /// Per landmark `j < K` and column `base + r`: `c_j[c][base + r]`.
    pub lc: &'a [[[T; 3]; 3]; K],
    /// The covariance, stored in `layout`.
    pub p: &'a [T],
    /// The covariance's layout.
    pub layout: &'a Layout,
}

/// Landmark `K`'s sweep over rows `0 … end` (see the module docs): the pose's panel columns
/// `pc` updated (at `K = 0` filled), the projections into `o`. Panics unless `end` is a
/// multiple of 8 and at least `n`, the landmark's columns lie in the state, `p` holds the
/// layout, and every vector has `end` entries or more.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub unsafe fn rows_f64<const K: usize>(
    a: &Rows<'_, f64, K>,
    pc: &mut [&mut [f64]; POSE],
    o: &mut [&mut [f64]; 3],
    end: usize,
) {
    let (n, starts) = (a.layout.n(), a.layout.starts());
    assert!(
        end.is_multiple_of(8)
            && end >= n
            && a.base >= POSE
            && a.base + 3 <= n
            && starts[n] <= a.p.len()
            && pc.iter().all(|v| v.len() >= end)
            && o.iter().all(|v| v.len() >= end)
            && a.bj
                .iter()
                .chain(a.cj.iter())
                .all(|s| s.iter().all(|v| v.len() >= end)),
        "the sweep's operands"
    );
    let mut i = 0;
    while i < end {
        // SAFETY: AVX2 and FMA (this function's); rows i … i + 8 ≤ end lie in every vector
        // (checked above).
        unsafe {
            if i >= 8 && i + 8 <= a.base {
                chunk::<K, ABOVE>(a, pc, o, i, n);
            } else if i >= 8 && i >= a.base + 3 {
                chunk::<K, BELOW>(a, pc, o, i, n);
            } else {
                chunk::<K, MIXED>(a, pc, o, i, n);
            }
        }
        i += 8;
    }
}

/// The forms of a chunk of rows ([`chunk`]).
const MIXED: u8 = 0;
const ABOVE: u8 = 1;
const BELOW: u8 = 2;

/// Rows `i … i + 8` in the form `F` (the module docs): [`ABOVE`] has the landmark's columns
/// above every row and the pose's below (`8 ≤ i`, `i + 8 ≤ base`), [`BELOW`] all below
/// (`8 ≤ i`, `base + 3 ≤ i`), [`MIXED`] chooses per lane.
///
/// # Safety
/// AVX2 and FMA; rows `i … i + 8` inside every vector (the panel's, the gains', the
/// coefficients', the outputs': read and written unchecked). The reads of `p` are checked; the
/// form's conditions keep them inside a row of the layout, since each row `q` is wider than
/// `q`: below the diagonal the four-wide loads of a row `q ≥ c0 + 3` at `c0`, above it row
/// `base + r`'s entries `i … i + 8 ≤ base`.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
#[inline]
unsafe fn chunk<const K: usize, const F: u8>(
    a: &Rows<'_, f64, K>,
    pc: &mut [&mut [f64]; POSE],
    o: &mut [&mut [f64]; 3],
    i: usize,
    n: usize,
) {
    let cov = Cov {
        p: a.p,
        starts: a.layout.starts(),
        n,
        i,
    };
    // The projection's three accumulators, and first the pose's five columns: landmark
    // `K − 1`'s step on the panel's values, or at `K = 0` the covariance's values; both stored.
    let mut acc = [[_mm256_setzero_pd(); 2]; 3];
    if K > 0 {
        let ck: [[__m256d; 2]; 3] = std::array::from_fn(|c| load8(a.cj[K - 1][c], i));
        let bk: [[__m256d; 2]; 3] = std::array::from_fn(|c| load8(a.bj[K - 1][c], i));
        for (m, col) in pc.iter_mut().enumerate() {
            let mut e = load8(col, i);
            let mask = below(i, m);
            for c in 0..3 {
                let u = _mm256_set1_pd(a.pu[m][c]);
                let q = _mm256_set1_pd(a.pq[m][c]);
                for (x, ex) in e.iter_mut().enumerate() {
                    *ex = if F == MIXED {
                        let cq = _mm256_blendv_pd(q, ck[c][x], mask[x]);
                        let bu = _mm256_blendv_pd(bk[c][x], u, mask[x]);
                        _mm256_fmadd_pd(cq, bu, *ex)
                    } else {
                        _mm256_fmadd_pd(ck[c][x], u, *ex)
                    };
                }
            }
            store8(col, i, e);
            project(&mut acc, a.h, m, e);
        }
    } else {
        let four = if F == MIXED {
            None
        } else {
            Some(cov.columns4(0))
        };
        for (m, col) in pc.iter_mut().enumerate() {
            let e = match four {
                Some(four) if m < 4 => four[m],
                Some(_) => cov.columns4(1)[3],
                None => cov.column(m),
            };
            store8(col, i, e);
            project(&mut acc, a.h, m, e);
        }
    }
    // The landmark's three columns, from the covariance, with the steps of landmarks `0 … K − 1`.
    let mut e: [[__m256d; 2]; 3] = match F {
        ABOVE => std::array::from_fn(|r| cov.row_run(a.base + r)),
        BELOW => {
            let four = cov.columns4(a.base);
            [four[0], four[1], four[2]]
        }
        _ => std::array::from_fn(|r| cov.column(a.base + r)),
    };
    let masks: [[__m256d; 2]; 3] = std::array::from_fn(|r| below(i, a.base + r));
    for j in 0..K {
        for c in 0..3 {
            let (cv, bv) = (load8(a.cj[j][c], i), load8(a.bj[j][c], i));
            for (r, er) in e.iter_mut().enumerate() {
                let u = _mm256_set1_pd(a.lu[j][r][c]);
                let q = _mm256_set1_pd(a.lc[j][r][c]);
                for (x, ex) in er.iter_mut().enumerate() {
                    *ex = match F {
                        BELOW => _mm256_fmadd_pd(cv[x], u, *ex),
                        ABOVE => _mm256_fmadd_pd(q, bv[x], *ex),
                        _ => {
                            let cq = _mm256_blendv_pd(q, cv[x], masks[r][x]);
                            let bu = _mm256_blendv_pd(bv[x], u, masks[r][x]);
                            _mm256_fmadd_pd(cq, bu, *ex)
                        }
                    };
                }
            }
        }
    }
    // The projection's last three terms.
    for (r, &er) in e.iter().enumerate() {
        project(&mut acc, a.h, POSE + r, er);
    }
    for (oc, ac) in o.iter_mut().zip(acc) {
        store8(oc, i, ac);
    }
}

/// Rows `i … i + 8` of `s`.
///
/// # Safety
/// AVX; `i + 8 ≤ s.len()`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn load8(s: &[f64], i: usize) -> [__m256d; 2] {
    let q = s.as_ptr().add(i);
    [_mm256_loadu_pd(q), _mm256_loadu_pd(q.add(4))]
}

/// Stores rows `i … i + 8` of `s`.
///
/// # Safety
/// AVX; `i + 8 ≤ s.len()`.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn store8(s: &mut [f64], i: usize, v: [__m256d; 2]) {
    let q = s.as_mut_ptr().add(i);
    _mm256_storeu_pd(q, v[0]);
    _mm256_storeu_pd(q.add(4), v[1]);
}

/// The lanes of rows `i … i + 8` at or below column `sc`'s diagonal (`row ≥ sc`).
///
/// # Safety
/// AVX.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn below(i: usize, sc: usize) -> [__m256d; 2] {
    let s = _mm256_set1_pd(sc as f64);
    let r0 = _mm256_setr_pd(i as f64, (i + 1) as f64, (i + 2) as f64, (i + 3) as f64);
    let r1 = _mm256_add_pd(r0, _mm256_set1_pd(4.0));
    [
        _mm256_cmp_pd::<_CMP_GE_OQ>(r0, s),
        _mm256_cmp_pd::<_CMP_GE_OQ>(r1, s),
    ]
}

/// The projection's term `t` for rows `i … i + 8`: `acc_c ← fma(h_c[t], e, acc_c)`.
///
/// # Safety
/// AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn project(acc: &mut [[__m256d; 2]; 3], h: &[[f64; 8]; 3], t: usize, e: [__m256d; 2]) {
    for (ac, hc) in acc.iter_mut().zip(h) {
        let hh = _mm256_set1_pd(hc[t]);
        for (v, ex) in ac.iter_mut().zip(e) {
            *v = _mm256_fmadd_pd(hh, ex, *v);
        }
    }
}

/// The covariance's reads for the chunk of rows `i … i + 8` (rows at or past `n` read 0).
#[cfg(target_arch = "x86_64")]
struct Cov<'a> {
    p: &'a [f64],
    starts: &'a [usize],
    n: usize,
    i: usize,
}

#[cfg(target_arch = "x86_64")]
impl Cov<'_> {
    /// Entry `(q, j)`, either order.
    #[inline(always)]
    fn at(&self, q: usize, j: usize) -> f64 {
        let (q, j) = if q >= j { (q, j) } else { (j, q) };
        if q < self.n {
            self.p[self.starts[q] + j]
        } else {
            0.0
        }
    }

    /// Column `sc`, entry by entry.
    ///
    /// # Safety
    /// AVX.
    #[inline(always)]
    unsafe fn column(&self, sc: usize) -> [__m256d; 2] {
        let v = |l: usize| self.at(self.i + l, sc);
        [
            _mm256_setr_pd(v(0), v(1), v(2), v(3)),
            _mm256_setr_pd(v(4), v(5), v(6), v(7)),
        ]
    }

    /// Row `q`'s entries `i … i + 8`, i.e. column `q` above its diagonal. Panics unless row `q`
    /// holds them (it does where `q < n` and `i + 8 ≤ q`: the row is wider than `q`).
    ///
    /// # Safety
    /// AVX.
    #[inline(always)]
    unsafe fn row_run(&self, q: usize) -> [__m256d; 2] {
        let s = self.starts[q] + self.i;
        load8(&self.p[s..s + 8], 0)
    }

    /// Columns `c0 … c0 + 3`, from four-wide loads of each row and two 4 × 4 transposes.
    /// Panics unless each row `q < n` of the chunk holds them (it does where `c0 + 3 ≤ i`: the
    /// row is wider than `q ≥ c0 + 3`).
    ///
    /// # Safety
    /// AVX.
    #[inline(always)]
    unsafe fn columns4(&self, c0: usize) -> [[__m256d; 2]; 4] {
        // (No closures here: a closure would not be compiled for AVX.)
        let mut r = [_mm256_setzero_pd(); 8];
        for (l, rl) in r.iter_mut().enumerate() {
            let q = self.i + l;
            if q < self.n {
                let s = self.starts[q] + c0;
                *rl = _mm256_loadu_pd(self.p[s..s + 4].as_ptr());
            }
        }
        let lo = transpose4(r[0], r[1], r[2], r[3]);
        let hi = transpose4(r[4], r[5], r[6], r[7]);
        [
            [lo[0], hi[0]],
            [lo[1], hi[1]],
            [lo[2], hi[2]],
            [lo[3], hi[3]],
        ]
    }
}

/// The columns of the 4 × 4 matrix whose rows are `r0 … r3`.
///
/// # Safety
/// AVX.
#[cfg(target_arch = "x86_64")]
#[inline(always)]
unsafe fn transpose4(r0: __m256d, r1: __m256d, r2: __m256d, r3: __m256d) -> [__m256d; 4] {
    let (t0, t1) = (_mm256_unpacklo_pd(r0, r1), _mm256_unpackhi_pd(r0, r1));
    let (t2, t3) = (_mm256_unpacklo_pd(r2, r3), _mm256_unpackhi_pd(r2, r3));
    [
        _mm256_permute2f128_pd::<0x20>(t0, t2),
        _mm256_permute2f128_pd::<0x20>(t1, t3),
        _mm256_permute2f128_pd::<0x31>(t0, t2),
        _mm256_permute2f128_pd::<0x31>(t1, t3),
    ]
}
