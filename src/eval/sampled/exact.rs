//! Box-Muller's `f32` normals bit for bit as [`crate::rng::box_muller`] computes them, but many
//! at a time in straight-line lane code that a vector version of the caller compiles into
//! vector instructions.
//!
//! [`crate::rng::box_muller`] calls the `libm` crate's `logf`, `cosf` and `sinf` (the FreeBSD
//! `msun` algorithms), one value at a time and through calls that are compiled for the
//! baseline. Their inputs here are never anything but Box-Muller's: a uniform in `(0, 1]` (a
//! positive normal number) for the logarithm and an angle `2π u`, `u ∈ [0, 1)`, for the sine and
//! cosine (`0 ≤ x < 2π`). On those inputs each function is a fixed sequence of IEEE operations
//! with a few branches on the input's range. This file runs the same operations in the same
//! order, with the branches turned into selects:
//! - `logf`: the reduction of `x` to `[√2/2, √2]` by its bits, then the same polynomial (the
//!   special cases, zero, negative, subnormal, infinite and `1`, are either impossible here or,
//!   for `1`, give the same `+0` through the general path);
//! - `sinf`, `cosf`: for `x ≤ 9π/4` both reduce to `y = x − r π/2` (`r` from four thresholds on
//!   the bits of `x`, `r π/2` the same correctly rounded `f64` products as libm's constants) and
//!   call the sine or cosine kernel of `y`, negated or not; the sine kernel is odd and the
//!   cosine kernel even, bit for bit, so `k_sin(−y) = −k_sin(y)`. Below `2⁻¹²` libm returns `x`
//!   and `1`.
//!
//! Rust contracts no operation into a fused multiply-add, so each lane gives libm's bits in
//! every compiled version. Checked on every input: all 2²⁴ uniforms and all 2²⁴ angles
//! (`tests` below).

#![expect(
    clippy::excessive_precision,
    reason = "libm's decimal literals digit for digit: the same text is the same constant"
)]

use crate::rng::{uniform_co, uniform_oc};

/// `logf`'s constants (`ln 2` split in two, and the polynomial of the reduced argument).
const LN2_HI: f32 = 6.931_381_225_6e-1;
const LN2_LO: f32 = 9.058_000_614_5e-6;
const LG1: f32 = 0.666_666_626_93;
const LG2: f32 = 0.400_009_721_52;
const LG3: f32 = 0.284_987_866_88;
const LG4: f32 = 0.242_790_788_41;
/// The sine kernel's coefficients.
const S1: f64 = -0.166_666_666_416_265_235_595;
const S2: f64 = 0.008_333_329_385_889_463_175_6;
const S3: f64 = -0.000_198_393_348_360_966_317_347;
const S4: f64 = 0.000_002_718_311_493_989_821_906_4;
/// The cosine kernel's coefficients.
const C0: f64 = -0.499_999_997_251_031_003_120;
const C1: f64 = 0.041_666_623_323_739_063_189_4;
const C2: f64 = -0.001_388_676_377_460_992_946_92;
const C3: f64 = 0.000_024_390_448_796_277_409_065_4;
/// Bits of `x` above which `sinf`/`cosf` reduce by one more `π/2` (`π/4`, `3π/4`, `5π/4`,
/// `7π/4`, each rounded as libm rounds it), and below which `x` is returned (`2⁻¹²`).
const QUADRANT_EDGES: [u32; 4] = [0x3f49_0fda, 0x4016_cbe3, 0x407b_53d1, 0x40af_eddf];
const TINY: u32 = 0x3980_0000;

/// `ln x` for a positive normal `x ≤ 1` (libm's `logf` on such inputs).
#[inline(always)]
fn ln(x: f32) -> f32 {
    let mut ix = x.to_bits();
    ix += 0x3f80_0000 - 0x3f35_04f3;
    let k = (ix >> 23) as i32 - 0x7f;
    ix = (ix & 0x007f_ffff) + 0x3f35_04f3;
    let x = f32::from_bits(ix);
    let f = x - 1.;
    let s = f / (2. + f);
    let z = s * s;
    let w = z * z;
    let t1 = w * (LG2 + w * LG4);
    let t2 = z * (LG1 + w * LG3);
    let r = t2 + t1;
    let hfsq = 0.5 * f * f;
    let dk = k as f32;
    s * (hfsq + r) + dk * LN2_LO - hfsq + f + dk * LN2_HI
}

#[inline(always)]
fn k_sin(x: f64) -> f32 {
    let z = x * x;
    let w = z * z;
    let r = S3 + z * S4;
    let s = z * x;
    ((x + s * (S1 + z * S2)) + s * w * r) as f32
}

