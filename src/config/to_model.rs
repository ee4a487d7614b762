//! What the model and the evaluators are built from: a validated configuration turned into the
//! model's constants ([`Params::from_config`]) and a sector problem's narrow spec
//! ([`Config::problem_spec`]). Kept on the configuration's side, so that neither the model nor
//! the evaluators read the configuration.

use super::Config;
use crate::error::{Error, Result};
use crate::eval::problem::{Belief, ProblemSpec, SectorProblem};
use crate::model::params::{cross, Params};

impl Params<f64> {
    /// Derives the constants from a validated configuration (MODEL.md §1-2).
    pub fn from_config(c: &Config) -> Result<Self> {
        let alpha = c.orbit.d_max / 2.0;
        let b2 = c.orbit.d_min * c.orbit.d_min - alpha * alpha;
        // β = 0 (d_min = d_max/2) is the flat ellipse in the radial/along-track plane.
        if b2.is_nan() || b2 < 0.0 {
            return Err(Error::invalid(
                "orbit.d_min",
                c.orbit.d_min,
                &format!("d_max/2 <= d_min <= d_max (d_max = {})", c.orbit.d_max),
            ));
        }
        let beta = b2.sqrt();
        let n = c.orbit.mean_motion;
        let period = std::f64::consts::TAU / n;
        let t = &c.timing;
        let dt = period / f64::from(t.sectors * t.boxes * t.steps_per_box);
        // x(0) = (0, 2α, 0), ẋ(0) = (α n, 0, β n): n̂ ∝ x(0) × ẋ(0) = (2αβn, 0, −2α²n).
        let s = (alpha * alpha + beta * beta).sqrt();
        let i_h = [0.0, 1.0, 0.0];
        let k_h = [beta / s, 0.0, -alpha / s];
        let j_h = cross(k_h, i_h);
        let f = &c.filter;
        Ok(Params {
            n,
            alpha,
            beta,
            dt,
            i_h,
            j_h,
            k_h,
            range: c.sensor.range,
            half_az: c.sensor.half_fov_azimuth_deg.to_radians(),
            half_el: c.sensor.half_fov_elevation_deg.to_radians(),
            psi0: c.sensor.psi0_deg.to_radians(),
            theta_max: c.sensor.theta_max_deg.to_radians(),
            a_max: c.sensor.a_max,
            q: f.process_sigma.map(|s| s * s),
            q_sigma: f.process_sigma,
            r: f.measurement_sigma.map(|s| s * s),
            r_sigma: f.measurement_sigma,
        })
    }
}

impl Config {
    /// The keys a sector problem is built from.
    pub fn problem_spec(&self) -> ProblemSpec {
        let p = &self.planner;
        ProblemSpec {
            seed: self.seed,
            boxes: self.timing.boxes,
            steps_per_box: self.timing.steps_per_box,
            cost: p.cost,
            rollout: p.rollout,
            samples: p.samples,
            actuation_weight: p.actuation_weight,
            risk: p.risk,
            cvar_alpha: p.cvar_alpha,
            chance_threshold: p.chance_threshold,
            feasibility: p.feasibility,
        }
    }
}

impl SectorProblem {
    /// The whole sector's problem under `config`, from the belief at its start.
    pub fn new(
        config: &Config,
        params: &Params<f64>,
        sector: u32,
        belief: Belief<'_>,
    ) -> Result<Self> {
        Self::with_boxes(
            config,
            params,
            sector,
            belief,
            config.timing.boxes as usize,
            0,
        )
    }

    /// [`SectorProblem::from_spec`] of `config`'s spec: the last `boxes` boxes of a sector,
    /// after `seen` landmark-steps observed in its executed boxes.
    pub fn with_boxes(
        config: &Config,
        params: &Params<f64>,
        sector: u32,
        belief: Belief<'_>,
        boxes: usize,
        seen: u64,
    ) -> Result<Self> {
        Self::from_spec(&config.problem_spec(), params, sector, belief, boxes, seen)
    }
}
