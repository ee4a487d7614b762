//! Which kernel shape fits a device: the TCM variant and panel block chosen from the
//! adapter's limits, the reason a shape does not fit, and the batch sizes its buffers allow.

use super::abi::CAND_BYTES;
use super::*;
use crate::error::{Error, Result};
use crate::eval::kinds::{Feasibility, RiskForm, RolloutMode};
use crate::eval::problem::SectorProblem;
use crate::eval::Request;
use crate::model::orbit::POSE;

/// A device's limits with the evaluator's options and loop budget.
pub(super) struct Fit<'a> {
    pub(super) ctx: &'a GpuContext,
    pub(super) options: &'a GpuOptions,
    pub(super) loop_budget: u64,
}

impl Fit<'_> {
    /// The largest per-candidate or per-rollout buffer the evaluator will allocate, bytes.
    pub(super) fn buffer_limit(&self) -> u64 {
        let l = self.ctx.device.limits();
        let mut limit = l
            .max_storage_buffer_binding_size
            .min(l.max_buffer_size)
            .min(u64::from(u32::MAX) & !15);
        if let Some(cap) = self.options.max_buffer_bytes {
            limit = limit.min(cap);
        }
        limit
    }

    /// Why `layout` cannot run on this device, if it cannot: threads per workgroup,
    /// workgroup memory, the loop budget or the buffer limit.
    pub(super) fn misfit(&self, layout: &KernelLayout) -> Option<String> {
        let l = self.ctx.device.limits();
        let threads = layout.rollout_threads();
        let most = l
            .max_compute_invocations_per_workgroup
            .min(l.max_compute_workgroup_size_x);
        if layout.tiles() && threads > MAX_TILE_THREADS.min(most) {
            return Some(format!(
                "{threads} threads per rollout ({} tiles), more than {} (max_compute_invocations_per_workgroup {}, \
                 max_compute_workgroup_size_x {}, register budget {MAX_TILE_THREADS})",
                layout.tile_count(),
                MAX_TILE_THREADS.min(most),
                l.max_compute_invocations_per_workgroup,
                l.max_compute_workgroup_size_x
            ));
        }
        if (layout.tcm() || layout.sampled())
            && layout.workgroup_bytes() > u64::from(l.max_compute_workgroup_storage_size)
        {
            return Some(format!(
                "{} bytes of workgroup memory, more than max_compute_workgroup_storage_size {}",
                layout.workgroup_bytes(),
                l.max_compute_workgroup_storage_size
            ));
        }
        if let Err(e) = layout.chunks_within(Kernel::Rollout, 1, self.loop_budget) {
            return Some(e.to_string());
        }
        let init = layout.unit_cost(Kernel::Init).0;
        if init > self.loop_budget {
            return Some(format!(
                "the init kernel needs {init} loop iterations, over the per-dispatch budget of {}",
                self.loop_budget
            ));
        }
        let slot = 4 * u64::from(layout.stride());
        if slot > self.buffer_limit() {
            return Some(format!(
                "one rollout's state needs {slot} bytes, more than the buffer limit of {} bytes (max_storage_buffer_binding_size {})",
                self.buffer_limit(),
                l.max_storage_buffer_binding_size
            ));
        }
        None
    }

    /// The layout `problem` runs with (see [`GpuEvaluator::layout`]).
    pub(super) fn layout(&self, problem: &SectorProblem) -> Result<KernelLayout> {
        if problem.feasibility == Feasibility::Samples {
            return Err(Error::Gpu(
                "planner.feasibility = \"samples\" (every sample's θ path judged) has no GPU kernel; `--backend auto` scores such sectors on the CPU path, `--backend cpu` every sector"
                    .into(),
            ));
        }
        let base = KernelLayout::of(problem);
        let candidates: Vec<TcmVariant> = match (base.tcm(), self.options.tcm) {
            (false, _) => vec![TcmVariant::Workgroup],
            (true, Some(v)) => vec![v],
            (true, None) => vec![TcmVariant::Tiles, TcmVariant::Panel, TcmVariant::Global],
        };
        let mut why = Vec::new();
        for &v in &candidates {
            let layout = self.with_block(base.with_variant(v));
            match self.misfit(&layout) {
                None => return Ok(layout),
                Some(w) => why.push(if base.tcm() {
                    format!("{v} kernel: {w}")
                } else {
                    w
                }),
            }
        }
        let largest = (0..base.landmarks).rev().find(|&l| {
            let smaller = KernelLayout {
                n: POSE as u32 + 3 * l,
                landmarks: l,
                ..base
            };
            candidates.iter().any(|&v| {
                self.misfit(&self.with_block(smaller.with_variant(v)))
                    .is_none()
            })
        });
        Err(Error::Gpu(format!(
            "{}; the largest that fits has {} landmarks",
            self.does_not_fit(&base, &why.join("; ")),
            largest.map_or("no".to_string(), |l| l.to_string())
        )))
    }

    /// "an expected tcm rollout of state dimension … does not fit <device>: `why`".
    pub(super) fn does_not_fit(&self, layout: &KernelLayout, why: &str) -> String {
        format!(
            "{} {} {} rollout of state dimension {} ({} landmarks) does not fit {}: {why}",
            article(layout.mode),
            layout.mode,
            layout.cost,
            layout.n,
            layout.landmarks,
            self.ctx.describe()
        )
    }

    /// A panel layout with the largest block the workgroup memory holds; others unchanged.
    pub(super) fn with_block(&self, layout: KernelLayout) -> KernelLayout {
        if layout.panel() {
            let limit = self.ctx.device.limits().max_compute_workgroup_storage_size;
            super::tcm_panel::fit_block(layout, u64::from(limit))
        } else {
            layout
        }
    }

    /// Candidates per batch and rollouts per state batch for the current sector.
    pub(super) fn batch_sizes(&self, layout: KernelLayout, boxes: usize) -> Result<(u64, u64)> {
        let l = self.ctx.device.limits();
        let limit = self.buffer_limit();
        let groups = u64::from(l.max_compute_workgroups_per_dimension);
        let per_cand = (4 * boxes as u64).max(CAND_BYTES);
        let cand_cap = (limit / per_cand).min(groups * u64::from(SINGLE_WORKGROUP_SIZE));
        let slot = 4 * u64::from(layout.stride());
        let roll_cap = (limit / slot).min(groups);
        if cand_cap == 0 {
            return Err(Error::Gpu(format!("one candidate needs {per_cand} bytes, more than the buffer limit of {limit} bytes (max_storage_buffer_binding_size)")));
        }
        if roll_cap == 0 {
            return Err(Error::Gpu(format!(
                "one rollout's state (dimension {}) needs {slot} bytes, more than the buffer limit of {limit} bytes (max_storage_buffer_binding_size {})",
                layout.n, l.max_storage_buffer_binding_size
            )));
        }
        Ok((cand_cap, roll_cap))
    }
}

