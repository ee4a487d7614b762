//! The stopping screen (MODEL.md §8; MODEL-DECISIONS.md, "Stopping screen"): whether the
//! sensor, at the end of a candidate's sector (a box boundary) with nominal θ and rate ω, can
//! still come to rest inside ±θ_max.
//!
//! The integrator is the rollout's: per step `ω ← ω + η δt`, then `θ ← θ + ω δt`, with η held
//! over each box of `K` steps and `|η| ≤ a_max`. Braking without reversing ω, the least travel
//! before rest is that of the front-loaded profile: full braking `−sgn(ω) a_max` for
//! `m = max(⌈|ω|/c⌉ − 1, 0)` whole boxes (`c = a_max K δt`, the rate one box removes), then one
//! box at the acceleration that leaves `ω = 0` at its end. With `s = K m` steps of full braking
//! and `r = |ω| − m c` the rate left for the last box,
//!
//! `D = δt (s |ω| − a_max δt s(s+1)/2 + r (K−1)/2)`,
//!
//! and the stopping point is `θ + sgn(ω) D`. Any other non-reversing braking profile has, step
//! by step, a rate at least as large (each step removes at most `a_max δt`, each box ends no
//! lower than the front-loaded one's), so it travels at least `D`. θ is monotone on the way, so
//! a candidate whose path stayed inside passes when `|θ + sgn(ω) D| ≤ θ_max`. The set of states
//! that pass is invariant under the stopping profile (one box of it leaves the stopping point
//! where it was), so from a state that passes some box-held profile keeps the nominal θ inside
//! for every later sector: only noise and the filter's updates of θ can leave the planner
//! nothing feasible.
//!
//! The continuous bound `θ + ω|ω|/(2 a_max)` is not conservative here: it assumes the rate can
//! be removed at full braking to the last instant, but with η held per box the last box removes
//! `r ≤ c` over all its `K` steps (`r (K−1) δt / 2` against `r²/(2 a_max)`).

use crate::model::params::{Params, Real};

/// The constants of the stopping screen, derived in `f64` and rounded once to `T`, so that the
/// `f32` instance and the shader (`stop_point` in `shaders/stopping.wgsl`, from the `Sector`
/// uniform's `brake_*` fields) compute with the same numbers.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Braking<T> {
    /// Filter step `δt`.
    pub dt: T,
    /// `a_max δt`: the rate one step of full braking removes.
    pub per_step: T,
    /// `c = a_max K δt`: the rate one box of full braking removes.
    pub per_box: T,
    /// `1 / c`.
    pub inv_per_box: T,
    /// `K`, the steps per box.
    pub steps: T,
    /// `(K − 1) / 2`: the last box's travel per unit of the rate it removes, in steps.
    pub tail: T,
}

impl Braking<f64> {
    /// The screen's constants for `params` (its `δt` and `a_max`) and `steps_per_box` steps per
    /// box.
    pub fn new(params: &Params<f64>, steps_per_box: usize) -> Self {
        let k = steps_per_box as f64;
        let per_step = params.a_max * params.dt;
        let per_box = per_step * k;
        Braking {
            dt: params.dt,
            per_step,
            per_box,
            inv_per_box: 1.0 / per_box,
            steps: k,
            tail: 0.5 * (k - 1.0),
        }
    }

    /// The same constants rounded to precision `T`.
    pub fn cast<T: Real>(&self) -> Braking<T> {
        Braking {
            dt: T::of(self.dt),
            per_step: T::of(self.per_step),
            per_box: T::of(self.per_box),
            inv_per_box: T::of(self.inv_per_box),
            steps: T::of(self.steps),
            tail: T::of(self.tail),
        }
    }
}

impl<T: Real> Braking<T> {
    /// Where θ comes to rest from `(theta, omega)` at a box boundary under the least-travel
    /// braking profile (the module's `θ + sgn(ω) D`). The shader's `stop_point` does the same
    /// operations in the same order.
    #[inline(always)]
    pub fn stop_point(&self, theta: T, omega: T) -> T {
        let w = omega.abs();
        let m = ((w * self.inv_per_box).ceil() - T::one()).max(T::zero());
        let s = m * self.steps;
        let r = (-m).mul_add(self.per_box, w);
        let full = (-self.per_step).mul_add(T::of(0.5) * s * (s + T::one()), s * w);
        // D / δt, signed (negation is exact), then one fma: a product followed by a sum is
        // where a shader compiler may contract differently from the CPU.
        let steps = r.mul_add(self.tail, full);
        let signed = if omega < T::zero() { -steps } else { steps };
        signed.mul_add(self.dt, theta)
    }

