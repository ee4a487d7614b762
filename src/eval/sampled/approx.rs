//! Branch-free `f64` approximations of the `libm` calls of a sampled TUO rollout (Box-Muller's
//! `ln`, `cos`, `sin` and the heading's `sin_cos`), written so that a loop over a slice
//! vectorises, with error bounds against `libm` that the fast path certifies its screen with.
//!
//! They never replace a value the result is computed from: the fast path runs the pose on
//! them, widens the screen's margins by the bounds below, and decides every landmark the
//! widened screen is unsure of on the exact (`libm`) pose, so the count stays the reference's.
//!
//! Bounds (checked by the tests below; the Box-Muller ones exhaustively, on all 2²⁴ inputs):
//! - [`ln`]: relative error below `1e-15` on normal positive inputs;
//! - [`sin_cos`]: absolute error below `1e-15` for `|x| ≤ 2²⁰` (three-part Cody-Waite
//!   reduction by `π/2`, Taylor polynomials of degree 17 and 18 on `|r| ≤ π/4`);
//! - the Box-Muller normal `n̂ = ρ̂ ĉ` against `libm`'s `f32` normal `n`:
//!   `|n − n̂| ≤ NORMAL_REL |n̂| + NORMAL_ABS` (see [`NORMAL_REL`]).

/// Relative bound of a Box-Muller normal against `libm`'s. `libm`'s `ρ = sqrt(−2 ln u)` and
/// `cos`, `sin` of the angle are within `2 · 2⁻²³` (relative) of the values here (the
/// exhaustive tests), the `f32` product rounds by `2⁻²⁴` and the fast path's own rounding to
/// `f32` (in the `f32` instance) by another `2⁻²⁴`: about `5 · 2⁻²³` in all, bounded by `8`.
pub(super) const NORMAL_REL: f64 = 8.0 / 8_388_608.0;
/// Absolute part of the normal's bound (covers `cos` near its zeros, where the tests' relative
/// bound has an absolute floor of `2⁻⁶⁰`).
pub(super) const NORMAL_ABS: f64 = 1.0 / (1u64 << 50) as f64;
/// Absolute bound of [`sin_cos`] against the exact function (the tests measure below `1e-15`).
pub(super) const SIN_COS_ABS: f64 = 1e-14;
/// Largest `|x|` [`sin_cos`] is used for; beyond it the fast path runs `libm` throughout.
pub(super) const SIN_COS_MAX: f64 = 1_048_576.0;

const FRAC_2_PI: f64 = std::f64::consts::FRAC_2_PI;
/// `π/2` in three parts: `P1 = f64(π/2)`, `P2 = f64(π/2 − P1)`, `P3 = f64(π/2 − P1 − P2)`.
const P1: f64 = std::f64::consts::FRAC_PI_2;
const P2: f64 = 6.123_233_995_736_766e-17;
const P3: f64 = -1.497_384_904_859_169_8e-33;
/// `1.5 · 2⁵²`: adding and subtracting it rounds to an integer, whose low bits sit in the
/// mantissa of the sum.
const ROUND: f64 = 6_755_399_441_055_744.0;

/// `(sin x, cos x)`, branch-free (see the module docs for the bound).
#[inline(always)]
pub(super) fn sin_cos(x: f64) -> (f64, f64) {
    let t = x.mul_add(FRAC_2_PI, ROUND);
    let quadrant = t.to_bits() & 3;
    let q = t - ROUND;
    let r = (-q).mul_add(P1, x);
    let r = (-q).mul_add(P2, r);
    let r = (-q).mul_add(P3, r);
    let r2 = r * r;
    // sin r = r (1 − r²/3! + … − r¹⁶/17!), cos r = 1 − r²/2! + … + r¹⁸/18!.
    let s = r2.mul_add(-1.0 / 355_687_428_096_000.0, 1.0 / 1_307_674_368_000.0);
    let s = r2.mul_add(s, -1.0 / 6_227_020_800.0);
    let s = r2.mul_add(s, 1.0 / 39_916_800.0);
    let s = r2.mul_add(s, -1.0 / 362_880.0);
    let s = r2.mul_add(s, 1.0 / 5_040.0);
    let s = r2.mul_add(s, -1.0 / 120.0);
    let s = r2.mul_add(s, 1.0 / 6.0);
    let sr = (-(r * r2)).mul_add(s, r);
    let c = r2.mul_add(1.0 / 6_402_373_705_728_000.0, -1.0 / 20_922_789_888_000.0);
    let c = r2.mul_add(c, 1.0 / 87_178_291_200.0);
    let c = r2.mul_add(c, -1.0 / 479_001_600.0);
    let c = r2.mul_add(c, 1.0 / 3_628_800.0);
    let c = r2.mul_add(c, -1.0 / 40_320.0);
    let c = r2.mul_add(c, 1.0 / 720.0);
    let c = r2.mul_add(c, -1.0 / 24.0);
    let c = r2.mul_add(c, 0.5);
    let cr = (-r2).mul_add(c, 1.0);
    // Quadrant j: sin x = (sin r, cos r, −sin r, −cos r)[j], cos x = (cos r, −sin r, −cos r, sin r)[j].
    let odd = quadrant & 1 == 1;
    let (a, b) = if odd { (cr, sr) } else { (sr, cr) };
    let sin = f64::from_bits(a.to_bits() ^ ((quadrant & 2) << 62));
    let cos = f64::from_bits(b.to_bits() ^ (((quadrant + 1) & 2) << 62));
    (sin, cos)
}