#[inline(always)]
fn k_cos(x: f64) -> f32 {
    let z = x * x;
    let w = z * z;
    let r = C2 + z * C3;
    (((1.0 + z * C0) + w * C1) + (w * z) * r) as f32
}

/// `(sin x, cos x)` for `0 ≤ x < 9π/4` (libm's `sinf` and `cosf` on such inputs).
#[inline(always)]
fn sin_cos(x: f32) -> (f32, f32) {
    let ix = x.to_bits();
    let r = QUADRANT_EDGES
        .iter()
        .map(|&e| u32::from(ix > e))
        .sum::<u32>();
    let y = f64::from(x) - f64::from(r) * std::f64::consts::FRAC_PI_2;
    let (ks, kc) = (k_sin(y), k_cos(y));
    let odd = r & 1 == 1;
    let (mut sin, mut cos) = if odd { (kc, ks) } else { (ks, kc) };
    if r == 2 || r == 3 {
        sin = -sin;
    }
    if r == 1 || r == 2 {
        cos = -cos;
    }
    if ix < TINY {
        (x, 1.0)
    } else {
        (sin, cos)
    }
}

/// Blocks of Box-Muller at a time (two pairs each): the lane count of the loops below.
const CHUNK: usize = 8;

/// The four normals of every block of words, as [`crate::rng::box_muller`] gives them, into
/// `out` (four per block).
#[inline(always)]
pub(super) fn box_muller_many(words: &[[u32; 4]], out: &mut [f32]) {
    assert_eq!(out.len(), 4 * words.len(), "four normals per block");
    for (w, o) in words.chunks(CHUNK).zip(out.chunks_mut(4 * CHUNK)) {
        // Pairs `(w0, w1)` and `(w2, w3)` of each block, as structure of arrays; the unused
        // lanes of a last, short chunk hold the words 0 (any valid input).
        let (mut u, mut ang) = ([1.0f32; 2 * CHUNK], [0.0f32; 2 * CHUNK]);
        for (b, block) in w.iter().enumerate() {
            for h in 0..2 {
                u[2 * b + h] = uniform_oc(block[2 * h]);
                ang[2 * b + h] = std::f32::consts::TAU * uniform_co(block[2 * h + 1]);
            }
        }
        let mut n = [[0.0f32; 2]; 2 * CHUNK];
        for l in 0..2 * CHUNK {
            let rho = (-2.0f32 * ln(u[l])).sqrt();
            let (s, c) = sin_cos(ang[l]);
            n[l] = [rho * c, rho * s];
        }
        for (dst, src) in o.chunks_exact_mut(2).zip(&n) {
            dst.copy_from_slice(src);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::rng::{box_muller, TWO_M24};

    /// Every uniform `(0, 1]` the logarithm is given, and every angle the sine and cosine are
    /// given: the lane code returns libm's bits (as `math` calls it) on all of them.
    #[test]
    fn every_input_gives_libms_bits() {
        for m in 1..=(1u32 << 24) {
            let u = m as f32 * TWO_M24;
            assert_eq!(
                ln(u).to_bits(),
                crate::math::ln(u).to_bits(),
                "ln of {m} · 2⁻²⁴"
            );
        }
        for m in 0..(1u32 << 24) {
            let x = std::f32::consts::TAU * (m as f32 * TWO_M24);
            let (s, c) = sin_cos(x);
            assert_eq!(
                s.to_bits(),
                crate::math::sin(x).to_bits(),
                "sin of 2π · {m} · 2⁻²⁴"
            );
            assert_eq!(
                c.to_bits(),
                crate::math::cos(x).to_bits(),
                "cos of 2π · {m} · 2⁻²⁴"
            );
        }
    }

    /// Whole blocks, short last chunks included, against [`box_muller`].
    #[test]
    fn blocks_give_box_mullers_normals() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand::rngs::StdRng::seed_from_u64(11);
        let mut next = || rng.random::<u32>();
        for count in [0usize, 1, 7, 8, 9, 24, 33] {
            let mut words: Vec<[u32; 4]> = (0..count)
                .map(|_| [next(), next(), next(), next()])
                .collect();
            if count > 2 {
                // The ends of the ranges: u = 2⁻²⁴ and 1, angles 0 and just below 2π.
                words[0] = [0, 0, u32::MAX, u32::MAX];
                words[1] = [u32::MAX, 0, 0, u32::MAX];
            }
            let mut out = vec![0.0f32; 4 * count];
            box_muller_many(&words, &mut out);
            for (b, w) in words.iter().enumerate() {
                let want = box_muller(*w).map(f32::to_bits);
                let got = [0, 1, 2, 3].map(|l| out[4 * b + l].to_bits());
                assert_eq!(got, want, "block {b} of {count}: {w:?}");
            }
        }
    }
}
