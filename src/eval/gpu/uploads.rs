//! What goes up once per sector: the tables of each sector problem and its `Sector` uniform
//! ([`push_tables`]), and the fingerprint that says whether a problem is already up.

use std::hash::{Hash, Hasher};

use super::abi::OWN_PATHS;
use super::*;
use crate::error::{Error, Result};
use crate::eval::kinds::{CostKind, RiskForm, RolloutMode};
use crate::eval::problem::SectorProblem;

/// The sector problems whose tables are uploaded: fingerprint and uniform (with its table
/// offsets) of each, and their shared layout.
pub(super) struct SectorState {
    pub(super) layout: KernelLayout,
    pub(super) uploaded: Vec<(u64, SectorUniform)>,
}

impl SectorState {
    /// The uniforms of the problems with these fingerprints, if every one is uploaded.
    pub(super) fn uniforms(&self, fingerprints: &[u64]) -> Option<Vec<SectorUniform>> {
        fingerprints
            .iter()
            .map(|f| self.uploaded.iter().find(|(g, _)| g == f).map(|(_, u)| *u))
            .collect()
    }

    /// The state of `problems` (with their `fingerprints`) uploaded for `layout`, and the
    /// tables to upload: each distinct problem once, in order. Fails, naming the limit, when
    /// the tables exceed one storage binding of a device with `limits`.
    pub(super) fn build(
        problems: &[&SectorProblem],
        fingerprints: &[u64],
        layout: KernelLayout,
        limits: &wgpu::Limits,
    ) -> Result<(Self, Vec<f32>)> {
        let mut tables: Vec<f32> = Vec::new();
        let mut uploaded: Vec<(u64, SectorUniform)> = Vec::new();
        for (problem, &f) in problems.iter().zip(fingerprints) {
            if uploaded.iter().any(|(g, _)| *g == f) {
                continue;
            }
            let uniform = push_tables(problem, layout, &mut tables)?;
            uploaded.push((f, uniform));
        }
        let bytes = 4 * tables.len() as u64;
        let l = limits;
        let binding = l.max_storage_buffer_binding_size.min(l.max_buffer_size);
        if bytes > binding {
            let d = &problems[0].f32;
            return Err(Error::Gpu(format!(
                "the tables of {} sector problem(s) ({} steps, {} landmarks, state dimension {}) need {bytes} bytes in one storage binding; \
                 the adapter's max_storage_buffer_binding_size is {} bytes (max_buffer_size {})",
                uploaded.len(),
                d.steps,
                d.landmarks,
                d.n,
                l.max_storage_buffer_binding_size,
                l.max_buffer_size
            )));
        }
        Ok((SectorState { layout, uploaded }, tables))
    }
}

/// Appends `problem`'s tables to `tables` and returns its uniform, whose offsets point into
/// them (iteration and part left at 0).
fn push_tables(
    problem: &SectorProblem,
    layout: KernelLayout,
    tables: &mut Vec<f32>,
) -> Result<SectorUniform> {
    let d = &problem.f32;
    let steps = d.steps;
    let expected = problem.mode == RolloutMode::Expected;
    let tcm = problem.cost == CostKind::Tcm;
    let offset = |tables: &mut Vec<f32>, part: &[f32]| {
        // Saturates: a table past u32::MAX entries fails the binding check of `ensure_sectors`.
        let at = u32::try_from(tables.len()).unwrap_or(u32::MAX);
        tables.extend_from_slice(part);
        at
    };
    let off_x0 = offset(tables, &d.x0);
    let off_p0 = offset(tables, &d.p0);
    let off_chol = offset(tables, if expected { &[] } else { &d.chol });
    let g: Vec<f32> = if expected && tcm {
        d.g.iter().flat_map(|g| [g[0], g[1], g[2], 0.0]).collect()
    } else {
        Vec::new()
    };
    let off_g = offset(tables, &g);
    let sight: Vec<f32> = if expected {
        d.bearing
            .iter()
            .zip(&d.in_range)
            .flat_map(|(&b, &r)| [b, if r { 1.0 } else { 0.0 }])
            .collect()
    } else {
        Vec::new()
    };
    let off_sight = offset(tables, &sight);
    let h: Vec<f32> = if expected && tcm {
        d.h.iter().flatten().copied().collect()
    } else {
        Vec::new()
    };
    // `tables4` reads the H rows four at a time: they start on a multiple of 4, and each
    // landmark-step's rows take a multiple of 4.
    const _: () =
        assert!(crate::eval::problem::H_STRIDE.is_multiple_of(4) && super::shape::G_ROW == 4);
    tables.resize(tables.len().next_multiple_of(4), 0.0);
    let off_h = offset(tables, &h);
    let p = &d.params;
    let total_units = steps as u64 * u64::from(layout.units_per_step());
    if total_units > u64::from(u32::MAX) {
        return Err(Error::Gpu(format!(
            "{total_units} work units per rollout exceed the 32-bit unit counter"
        )));
    }
    let v4 = |a: [f32; 3]| [a[0], a[1], a[2], 0.0];
    Ok(SectorUniform {
        steps: steps as u32,
        steps_per_box: d.steps_per_box as u32,
        boxes: problem.boxes as u32,
        samples: problem.rollouts_per_candidate() as u32,
        key_lo: problem.seed as u32,
        key_hi: (problem.seed >> 32) as u32,
        sector: problem.sector,
        total_units: total_units as u32,
        off_g,
        off_sight,
        off_h,
        off_x0,
        off_p0,
        off_chol,
        risk: match problem.risk.form {
            RiskForm::Mean => 0,
            RiskForm::Cvar => 1,
            RiskForm::Chance => 2,
        },
        chance_threshold: problem.risk.threshold,
        dt: p.dt,
        mean_motion: p.n,
        alpha: p.alpha,
        beta: p.beta,
        range: p.range,
        half_az: p.half_az,
        half_el: p.half_el,
        psi0: p.psi0,
        theta_max: p.theta_max,
        omega0: d.omega0,
        theta0: d.x0[4],
        actuation_weight: d.actuation_weight,
        i_h: v4(p.i_h),
        j_h: v4(p.j_h),
        k_h: v4(p.k_h),
        q_lo: [p.q[0], p.q[1], p.q[2], p.q[3]],
        q_hi: [p.q[4], 0.0, 0.0, 0.0],
        q_sigma_lo: [p.q_sigma[0], p.q_sigma[1], p.q_sigma[2], p.q_sigma[3]],
        q_sigma_hi: [p.q_sigma[4], 0.0, 0.0, 0.0],
        r: v4(p.r),
        r_sigma: v4(p.r_sigma),
        cvar_worst: problem.risk.worst,
        iteration: 0,
        part_first: 0,
        common_word: OWN_PATHS,
        brake_step: d.braking.per_step,
        brake_box: d.braking.per_box,
        inv_brake_box: d.braking.inv_per_box,
        brake_tail: d.braking.tail,
    })
}

/// What identifies an uploaded sector: the problem's identity (its tables are fixed at
/// construction) and every scalar key that the uniform or the kernels depend on. Computed per
/// evaluation in nanoseconds, instead of hashing the tables (~110 µs at paper scale).
pub(super) fn fingerprint(problem: &SectorProblem) -> u64 {
    let mut h = std::collections::hash_map::DefaultHasher::new();
    (
        problem.id(),
        problem.seed,
        problem.sector,
        problem.cost as u8,
        problem.mode as u8,
        problem.samples,
        problem.boxes,
        problem.risk.form as u8,
        problem.risk.worst,
        problem.risk.threshold,
    )
        .hash(&mut h);
    h.finish()
}
