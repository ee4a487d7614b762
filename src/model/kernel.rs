//! The two inner loops of every TCM rollout, and the cache-line-aligned buffers they run on:
//! the projection `b_c = P h_cᵀ` of a landmark update from the 8 gathered columns of `P`, and
//! its rank-3 pass over a block of rows of the covariance (see
//! [`super::filter::landmark_update`]).
//!
//! Per entry the arithmetic is fixed:
//! - projection: `b_c[i] = fma(h_c7, col_7[i], … fma(h_c0, col_0[i], 0))`;
//! - rank-3 pass: every entry `p` of a row `q` gets `p ← c₂ u₂ + (c₁ u₁ + (c₀ u₀ + p))`, three
//!   fused multiply-adds in that order, with `c = c[q]` and `u_k` the gain vectors at the
//!   entry's column.
//!
//! The portable versions ([`project_portable`], [`rank3_block_portable`]) and the vector
//! versions (8 lanes: AVX-512 for `f64`, AVX2 with FMA for `f32`, chosen at compile time from
//! the target's features) do the same correctly rounded operations per entry, so they give
//! identical bits (`tests::vector_kernels_equal_portable_bit_for_bit`); only the order in which
//! entries are visited differs. The vector rank-3 pass loads each chunk of the gain vectors
//! once for up to eight rows of the same width (a group of the padded layout), so a row chunk
//! costs one load and one store of `P` beside its three FMAs.

use std::ops::{Deref, DerefMut};

use num_traits::Float;

/// Rows handled together by one block: the rows of the padded layout that share a width.
pub const BLOCK_ROWS: usize = 8;

/// The inner loops, in the best version this build has for the type.
pub trait Kernels: Copy {
    /// `out[c·out_stride + i] = Σ_k h[c][k] cols[k·stride + i]` for `c < 3`, `i < rows`, as
    /// the chain of fused multiply-adds of the module docs.
    fn project(
        cols: &[Self],
        stride: usize,
        rows: usize,
        h: &[[Self; 8]; 3],
        out: &mut [Self],
        out_stride: usize,
    );
    /// The rank-3 pass over `c.len()` (at most [`BLOCK_ROWS`]) consecutive rows of width
    /// `width` stored back to back in `rows`, against the gain vectors `u` (each at least
    /// `width` long).
    fn rank3_block(rows: &mut [Self], width: usize, c: &[[Self; 3]], u: [&[Self]; 3]);
}

fn check_project<T>(cols: &[T], stride: usize, rows: usize, out: &[T], out_stride: usize) {
    assert!(
        rows <= stride && rows <= out_stride,
        "rows past the column stride"
    );
    assert!(
        cols.len() >= 7 * stride + rows,
        "8 columns of {rows} at stride {stride}"
    );
    assert!(
        out.len() >= 2 * out_stride + rows,
        "3 outputs of {rows} at {out_stride}"
    );
}

fn check_block<T>(rows: &[T], width: usize, c: &[[T; 3]], u: &[&[T]; 3]) {
    assert!(c.len() <= BLOCK_ROWS, "at most {BLOCK_ROWS} rows per block");
    assert_eq!(
        rows.len(),
        c.len() * width,
        "block of {} rows of {width}",
        c.len()
    );
    assert!(
        u.iter().all(|v| v.len() >= width),
        "gain vectors shorter than the row"
    );
}

/// The portable projection over rows `from..rows` (the vector versions finish with it).
fn project_rows<T: Float>(
    cols: &[T],
    stride: usize,
    (from, rows): (usize, usize),
    h: &[[T; 8]; 3],
    out: &mut [T],
    out_stride: usize,
) {
    for i in from..rows {
        for (c, hc) in h.iter().enumerate() {
            let mut acc = T::zero();
            for (k, &hk) in hc.iter().enumerate() {
                acc = hk.mul_add(cols[k * stride + i], acc);
            }
            out[c * out_stride + i] = acc;
        }
    }
}

/// The portable projection.
pub fn project_portable<T: Float>(
    cols: &[T],
    stride: usize,
    rows: usize,
    h: &[[T; 8]; 3],
    out: &mut [T],
    out_stride: usize,
) {
    check_project(cols, stride, rows, out, out_stride);
    project_rows(cols, stride, (0, rows), h, out, out_stride);
}

/// The portable pass over columns `from..width` of every row (the vector versions finish
/// with it).
fn rank3_cols<T: Float>(rows: &mut [T], width: usize, from: usize, c: &[[T; 3]], u: [&[T]; 3]) {
    for (q, cq) in c.iter().enumerate() {
        for j in from..width {
            let p = &mut rows[q * width + j];
            *p = cq[2].mul_add(u[2][j], cq[1].mul_add(u[1][j], cq[0].mul_add(u[0][j], *p)));
        }
    }
}

/// The portable rank-3 pass, entry by entry, row by row.
pub fn rank3_block_portable<T: Float>(rows: &mut [T], width: usize, c: &[[T; 3]], u: [&[T]; 3]) {
    check_block(rows, width, c, &u);
    rank3_cols(rows, width, 0, c, u);
}

