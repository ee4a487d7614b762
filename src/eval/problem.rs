//! One sector's planning problem, built once from the filter's belief at the sector's start.
//!
//! In expected mode the mean does not depend on the candidate except through θ: position and
//! heading follow the motion model alone, and zero innovations leave the mean unchanged. So
//! the nominal path, each mapped landmark's bearing (azimuth before θ), its range and
//! elevation test, and its `H` rows are tabulated once per sector here, and every candidate's
//! rollout only integrates θ, tests azimuths and (TCM) updates its covariance.

use super::kinds::{CostKind, Feasibility, RiskForm, RolloutMode};
use super::risk::Risk;
use super::stopping::Braking;
use crate::error::{Error, Result};
use crate::model::filter::{at, packed_len, row, slot_base};
use crate::model::orbit::{motion_jacobian, step_pose, POSE};
use crate::model::params::{Params, Real};
use crate::model::sensor::{jacobian_of, sight};

/// What the planner needs of the mission at a sector's start.
#[derive(Clone, Debug)]
pub struct Belief<'a> {
    /// Filter mean `[pose, landmarks]`.
    pub x: &'a [f64],
    /// Packed covariance.
    pub p: &'a [f64],
    /// Sensor rate at the sector's start.
    pub omega: f64,
}

/// The tables of one sector in precision `T`.
#[derive(Clone, Debug)]
pub struct SectorData<T> {
    /// Model constants.
    pub params: Params<T>,
    /// State dimension `5 + 3Ñ`.
    pub n: usize,
    /// Mapped landmarks `Ñ`.
    pub landmarks: usize,
    /// Filter steps in the sector.
    pub steps: usize,
    /// Steps per box.
    pub steps_per_box: usize,
    /// Mean at the start.
    pub x0: Vec<T>,
    /// Packed covariance at the start.
    pub p0: Vec<T>,
    /// Packed lower Cholesky factor of `p0` (sampled mode only, else empty).
    pub chol: Vec<T>,
    /// The same factor by columns: column `j` (rows `j..n`) from [`col_start`]`(n, j)`, so
    /// that drawing a truth runs down contiguous memory (sampled mode only, else empty).
    pub chol_cols: Vec<T>,
    /// Sensor rate at the start.
    pub omega0: T,
    /// Actuation weight `R`.
    pub actuation_weight: T,
    /// The stopping screen's constants (`a_max`, `δt`, steps per box), applied at the sector's
    /// end.
    pub braking: Braking<T>,
    /// Per step: the φ column of `F` (at the heading before the step).
    pub g: Vec<[T; 3]>,
    /// Per step and landmark (`k·Ñ + i`): bearing on the nominal path.
    pub bearing: Vec<T>,
    /// Per step and landmark: range and elevation within limits on the nominal path.
    pub in_range: Vec<bool>,
    /// Per step, landmark and component (`3(k·Ñ + i) + c`): the `H` row over the 8 entries.
    pub h: Vec<[T; H_ROW]>,
}

/// Entries of one `H` row: the 5 pose states and the landmark's 3.
pub const H_ROW: usize = 8;
/// Entries of the three `H` rows of one landmark-step in the tables.
pub const H_STRIDE: usize = 3 * H_ROW;

/// One sector's planning problem: keys, cost, mode and tables in both precisions.
///
/// Its tables are not to be changed after construction: the GPU evaluator keeps them on the
/// device under the problem's [`SectorProblem::id`] (with its scalar keys) and uploads them
/// again only for another problem.
#[derive(Clone, Debug)]
pub struct SectorProblem {
    /// Unique per construction (a clone shares it: it has the same tables).
    id: u64,
    /// Run seed.
    pub seed: u64,
    /// Global sector index (recognition sectors included), a key of the random numbers.
    pub sector: u32,
    /// Cost function.
    pub cost: CostKind,
    /// Rollout mode.
    pub mode: RolloutMode,
    /// Monte Carlo samples per candidate (sampled mode).
    pub samples: u32,
    /// How the samples fold into a candidate's cost (sampled mode; the mean otherwise).
    pub risk: Risk,
    /// Where θ's bound is judged (sampled mode; [`Feasibility::Mean`] otherwise).
    pub feasibility: Feasibility,
    /// Boxes per sector: the candidate dimension.
    pub boxes: usize,
    /// The reference tables.
    pub f64: SectorData<f64>,
    /// The same tables rounded to `f32`, for the GPU path and its CPU mirror.
    pub f32: SectorData<f32>,
}

