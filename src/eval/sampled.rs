//! The fast sampled TUO rollout: the same bits as the scalar reference
//! ([`super::rollout::sample_terminal_reference`]), in batched, vector-friendly loops.
//!
//! A sampled TUO rollout needs the truth alone: draw it from the belief (`x = x̂ + L z`), drive
//! its pose with process noise, and count the mapped landmarks it sees at each step. The
//! reference does this one normal and one landmark at a time, with two `atan2` and two `sqrt`
//! per landmark-step. Here:
//! - all Philox blocks of a sample (the init's `⌈n/4⌉`, the steps' two each) are generated in
//!   one batch, 16 counters at a time in the rollout's own vector registers
//!   ([`crate::rng::philox_many`]); the init's Box-Muller is `libm`'s algorithm in lanes
//!   (`exact`, the same bits), the steps' is approximated with a certified bound (`approx`,
//!   below; for a step's second block only its first normal is needed and computed);
//! - `L z` runs down the columns of the factor ([`SectorData::chol_cols`]), with the same
//!   fused multiply-adds per entry in the same order as the reference;
//! - visibility is first decided by a certified screen over all landmarks at once
//!   (`sampled/screen.rs`): the sight vector `d` is computed in `T` exactly as
//!   [`sight`](crate::model::sensor::sight) does, then widened to `f64` and tested
//!   against the field of view with a margin ([`Screen`]) that covers every rounding of the
//!   reference's own test (its `sqrt`, `atan2`, the angle subtractions and the wrap). Only a
//!   landmark inside the margin (a fraction of a percent) is decided by the reference's test
//!   itself. So the count of seen landmark-steps, the only thing TUO keeps, is the reference's.
//!
//! The bit-for-bit agreement is tested in `tests/sampled_rollouts.rs` (both precisions, wide
//! and narrow fields of view, random keys) and the screen's margins are derived in
//! [`Screen::new`].

use super::problem::{col_start, SectorData};
use super::rollout::RolloutCost;
use crate::model::orbit::{step_pose, POSE};
use crate::model::params::{Params, Real};
use crate::rng::{
    box_muller, box_muller_first, key_of, philox_many, uniform_co, uniform_oc, Stream, Tuple,
};

mod approx;
mod exact;
mod screen;

use screen::{count_visible, reference_visible, Axis};
pub use screen::{Frame, Screen, Slack};

/// Working memory of the fast path (one per thread, sized on first use; no allocation per
/// draw or per rollout once warm).
#[derive(Clone, Debug)]
pub struct TruthScratch<T> {
    ctr: Vec<[u32; 4]>,
    words: Vec<[u32; 4]>,
    init_normals: Vec<f32>,
    z: Vec<T>,
    truth: Vec<T>,
    lm: [Vec<T>; 3],
    frame: Frame,
    flags: Vec<u8>,
    /// Box-Muller inputs of the steps (three pairs each) and the approximate normals.
    bm_u: Vec<f64>,
    bm_ang: Vec<f64>,
    bm_cos: Vec<f64>,
    bm_sin: Vec<f64>,
    noise: Vec<[f64; POSE]>,
    /// The approximate headings before each step, their sines and cosines, and `ω` per step.
    heading: Vec<f64>,
    heading_sin: Vec<f64>,
    heading_cos: Vec<f64>,
    omega: Vec<T>,
    /// Steps run, and steps the exact pose was advanced through (the fallback's share).
    steps: u64,
    exact_steps: u64,
}

impl<T: Real> TruthScratch<T> {
    /// Sizes every buffer for a rollout of state dimension `n` with `landmarks` landmarks
    /// over `steps` steps: the one place the fast path's buffers are sized, called by each
    /// sample and, before a batch, for every worker ([`super::rollout::Scratch::fit`]), so
    /// that no buffer grows inside a batch whichever worker scores which candidate.
    pub(super) fn fit(&mut self, n: usize, landmarks: usize, steps: usize) {
        let init_blocks = n.div_ceil(4);
        let blocks = init_blocks + 2 * steps;
        self.ctr.resize(blocks, [0; 4]);
        self.words.resize(blocks, [0; 4]);
        self.init_normals.resize(4 * init_blocks, 0.0);
        self.z.resize(4 * init_blocks, T::zero());
        self.truth.clear();
        self.truth.reserve(n);
        for lm in &mut self.lm {
            lm.resize(landmarks, T::zero());
        }
        self.frame.fit(landmarks);
        self.flags.resize(landmarks, 0);
        for v in [
            &mut self.bm_u,
            &mut self.bm_ang,
            &mut self.bm_cos,
            &mut self.bm_sin,
        ] {
            v.resize(3 * steps, 0.0);
        }
        self.noise.resize(steps, [0.0; POSE]);
        for v in [
            &mut self.heading,
            &mut self.heading_sin,
            &mut self.heading_cos,
        ] {
            v.resize(steps, 0.0);
        }
        self.omega.resize(steps, T::zero());
    }
}

