//! The column vectors of one vector projection block ([`super::Kernels::project_block`]): the
//! pose's and the landmark's entries of up to eight rows, loaded and transposed in registers.

use super::Landmark;

/// The 8 column vectors of one AVX-512 projection block (checked by the caller): the pose
/// entries of the block's rows (masked loads of 5 lanes) transposed in registers, and the
/// landmark's entries the same way when they lie in the rows.
///
/// # Safety
/// The CPU must have AVX-512F.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx512f")]
pub(super) unsafe fn columns_f64(
    p: &[f64],
    (r0, width, rows): (usize, usize, usize),
    lm: Landmark<'_, f64>,
) -> [std::arch::x86_64::__m512d; 8] {
    use std::arch::x86_64::*;
    // Lanes `0..lanes` of the block's rows from entry `at` on, transposed: vector `k` holds
    // entry `at + k` of row `q` in lane `q`.
    let columns = |at: usize, lanes: u8| -> [__m512d; 5] {
        let ix = |v: [i64; 8]| _mm512_set_epi64(v[7], v[6], v[5], v[4], v[3], v[2], v[1], v[0]);
        let r: [__m512d; 8] = std::array::from_fn(|q| {
            if q < rows {
                _mm512_maskz_loadu_pd(lanes, p.as_ptr().add(r0 + q * width + at))
            } else {
                _mm512_setzero_pd()
            }
        });
        // Pairs of rows, then quadruples, then all eight.
        let a: [__m512d; 4] = std::array::from_fn(|j| _mm512_unpacklo_pd(r[2 * j], r[2 * j + 1]));
        let b: [__m512d; 4] = std::array::from_fn(|j| _mm512_unpackhi_pd(r[2 * j], r[2 * j + 1]));
        let (lo, hi) = (
            ix([0, 1, 8, 9, 4, 5, 12, 13]),
            ix([2, 3, 10, 11, 6, 7, 14, 15]),
        );
        let e = [0, 2].map(|j| _mm512_permutex2var_pd(a[j], lo, a[j + 1])); // k = 0, 4
        let f = [0, 2].map(|j| _mm512_permutex2var_pd(a[j], hi, a[j + 1])); // k = 2
        let g = [0, 2].map(|j| _mm512_permutex2var_pd(b[j], lo, b[j + 1])); // k = 1
        let hh = [0, 2].map(|j| _mm512_permutex2var_pd(b[j], hi, b[j + 1])); // k = 3
        let (first, second) = (
            ix([0, 1, 2, 3, 8, 9, 10, 11]),
            ix([4, 5, 6, 7, 12, 13, 14, 15]),
        );
        [
            _mm512_permutex2var_pd(e[0], first, e[1]),
            _mm512_permutex2var_pd(g[0], first, g[1]),
            _mm512_permutex2var_pd(f[0], first, f[1]),
            _mm512_permutex2var_pd(hh[0], first, hh[1]),
            _mm512_permutex2var_pd(e[0], second, e[1]),
        ]
    };
    let pose = columns(0, 0x1f);
    let landmark = match lm {
        Landmark::InRows(base) => {
            let c = columns(base, 0x07);
            [c[0], c[1], c[2]]
        }
        Landmark::Given(cols) => {
            let live = ((1u32 << rows) - 1) as u8;
            cols.map(|c| _mm512_maskz_loadu_pd(live, c.as_ptr()))
        }
    };
    [
        pose[0],
        pose[1],
        pose[2],
        pose[3],
        pose[4],
        landmark[0],
        landmark[1],
        landmark[2],
    ]
}

/// The 8 column vectors of one AVX2 projection block (checked by the caller): the pose
/// entries of the block's rows (masked loads of 5 lanes) transposed in registers, and the
/// landmark's entries the same way when they lie in the rows.
///
/// # Safety
/// The CPU must have AVX2 and FMA.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2,fma")]
pub(super) unsafe fn columns_f32(
    p: &[f32],
    (r0, width, rows): (usize, usize, usize),
    lm: Landmark<'_, f32>,
) -> [std::arch::x86_64::__m256; 8] {
    use std::arch::x86_64::*;
    let lanes = |n: usize| {
        let lane = _mm256_set_epi32(7, 6, 5, 4, 3, 2, 1, 0);
        _mm256_cmpgt_epi32(_mm256_set1_epi32(n as i32), lane)
    };
    // Lanes `0..n` of the block's rows from entry `at` on, transposed: vector `k` holds entry
    // `at + k` of row `q` in lane `q`.
    let columns = |at: usize, n: usize| -> [__m256; 5] {
        let mask = lanes(n);
        let r: [__m256; 8] = std::array::from_fn(|q| {
            if q < rows {
                _mm256_maskload_ps(p.as_ptr().add(r0 + q * width + at), mask)
            } else {
                _mm256_setzero_ps()
            }
        });
        let t: [__m256; 8] = std::array::from_fn(|j| {
            let (x, y) = (r[2 * (j / 2)], r[2 * (j / 2) + 1]);
            if j % 2 == 0 {
                _mm256_unpacklo_ps(x, y)
            } else {
                _mm256_unpackhi_ps(x, y)
            }
        });
        // s[4m + k]: entries k (lanes 0-3) and k + 4 (lanes 4-7) of rows 4m..4m + 4.
        let s: [__m256; 8] = std::array::from_fn(|j| {
            let (m, k) = (j / 4, j % 4);
            let (x, y) = (t[4 * m + k / 2], t[4 * m + 2 + k / 2]);
            if k % 2 == 0 {
                _mm256_shuffle_ps::<0x44>(x, y)
            } else {
                _mm256_shuffle_ps::<0xee>(x, y)
            }
        });
        [
            _mm256_permute2f128_ps::<0x20>(s[0], s[4]),
            _mm256_permute2f128_ps::<0x20>(s[1], s[5]),
            _mm256_permute2f128_ps::<0x20>(s[2], s[6]),
            _mm256_permute2f128_ps::<0x20>(s[3], s[7]),
            _mm256_permute2f128_ps::<0x31>(s[0], s[4]),
        ]
    };
    let pose = columns(0, 5);
    let landmark = match lm {
        Landmark::InRows(base) => {
            let c = columns(base, 3);
            [c[0], c[1], c[2]]
        }
        Landmark::Given(cols) => {
            let live = lanes(rows);
            cols.map(|c| _mm256_maskload_ps(c.as_ptr(), live))
        }
    };
    [
        pose[0],
        pose[1],
        pose[2],
        pose[3],
        pose[4],
        landmark[0],
        landmark[1],
        landmark[2],
    ]
}
