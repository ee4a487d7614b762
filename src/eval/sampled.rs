//! The fast sampled TUO rollout: the same bits as the scalar reference
//! ([`super::rollout::sample_terminal_reference`]), in batched, vector-friendly loops.
//!
//! A sampled TUO rollout needs the truth alone: draw it from the belief (`x = x̂ + L z`), drive
//! its pose with process noise, and count the mapped landmarks it sees at each step. The
//! reference does this one normal and one landmark at a time, with two `atan2` and two `sqrt`
//! per landmark-step. Here:
//! - all Philox blocks of a sample (the init's `⌈n/4⌉`, the steps' two each) are generated in
//!   one batch, 8 counters at a time ([`crate::rng::philox_many`]); Box-Muller is the same `f32`
//!   code (for a step's second block only its first normal is needed and computed);
//! - `L z` runs down the columns of the factor ([`SectorData::chol_cols`]), with the same
//!   fused multiply-adds per entry in the same order as the reference;
//! - visibility is first decided by a certified screen over all landmarks at once: the sight
//!   vector `d` is computed in `T` exactly as [`sight`] does, then widened to `f64` and tested
//!   against the field of view with a margin ([`Screen`]) that covers every rounding of the
//!   reference's own test (its `sqrt`, `atan2`, the angle subtractions and the wrap). Only a
//!   landmark inside the margin (a fraction of a percent) is decided by the reference's test
//!   itself. So the count of seen landmark-steps, the only thing TUO keeps, is the reference's.
//!
//! The bit-for-bit agreement is tested in `tests/sampled_rollouts.rs` (both precisions, wide
//! and narrow fields of view, random keys) and the screen's margins are derived in
//! [`Screen::new`].

use super::rollout::RolloutCost;
use super::sector::{col_start, SectorData};
use crate::model::orbit::{step_pose, POSE};
use crate::model::params::{Params, Real};
use crate::model::sensor::{in_azimuth, sight};
use crate::rng::{box_muller, box_muller_first, key_of, philox_many, Stream, Tuple};

/// Working memory of the fast path (one per thread, sized on first use; no allocation per
/// draw or per rollout once warm).
#[derive(Clone, Debug)]
pub struct TruthScratch<T> {
    ctr: Vec<[u32; 4]>,
    words: Vec<[u32; 4]>,
    z: Vec<T>,
    truth: Vec<T>,
    lm: [Vec<T>; 3],
    noise: Vec<[T; POSE]>,
    flags: Vec<u8>,
}

impl<T> Default for TruthScratch<T> {
    fn default() -> Self {
        TruthScratch {
            ctr: Vec::new(),
            words: Vec::new(),
            z: Vec::new(),
            truth: Vec::new(),
            lm: [Vec::new(), Vec::new(), Vec::new()],
            noise: Vec::new(),
            flags: Vec::new(),
        }
    }
}

/// What a test hook may do to the draws of a sampled rollout.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Draws {
    /// The Philox normals of MODEL.md §9 (every real rollout).
    Philox,
    /// Every normal zero: the truth starts at the mean and moves without noise (tests).
    Zero,
}

