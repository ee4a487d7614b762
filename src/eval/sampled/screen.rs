//! The certified visibility screen of the fast sampled TUO rollout ([`super`]): the sight
//! vectors of all landmarks at once from the sensor's axes ([`Frame`]), tested against the
//! field of view with a margin that covers every rounding of the reference's own test
//! ([`Screen::new`] derives it) and, for an approximate pose, the pose's error bound
//! ([`Slack`]). A landmark inside the margin is left to the reference's test
//! ([`reference_visible`]).

use crate::math;
use crate::model::orbit::POSE;
use crate::model::params::{Params, Real};
use crate::model::sensor::{in_azimuth, sight};

/// The certified visibility screen of one step (see the module docs). Built per rollout from
/// the model's constants; `enabled` is false when the field of view is too close to a right
/// angle for the screen's cosine and tangent forms, and then every landmark is decided by the
/// reference test.
#[derive(Clone, Copy, Debug)]
pub struct Screen {
    pub(super) enabled: bool,
    /// `range (1 − m_r)`, `range (1 + m_r)`.
    r_in: f64,
    r_out: f64,
    /// `tan²(half_el − m_e)`, `tan²(half_el + m_e)`.
    tel2_in: f64,
    tel2_out: f64,
    /// Half azimuth field and the relative angle margin factor.
    half_az: f64,
    az_margin: f64,
    psi0: f64,
    /// `ρ²` below which a landmark is left to the reference: `atan2(0, 0)`, and squares that
    /// underflow in `T` (each then errs by at most `T`'s smallest normal, `1e-16` of this).
    tiny_rho2: f64,
}

/// Margin in units of the precision's epsilon. The reference's test rounds at most a handful
/// of times (below), each at most half an ulp; 256 leaves a factor of more than ten.
const MARGIN_ULPS: f64 = 256.0;
/// The least angle margin (radians): it covers the screen's own arithmetic, the incremental
/// axis of [`Axis`] included (below 1e-13 rad), whatever the precision.
const MARGIN_FLOOR: f64 = 1e-9;
/// Largest step of the axis angle that [`Axis`] rotates by (beyond it: `sin_cos` afresh).
const ROTATE_MAX: f64 = 0.05;
/// Steps of [`Axis`] between fresh `sin_cos` anchors.
const ANCHOR_EVERY: u32 = 16;

impl Screen {
    /// The screen for precision `T`, with `eps` its machine epsilon. Margins:
    /// - range: the reference's `r = sqrt((d₀² + d₁²) + d₂²)` in `T` is within `3 eps` of the
    ///   exact norm of the same `d` (relative); the screen compares the exact `f64` square
    ///   against `range² (1 ± m_r)²`, `m_r = 256 eps`;
    /// - elevation: `atan2(d₂, ρ)` with `ρ` rounded is within a few ulps of `π/2` of the exact
    ///   angle; the screen tests `d₂² ≶ tan²(half_el ∓ m_e) ρ²`, `m_e = 256 eps`;
    /// - azimuth: the reference computes `wrap(((atan2(d₁, d₀) − φ) − ψ₀) − θ)`, whose rounding
    ///   is at most a few ulps of `M = |φ| + |ψ₀| + |θ| + 2π` (the wrap's `2π k` adds `|k|`
    ///   ulps of 2π, `|k| ≤ M/2π + 1`); the screen measures the same angle as the cosine
    ///   `d·u / ρ` against the axis `u = (cos c, sin c)`, `c = φ + ψ₀ + θ` in `f64`, with the
    ///   margin `m_a = 256 eps (M + 8)` (with `M` rounded up to a power of two, and every
    ///   margin at least `MARGIN_FLOOR`). A wrap that rounds to the other side of ±π leaves
    ///   `|a|` near π, outside the field either way.
    ///
    /// The screen's own `f64` arithmetic errs by about `1e-15 M`, far inside the `f32` margin
    /// and a factor of 50 inside the `f64` one.
    pub fn new<T: Real>(p: &Params<T>) -> Screen {
        let eps = T::epsilon().f64();
        let m = MARGIN_ULPS * eps;
        let range = p.range.f64();
        let half_el = p.half_el.f64();
        let half_az = p.half_az.f64();
        let right = std::f64::consts::FRAC_PI_2 - 0.01;
        // (`range < 1e100`: the padding landmarks of `Frame` are then surely out of range.)
        let enabled = half_el + m < right && half_el > m && half_az < right && range < 1e100;
        let m = m.max(MARGIN_FLOOR);
        Screen {
            enabled,
            r_in: range * (1.0 - m),
            r_out: range * (1.0 + m),
            tel2_in: math::tan(half_el - m).powi(2),
            tel2_out: math::tan(half_el + m).powi(2),
            half_az,
            az_margin: MARGIN_ULPS * eps,
            psi0: p.psi0.f64(),
            tiny_rho2: T::min_positive_value().f64() * 1e16,
        }
    }
}

