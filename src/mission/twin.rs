//! One twin of a mission: the true pose with its noise, the filter's belief, and the record of
//! every step and measurement ([`Run`]), with the end-of-run NEES ([`nees`]).

use crate::config::Config;
use crate::error::{Error, Result};
use crate::eval::problem::Belief;
use crate::model::ekf::Ekf;
use crate::model::filter::at;
use crate::model::finite::first_non_finite;
use crate::model::orbit::{initial_pose, step_pose, POSE};
use crate::model::params::Params;
use crate::model::sensor::visible;
use crate::rng::{NormalRun, Stream, Tuple};

/// The fixed part of a run: model constants and the true landmarks.
#[derive(Clone, Debug)]
pub struct Scenario {
    /// Model constants.
    pub params: Params<f64>,
    /// True landmark positions in {G}, by id.
    pub landmarks: Vec<[f64; 3]>,
}

impl Scenario {
    /// Validates the configuration and draws the landmarks: uniform in a cube of side
    /// `cube_fraction · d_min` centred on the target (MODEL.md §5). Landmark `i` takes the
    /// uniforms of block 0 of the tuple `(seed, 0, 0, i, 0, 0)` in [`Stream::Landmarks`].
    pub fn new(config: &Config) -> Result<Self> {
        config.validate()?;
        let params = Params::from_config(config)?;
        let side = config.landmarks.cube_fraction * config.orbit.d_min;
        let landmarks = (0..config.landmarks.count)
            .map(|i| {
                let u = Tuple::new(config.seed, 0, 0, i, 0, 0).uniforms(Stream::Landmarks, 0);
                [0, 1, 2].map(|k| side * (f64::from(u[k]) - 0.5))
            })
            .collect();
        Ok(Scenario { params, landmarks })
    }
}

/// One filter step of a run, as written to `trajectory.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct StepRecord {
    /// Global step, from 1.
    pub step: u32,
    /// Time `step · δt`.
    pub t: f64,
    /// True pose `[x, y, z, φ, θ]`.
    pub truth: [f64; POSE],
    /// Estimated pose.
    pub estimate: [f64; POSE],
    /// Marginal σ of the estimated pose.
    pub sigma: [f64; POSE],
    /// Landmarks measured at this step.
    pub visible: u32,
    /// Sensor rate `ω_θ` after this step's acceleration.
    pub omega: f64,
    /// This step's acceleration `η`.
    pub eta: f64,
}

/// One measurement, as written to `measurements.csv`.
#[derive(Clone, Debug, PartialEq)]
pub struct Measurement {
    /// Global step.
    pub step: u32,
    /// Landmark id.
    pub landmark: u32,
    /// `(r, a, e)` with noise.
    pub z: [f64; 3],
}

/// Truth, filter and log of one of the twins.
#[derive(Clone, Debug)]
pub struct Run {
    /// True pose.
    pub truth: [f64; POSE],
    /// Sensor rate.
    pub omega: f64,
    /// The filter.
    pub ekf: Ekf,
    /// Per-step log.
    pub steps: Vec<StepRecord>,
    /// Every measurement.
    pub measurements: Vec<Measurement>,
    /// Global step at which each landmark was first mapped.
    pub first_seen: Vec<Option<u32>>,
    /// NIS threshold of the innovation gate (`+∞`: no gate).
    pub gate: f64,
    /// Measurements of mapped landmarks the gate rejected.
    pub rejected: u64,
    /// Measurements of mapped landmarks used in updates.
    pub updates: u64,
}

impl Run {
    /// The start of a run: true initial pose, the filter's initial belief (MODEL.md §6).
    pub fn new(config: &Config, scenario: &Scenario) -> Self {
        let pose = initial_pose(&scenario.params);
        let n = scenario.landmarks.len();
        Run {
            truth: pose,
            omega: 0.0,
            ekf: Ekf::new(pose, config.filter.initial_sigma, n).with_variant(config.filter.variant),
            steps: Vec::new(),
            measurements: Vec::new(),
            first_seen: vec![None; n],
            gate: config.filter.gate_threshold(),
            rejected: 0,
            updates: 0,
        }
    }

