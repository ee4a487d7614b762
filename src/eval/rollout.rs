//! One candidate's rollout over a sector, and its cost (MODEL.md §8-9; Eqs. 24-26, 34).
//!
//! Generic over precision: the `f64` instance is the reference, the `f32` instance mirrors
//! the shader modules under `shaders/` operation by operation (same loops, same order, `fma`
//! where the shader has `fma`).
//!
//! Per step `k` of the sector, with `η` the box's acceleration:
//! `ω ← ω + η δt`, `θ ← θ + ω δt` (Eq. 34, then Eq. 14), the predict, then the updates of the
//! visible mapped landmarks in slot order. A candidate whose nominal θ leaves ±θ_max at any
//! step, or ends the sector where the sensor can no longer come to rest inside ±θ_max
//! ([`super::stopping`]), is infeasible: its cost is `+∞`. Nominal θ is the belief's θ
//! integrated with the candidate's rates, the same in both modes. The actuation cost is
//! `Σ_k ½ R η_k²` over the sector's filter steps.

use super::kinds::{CostKind, Feasibility};
use super::problem::SectorData;
use super::risk::{fold, Risk};
use super::sampled::{tuo_sample, Draws, Screen, TruthScratch};
use crate::model::blocked::{block_for, block_scratch, joint_update_block, Linearise, MAX_BLOCK};
use crate::model::filter::{
    joint_update, landmark_scratch, measurement_update, predict, predict_cov, slot_base, trace,
    Layout,
};
use crate::model::kernel::Aligned;
use crate::model::orbit::{step_pose, POSE};
use crate::model::params::Real;
use crate::model::sensor::{in_azimuth, sight};
use crate::rng::{NormalRun, Stream, Tuple};

/// Per-thread working memory of rollouts, sized for one sector's state. The covariance is
/// kept in the padded layout ([`Layout::padded`]), and it and the landmark update's scratch
/// start on cache lines ([`Aligned`]): same arithmetic, no scalar loop tails, no vector load
/// split across two lines. Kept across candidates and evaluations (the CPU evaluator holds one
/// per worker thread): a rollout allocates nothing and zeroes nothing beyond the load of `P₀`.
#[derive(Clone, Debug)]
pub struct Scratch<T: Real> {
    layout: Layout,
    block: usize,
    p: Aligned<T>,
    b: Aligned<T>,
    eta: Vec<T>,
    x: Vec<T>,
    truth: Vec<T>,
    fast: TruthScratch<T>,
    terminal: Vec<T>,
    seen: Vec<u32>,
    order: Vec<u32>,
}

impl<T: Real> Scratch<T> {
    /// Working memory for state dimension `n`, the expected TCM rollout's landmarks updated
    /// in blocks of the size measured best for this CPU ([`block_for`]).
    pub fn new(n: usize) -> Self {
        Self::with_block(n, block_for(crate::simd::Simd::detected()))
    }

    /// [`Scratch::new`] with blocks of `block` landmarks (1 to [`MAX_BLOCK`]; 1: one
    /// [`joint_update`] per landmark). Every block size gives the same bits.
    pub fn with_block(n: usize, block: usize) -> Self {
        assert!(
            (1..=MAX_BLOCK).contains(&block),
            "1 to {MAX_BLOCK} landmarks per block"
        );
        let layout = Layout::padded(n);
        let b = landmark_scratch(&layout).max(block_scratch(&layout, block));
        Scratch {
            p: Aligned::zeroed(layout.len()),
            b: Aligned::zeroed(b),
            block,
            eta: Vec::new(),
            x: vec![T::zero(); n],
            truth: vec![T::zero(); n],
            fast: TruthScratch::default(),
            terminal: Vec::new(),
            seen: Vec::new(),
            order: Vec::new(),
            layout,
        }
    }

    /// State dimension the scratch is sized for.
    pub fn n(&self) -> usize {
        self.layout.n()
    }

    /// Landmarks per block of the expected TCM rollout.
    pub fn block(&self) -> usize {
        self.block
    }