    /// Whether the sensor can still come to rest inside `±theta_max` from `(theta, omega)`.
    #[inline(always)]
    pub fn can_stop(&self, theta_max: T, theta: T, omega: T) -> bool {
        self.stop_point(theta, omega).abs() <= theta_max
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn braking(dt: f64, a: f64, k: usize) -> Braking<f64> {
        let k_f = k as f64;
        Braking {
            dt,
            per_step: a * dt,
            per_box: a * dt * k_f,
            inv_per_box: 1.0 / (a * dt * k_f),
            steps: k_f,
            tail: 0.5 * (k_f - 1.0),
        }
    }

    /// One box of `k` steps at `eta` on the rollout's integrator.
    fn run_box(theta: f64, omega: f64, eta: f64, dt: f64, k: usize) -> (f64, f64, f64) {
        let (mut th, mut om, mut peak) = (theta, omega, theta.abs());
        for _ in 0..k {
            om = eta.mul_add(dt, om);
            th = om.mul_add(dt, th);
            peak = peak.max(th.abs());
        }
        (th, om, peak)
    }

    /// The front-loaded profile simulated step by step: whole boxes of full braking while the
    /// rate is more than one box removes, then the box that leaves ω = 0; θ where it rests and
    /// the largest |θ| on the way.
    fn simulate_stop(theta: f64, omega: f64, dt: f64, a: f64, k: usize) -> (f64, f64) {
        let (mut th, mut om, mut peak) = (theta, omega, theta.abs());
        let c = a * dt * k as f64;
        for _ in 0..100_000 {
            if om == 0.0 {
                break;
            }
            let eta = if om.abs() > c * (1.0 + 1e-12) {
                -a * om.signum()
            } else {
                -om / (dt * k as f64)
            };
            let (t, o, p) = run_box(th, om, eta, dt, k);
            (th, om, peak) = (t, if o.abs() < 1e-12 { 0.0 } else { o }, peak.max(p));
        }
        assert_eq!(om, 0.0, "the profile came to rest");
        (th, peak)
    }

    const CASES: [(f64, f64, usize); 4] = [
        (0.055, 0.8, 10),
        (0.055, 0.8, 1),
        (0.01, 2.0, 7),
        (0.55, 0.3, 100),
    ];

    /// The closed form equals the simulated front-loaded profile's resting θ (which is also its
    /// largest |θ|: θ is monotone), for both signs of ω, rates below one box's and many boxes',
    /// rates on the box boundaries, and ω = 0 (D = 0).
    #[test]
    fn closed_form_matches_the_simulated_stop() {
        for (dt, a, k) in CASES {
            let b = braking(dt, a, k);
            let c = a * dt * k as f64;
            for omega in [
                0.0,
                1e-9,
                0.1 * c,
                0.5 * c,
                c,
                1.5 * c,
                2.0 * c,
                3.7 * c,
                25.3 * c,
            ] {
                for sign in [1.0, -1.0] {
                    for theta in [0.0, 0.3, -0.7] {
                        let om = sign * omega;
                        let (rest, peak) = simulate_stop(theta, om, dt, a, k);
                        let stop = b.stop_point(theta, om);
                        let scale = 1.0 + rest.abs();
                        assert!(
                            (stop - rest).abs() <= 1e-9 * scale,
                            "dt {dt} a {a} K {k} θ {theta} ω {om}: closed {stop}, simulated {rest}"
                        );
                        assert!(peak <= rest.abs().max(theta.abs()) * (1.0 + 1e-12));
                        if omega == 0.0 {
                            assert_eq!(stop, theta);
                        } else {
                            assert!(sign * (stop - theta) >= 0.0, "θ {theta} ω {om}");
                        }
                    }
                }
            }
        }
    }

    /// Optimality, by brute force over one box: from any state, no acceleration in
    /// `[−a_max, a_max]` (a fine grid) that does not reverse ω leads to a state whose
    /// stopping point lies nearer θ's start than the closed form's (`D(x) ≤ D(x₁)` in the
    /// direction of travel), and the front-loaded box keeps it where it was.
    #[test]
    fn no_box_profile_stops_shorter() {
        for (dt, a, k) in CASES {
            let b = braking(dt, a, k);
            let c = a * dt * k as f64;
            for omega in [0.05 * c, 0.6 * c, c, 1.3 * c, 4.2 * c] {
                for sign in [1.0, -1.0] {
                    let (theta, om) = (0.2, sign * omega);
                    let stop = b.stop_point(theta, om);
                    for i in 0..=400 {
                        let eta = a * (i as f64 / 200.0 - 1.0);
                        let (t1, o1, _) = run_box(theta, om, eta, dt, k);
                        // ω is linear over the box: it reversed iff it ends reversed.
                        if o1 * om < 0.0 {
                            continue;
                        }
                        let later = b.stop_point(t1, o1);
                        assert!(
                            sign * (later - stop) >= -1e-9 * (1.0 + stop.abs()),
                            "K {k} ω {om} η {eta}: stops at {later}, closed form {stop}"
                        );
                    }
                    let eta = if omega > c {
                        -a * sign
                    } else {
                        -om / (dt * k as f64)
                    };
                    let (t1, o1, _) = run_box(theta, om, eta, dt, k);
                    let kept = b.stop_point(t1, o1);
                    assert!(
                        (kept - stop).abs() <= 1e-9 * (1.0 + stop.abs()),
                        "{kept} {stop}"
                    );
                }
            }
        }
    }

    /// At the bound: a state whose stopping point is a hair inside θ_max passes, one a hair
    /// outside fails, on either side; at rest on the bound it passes, just outside it fails.
    #[test]
    fn the_bound_itself_passes() {
        let (dt, a, k) = (0.055, 0.8, 10);
        let b = braking(dt, a, k);
        let theta_max = 1.0;
        for sign in [1.0, -1.0] {
            let om = sign * 1.234;
            let travel = b.stop_point(0.0, om);
            let theta = sign * theta_max - travel;
            assert!(b.can_stop(theta_max, theta - sign * 1e-12, om));
            assert!(!b.can_stop(theta_max, theta + sign * 1e-9, om));
            assert!(b.can_stop(theta_max, sign * theta_max, 0.0));
            assert!(!b.can_stop(theta_max, sign * (theta_max + 1e-12), 0.0));
            // Moving inwards from the bound: stops inside unless the far bound is reached.
            assert!(b.can_stop(theta_max, sign * theta_max, -om));
        }
    }

    /// The continuous bound is not conservative with boxes held: a small rate needs a whole
    /// box, so the screen's travel exceeds `ω²/(2 a_max)`; with one step per box and a rate on
    /// a step boundary the two differ by the integrator's `ω δt / 2` (the discrete travel is
    /// shorter).
    #[test]
    fn the_continuous_bound_is_not_the_screen() {
        let (dt, a) = (0.055, 0.8);
        let boxed = braking(dt, a, 10);
        let om = 0.1;
        assert!(boxed.stop_point(0.0, om) > om * om / (2.0 * a) * 2.0);
        let step = braking(dt, a, 1);
        let om = 7.0 * a * dt;
        let gap = om * om / (2.0 * a) - step.stop_point(0.0, om);
        assert!((gap - om * dt / 2.0).abs() < 1e-12, "{gap}");
    }

    /// The `f32` instance is the same expression: within rounding of the `f64` one.
    #[test]
    fn f32_follows_f64() {
        let b = braking(0.055, 0.8, 10);
        let b32 = b.cast::<f32>();
        for om in [0.0, 0.01, 0.44, 1.7, -3.1] {
            let s64 = b.stop_point(0.4, om);
            let s32 = b32.stop_point(0.4f32, om as f32);
            assert!(
                (f64::from(s32) - s64).abs() < 1e-5 * (1.0 + s64.abs()),
                "{om}"
            );
        }
    }
}