    /// One step with acceleration `eta`: truth with noise, predict, measure, update, map.
    /// Noise of global step `step` is the tuple `(seed, 0, 0, step, 0, 0)` in
    /// [`Stream::MissionNoise`]: normals 0-4 drive the pose, `5 + 3i + c` landmark `i`'s
    /// component `c`.
    pub fn advance(&mut self, config: &Config, scenario: &Scenario, step: u32, eta: f64) {
        let p = &scenario.params;
        self.omega += eta * p.dt;
        let mut noise = NormalRun::new(
            Tuple::new(config.seed, 0, 0, step, 0, 0),
            Stream::MissionNoise,
        );
        step_pose(p, &mut self.truth, self.omega);
        for j in 0..POSE {
            self.truth[j] += config.truth.process_sigma[j] * f64::from(noise.get(j as u32));
        }
        self.ekf.predict(p, self.omega);
        let mut seen = Vec::new();
        for (id, &lm) in scenario.landmarks.iter().enumerate() {
            if let Some(mut z) = visible(p, &self.truth, lm) {
                for (c, zc) in z.iter_mut().enumerate() {
                    *zc += config.truth.measurement_sigma[c]
                        * f64::from(noise.get((POSE + 3 * id + c) as u32));
                }
                seen.push((id, z));
                self.measurements.push(Measurement {
                    step,
                    landmark: id as u32,
                    z,
                });
            }
        }
        // Mapped landmarks in slot order, then new ones in id order.
        let mut by_slot: Vec<(usize, [f64; 3])> = seen
            .iter()
            .filter_map(|&(id, z)| self.ekf.slot_of[id].map(|s| (s, z)))
            .collect();
        by_slot.sort_by_key(|&(s, _)| s);
        let (applied, rejected) = self.ekf.update_step(p, &by_slot, self.gate);
        self.updates += applied;
        self.rejected += rejected;
        for &(id, z) in &seen {
            if self.ekf.slot_of[id].is_none() {
                self.ekf.augment(p, id, z);
                self.first_seen[id] = Some(step);
            }
        }
        let mut estimate = [0.0; POSE];
        estimate.copy_from_slice(&self.ekf.x[..POSE]);
        self.steps.push(StepRecord {
            step,
            t: f64::from(step) * p.dt,
            truth: self.truth,
            estimate,
            sigma: std::array::from_fn(|i| self.ekf.sigma(i)),
            visible: seen.len() as u32,
            omega: self.omega,
            eta,
        });
    }

    /// `steps` more steps without control (`η = 0`), numbered on from the last one run.
    pub fn coast(&mut self, config: &Config, scenario: &Scenario, steps: u32) {
        let last = self.steps.last().map_or(0, |s| s.step);
        for step in last + 1..=last + steps {
            self.advance(config, scenario, step, 0.0);
        }
    }

    /// [`Run::coast`], stopped with an error by a pending stop request
    /// ([`crate::interrupt::check`]) before any step, or by a non-finite number
    /// ([`Run::check_finite`]) after one.
    pub fn coast_checked(
        &mut self,
        config: &Config,
        scenario: &Scenario,
        steps: u32,
        twin: &str,
    ) -> Result<()> {
        let last = self.steps.last().map_or(0, |s| s.step);
        for step in last + 1..=last + steps {
            crate::interrupt::check()?;
            self.advance(config, scenario, step, 0.0);
            self.check_finite(twin, step, scenario.params.dt)?;
        }
        Ok(())
    }

    /// [`Error::Numerical`] naming `twin`, the step and the quantity when the true pose, the
    /// filter's mean or its covariance's diagonal holds a non-finite number after step `step`
    /// ([`first_non_finite`]): a run that left floating-point range stops there instead of
    /// writing inf and NaN for the rest of the mission.
    pub fn check_finite(&self, twin: &str, step: u32, dt: f64) -> Result<()> {
        match first_non_finite(&self.truth, &self.ekf) {
            None => Ok(()),
            Some(found) => Err(Error::Numerical(format!(
                "{twin} left floating-point range at step {step} (t = {} s): {found}",
                f64::from(step) * dt
            ))),
        }
    }