/// The boresight axis `(cos c, sin c)` of the screen, `c = φ + ψ₀ + θ`, followed from step to
/// step by rotating through the small change of `c` (Taylor series of degree 7 and 8, whose
/// truncation is below 1e-17 for `|Δ| ≤ 0.05`), with a fresh `sin_cos` at the start, every
/// [`ANCHOR_EVERY`] steps and after a larger change: the rotations' rounding stays below
/// 1e-13 rad, inside [`MARGIN_FLOOR`]. Also caches the azimuth bounds for the current power of
/// two above `M`.
#[derive(Clone, Copy, Debug)]
pub(super) struct Axis {
    c: f64,
    cos: f64,
    sin: f64,
    since: u32,
    bound: f64,
    caz2_in: f64,
    caz2_out: f64,
    az_ok: bool,
}

impl Axis {
    pub(super) fn new() -> Axis {
        Axis {
            c: f64::NAN,
            cos: 1.0,
            sin: 0.0,
            since: ANCHOR_EVERY,
            bound: f64::NAN,
            caz2_in: f64::INFINITY,
            caz2_out: 0.0,
            az_ok: false,
        }
    }

    /// Moves the axis to `c`, and the bounds to `M ≤ big`.
    #[inline(always)]
    fn update(&mut self, screen: &Screen, c: f64, big: f64) {
        let delta = c - self.c;
        if self.since < ANCHOR_EVERY && delta.abs() <= ROTATE_MAX {
            let d2 = delta * delta;
            // (Reciprocals of the factorials' factors: a rounding each, inside the bound.)
            let sd = delta
                * (1.0 - d2 * (1.0 / 6.0) * (1.0 - d2 * (1.0 / 20.0) * (1.0 - d2 * (1.0 / 42.0))));
            let cd = 1.0
                - d2 * 0.5
                    * (1.0
                        - d2 * (1.0 / 12.0)
                            * (1.0 - d2 * (1.0 / 30.0) * (1.0 - d2 * (1.0 / 56.0))));
            let (co, si) = (self.cos, self.sin);
            self.cos = co * cd - si * sd;
            self.sin = si * cd + co * sd;
            self.since += 1;
        } else {
            (self.sin, self.cos) = math::sin_cos(c);
            self.since = 0;
        }
        self.c = c;
        // The bounds for the power of two above `big` (≥ big, so the margin only grows).
        let bound = f64::from_bits(big.to_bits() & 0xFFF0_0000_0000_0000) * 2.0;
        if bound != self.bound {
            self.bound = bound;
            let m = (screen.az_margin * bound).max(MARGIN_FLOOR);
            // Nothing is surely in when the field is narrower than the margin; nothing is
            // surely out by azimuth when the margin reaches a right angle (φ very large).
            self.caz2_in = if screen.half_az > m {
                math::cos(screen.half_az - m).powi(2)
            } else {
                f64::INFINITY
            };
            self.az_ok = screen.half_az + m < std::f64::consts::FRAC_PI_2 - 0.01;
            self.caz2_out = math::cos(screen.half_az + m).powi(2);
        }
    }
}