/// The 8-lane vector kernels for one precision. `$ok` is whether the build enables the
/// instructions; without them the type gets the portable kernels.
macro_rules! vector_kernels {
    ($t:ty, $ok:meta, $m:ident, $v:ident, $load:ident, $store:ident, $set1:ident, $zero:ident, $fma:ident) => {
        #[cfg($ok)]
        impl Kernels for $t {
            fn project(
                cols: &[$t],
                stride: usize,
                rows: usize,
                h: &[[$t; 8]; 3],
                out: &mut [$t],
                out_stride: usize,
            ) {
                check_project(cols, stride, rows, out, out_stride);
                let full = rows / 8 * 8;
                $m::project(cols, stride, full, h, out, out_stride);
                project_rows(cols, stride, (full, rows), h, out, out_stride);
            }

            fn rank3_block(rows: &mut [$t], width: usize, c: &[[$t; 3]], u: [&[$t]; 3]) {
                check_block(rows, width, c, &u);
                let full = width / 8 * 8;
                if c.len() == BLOCK_ROWS {
                    $m::block::<BLOCK_ROWS>(rows, width, full, c, u);
                } else {
                    for (q, cq) in c.iter().enumerate() {
                        let row = &mut rows[q * width..(q + 1) * width];
                        $m::block::<1>(row, width, full, &[*cq], u);
                    }
                }
                rank3_cols(rows, width, full, c, u);
            }
        }

        #[cfg(not($ok))]
        impl Kernels for $t {
            fn project(
                cols: &[$t],
                stride: usize,
                rows: usize,
                h: &[[$t; 8]; 3],
                out: &mut [$t],
                out_stride: usize,
            ) {
                project_portable(cols, stride, rows, h, out, out_stride);
            }

            fn rank3_block(rows: &mut [$t], width: usize, c: &[[$t; 3]], u: [&[$t]; 3]) {
                rank3_block_portable(rows, width, c, u);
            }
        }

        #[cfg($ok)]
        mod $m {
            #[cfg(target_arch = "x86_64")]
            use std::arch::x86_64::{$fma, $load, $set1, $store, $v, $zero};

            /// Rows `0..full` (a multiple of 8; the callers' checks bound every access).
            #[inline(always)]
            pub fn project(
                cols: &[$t],
                stride: usize,
                full: usize,
                h: &[[$t; 8]; 3],
                out: &mut [$t],
                out_stride: usize,
            ) {
                assert!(full % 8 == 0 && full <= stride && full <= out_stride);
                assert!(cols.len() >= 7 * stride + full && out.len() >= 2 * out_stride + full);
                // SAFETY: the build enables the instructions (cfg above).
                let hv: [[$v; 8]; 3] = std::array::from_fn(|c| h[c].map(|x| unsafe { $set1(x) }));
                let (src, dst) = (cols.as_ptr(), out.as_mut_ptr());
                for i in (0..full).step_by(8) {
                    // SAFETY: k·stride + i + 8 ≤ 7·stride + full ≤ cols.len() and
                    // c·out_stride + i + 8 ≤ 2·out_stride + full ≤ out.len() (asserted).
                    unsafe {
                        let v: [$v; 8] = std::array::from_fn(|k| $load(src.add(k * stride + i)));
                        for (c, hc) in hv.iter().enumerate() {
                            let mut acc = $zero();
                            for (hk, vk) in hc.iter().zip(&v) {
                                acc = $fma(*hk, *vk, acc);
                            }
                            $store(dst.add(c * out_stride + i), acc);
                        }
                    }
                }
            }

            /// `M` rows (`c.len() == M`), columns `0..full` (a multiple of 8 not past the
            /// width); `rows.len() == M·width` and `u[k].len() ≥ width`.
            #[inline(always)]
            pub fn block<const M: usize>(
                rows: &mut [$t],
                width: usize,
                full: usize,
                c: &[[$t; 3]],
                u: [&[$t]; 3],
            ) {
                assert!(c.len() == M && rows.len() == M * width && full % 8 == 0);
                assert!(full <= width && u.iter().all(|v| v.len() >= width));
                // SAFETY: the build enables the instructions (cfg above).
                let cv: [[$v; 3]; M] = std::array::from_fn(|q| c[q].map(|x| unsafe { $set1(x) }));
                let base = rows.as_mut_ptr();
                for j in (0..full).step_by(8) {
                    // SAFETY: j + 8 ≤ full ≤ width ≤ u[k].len(), and q·width + j + 8 ≤
                    // M·width = rows.len() (asserted), so every access is in bounds.
                    unsafe {
                        let a = $load(u[0].as_ptr().add(j));
                        let b = $load(u[1].as_ptr().add(j));
                        let d = $load(u[2].as_ptr().add(j));
                        for (q, cq) in cv.iter().enumerate() {
                            let at = base.add(q * width + j);
                            let mut p = $load(at);
                            p = $fma(cq[0], a, p);
                            p = $fma(cq[1], b, p);
                            p = $fma(cq[2], d, p);
                            $store(at, p);
                        }
                    }
                }
            }
        }
    };
}