/// What of the configuration a sector problem is built from: the keys of `timing`, `planner`
/// and `seed` that the rollouts read (`Config::problem_spec` makes one).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ProblemSpec {
    /// The run's seed (`seed`): keys the random numbers of sampled rollouts.
    pub seed: u64,
    /// Boxes per sector (`timing.boxes`).
    pub boxes: u32,
    /// Filter steps per box (`timing.steps_per_box`).
    pub steps_per_box: u32,
    /// The cost (`planner.cost`).
    pub cost: CostKind,
    /// The rollout mode (`planner.rollout`).
    pub rollout: RolloutMode,
    /// Samples per candidate in sampled mode (`planner.samples`).
    pub samples: u32,
    /// Weight of the actuation term (`planner.actuation_weight`).
    pub actuation_weight: f64,
    /// The fold of sampled costs (`planner.risk`).
    pub risk: RiskForm,
    /// The CVaR level (`planner.cvar_alpha`).
    pub cvar_alpha: f64,
    /// The chance form's landmark-steps (`planner.chance_threshold`).
    pub chance_threshold: u32,
    /// θ's feasibility rule in sampled mode (`planner.feasibility`).
    pub feasibility: Feasibility,
}

impl SectorProblem {
    /// The problem of the last `boxes` boxes of a sector (all of them for a plan at the
    /// sector's start; fewer for a replan, `planner.replan = "box"`), from the belief where
    /// they start, after `seen` landmark-steps were observed in the sector's boxes already
    /// executed. The chance form's threshold is what is left to see: `τ − seen`, at least 0
    /// (MODEL-DECISIONS.md, "Closed-loop replanning").
    pub fn from_spec(
        spec: &ProblemSpec,
        params: &Params<f64>,
        sector: u32,
        belief: Belief<'_>,
        boxes: usize,
        seen: u64,
    ) -> Result<Self> {
        let n = belief.x.len();
        let landmarks = (n - POSE) / 3;
        let steps_per_box = spec.steps_per_box as usize;
        let steps = steps_per_box * boxes;
        let mut pose: Vec<f64> = belief.x[..POSE].to_vec();
        let mut g = Vec::with_capacity(steps);
        let mut bearing = Vec::with_capacity(steps * landmarks);
        let mut in_range = Vec::with_capacity(steps * landmarks);
        let mut h = Vec::with_capacity(3 * steps * landmarks);
        for _ in 0..steps {
            g.push(motion_jacobian(params, pose[3]));
            step_pose(params, &mut pose, 0.0);
            for i in 0..landmarks {
                let b = slot_base(i);
                let s = sight(
                    params,
                    &pose,
                    [belief.x[b], belief.x[b + 1], belief.x[b + 2]],
                );
                bearing.push(s.bearing);
                in_range.push(s.in_range(params));
                h.extend(jacobian_of(params, &s));
            }
        }
        let chol = match spec.rollout {
            RolloutMode::Sampled => cholesky_packed(belief.p, n)?,
            RolloutMode::Expected => Vec::new(),
        };
        let data = SectorData {
            params: params.clone(),
            n,
            landmarks,
            steps,
            steps_per_box,
            x0: belief.x.to_vec(),
            p0: belief.p.to_vec(),
            chol_cols: columns(&chol, n),
            chol,
            omega0: belief.omega,
            actuation_weight: spec.actuation_weight,
            braking: Braking::new(params, steps_per_box),
            g,
            bearing,
            in_range,
            h,
        };
        static NEXT_ID: std::sync::atomic::AtomicU64 = std::sync::atomic::AtomicU64::new(0);
        Ok(SectorProblem {
            id: NEXT_ID.fetch_add(1, std::sync::atomic::Ordering::Relaxed),
            seed: spec.seed,
            sector,
            cost: spec.cost,
            mode: spec.rollout,
            samples: spec.samples,
            risk: match spec.rollout {
                RolloutMode::Sampled => {
                    let mut risk = Risk::of(
                        spec.risk,
                        spec.cvar_alpha,
                        spec.chance_threshold,
                        spec.samples,
                        steps,
                        landmarks,
                    );
                    risk.threshold = u64::from(risk.threshold).saturating_sub(seen) as u32;
                    risk
                }
                RolloutMode::Expected => Risk::MEAN,
            },
            feasibility: match spec.rollout {
                RolloutMode::Sampled => spec.feasibility,
                RolloutMode::Expected => Feasibility::Mean,
            },
            boxes,
            f32: data.cast(),
            f64: data,
        })
    }