/// The certified visibility screen of one step (see the module docs). Built per rollout from
/// the model's constants; `enabled` is false when the field of view is too close to a right
/// angle for the screen's cosine and tangent forms, and then every landmark is decided by the
/// reference test.
#[derive(Clone, Copy, Debug)]
pub struct Screen {
    enabled: bool,
    /// `(range (1 − m_r))²`, `(range (1 + m_r))²`.
    r2_in: f64,
    r2_out: f64,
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
        let enabled = half_el + m < right && half_el > m && half_az < right;
        let m = m.max(MARGIN_FLOOR);
        Screen {
            enabled,
            r2_in: (range * (1.0 - m)).powi(2),
            r2_out: (range * (1.0 + m)).powi(2),
            tel2_in: (half_el - m).tan().powi(2),
            tel2_out: (half_el + m).tan().powi(2),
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
struct Axis {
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
    fn new() -> Axis {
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
    #[inline]
    fn update(&mut self, screen: &Screen, c: f64, big: f64) {
        let delta = c - self.c;
        if self.since < ANCHOR_EVERY && delta.abs() <= ROTATE_MAX {
            let d2 = delta * delta;
            let sd = delta * (1.0 - d2 / 6.0 * (1.0 - d2 / 20.0 * (1.0 - d2 / 42.0)));
            let cd = 1.0 - d2 / 2.0 * (1.0 - d2 / 12.0 * (1.0 - d2 / 30.0 * (1.0 - d2 / 56.0)));
            let (co, si) = (self.cos, self.sin);
            self.cos = co * cd - si * sd;
            self.sin = si * cd + co * sd;
            self.since += 1;
        } else {
            (self.sin, self.cos) = c.sin_cos();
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
                (screen.half_az - m).cos().powi(2)
            } else {
                f64::INFINITY
            };
            self.az_ok = screen.half_az + m < std::f64::consts::FRAC_PI_2 - 0.01;
            self.caz2_out = (screen.half_az + m).cos().powi(2);
        }
    }
}

/// One sample's terminal TUO cost (minus the landmark-steps seen) and the count: bit for bit
/// what [`super::rollout::sample_terminal_reference`] returns for [`crate::config::CostKind::Tuo`].
pub fn tuo_sample<T: Real>(
    d: &SectorData<T>,
    screen: &Screen,
    key: (u64, u32, u32, u32),
    sample: u32,
    eta: &[T],
    s: &mut TruthScratch<T>,
    draws: Draws,
) -> RolloutCost<T> {
    let (seed, sector, iteration, candidate) = key;
    let (n, nl, steps) = (d.n, d.landmarks, d.steps);
    let init_blocks = n.div_ceil(4);
    // Counters: the init's blocks, then two per step.
    s.ctr.clear();
    let init = Tuple::new(seed, sector, iteration, candidate, sample, 0);
    s.ctr
        .extend((0..init_blocks as u32).map(|b| init.counter(Stream::RolloutInit, b)));
    for k in 0..steps {
        let t = Tuple::new(seed, sector, iteration, candidate, sample, k as u32 + 1);
        s.ctr.push(t.counter(Stream::RolloutStep, 0));
        s.ctr.push(t.counter(Stream::RolloutStep, 1));
    }
    s.words.resize(s.ctr.len(), [0; 4]);
    if draws == Draws::Philox {
        philox_many(key_of(seed), &s.ctr, &mut s.words);
    }
    let widen = |x: f32| T::of(f64::from(x));
    // Normals of the init.
    s.z.resize(4 * init_blocks, T::zero());
    for b in 0..init_blocks {
        let z = match draws {
            Draws::Philox => box_muller(s.words[b]),
            Draws::Zero => [0.0; 4],
        };
        for (l, &v) in z.iter().enumerate() {
            s.z[4 * b + l] = widen(v);
        }
    }
    // Truth x = x̂ + L z, column by column (per entry: fma over j = 0..=i, as the reference).
    s.truth.clear();
    s.truth.extend_from_slice(&d.x0);
    for j in 0..n {
        let zj = s.z[j];
        let col = &d.chol_cols[col_start(n, j)..col_start(n, j) + n - j];
        for (t, &l) in s.truth[j..n].iter_mut().zip(col) {
            *t = l.mul_add(zj, *t);
        }
    }
    // Step noise: the five pose normals of each step.
    s.noise.resize(steps, [T::zero(); POSE]);
    for k in 0..steps {
        let (w0, w1) = (
            s.words[init_blocks + 2 * k],
            s.words[init_blocks + 2 * k + 1],
        );
        let v = match draws {
            Draws::Philox => {
                let a = box_muller(w0);
                [a[0], a[1], a[2], a[3], box_muller_first(w1[0], w1[1])]
            }
            Draws::Zero => [0.0; POSE],
        };
        s.noise[k] = v.map(widen);
    }
    // Landmarks by coordinate (they do not move).
    for (c, lm) in s.lm.iter_mut().enumerate() {
        lm.clear();
        lm.extend((0..nl).map(|i| s.truth[POSE + 3 * i + c]));
    }
    s.flags.resize(nl, 0);
    let p = &d.params;
    let mut pose = [T::zero(); POSE];
    pose.copy_from_slice(&s.truth[..POSE]);
    let mut omega = d.omega0;
    let mut seen = 0u32;
    let mut axis = Axis::new();
    for k in 0..steps {
        let e = eta[k / d.steps_per_box];
        omega = e.mul_add(p.dt, omega);
        step_pose(p, &mut pose, omega);
        for (j, x) in pose.iter_mut().enumerate() {
            *x = p.q_sigma[j].mul_add(s.noise[k][j], *x);
        }
        seen += count_visible(p, screen, &mut axis, &pose, &s.lm, &mut s.flags);
    }
    let seen = T::of(f64::from(seen));
    RolloutCost {
        cost: -seen,
        observed: seen,
    }
}

/// Landmarks of `lm` (by coordinate) the reference test sees from `pose`: the screen over all
/// of them, then the reference test for those inside its margin.
#[inline]
fn count_visible<T: Real>(
    p: &Params<T>,
    screen: &Screen,
    axis: &mut Axis,
    pose: &[T; POSE],
    lm: &[Vec<T>; 3],
    flags: &mut [u8],
) -> u32 {
    let nl = flags.len();
    let mut seen = 0u32;
    if !screen.enabled {
        let (lx, ly, lz) = (&lm[0][..nl], &lm[1][..nl], &lm[2][..nl]);
        for ((&x, &y), &z) in lx.iter().zip(ly).zip(lz) {
            seen += u32::from(reference_visible(p, pose, [x, y, z]));
        }
        return seen;
    }
    let (ph, th) = (pose[3].f64(), pose[4].f64());
    let big = ph.abs() + screen.psi0.abs() + th.abs() + 8.0;
    axis.update(screen, ph + screen.psi0 + th, big);
    let (cc, sc) = (axis.cos, axis.sin);
    let (caz2_in, caz2_out, az_ok) = (axis.caz2_in, axis.caz2_out, axis.az_ok);
    let tiny = screen.tiny_rho2;
    let (ih, jh, kh) = (p.i_h, p.j_h, p.k_h);
    let (lx, ly, lz) = (&lm[0][..nl], &lm[1][..nl], &lm[2][..nl]);
    let mut unsure_any = false;
    for i in 0..nl {
        // `d` exactly as `sight` computes it.
        let g = [lx[i] - pose[0], ly[i] - pose[1], lz[i] - pose[2]];
        let d0 = (g[0] * ih[0] + g[1] * ih[1] + g[2] * ih[2]).f64();
        let d1 = (g[0] * jh[0] + g[1] * jh[1] + g[2] * jh[2]).f64();
        let d2 = (g[0] * kh[0] + g[1] * kh[1] + g[2] * kh[2]).f64();
        let rho2 = d0 * d0 + d1 * d1;
        let r2 = rho2 + d2 * d2;
        let e2 = d2 * d2;
        let dot = d0 * cc + d1 * sc;
        let dot2 = dot * dot;
        let flat = rho2 > tiny;
        let surely_in = flat
            & (r2 < screen.r2_in)
            & (e2 < screen.tel2_in * rho2)
            & (dot > 0.0)
            & (dot2 > caz2_in * rho2);
        let surely_out = (r2 > screen.r2_out)
            | (e2 > screen.tel2_out * rho2)
            | (flat & az_ok & ((dot <= 0.0) | (dot2 < caz2_out * rho2)));
        let unsure = !surely_in & !surely_out;
        seen += u32::from(surely_in);
        flags[i] = u8::from(unsure);
        unsure_any |= unsure;
    }
    if unsure_any {
        for (i, &f) in flags.iter().enumerate() {
            if f != 0 && reference_visible(p, pose, [lm[0][i], lm[1][i], lm[2][i]]) {
                seen += 1;
            }
        }
    }
    seen
}

/// The reference's visibility test of one landmark.
#[inline]
fn reference_visible<T: Real>(p: &Params<T>, pose: &[T; POSE], lm: [T; 3]) -> bool {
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
    /// the boresight's own axis, a landmark straight above), at headings up to 40 rad.
    fn edges<T: Real>(rng: &mut impl Rng) -> (usize, usize) {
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
                let h = [el.cos() * ang.cos(), el.cos() * ang.sin(), el.sin()];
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
            // All 16 at once, and each alone (so that errors cannot cancel in the count).
            let mut flags = vec![0u8; 16];
            let fast = count_visible(&p, &screen, &mut axis, &pose, &lm, &mut flags);
            let mut slow = 0;
            for one in (0..16).map(|i| [lm[0][i], lm[1][i], lm[2][i]]) {
                let reference = reference_visible(&p, &pose, one);
                let single = one.map(|x| vec![x]);
                let alone =
                    count_visible(&p, &screen, &mut Axis::new(), &pose, &single, &mut [0u8]);
                assert_eq!(
                    alone,
                    u32::from(reference),
                    "pose {pose:?}, landmark {one:?}"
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
        let (n64, s64) = edges::<f64>(&mut rng);
        let (n32, s32) = edges::<f32>(&mut rng);
        // Both outcomes occur often (the test is not all-in or all-out).
        assert!(s64 * 10 > n64 && s64 * 10 < 9 * n64, "{s64} of {n64}");
        assert!(s32 * 10 > n32 && s32 * 10 < 9 * n32, "{s32} of {n32}");
    }
}