/// How far the pose the screen is given may be from the exact pose: `pos` bounds the
/// position's error (sum of the three coordinates' bounds, so at least its Euclidean norm),
/// `ang` the error of `φ + θ`. Zero for the exact pose.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Slack {
    pub(super) pos: f64,
    pub(super) ang: f64,
}

/// The landmarks in the sensor's axes, `R lm` (rows `î, ĵ, k̂`), in `f64`, once per sample:
/// a step's sight vectors are then `R lm − R p`, three subtractions per landmark. `lmax`
/// bounds `|lm|₁` (for the rounding term of `count_visible`). The rows are padded to a
/// multiple of `PAD_TO` (16) with landmarks at `PAD_AT` (`1e150`), which the screen surely rejects by
/// range, so that its loop runs whole vectors and no scalar remainder.
#[derive(Clone, Debug, Default)]
pub struct Frame {
    a: [Vec<f64>; 3],
    lmax: f64,
    /// The sensor's axes `î, ĵ, k̂` (rows of `R`) in `f64`.
    rows: [[f64; 3]; 3],
}

/// Landmarks of [`Frame`] come in multiples of this (two AVX-512 or four AVX2 vectors of
/// `f64`: the unrolled vector loop's step).
const PAD_TO: usize = 16;
/// Every coordinate of a padding landmark. Its sight vector's squares (about `3e300`) stay
/// finite and exceed any squared range the screen is enabled for ([`Screen::new`] requires
/// `range < 1e100`), so a padding landmark is surely out and never counted nor unsure.
const PAD_AT: f64 = 1e150;

impl Frame {
    /// Sizes the rows for `landmarks` landmarks, padded (see [`TruthScratch::fit`]).
    pub(super) fn fit(&mut self, landmarks: usize) {
        let padded = landmarks.next_multiple_of(PAD_TO);
        for a in &mut self.a {
            a.resize(padded, PAD_AT);
        }
    }

    #[inline(always)]
    pub(super) fn fill<T: Real>(&mut self, p: &Params<T>, lm: &[Vec<T>; 3]) {
        let nl = lm[0].len();
        // (Plain indexed loops, no iterator adaptors: they are compiled into the caller's
        // vector version instead of being called in the baseline's.)
        let (x, y, z) = (&lm[0][..nl], &lm[1][..nl], &lm[2][..nl]);
        let ax = [p.i_h, p.j_h, p.k_h];
        for (r, row) in self.rows.iter_mut().zip(&ax) {
            *r = [row[0].f64(), row[1].f64(), row[2].f64()];
        }
        let padded = nl.next_multiple_of(PAD_TO);
        for (a, row) in self.a.iter_mut().zip(&self.rows) {
            debug_assert_eq!(a.len(), padded, "sized by `Frame::fit`");
            let a = &mut a[..padded];
            for i in 0..nl {
                a[i] = row[0] * x[i].f64() + row[1] * y[i].f64() + row[2] * z[i].f64();
            }
            a[nl..].fill(PAD_AT);
        }
        let mut lmax = 0.0f64;
        for i in 0..nl {
            lmax = lmax.max(x[i].f64().abs() + y[i].f64().abs() + z[i].f64().abs());
        }
        self.lmax = lmax;
    }
}