vector_kernels!(
    f64,
    all(target_arch = "x86_64", target_feature = "avx512f"),
    avx512,
    __m512d,
    _mm512_loadu_pd,
    _mm512_storeu_pd,
    _mm512_set1_pd,
    _mm512_setzero_pd,
    _mm512_fmadd_pd
);

vector_kernels!(
    f32,
    all(
        target_arch = "x86_64",
        target_feature = "avx2",
        target_feature = "fma"
    ),
    avx2,
    __m256,
    _mm256_loadu_ps,
    _mm256_storeu_ps,
    _mm256_set1_ps,
    _mm256_setzero_ps,
    _mm256_fmadd_ps
);

/// Bytes of the alignment [`Aligned`] gives: one cache line, one AVX-512 vector.
pub const ALIGN: usize = 64;

/// A zero-initialised buffer of `T` whose first element sits on an [`ALIGN`]-byte boundary,
/// so that the padded covariance rows and the gain vectors (whole multiples of 8 numbers)
/// start on cache lines: an unaligned 64-byte vector load touches two lines.
#[derive(Debug)]
pub struct Aligned<T> {
    buf: Vec<T>,
    off: usize,
    len: usize,
}

impl<T: Copy + num_traits::Zero> Aligned<T> {
    /// `len` zeros.
    pub fn zeroed(len: usize) -> Self {
        let size = std::mem::size_of::<T>().max(1);
        let buf = vec![T::zero(); len + ALIGN / size];
        let misalign = buf.as_ptr() as usize % ALIGN;
        let off = if misalign == 0 {
            0
        } else {
            (ALIGN - misalign) / size
        };
        Aligned { buf, off, len }
    }
}

impl<T> Deref for Aligned<T> {
    type Target = [T];
    fn deref(&self) -> &[T] {
        &self.buf[self.off..self.off + self.len]
    }
}

impl<T> DerefMut for Aligned<T> {
    fn deref_mut(&mut self) -> &mut [T] {
        &mut self.buf[self.off..self.off + self.len]
    }
}

impl<T: Copy + num_traits::Zero> Clone for Aligned<T> {
    fn clone(&self) -> Self {
        let mut out = Aligned::zeroed(self.len);
        out.copy_from_slice(self);
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};

    fn case<T: Kernels + Float + std::fmt::Debug>(rng: &mut impl Rng, of: impl Fn(f64) -> T) {
        let mut draw =
            |len: usize| -> Vec<T> { (0..len).map(|_| of(rng.random_range(-2.0..2.0))).collect() };
        for width in [1usize, 7, 8, 16, 21, 96] {
            for m in 1..=BLOCK_ROWS {
                let rows = draw(m * width);
                let u = [draw(width + 3), draw(width), draw(width + 8)];
                let flat = draw(3 * m);
                let c: Vec<[T; 3]> = flat.chunks(3).map(|v| [v[0], v[1], v[2]]).collect();
                let mut fast = rows.clone();
                let mut slow = rows;
                T::rank3_block(&mut fast, width, &c, [&u[0], &u[1], &u[2]]);
                rank3_block_portable(&mut slow, width, &c, [&u[0], &u[1], &u[2]]);
                assert_eq!(fast, slow, "rank-3 pass, width {width}, {m} rows");
            }
            let stride = width + 5;
            let cols = draw(8 * stride);
            let flat = draw(24);
            let h: [[T; 8]; 3] = std::array::from_fn(|c| std::array::from_fn(|k| flat[8 * c + k]));
            let mut fast = draw(3 * stride);
            let mut slow = fast.clone();
            T::project(&cols, stride, width, &h, &mut fast, stride);
            project_portable(&cols, stride, width, &h, &mut slow, stride);
            assert_eq!(fast, slow, "projection, {width} rows");
        }
    }

    /// Whichever versions this build compiled (vector or portable), they give the portable
    /// kernels' bits, in both precisions.
    #[test]
    fn vector_kernels_equal_portable_bit_for_bit() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        case::<f64>(&mut rng, |x| x);
        case::<f32>(&mut rng, |x| x as f32);
    }

    #[test]
    fn aligned_buffers_start_on_a_cache_line() {
        for len in [0usize, 1, 95, 4896] {
            let a = Aligned::<f64>::zeroed(len);
            let b = a.clone();
            let c = Aligned::<f32>::zeroed(len);
            assert_eq!((a.len(), b.len(), c.len()), (len, len, len));
            assert_eq!(a.as_ptr() as usize % ALIGN, 0);
            assert_eq!(b.as_ptr() as usize % ALIGN, 0);
            assert_eq!(c.as_ptr() as usize % ALIGN, 0);
            assert!(a.iter().chain(b.iter()).all(|&v| v == 0.0));
        }
    }
}