    /// The filter's belief and the sensor rate: what a sector's plan starts from.
    pub fn belief(&self) -> Belief<'_> {
        Belief {
            x: &self.ekf.x,
            p: &self.ekf.p,
            omega: self.omega,
        }
    }

    /// Steps of the whole run (recognition orbits included) whose true `|θ|` exceeds
    /// `theta_max`, and the largest `|θ| − theta_max` over them (0 when there are none).
    pub fn theta_outside(&self, theta_max: f64) -> (u64, f64) {
        self.steps
            .iter()
            .map(|s| s.truth[4].abs() - theta_max)
            .filter(|&excess| excess > 0.0)
            .fold((0, 0.0), |(n, largest), excess| {
                (n + 1, excess.max(largest))
            })
    }

    /// Landmark-steps under observation over global steps `from..=to`.
    pub fn observed(&self, from: u32, to: u32) -> u64 {
        self.steps
            .iter()
            .filter(|s| s.step >= from && s.step <= to)
            .map(|s| u64::from(s.visible))
            .sum()
    }

    /// End-of-run statistics against the truth.
    pub fn summary(&self, scenario: &Scenario) -> RunSummary {
        let ekf = &self.ekf;
        let mapped = ekf.ids.len();
        let mut sq = 0.0;
        for (slot, &id) in ekf.ids.iter().enumerate() {
            let est = ekf.landmark(slot);
            sq += (0..3)
                .map(|k| (est[k] - scenario.landmarks[id][k]).powi(2))
                .sum::<f64>();
        }
        let rmse = if mapped > 0 {
            (sq / mapped as f64).sqrt()
        } else {
            f64::NAN
        };
        let (pose_nees, landmark_nees) = nees(ekf, &self.truth, scenario);
        RunSummary {
            mapped,
            landmark_trace: ekf.landmark_trace(),
            rmse,
            pose_nees,
            landmark_nees,
        }
    }
}

/// End-of-run statistics of one twin.
#[derive(Clone, Debug, PartialEq)]
pub struct RunSummary {
    /// Landmarks mapped.
    pub mapped: usize,
    /// Trace of the landmark block of the covariance.
    pub landmark_trace: f64,
    /// RMSE of the landmark estimates (per landmark, 3-D distance).
    pub rmse: f64,
    /// NEES of the pose (5 degrees of freedom).
    pub pose_nees: f64,
    /// Joint NEES of the mapped landmarks (`3 · mapped` degrees of freedom).
    pub landmark_nees: f64,
}

/// Pose and joint-landmark NEES, `eᵀ P⁻¹ e`, of the filter against the truth.
pub fn nees(ekf: &Ekf, truth: &[f64; POSE], scenario: &Scenario) -> (f64, f64) {
    let quad = |idx: &[usize], err: &[f64]| -> f64 {
        let k = idx.len();
        let m = nalgebra::DMatrix::from_fn(k, k, |a, b| ekf.p[at(idx[a], idx[b])]);
        let e = nalgebra::DVector::from_column_slice(err);
        match m.cholesky() {
            Some(c) => (e.transpose() * c.solve(&e))[(0, 0)],
            None => f64::NAN,
        }
    };
    let pose_idx: Vec<usize> = (0..POSE).collect();
    let pose_err: Vec<f64> = (0..POSE).map(|i| ekf.x[i] - truth[i]).collect();
    let lm_idx: Vec<usize> = (POSE..ekf.dim()).collect();
    let lm_err: Vec<f64> = lm_idx
        .iter()
        .map(|&i| ekf.x[i] - scenario.landmarks[ekf.ids[(i - POSE) / 3]][(i - POSE) % 3])
        .collect();
    let lm = if lm_idx.is_empty() {
        f64::NAN
    } else {
        quad(&lm_idx, &lm_err)
    };
    (quad(&pose_idx, &pose_err), lm)
}