/// "an expected", "a sampled".
fn article(mode: RolloutMode) -> &'static str {
    match mode {
        RolloutMode::Expected => "an",
        RolloutMode::Sampled => "a",
    }
}

/// Checks the parts of one plan: a CVaR candidate's samples fit one invocation's loop budget,
/// each part has a row of `boxes` entries per cost, and the candidates number below 2³².
/// Returns their count.
pub(super) fn check_parts(parts: &[Request<'_>]) -> Result<u64> {
    for r in parts.iter() {
        if r.problem.risk.form == RiskForm::Cvar {
            // `finish` ranks a candidate's K samples against each other in one invocation.
            let k = u64::from(r.problem.samples);
            if k * k + 2 * k > LOOP_BUDGET {
                return Err(Error::Gpu(format!(
                    "planner.risk = \"cvar\" with planner.samples = {k} needs {} loop iterations in one GPU invocation, over the budget of {LOOP_BUDGET}; \
                     allowed on the GPU: samples <= 127 (or use --backend cpu)",
                    k * k + 2 * k
                )));
            }
        }
        assert_eq!(
            r.candidates.len(),
            r.costs.len() * r.problem.boxes,
            "one row of `boxes` entries per cost"
        );
    }
    let total: u64 = parts.iter().map(|r| r.costs.len() as u64).sum();
    // Candidate and rollout indices are 32-bit on the device (and key the random numbers):
    // a batch never holds more than 2³² − 1 rollouts, and the candidates of one
    // evaluation are numbered below 2³².
    if total > u64::from(u32::MAX) {
        return Err(Error::Gpu(format!(
            "{total} candidates in one evaluation; the GPU path numbers candidates in 32 bits: at most {}",
            u32::MAX
        )));
    }
    Ok(total)
}