    /// Sizes every buffer a rollout of `d` with `boxes` accelerations and `samples` samples
    /// uses (the fast path's included), so that scoring a batch grows nothing whichever
    /// candidates this scratch's worker is given ([`crate::eval::cpu`] calls it for every
    /// worker before a batch). `d` must have the dimension the scratch was built for.
    pub fn fit(&mut self, d: &SectorData<T>, boxes: usize, samples: usize) {
        assert_eq!(d.n, self.n(), "a scratch built for this state dimension");
        hold(&mut self.eta, boxes);
        hold(&mut self.terminal, samples);
        hold(&mut self.seen, samples);
        hold(&mut self.order, samples);
        self.fast.fit(d.n, d.landmarks, d.steps);
    }

    /// The buffer [`crate::eval::cpu::score`] converts a candidate's accelerations into,
    /// taken out of the scratch (put it back with [`Scratch::put_eta`] to keep its capacity).
    pub fn take_eta(&mut self) -> Vec<T> {
        std::mem::take(&mut self.eta)
    }

    /// Returns the buffer of [`Scratch::take_eta`].
    pub fn put_eta(&mut self, eta: Vec<T>) {
        self.eta = eta;
    }

    /// The true state the last sampled TCM rollout ([`sample_terminal_reference`]) ended with
    /// (tests).
    pub fn truth(&self) -> &[T] {
        &self.truth
    }

    /// The covariance the last TCM rollout ended with, as a canonical packed triangle
    /// (numerics tests).
    pub fn covariance(&self) -> Vec<T> {
        let n = self.layout.n();
        let mut out = Vec::with_capacity(n * (n + 1) / 2);
        for i in 0..n {
            let r = self.layout.row(i);
            out.extend_from_slice(&self.p[r..=r + i]);
        }
        out
    }
}

/// Makes `v`'s capacity at least `capacity` (its contents kept).
fn hold<V>(v: &mut Vec<V>, capacity: usize) {
    v.reserve(capacity.saturating_sub(v.len()));
}

/// What a rollout reports: its cost and the landmark-steps under observation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct RolloutCost<T> {
    /// Cost to minimise (`+∞` when infeasible).
    pub cost: T,
    /// Mapped landmarks visible, summed over steps (mean over samples in sampled mode).
    pub observed: T,
}

impl<T: Real> RolloutCost<T> {
    /// The cost of a candidate whose nominal θ leaves ±θ_max (or cannot stop inside it at
    /// the sector's end): `+∞`, nothing observed.
    pub fn infeasible() -> Self {
        RolloutCost {
            cost: T::infinity(),
            observed: T::zero(),
        }
    }
}

/// `½ R Σ_k η_k²` and the feasibility of the nominal θ path: inside ±θ_max at every step, and
/// at the sector's end a state from which the sensor can still come to rest inside
/// ([`can_stop`](super::stopping::Braking::can_stop); the shader's `prepare` runs the same
/// operations).
#[inline(always)]
fn actuation<T: Real>(d: &SectorData<T>, eta: &[T]) -> Option<T> {
    let dt = d.params.dt;
    let mut omega = d.omega0;
    let mut theta = d.x0[4];
    let mut sum = T::zero();
    for k in 0..d.steps {
        let e = eta[k / d.steps_per_box];
        sum = e.mul_add(e, sum);
        omega = e.mul_add(dt, omega);
        theta = omega.mul_add(dt, theta);
        if theta.abs() > d.params.theta_max {
            return None;
        }
    }
    if !d.braking.can_stop(d.params.theta_max, theta, omega) {
        return None;
    }
    Some(T::of(0.5) * d.actuation_weight * sum)
}

/// The nominal rate at the sector's end (`ω ← ω + η δt` over its steps, as [`actuation`]).
fn end_rate<T: Real>(d: &SectorData<T>, eta: &[T]) -> T {
    let mut omega = d.omega0;
    for k in 0..d.steps {
        omega = eta[k / d.steps_per_box].mul_add(d.params.dt, omega);
    }
    omega
}