/// Landmarks of `lm` (by coordinate) the reference test surely sees from the exact pose, given
/// the screen's `pose` within `slack` of it; `flags[i]` is set (and the second value true)
/// for each landmark the screen is unsure of, to be decided by the reference test.
///
/// With `slack`: every quantity the screen tests moves by at most `δ` = `slack.pos` (plus both
/// paths' rounding of the sight vector, `32 u B`) for `d`, `ρ`, `r` and the elevation's `d₂`,
/// and by `δₐ = δ + B slack.ang` for `d·u` (the axis turns by at most `slack.ang`), where
/// `B` bounds `|d|` on both poses whenever the landmark is not surely out of range. Squaring
/// the shifted inequalities and bounding the cross terms by `B` gives the constants `k1..k4`
/// below (derived in docs/PERFORMANCE.md, "Sampled mode"). With zero slack they are zero and
/// the screen is the exact one.
#[inline(always)]
pub(super) fn count_visible<T: Real>(
    screen: &Screen,
    axis: &mut Axis,
    pose: &[T; POSE],
    slack: Slack,
    frame: &Frame,
    flags: &mut [u8],
) -> (u32, bool) {
    let nl = flags.len();
    if !screen.enabled {
        flags.fill(1);
        return (0, nl > 0);
    }
    let mut seen = 0u32;
    let (ph, th) = (pose[3].f64(), pose[4].f64());
    let big = ph.abs() + screen.psi0.abs() + th.abs() + slack.ang + 8.0;
    axis.update(screen, ph + screen.psi0 + th, big);
    let (cc, sc) = (axis.cos, axis.sin);
    let (caz2_in, caz2_out, az_ok) = (axis.caz2_in, axis.caz2_out, axis.az_ok);
    let (tel2_in, tel2_out) = (screen.tel2_in, screen.tel2_out);
    let pos = [pose[0].f64(), pose[1].f64(), pose[2].f64()];
    let rows = &frame.rows;
    let rp = [
        rows[0][0] * pos[0] + rows[0][1] * pos[1] + rows[0][2] * pos[2],
        rows[1][0] * pos[0] + rows[1][1] * pos[1] + rows[1][2] * pos[2],
        rows[2][0] * pos[0] + rows[2][1] * pos[1] + rows[2][2] * pos[2],
    ];
    // The reference's `d = R (lm − p)` in `T` and this `R lm − R p` in `f64` each round by at
    // most `4 u` of `|lm|₁ + |p|₁` per component (`|R_cj| ≤ 1`): `√3 · 2 · 4 u ≤ 16 u` in the
    // norm, with `u` the larger unit roundoff.
    let unit = 0.5 * T::epsilon().f64().max(f64::EPSILON);
    let l1 = frame.lmax + pos[0].abs() + pos[1].abs() + pos[2].abs();
    let delta = slack.pos + 16.0 * unit * l1 * (1.0 + 1e-9);
    let rr = screen.r_out + delta;
    let b = rr + delta;
    let da = delta + b * slack.ang;
    let r2_in = if screen.r_in > delta {
        (screen.r_in - delta).powi(2)
    } else {
        -1.0
    };
    let r2_out = rr * rr;
    let tiny = (screen.tiny_rho2.sqrt() + delta).powi(2);
    let db = 2.0 * delta * b;
    let k1 = db + delta * delta + tel2_in * db;
    let k2 = db + tel2_out * (db + delta * delta);
    let k3 = 2.0 * b * da + caz2_in * (db + delta * delta);
    let k4 = 2.0 * b * da + da * da + caz2_out * db;
    // The hot loop runs over the padded rows (whole vectors); the flags over the landmarks.
    let padded = frame.a[0].len();
    debug_assert!(padded >= nl && padded.is_multiple_of(PAD_TO));
    let (ax, ay, az) = (
        &frame.a[0][..padded],
        &frame.a[1][..padded],
        &frame.a[2][..padded],
    );
    let mut unsure = false;
    for i in 0..padded {
        let (d0, d1, d2) = (ax[i] - rp[0], ay[i] - rp[1], az[i] - rp[2]);
        let rho2 = d0 * d0 + d1 * d1;
        let r2 = rho2 + d2 * d2;
        let e2 = d2 * d2;
        let dot = d0 * cc + d1 * sc;
        let dot2 = dot * dot;
        let flat = rho2 > tiny;
        let surely_in = flat
            & (r2 < r2_in)
            & (e2 + k1 < tel2_in * rho2)
            & (dot > da)
            & (dot2 > caz2_in * rho2 + k3);
        let surely_out = (r2 > r2_out)
            | (e2 > tel2_out * rho2 + k2)
            | (flat & az_ok & ((dot <= -da) | (dot2 + k4 < caz2_out * rho2)));
        // (Wrapping: no overflow check in the loop, which kept it scalar in the dev profile;
        // the count is at most the padded landmarks. Of the unsure, only whether any is.)
        seen = seen.wrapping_add(u32::from(surely_in));
        unsure |= !surely_in & !surely_out;
    }
    if unsure {
        // Rare: the same tests again, landmark by landmark, to flag the unsure ones. Written
        // out twice on purpose: one closure shared by both loops measured 4-15 % slower on
        // the sampled TUO bench, the hot loop no longer compiled as tightly.
        for i in 0..nl {
            let (d0, d1, d2) = (ax[i] - rp[0], ay[i] - rp[1], az[i] - rp[2]);
            let rho2 = d0 * d0 + d1 * d1;
            let r2 = rho2 + d2 * d2;
            let e2 = d2 * d2;
            let dot = d0 * cc + d1 * sc;
            let dot2 = dot * dot;
            let flat = rho2 > tiny;
            let surely_in = flat
                & (r2 < r2_in)
                & (e2 + k1 < tel2_in * rho2)
                & (dot > da)
                & (dot2 > caz2_in * rho2 + k3);
            let surely_out = (r2 > r2_out)
                | (e2 > tel2_out * rho2 + k2)
                | (flat & az_ok & ((dot <= -da) | (dot2 + k4 < caz2_out * rho2)));
            flags[i] = u8::from(!surely_in & !surely_out);
        }
    }
    (seen, unsure)
}