const SQRT_2: f64 = std::f64::consts::SQRT_2;
const LN_2: f64 = std::f64::consts::LN_2;
/// `2⁵²`, and the bits of `2⁵² + 1023` (the exponent bias) for the exponent's conversion.
const TWO_52: f64 = 4_503_599_627_370_496.0;

/// `ln x` for a normal positive `x`, branch-free: `x = 2ᵉ m`, `m ∈ [√½, √2)`,
/// `ln m = 2 atanh s`, `s = (m − 1)/(m + 1)`, `|s| ≤ 0.1716`, by its series to `s¹⁹`
/// (truncation below `1e-17`).
#[inline(always)]
pub(super) fn ln(x: f64) -> f64 {
    let bits = x.to_bits();
    let m = f64::from_bits((bits & 0x000F_FFFF_FFFF_FFFF) | 0x3FF0_0000_0000_0000);
    // The biased exponent as a float, through the mantissa of 2⁵² (no integer conversion).
    let biased = f64::from_bits((bits >> 52) | 0x4330_0000_0000_0000) - TWO_52;
    let high = m > SQRT_2;
    let m = if high { m * 0.5 } else { m };
    let e = biased - 1023.0 + if high { 1.0 } else { 0.0 };
    let s = (m - 1.0) / (m + 1.0);
    let s2 = s * s;
    let p = s2.mul_add(1.0 / 19.0, 1.0 / 17.0);
    let p = s2.mul_add(p, 1.0 / 15.0);
    let p = s2.mul_add(p, 1.0 / 13.0);
    let p = s2.mul_add(p, 1.0 / 11.0);
    let p = s2.mul_add(p, 1.0 / 9.0);
    let p = s2.mul_add(p, 1.0 / 7.0);
    let p = s2.mul_add(p, 1.0 / 5.0);
    let p = s2.mul_add(p, 1.0 / 3.0);
    let two_s = s + s;
    let ln_m = (two_s * s2).mul_add(p, two_s);
    e.mul_add(LN_2, ln_m)
}

/// `sqrt(−2 ln u)` of Box-Muller for `u ∈ (0, 1]`, in `f64`.
#[inline(always)]
pub(super) fn radius(u: f64) -> f64 {
    (-2.0 * ln(u)).sqrt()
}

/// Box-Muller by [`radius`] and [`sin_cos`] over slices: `cos[i] = ρ(u[i]) cos(ang[i])`,
/// `sin[i] = ρ(u[i]) sin(ang[i])`. Separate slices (no aliasing), so the loop vectorises
/// (inlined into the fast path's versions for each instruction set).
#[inline(always)]
pub(super) fn box_muller_many(u: &[f64], ang: &[f64], cos: &mut [f64], sin: &mut [f64]) {
    let len = u.len().min(ang.len()).min(cos.len()).min(sin.len());
    let (u, ang, cos, sin) = (&u[..len], &ang[..len], &mut cos[..len], &mut sin[..len]);
    for i in 0..len {
        let rho = radius(u[i]);
        let (s, c) = sin_cos(ang[i]);
        cos[i] = rho * c;
        sin[i] = rho * s;
    }
}