crate::simd::multiversioned! {
    /// The expected rollout: no noise, visibility on the nominal path, covariance through the
    /// EKF's predict and updates (TCM only: TUO needs visibility alone).
    ///
    /// Compiled also for AVX2 + FMA and for AVX-512, and the version for this CPU runs
    /// ([`Simd::detected`](crate::simd::Simd::detected)), as [`tuo_sample`] is: in a build for the baseline the `mul_add`s
    /// of the heading are then FMA instructions instead of `libm` calls and the landmark loop may
    /// use wider vectors. `mul_add` is correctly rounded either way, so the bits are the same.
    pub fn expected<T: Real>(
        d: &SectorData<T>,
        cost: CostKind,
        eta: &[T],
        s: &mut Scratch<T>,
    ) -> RolloutCost<T> => expected_body
}

/// The body of [`expected`], inlined into each version.
#[inline(always)]
fn expected_body<T: Real>(
    d: &SectorData<T>,
    cost: CostKind,
    eta: &[T],
    s: &mut Scratch<T>,
) -> RolloutCost<T> {
    let Some(act) = actuation(d, eta) else {
        return RolloutCost::infeasible();
    };
    let tcm = cost == CostKind::Tcm;
    if tcm {
        s.layout.load(&d.p0, &mut s.p);
    }
    let (nl, dt) = (d.landmarks, d.params.dt);
    let mut omega = d.omega0;
    let mut theta = d.x0[4];
    let mut seen = 0u32;
    // The visible landmarks of a step waiting for their block: slot bases and `H` rows.
    let mut bases = [0usize; MAX_BLOCK];
    let mut hs = [[[T::zero(); 8]; 3]; MAX_BLOCK];
    for k in 0..d.steps {
        let e = eta[k / d.steps_per_box];
        omega = e.mul_add(dt, omega);
        theta = omega.mul_add(dt, theta);
        if tcm {
            predict_cov(&mut s.p, &s.layout, d.g[k], &d.params.q);
        }
        let mut waiting = 0;
        for i in 0..nl {
            let j = k * nl + i;
            if d.in_range[j] && in_azimuth(&d.params, d.bearing[j], theta) {
                seen += 1;
                if !tcm {
                    continue;
                }
                let h = [d.h[3 * j], d.h[3 * j + 1], d.h[3 * j + 2]];
                if s.block == 1 {
                    joint_update(
                        &mut s.p,
                        &s.layout,
                        slot_base(i),
                        &h,
                        &d.params.r,
                        &mut s.b,
                        None,
                    );
                    continue;
                }
                (bases[waiting], hs[waiting]) = (slot_base(i), h);
                waiting += 1;
                if waiting == s.block {
                    let lin = Linearise::Given(&hs[..waiting]);
                    let b = &bases[..waiting];
                    joint_update_block(&mut s.p, &s.layout, b, &d.params.r, &mut s.b, lin);
                    waiting = 0;
                }
            }
        }
        if waiting > 0 {
            let lin = Linearise::Given(&hs[..waiting]);
            let b = &bases[..waiting];
            joint_update_block(&mut s.p, &s.layout, b, &d.params.r, &mut s.b, lin);
        }
    }
    let observed = T::of(f64::from(seen));
    let terminal = if tcm {
        trace(&s.p, &s.layout)
    } else {
        -observed
    };
    RolloutCost {
        cost: terminal + act,
        observed,
    }
}

/// Whether sample `sample`'s true θ leaves ±θ_max at any step of the sector, or ends it where
/// the sensor can no longer come to rest inside ±θ_max (`planner.feasibility = "samples"`):
/// [`sample_theta`]'s largest `|θ|` above θ_max, or its final θ with the sector's final rate
/// (the process noise moves θ, not ω) failing
/// [`can_stop`](super::stopping::Braking::can_stop). The stopping screen applies to each
/// sample's true end state as it does to the nominal one: "samples" judges the bound on every
/// path the candidate is scored on, and a sample that cannot stop leaves the bound in the next
/// sector whatever is planned there.
pub fn sample_leaves_bound<T: Real>(
    d: &SectorData<T>,
    key: (u64, u32, u32, u32),
    sample: u32,
    eta: &[T],
    draws: Draws,
) -> bool {
    let (theta, largest) = sample_theta(d, key, sample, eta, draws);
    largest > d.params.theta_max
        || !d
            .braking
            .can_stop(d.params.theta_max, theta, end_rate(d, eta))
}