/// The reference's visibility test of one landmark.
#[inline]
pub(super) fn reference_visible<T: Real>(p: &Params<T>, pose: &[T; POSE], lm: [T; 3]) -> bool {
    let view = sight(p, pose, lm);
    view.in_range(p) && in_azimuth(p, view.bearing, pose[4])
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;
    use rand::{Rng, SeedableRng};

    /// The screen plus fallback against the reference test on landmarks placed on and near
    /// every edge of the field of view (range, elevation, both azimuth edges, the wrap at ±π,
    /// the boresight's own axis, a landmark straight above), at headings up to 40 rad. With
    /// `perturbed`, the screen sees a pose moved by up to 1e-12 to 1e-4 per coordinate with
    /// the matching [`Slack`], and the fallback decides on the exact pose (the fast path's
    /// case): the count must still be the reference's.
    fn edges<T: Real>(rng: &mut impl Rng, perturbed: bool) -> (usize, usize) {
        let p: Params<T> = Params::from_config(&Config::default()).unwrap().cast();
        let screen = Screen::new(&p);
        let (mut checked, mut seen) = (0, 0);
        // One axis followed through the poses (most steps small: the rotated axis is tested).
        let mut axis = Axis::new();
        let mut pose64 = [0.0; POSE];
        for step in 0..4000 {
            if step % 8 == 0 {
                pose64 = [
                    rng.random_range(-15.0..15.0),
                    rng.random_range(-30.0..30.0),
                    rng.random_range(-6.0..6.0),
                    rng.random_range(-40.0..40.0),
                    rng.random_range(-1.0..1.0),
                ];
            } else {
                pose64[3] += rng.random_range(-0.02..0.03);
                pose64[4] += rng.random_range(-0.02..0.02);
            }
            let pose: [T; POSE] = pose64.map(T::of);
            let (ph, th) = (pose[3].f64(), pose[4].f64());
            let psi0 = p.psi0.f64();
            let mut lm: [Vec<T>; 3] = [Vec::new(), Vec::new(), Vec::new()];
            for _ in 0..16 {
                // Target angles: an edge, plus or minus a few ulps to a few margins.
                let jitter = |rng: &mut dyn rand::RngCore| {
                    let scale = [1e-15, 1e-12, 1e-9, 1e-7, 1e-6, 1e-5, 1e-4, 1e-3, 0.1];
                    scale[rng.random_range(0..scale.len())] * rng.random_range(-1.0..1.0)
                };
                let az = match rng.random_range(0..4) {
                    0 => p.half_az.f64(),
                    1 => -p.half_az.f64(),
                    2 => std::f64::consts::PI,
                    _ => 0.0,
                } + jitter(rng);
                let el = match rng.random_range(0..3) {
                    0 => p.half_el.f64(),
                    1 => -p.half_el.f64(),
                    _ => 0.0,
                } + jitter(rng);
                let r = match rng.random_range(0..3) {
                    0 => p.range.f64() * (1.0 + jitter(rng)),
                    1 => 1e-20,
                    _ => rng.random_range(0.5..40.0),
                };
                let ang = az + ph + psi0 + th;
                let h = [
                    math::cos(el) * math::cos(ang),
                    math::cos(el) * math::sin(ang),
                    math::sin(el),
                ];
                let straight_up = rng.random_range(0..20) == 0;
                for c in 0..3 {
                    let dir = if straight_up {
                        p.k_h[c].f64()
                    } else {
                        h[0] * p.i_h[c].f64() + h[1] * p.j_h[c].f64() + h[2] * p.k_h[c].f64()
                    };
                    lm[c].push(T::of(pose64[c] + r * dir));
                }
            }
            // The screen's pose: the exact one, or (perturbed) one within a slack of it.
            let (screen_pose, slack) = if perturbed {
                let size = [1e-12, 1e-9, 1e-6, 1e-4][rng.random_range(0..4)];
                let mut hat = pose;
                let mut slack = Slack::default();
                for c in 0..POSE {
                    let off = size * rng.random_range(-1.0..1.0);
                    hat[c] = T::of(pose[c].f64() + off);
                    let moved = (hat[c].f64() - pose[c].f64()).abs() * (1.0 + 1e-9);
                    if c < 3 {
                        slack.pos += moved;
                    } else {
                        slack.ang += moved;
                    }
                }
                (hat, slack)
            } else {
                (pose, Slack::default())
            };
            let decide = |axis: &mut Axis, lm: &[Vec<T>; 3], flags: &mut [u8]| {
                let mut frame = Frame::default();
                frame.fit(lm[0].len());
                frame.fill(&p, lm);
                let (mut seen, unsure) =
                    count_visible(&screen, axis, &screen_pose, slack, &frame, flags);
                if unsure {
                    for (i, &f) in flags.iter().enumerate() {
                        seen += u32::from(
                            f != 0 && reference_visible(&p, &pose, [lm[0][i], lm[1][i], lm[2][i]]),
                        );
                    }
                }
                seen
            };
            // All 16 at once, and each alone (so that errors cannot cancel in the count).
            let mut flags = vec![0u8; 16];
            let fast = decide(&mut axis, &lm, &mut flags);
            let mut slow = 0;
            for one in (0..16).map(|i| [lm[0][i], lm[1][i], lm[2][i]]) {
                let reference = reference_visible(&p, &pose, one);
                let single = one.map(|x| vec![x]);
                let alone = decide(&mut Axis::new(), &single, &mut [0u8]);
                assert_eq!(
                    alone,
                    u32::from(reference),
                    "pose {pose:?}, screen pose {screen_pose:?}, landmark {one:?}"
                );
                slow += u32::from(reference);
            }
            assert_eq!(fast, slow, "pose {pose:?}");
            checked += 16;
            seen += slow as usize;
        }
        (checked, seen)
    }

    #[test]
    fn screen_and_reference_agree_at_every_edge() {
        let mut rng = rand::rngs::StdRng::seed_from_u64(3);
        for perturbed in [false, true] {
            let (n64, s64) = edges::<f64>(&mut rng, perturbed);
            let (n32, s32) = edges::<f32>(&mut rng, perturbed);
            // Both outcomes occur often (the test is not all-in or all-out).
            assert!(s64 * 10 > n64 && s64 * 10 < 9 * n64, "{s64} of {n64}");
            assert!(s32 * 10 > n32 && s32 * 10 < 9 * n32, "{s32} of {n32}");
        }
    }
}