/// [`sin_cos`] over a slice (vectorised; inlined as [`box_muller_many`]).
#[inline(always)]
pub(super) fn sin_cos_many(x: &[f64], sin: &mut [f64], cos: &mut [f64]) {
    let len = x.len().min(sin.len()).min(cos.len());
    let (x, sin, cos) = (&x[..len], &mut sin[..len], &mut cos[..len]);
    for i in 0..len {
        (sin[i], cos[i]) = sin_cos(x[i]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::math;
    use crate::rng::{uniform_co, uniform_oc};
    use rand::{Rng, SeedableRng};

    const ULP23: f64 = 1.0 / 8_388_608.0;

    /// Box-Muller's radius: every one of the 2²⁴ uniforms, `libm`'s `f32` value within
    /// `2 · 2⁻²³` (relative) of this module's.
    #[test]
    fn radius_matches_libm_on_every_uniform() {
        let mut worst: f64 = 0.0;
        for i in 0..1u32 << 24 {
            let w = i << 8;
            let u = uniform_oc(w);
            let libm = f64::from((-2.0f32 * math::ln(u)).sqrt());
            let ours = radius(f64::from(u));
            if ours == 0.0 {
                assert_eq!(libm, 0.0, "u = {u}");
                continue;
            }
            let rel = (libm - ours).abs() / ours;
            worst = worst.max(rel);
            assert!(rel <= 2.0 * ULP23, "u = {u}: libm {libm}, ours {ours}");
        }
        println!(
            "radius: worst relative gap to libm {:.3} x 2^-23",
            worst / ULP23
        );
    }

    /// Box-Muller's angle: every one of the 2²⁴ angles, `libm`'s `f32` `cos` and `sin` within
    /// `2 · 2⁻²³` (relative, with an absolute floor of `2⁻⁶⁰`) of this module's.
    #[test]
    fn cos_sin_match_libm_on_every_angle() {
        let (mut wc, mut ws): (f64, f64) = (0.0, 0.0);
        for i in 0..1u32 << 24 {
            let ang = std::f32::consts::TAU * uniform_co(i << 8);
            let (s, c) = sin_cos(f64::from(ang));
            let (lc, ls) = (f64::from(math::cos(ang)), f64::from(math::sin(ang)));
            let floor = 1.0 / (1u64 << 60) as f64;
            let gc = (lc - c).abs() / (c.abs() + floor);
            let gs = (ls - s).abs() / (s.abs() + floor);
            wc = wc.max(gc);
            ws = ws.max(gs);
            assert!(gc <= 2.0 * ULP23, "ang {ang}: cos libm {lc}, ours {c}");
            assert!(gs <= 2.0 * ULP23, "ang {ang}: sin libm {ls}, ours {s}");
        }
        println!(
            "angle: worst relative gap to libm cos {:.3}, sin {:.3} x 2^-23",
            wc / ULP23,
            ws / ULP23
        );
    }

    /// The heading's `sin_cos` against `libm`'s `f64` one: random angles to 2²⁰ and angles
    /// next to multiples of `π/4` (the reduction's edges), within `1e-15` (the code assumes
    /// [`SIN_COS_ABS`], ten times more).
    #[test]
    fn sin_cos_matches_libm() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(9);
        let mut worst: f64 = 0.0;
        for i in 0..400_000 {
            let x = match i % 4 {
                0 => rng.random_range(-4.0..4.0),
                1 => rng.random_range(-200.0..200.0),
                2 => rng.random_range(-SIN_COS_MAX..SIN_COS_MAX),
                _ => {
                    let k = rng.random_range(-2000i32..2000);
                    let j = [0.0, 1e-300, 1e-17, 1e-12, 1e-6][rng.random_range(0..5)];
                    f64::from(k) * std::f64::consts::FRAC_PI_4 + j * rng.random_range(-1.0..1.0)
                }
            };
            let (s, c) = sin_cos(x);
            let (ls, lc) = math::sin_cos(x);
            worst = worst.max((s - ls).abs()).max((c - lc).abs());
            assert!(
                (s - ls).abs() <= 1e-15 && (c - lc).abs() <= 1e-15,
                "x {x}: ({s}, {c}) against ({ls}, {lc})"
            );
        }
        println!("sin_cos: worst absolute gap to libm {worst:e}");
    }

    /// [`ln`] against `libm` on random normal inputs of every exponent.
    #[test]
    fn ln_matches_libm() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(10);
        for i in 0..400_000 {
            let x = if i % 2 == 0 {
                1.0 + rng.random_range(-1e-6..1e-6)
            } else {
                f64::from_bits(rng.random_range(0x0010_0000_0000_0000u64..0x7FF0_0000_0000_0000))
            };
            let (ours, libm) = (ln(x), math::ln(x));
            assert!(
                (ours - libm).abs() <= 1e-15 * libm.abs().max(1e-300),
                "x {x}: {ours} against {libm}"
            );
        }
        assert_eq!(ln(1.0), 0.0);
    }
}