/// Sample `sample`'s true θ at the sector's end and its largest `|θ|` over the sector's steps.
/// It is the reference's θ, bit for bit: the truth's initial θ from `x̂ + L z` (row 4 of `L`,
/// `fma` over `j = 0..=4` in order), then per step `θ + ω δt` ([`step_pose`]) and the process
/// noise `σ_θ n₄` ([`sample_terminal_reference`]'s normals), so it is the θ path the sample's
/// visibility is decided on.
pub fn sample_theta<T: Real>(
    d: &SectorData<T>,
    key: (u64, u32, u32, u32),
    sample: u32,
    eta: &[T],
    draws: Draws,
) -> (T, T) {
    let (seed, sector, iteration, candidate) = key;
    let normal = |run: &mut NormalRun, j: u32| match draws {
        Draws::Philox => T::of(f64::from(run.get(j))),
        Draws::Zero => T::zero(),
    };
    let mut init = NormalRun::new(
        Tuple::new(seed, sector, iteration, candidate, sample, 0),
        Stream::RolloutInit,
    );
    let mut theta = d.x0[4];
    for j in 0..POSE {
        theta = d.chol[4 * 5 / 2 + j].mul_add(normal(&mut init, j as u32), theta);
    }
    let (dt, q) = (d.params.dt, d.params.q_sigma[4]);
    let mut omega = d.omega0;
    let mut largest = T::zero();
    for k in 0..d.steps {
        omega = eta[k / d.steps_per_box].mul_add(dt, omega);
        let mut noise = NormalRun::new(
            Tuple::new(seed, sector, iteration, candidate, sample, k as u32 + 1),
            Stream::RolloutStep,
        );
        theta = theta + omega * dt;
        theta = q.mul_add(normal(&mut noise, 4), theta);
        if theta.abs() > largest {
            largest = theta.abs();
        }
    }
    (theta, largest)
}

/// The sampled rollout: `samples` truths drawn from `N(x̂, P)`, each run beside its EKF with
/// process and measurement noise of the filter's model; visibility on the sampled truth. The
/// cost is the mean over samples. TUO does not run the EKF (its cost needs the truth alone).
pub fn sampled<T: Real>(
    d: &SectorData<T>,
    cost: CostKind,
    key: (u64, u32, u32, u32),
    samples: u32,
    eta: &[T],
    s: &mut Scratch<T>,
) -> RolloutCost<T> {
    sampled_with(
        d,
        cost,
        &Risk::MEAN,
        Feasibility::Mean,
        key,
        samples,
        eta,
        s,
        Draws::Philox,
    )
}

/// [`sampled`] with the samples folded by `risk` ([`super::risk`]), θ's bound judged as
/// `feasibility` says (with [`Feasibility::Samples`] a candidate one of whose samples leaves
/// ±θ_max is infeasible, [`sample_leaves_bound`]), and a choice of draws: [`Draws::Zero`] is the
/// test hook that replaces every normal by zero.
#[expect(
    clippy::too_many_arguments,
    reason = "the rollout's inputs, kept apart as in `sampled`"
)]
pub fn sampled_with<T: Real>(
    d: &SectorData<T>,
    cost: CostKind,
    risk: &Risk,
    feasibility: Feasibility,
    key: (u64, u32, u32, u32),
    samples: u32,
    eta: &[T],
    s: &mut Scratch<T>,
    draws: Draws,
) -> RolloutCost<T> {
    let Some(act) = actuation(d, eta) else {
        return RolloutCost::infeasible();
    };
    if feasibility == Feasibility::Samples
        && (0..samples).any(|sample| sample_leaves_bound(d, key, sample, eta, draws))
    {
        return RolloutCost::infeasible();
    }
    let screen = Screen::new(&d.params);
    let mut observed = T::zero();
    s.terminal.clear();
    s.seen.clear();
    for sample in 0..samples {
        let one = match cost {
            CostKind::Tuo => tuo_sample(d, &screen, key, sample, eta, &mut s.fast, draws),
            CostKind::Tcm => sample_terminal_reference(d, cost, key, sample, eta, s, draws),
        };
        s.terminal.push(one.cost);
        s.seen.push(one.observed.f64() as u32);
        observed = observed + one.observed;
    }
    let k = T::of(f64::from(samples));
    RolloutCost {
        cost: fold(risk, &s.terminal, &s.seen, &mut s.order) + act,
        observed: observed / k,
    }
}