    /// The problem's identity: distinct for every problem built.
    pub fn id(&self) -> u64 {
        self.id
    }

    /// Rollouts one candidate costs: 1 in expected mode, `samples` in sampled mode.
    pub fn rollouts_per_candidate(&self) -> u64 {
        match self.mode {
            RolloutMode::Expected => 1,
            RolloutMode::Sampled => u64::from(self.samples),
        }
    }
}

impl SectorData<f64> {
    /// The same tables rounded to precision `T`.
    pub fn cast<T: Real>(&self) -> SectorData<T> {
        let v = |a: &[f64]| a.iter().map(|&x| T::of(x)).collect::<Vec<T>>();
        SectorData {
            params: self.params.cast(),
            n: self.n,
            landmarks: self.landmarks,
            steps: self.steps,
            steps_per_box: self.steps_per_box,
            x0: v(&self.x0),
            p0: v(&self.p0),
            chol: v(&self.chol),
            chol_cols: v(&self.chol_cols),
            omega0: T::of(self.omega0),
            actuation_weight: T::of(self.actuation_weight),
            braking: self.braking.cast(),
            g: self.g.iter().map(|g| g.map(T::of)).collect(),
            bearing: v(&self.bearing),
            in_range: self.in_range.clone(),
            h: self.h.iter().map(|r| r.map(T::of)).collect(),
        }
    }
}

/// Where column `j` of an `n × n` lower triangle starts when stored by columns.
#[inline]
pub fn col_start(n: usize, j: usize) -> usize {
    j * n - j * j.saturating_sub(1) / 2
}

/// A packed lower triangle (row `i` at `i(i+1)/2`) stored by columns instead.
fn columns<T: Copy>(packed: &[T], n: usize) -> Vec<T> {
    if packed.is_empty() {
        return Vec::new();
    }
    let mut out = Vec::with_capacity(packed.len());
    for j in 0..n {
        debug_assert_eq!(out.len(), col_start(n, j));
        out.extend((j..n).map(|i| packed[row(i) + j]));
    }
    out
}

/// Packed lower Cholesky factor `L` (`P = L Lᵀ`) of a packed covariance. A semi-definite `P`
/// (a zero-variance entry) is factored after adding `ε·trace(P)` to the diagonal, with `ε` the
/// first of 1e-15 and 1e-12 that works.
pub fn cholesky_packed(p: &[f64], n: usize) -> Result<Vec<f64>> {
    let dense = nalgebra::DMatrix::from_fn(n, n, |i, j| p[at(i, j)]);
    let tr: f64 = (0..n).map(|i| dense[(i, i)]).sum();
    let mut chol = None;
    for jitter in [0.0, 1e-15, 1e-12] {
        let m = &dense + nalgebra::DMatrix::identity(n, n) * (jitter * tr);
        if let Some(c) = m.cholesky() {
            chol = Some(c.l());
            break;
        }
    }
    let l = chol.ok_or_else(|| {
        Error::Numerical(format!(
            "belief covariance ({n}×{n}) is not positive definite"
        ))
    })?;
    let mut out = vec![0.0; packed_len(n)];
    for i in 0..n {
        for j in 0..=i {
            out[row(i) + j] = l[(i, j)];
        }
    }
    Ok(out)
}