impl<T> TruthScratch<T> {
    /// The share of the steps run with this scratch that the exact pose was advanced through
    /// (the fallback of the screen; 0 before any step).
    pub fn exact_pose_share(&self) -> f64 {
        if self.steps == 0 {
            0.0
        } else {
            self.exact_steps as f64 / self.steps as f64
        }
    }
}

impl<T> Default for TruthScratch<T> {
    fn default() -> Self {
        TruthScratch {
            ctr: Vec::new(),
            words: Vec::new(),
            init_normals: Vec::new(),
            z: Vec::new(),
            truth: Vec::new(),
            lm: [Vec::new(), Vec::new(), Vec::new()],
            frame: Frame::default(),
            flags: Vec::new(),
            bm_u: Vec::new(),
            bm_ang: Vec::new(),
            bm_cos: Vec::new(),
            bm_sin: Vec::new(),
            noise: Vec::new(),
            heading: Vec::new(),
            heading_sin: Vec::new(),
            heading_cos: Vec::new(),
            omega: Vec::new(),
            steps: 0,
            exact_steps: 0,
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

/// Error bounds of the approximate pose (see [`tuo_sample`]): absolute, per coordinate.
#[derive(Clone, Copy, Debug, Default)]
struct PoseError {
    x: f64,
    y: f64,
    z: f64,
    phi: f64,
    theta: f64,
}

/// The exact (reference) pose, advanced step by step on demand with `libm` and the exact
/// normals: only when the widened screen is unsure of a landmark.
struct ExactPose<T> {
    pose: [T; POSE],
    next: usize,
}

impl<T: Real> ExactPose<T> {
    /// The reference's pose after step `k` (steps `next..=k` applied now).
    fn at(
        &mut self,
        p: &Params<T>,
        k: usize,
        omega: &[T],
        words: &[[u32; 4]],
        draws: Draws,
    ) -> &[T; POSE] {
        while self.next <= k {
            let j = self.next;
            step_pose(p, &mut self.pose, omega[j]);
            let v = match draws {
                Draws::Philox => {
                    let a = box_muller(words[2 * j]);
                    [
                        a[0],
                        a[1],
                        a[2],
                        a[3],
                        box_muller_first(words[2 * j + 1][0], words[2 * j + 1][1]),
                    ]
                }
                Draws::Zero => [0.0; POSE],
            };
            for (c, x) in self.pose.iter_mut().enumerate() {
                *x = p.q_sigma[c].mul_add(T::of(f64::from(v[c])), *x);
            }
            self.next += 1;
        }
        &self.pose
    }
}

crate::simd::multiversioned! {
    /// One sample's terminal TUO cost (minus the landmark-steps seen) and the count: bit for bit
    /// what [`super::rollout::sample_terminal_reference`] returns for [`super::kinds::CostKind::Tuo`].
    ///
    /// The truth's landmarks are drawn exactly (the reference's normals and `L z`). Its pose is
    /// run on the approximations of `approx` (Box-Muller's normals and the heading's `sin_cos`
    /// in vector loops instead of `libm`), with a running bound of its error against the
    /// reference's pose (`PoseError`); the screen widens its margins by that bound ([`Slack`])
    /// and every landmark it is then unsure of is decided by the reference's test on the exact
    /// pose (`ExactPose`, computed up to that step on first need).
    ///
    /// The whole rollout is compiled also for AVX2 + FMA and for AVX-512 and the version for this
    /// CPU runs ([`Simd::detected`](crate::simd::Simd::detected)): in a build for the baseline the screen then runs 4 or 8
    /// `f64` lanes instead of SSE2's 2, and the `mul_add`s of `L z`, of the pose and of the
    /// approximations are FMA instructions instead of `libm` calls. `mul_add` is correctly
    /// rounded either way and Rust contracts nothing else, so every version gives the same bits.
    pub fn tuo_sample<T: Real>(
        d: &SectorData<T>,
        screen: &Screen,
        key: (u64, u32, u32, u32),
        sample: u32,
        eta: &[T],
        s: &mut TruthScratch<T>,
        draws: Draws,
    ) -> RolloutCost<T> => tuo_sample_body
}

/// The body of [`tuo_sample`], inlined into each version (as are the helpers it calls per
/// rollout and per step, so that they are compiled for the same instructions).
#[inline(always)]
fn tuo_sample_body<T: Real>(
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
    // Counters: the init's blocks, then two per step (indexed writes into buffers sized once,
    // so that the loops are compiled into this version rather than called).
    s.fit(n, nl, steps);
    let init = Tuple::new(seed, sector, iteration, candidate, sample, 0);
    for (b, c) in s.ctr[..init_blocks].iter_mut().enumerate() {
        *c = init.counter(Stream::RolloutInit, b as u32);
    }
    for (k, c) in s.ctr[init_blocks..].chunks_exact_mut(2).enumerate() {
        let t = Tuple::new(seed, sector, iteration, candidate, sample, k as u32 + 1);
        c[0] = t.counter(Stream::RolloutStep, 0);
        c[1] = t.counter(Stream::RolloutStep, 1);
    }
    if draws == Draws::Philox {
        philox_many(key_of(seed), &s.ctr, &mut s.words);
    }
    let widen = |x: f32| T::of(f64::from(x));
    // Normals of the init: Box-Muller's bits, in lanes (`exact`).
    match draws {
        Draws::Philox => exact::box_muller_many(&s.words[..init_blocks], &mut s.init_normals),
        Draws::Zero => s.init_normals.fill(0.0),
    }
    for (z, &v) in s.z.iter_mut().zip(&s.init_normals) {
        *z = widen(v);
    }
    // Truth x = x̂ + L z, column by column (per entry: fma over j = 0..=i, as the reference).
    s.truth.clear();
    s.truth.extend_from_slice(&d.x0);
    let mut start = 0;
    for j in 0..n {
        debug_assert_eq!(start, col_start(n, j));
        let zj = s.z[j];
        let col = &d.chol_cols[start..start + n - j];
        for (t, &l) in s.truth[j..n].iter_mut().zip(col) {
            *t = l.mul_add(zj, *t);
        }
        start += n - j;
    }
    // Approximate step noise: Box-Muller's three pairs per step in one vector loop.
    // (The words leave the scratch for the rest of the rollout, so that it can be borrowed.)
    let words = std::mem::take(&mut s.words);
    let step_words = &words[init_blocks..];
    approx_step_normals(step_words, draws, s);
    // Landmarks by coordinate (they do not move).
    for (c, lm) in s.lm.iter_mut().enumerate() {
        for (i, x) in lm.iter_mut().enumerate() {
            *x = s.truth[POSE + 3 * i + c];
        }
    }
    let p = &d.params;
    s.frame.fill(p, &s.lm);
    // ω per step (the same on both poses) and the approximate heading before each step.
    let mut omega = d.omega0;
    for (k, w) in s.omega.iter_mut().enumerate() {
        omega = eta[k / d.steps_per_box].mul_add(p.dt, omega);
        *w = omega;
    }
    let ndt = p.n * p.dt;
    let mut phi = s.truth[3];
    for (h, v) in s.heading.iter_mut().zip(&s.noise[..steps]) {
        *h = phi.f64();
        phi = p.q_sigma[3].mul_add(T::of(v[3]), phi + ndt);
    }
    // The approximations hold for moderate headings; otherwise the exact pose throughout.
    let approximate = screen.enabled && s.heading.iter().all(|h| h.abs() <= approx::SIN_COS_MAX);
    if approximate {
        approx::sin_cos_many(&s.heading, &mut s.heading_sin, &mut s.heading_cos);
    }
    let mut pose = [T::zero(); POSE];
    pose.copy_from_slice(&s.truth[..POSE]);
    let mut exact = ExactPose { pose, next: 0 };
    let unit = 0.5 * T::epsilon().f64();
    let sc_err = approx::SIN_COS_ABS + 4.0 * unit;
    let (an, a2n, bn) = (
        (p.alpha * ndt).f64().abs(),
        ((p.alpha + p.alpha) * ndt).f64().abs(),
        (p.beta * ndt).f64().abs(),
    );
    let q = p.q_sigma.map(|v| v.f64().abs());
    let ndt64 = ndt.f64().abs();
    let mut err = PoseError::default();
    let mut seen = 0u32;
    let mut axis = Axis::new();
    for k in 0..steps {
        let omega = s.omega[k];
        let (screen_pose, slack) = if approximate {
            // The reference's `step_pose` and noise, on the approximate sine, cosine and
            // normals; the bounds add each operation's input error and both paths' rounding.
            let (sn, cs) = (s.heading_sin[k], s.heading_cos[k]);
            let (sn, cs) = (T::of(sn), T::of(cs));
            pose[0] = pose[0] + p.alpha * cs * ndt;
            pose[1] = pose[1] - (p.alpha + p.alpha) * sn * ndt;
            pose[2] = pose[2] + p.beta * cs * ndt;
            pose[3] = pose[3] + ndt;
            pose[4] = pose[4] + omega * p.dt;
            let v = s.noise[k];
            for (j, x) in pose.iter_mut().enumerate() {
                *x = p.q_sigma[j].mul_add(T::of(v[j]), *x);
            }
            let dn = |j: usize| approx::NORMAL_REL * v[j].abs() + approx::NORMAL_ABS;
            let noise = |j: usize| q[j] * v[j].abs();
            let dsc = err.phi + sc_err;
            let round = 16.0 * unit;
            err.x +=
                an * dsc + q[0] * dn(0) + round * (pose[0].f64().abs() + an + noise(0) + err.x);
            err.y +=
                a2n * dsc + q[1] * dn(1) + round * (pose[1].f64().abs() + a2n + noise(1) + err.y);
            err.z +=
                bn * dsc + q[2] * dn(2) + round * (pose[2].f64().abs() + bn + noise(2) + err.z);
            let wdt = (omega * p.dt).f64().abs();
            err.phi += q[3] * dn(3) + round * (pose[3].f64().abs() + ndt64 + noise(3) + err.phi);
            err.theta += q[4] * dn(4) + round * (pose[4].f64().abs() + wdt + noise(4) + err.theta);
            let slack = Slack {
                pos: (err.x + err.y + err.z) * (1.0 + 1e-9),
                ang: (err.phi + err.theta) * (1.0 + 1e-9),
            };
            (pose, slack)
        } else {
            (
                *exact.at(p, k, &s.omega, step_words, draws),
                Slack::default(),
            )
        };
        let (sure, unsure) = count_visible(
            screen,
            &mut axis,
            &screen_pose,
            slack,
            &s.frame,
            &mut s.flags,
        );
        seen += sure;
        if unsure {
            let exact_pose = exact.at(p, k, &s.omega, step_words, draws);
            for (i, &f) in s.flags.iter().enumerate() {
                if f != 0 && reference_visible(p, exact_pose, [s.lm[0][i], s.lm[1][i], s.lm[2][i]])
                {
                    seen += 1;
                }
            }
        }
    }
    s.words = words;
    s.steps += steps as u64;
    s.exact_steps += exact.next as u64;
    let seen = T::of(f64::from(seen));
    RolloutCost {
        cost: -seen,
        observed: seen,
    }
}

/// The five pose normals of every step by the approximations of [`approx`], into `s.noise`
/// (in `f64`; zero for [`Draws::Zero`]). Per step Box-Muller's pairs `(w0, w1)`, `(w2, w3)`
/// of the first block and `(w0, w1)` of the second, as [`box_muller`] and
/// [`box_muller_first`] pair them; the uniforms and the `f32` angle are the same numbers.
#[inline(always)]
fn approx_step_normals<T>(words: &[[u32; 4]], draws: Draws, s: &mut TruthScratch<T>) {
    let steps = words.len() / 2;
    debug_assert_eq!(s.noise.len(), steps, "sized by `TruthScratch::fit`");
    if draws == Draws::Zero {
        s.noise.fill([0.0; POSE]);
        return;
    }
    // (Indexed writes into buffers sized once: no capacity check per element.)
    debug_assert_eq!(s.bm_u.len(), 3 * steps, "sized by `TruthScratch::fit`");
    for (k, w) in words.chunks_exact(2).enumerate() {
        let (a, b) = (w[0], w[1]);
        for (j, (wu, wa)) in [(a[0], a[1]), (a[2], a[3]), (b[0], b[1])]
            .into_iter()
            .enumerate()
        {
            s.bm_u[3 * k + j] = f64::from(uniform_oc(wu));
            s.bm_ang[3 * k + j] = f64::from(std::f32::consts::TAU * uniform_co(wa));
        }
    }
    approx::box_muller_many(&s.bm_u, &s.bm_ang, &mut s.bm_cos, &mut s.bm_sin);
    for (k, v) in s.noise.iter_mut().enumerate() {
        let (c, sn) = (&s.bm_cos[3 * k..3 * k + 3], &s.bm_sin[3 * k..3 * k + 3]);
        *v = [c[0], sn[0], c[1], sn[1], c[2]];
    }
}