/// One sample of a sampled rollout: its terminal cost (trace of `P` for TCM, minus the
/// landmark-steps observed for TUO) without actuation and without the feasibility screen.
/// `key` is `(seed, sector, iteration, candidate)`. TUO runs the fast path
/// ([`super::sampled`]), TCM the reference; both give the reference's bits.
pub fn sample_terminal<T: Real>(
    d: &SectorData<T>,
    cost: CostKind,
    key: (u64, u32, u32, u32),
    sample: u32,
    eta: &[T],
    s: &mut Scratch<T>,
) -> RolloutCost<T> {
    match cost {
        CostKind::Tuo => tuo_sample(
            d,
            &Screen::new(&d.params),
            key,
            sample,
            eta,
            &mut s.fast,
            Draws::Philox,
        ),
        CostKind::Tcm => sample_terminal_reference(d, cost, key, sample, eta, s, Draws::Philox),
    }
}

/// The scalar reference of one sample (the operation order the shaders mirror):
/// one normal and one landmark at a time. The fast TUO path is tested against it bit for bit.
pub fn sample_terminal_reference<T: Real>(
    d: &SectorData<T>,
    cost: CostKind,
    key: (u64, u32, u32, u32),
    sample: u32,
    eta: &[T],
    s: &mut Scratch<T>,
    draws: Draws,
) -> RolloutCost<T> {
    let (seed, sector, iteration, candidate) = key;
    let tcm = cost == CostKind::Tcm;
    let (n, nl, dt) = (d.n, d.landmarks, d.params.dt);
    let normal = |run: &mut NormalRun, j: u32| match draws {
        Draws::Philox => T::of(f64::from(run.get(j))),
        Draws::Zero => T::zero(),
    };
    // Truth from the belief: x = x̂ + L z.
    let mut init = NormalRun::new(
        Tuple::new(seed, sector, iteration, candidate, sample, 0),
        Stream::RolloutInit,
    );
    s.truth[..n].copy_from_slice(&d.x0);
    for j in 0..n {
        let z = normal(&mut init, j as u32);
        for i in j..n {
            s.truth[i] = d.chol[i * (i + 1) / 2 + j].mul_add(z, s.truth[i]);
        }
    }
    if tcm {
        s.x.clear();
        s.x.extend_from_slice(&d.x0);
        s.layout.load(&d.p0, &mut s.p);
    }
    let mut omega = d.omega0;
    let mut seen = 0u32;
    for k in 0..d.steps {
        let e = eta[k / d.steps_per_box];
        omega = e.mul_add(dt, omega);
        let mut noise = NormalRun::new(
            Tuple::new(seed, sector, iteration, candidate, sample, k as u32 + 1),
            Stream::RolloutStep,
        );
        step_pose(&d.params, &mut s.truth, omega);
        for j in 0..POSE {
            s.truth[j] = d.params.q_sigma[j].mul_add(normal(&mut noise, j as u32), s.truth[j]);
        }
        if tcm {
            predict(&d.params, &mut s.x[..n], &mut s.p, &s.layout, omega);
        }
        for i in 0..nl {
            let b = slot_base(i);
            let lm = [s.truth[b], s.truth[b + 1], s.truth[b + 2]];
            let view = sight(&d.params, &s.truth, lm);
            if view.in_range(&d.params) && in_azimuth(&d.params, view.bearing, s.truth[4]) {
                seen += 1;
                if tcm {
                    let mut z = view.z(s.truth[4]);
                    for (c, zc) in z.iter_mut().enumerate() {
                        let v = normal(&mut noise, (POSE + 3 * i + c) as u32);
                        *zc = d.params.r_sigma[c].mul_add(v, *zc);
                    }
                    measurement_update(
                        &d.params,
                        &mut s.x[..n],
                        &mut s.p,
                        &s.layout,
                        i,
                        z,
                        &mut s.b,
                    );
                }
            }
        }
    }
    let seen = T::of(f64::from(seen));
    RolloutCost {
        cost: if tcm { trace(&s.p, &s.layout) } else { -seen },
        observed: seen,
    }
}
