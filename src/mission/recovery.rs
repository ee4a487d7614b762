//! The recovery profile: what a sector applies when the null profile and every CE candidate
//! leave ±θ_max (MODEL-DECISIONS.md, "Recovery").

use crate::model::params::Params;

/// Stopping point of the nominal θ under full braking, `θ + ω|ω| / (2 a_max)`: where θ comes
/// to rest if the largest acceleration opposes ω from now on (continuous time).
fn stopping_point(theta: f64, omega: f64, a_max: f64) -> f64 {
    theta + omega * omega.abs() / (2.0 * a_max)
}

/// The profile applied when the null profile and every CE candidate leave ±θ_max
/// (MODEL-DECISIONS.md, "Recovery"): the minimum-time bang-bang law of the double integrator
/// `θ̈ = η`, `|η| ≤ a_max`, to rest at θ = 0, sampled box by box on the rollout's integration
/// (`ω ← ω + η δt`, then `θ ← θ + ω δt`, from the belief's θ and the known ω).
///
/// Each box takes the `η ∈ [−a_max, a_max]` that brings the `stopping_point` at the box's
/// end closest to 0. That point grows with η (so does θ and ω at the end), so it is `−a_max`
/// while it stays positive (accelerate towards the bound, or brake an outward rate), `+a_max`
/// while negative, and in the box where the switching curve is crossed the root, found by
/// bisection: full acceleration inwards, one switch, full braking onto θ = 0, ω = 0.
pub fn recovery_profile(
    params: &Params<f64>,
    theta0: f64,
    omega0: f64,
    boxes: usize,
    steps_per_box: usize,
    a_max: f64,
) -> Vec<f64> {
    let dt = params.dt;
    let through = |theta: f64, omega: f64, eta: f64| {
        let (mut th, mut om) = (theta, omega);
        for _ in 0..steps_per_box {
            om = eta.mul_add(dt, om);
            th = om.mul_add(dt, th);
        }
        (th, om)
    };
    let end = |theta: f64, omega: f64, eta: f64| {
        let (th, om) = through(theta, omega, eta);
        stopping_point(th, om, a_max)
    };
    let (mut theta, mut omega) = (theta0, omega0);
    let mut profile = Vec::with_capacity(boxes);
    for _ in 0..boxes {
        let eta = if end(theta, omega, -a_max) >= 0.0 {
            -a_max
        } else if end(theta, omega, a_max) <= 0.0 {
            a_max
        } else {
            let (mut lo, mut hi) = (-a_max, a_max);
            for _ in 0..100 {
                let mid = 0.5 * (lo + hi);
                if mid <= lo || mid >= hi {
                    break;
                }
                if end(theta, omega, mid) < 0.0 {
                    lo = mid;
                } else {
                    hi = mid;
                }
            }
            0.5 * (lo + hi)
        };
        (theta, omega) = through(theta, omega, eta);
        profile.push(eta);
    }
    profile
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::Config;

    /// Far outside the bound at rest, the recovery law re-enters ±θ_max no later than the
    /// continuous minimum-time law to rest at 0 (`2√(θ0/a) − √(2θ_max/a)`) plus one box, and
    /// stays inside from then on, sector after sector.
    #[test]
    fn recovery_reenters_in_minimum_time_and_stays() {
        let config = Config::default();
        let p = Params::from_config(&config).unwrap();
        let (boxes, k) = (5, 10);
        let a = config.sensor.a_max;
        for theta0 in [3.0, -10.0, 135.0] {
            let (mut theta, mut omega) = (theta0, 0.0f64);
            let mut entered: Option<usize> = None;
            let mut step = 0usize;
            for _ in 0..40 {
                for eta in recovery_profile(&p, theta, omega, boxes, k, a) {
                    assert!(eta.abs() <= a);
                    for _ in 0..k {
                        omega = eta.mul_add(p.dt, omega);
                        theta = omega.mul_add(p.dt, theta);
                        step += 1;
                        let inside = theta.abs() <= p.theta_max;
                        match entered {
                            None if inside => entered = Some(step),
                            Some(_) => assert!(inside, "left again at step {step}: θ {theta}"),
                            None => {}
                        }
                    }
                }
            }
            let t_enter = entered.expect("re-entered") as f64 * p.dt;
            let bound = 2.0 * (theta0.abs() / a).sqrt() - (2.0 * p.theta_max / a).sqrt();
            assert!(
                t_enter <= bound + k as f64 * p.dt,
                "θ0 {theta0}: entered at {t_enter}, minimum time {bound}"
            );
            assert!(theta.abs() < 1e-2 && omega.abs() < 1e-2, "{theta} {omega}");
        }
    }

    /// Inside the bound with an outward rate too large to stop in time, the law brakes at full
    /// acceleration from the first box (the smallest excursion).
    #[test]
    fn recovery_brakes_an_outward_rate_at_once() {
        let config = Config::default();
        let p = Params::from_config(&config).unwrap();
        let prof = recovery_profile(&p, 0.9, 2.0, 5, 10, 0.8);
        assert_eq!(prof[0], -0.8);
        let prof = recovery_profile(&p, -0.9, -2.0, 5, 10, 0.8);
        assert_eq!(prof[0], 0.8);
    }
}
