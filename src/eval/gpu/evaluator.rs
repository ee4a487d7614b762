//! [`GpuEvaluator`]: the pipelines of each kernel shape, the sector's uploads, and the plan of
//! dispatches of an evaluation, executed; what it reads back is in `readback.rs`.

use std::collections::HashMap;
use std::path::Path;

use super::abi::{CAND_BYTES, CHUNK_BYTES, OWN_PATHS, SECTOR_BYTES};
use super::adapters::unusable;
use super::buffers::Buffers;
use super::fit::{check_parts, Fit};
use super::pipelines::{PipelineCache, Pipelines};
use super::plan::{group_by_key, DispatchPlan, PlanShape};
use super::uploads::{fingerprint, SectorState};
use super::*;
use crate::error::{Error, Result};
use crate::eval::kinds::RiskForm;
use crate::eval::problem::SectorProblem;
use crate::eval::{Evaluator, EvaluatorKind, Paths, Request};

mod readback;

use readback::push_details;
pub use readback::RolloutDetail;

/// Command submissions and readbacks since the evaluator was built
/// ([`GpuEvaluator::transfers`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Transfers {
    /// Command buffers submitted.
    pub submits: u64,
    /// Buffers mapped and read back.
    pub readbacks: u64,
}

/// The wgpu evaluator (see the module docs).
pub struct GpuEvaluator {
    ctx: GpuContext,
    options: GpuOptions,
    bind_layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
    pipelines: HashMap<KernelLayout, Pipelines>,
    sector: Option<SectorState>,
    pipeline_cache: Option<PipelineCache>,
    transfers: Transfers,
    /// The device buffers and their bind group.
    buffers: Buffers,
    chunk_stride: u64,
    loop_budget: u64,
}

impl GpuEvaluator {
    /// Opens a device as [`GpuContext::new`] does and builds the evaluator on it.
    pub fn new(options: GpuOptions) -> Result<Self> {
        let ctx = GpuContext::new(&options)?;
        Self::with_context(ctx, options)
    }

    /// Builds the evaluator on an existing context.
    pub fn with_context(ctx: GpuContext, options: GpuOptions) -> Result<Self> {
        if let Some(why) = unusable(&ctx.adapter) {
            return Err(Error::Gpu(format!(
                "{} cannot run the rollout kernels: {why}",
                ctx.describe()
            )));
        }
        let device = &ctx.device;
        let (bind_layout, pipeline_layout) = Pipelines::layouts(device);
        // Dynamic offsets must be multiples of the alignment.
        let chunk_stride = CHUNK_BYTES.next_multiple_of(u64::from(
            ctx.device.limits().min_uniform_buffer_offset_alignment,
        ));
        // The loop budget only where the driver cuts long loops (llvmpipe): detected by
        // running a loop past the known limit, not by the adapter's name.
        let probe = 2 * LLVMPIPE_LOOP_LIMIT as u32;
        let loop_budget = if probe_loop(&ctx, probe)? < probe {
            LOOP_BUDGET
        } else {
            UNLIMITED_BUDGET
        };
        let ev = GpuEvaluator {
            buffers: Buffers::new(device),
            pipeline_cache: PipelineCache::open(
                &ctx,
                &options
                    .pipeline_cache
                    .clone()
                    .unwrap_or_else(default_pipeline_cache_dir),
            ),
            transfers: Transfers::default(),
            bind_layout,
            pipeline_layout,
            pipelines: HashMap::new(),
            sector: None,
            chunk_stride,
            loop_budget,
            options,
            ctx,
        };
        ev.ctx.check("building the evaluator")?;
        Ok(ev)
    }

    /// Submissions and readbacks so far: an evaluation whose candidates fit one batch
    /// (the buffer limit) is one submission and one readback.
    pub fn transfers(&self) -> Transfers {
        self.transfers
    }

    /// The file of the pipeline cache in use, if any.
    pub fn pipeline_cache_file(&self) -> Option<&Path> {
        self.pipeline_cache.as_ref().map(|c| c.file.as_path())
    }

    /// The device context.
    pub fn context(&self) -> &GpuContext {
        &self.ctx
    }

    /// The per-dispatch loop budget in use: [`LOOP_BUDGET`] where the driver cuts long loops
    /// (detected at start-up with [`probe_loop`]), `None` where it does not (a sector's units
    /// then run in one dispatch).
    pub fn loop_budget(&self) -> Option<u64> {
        (self.loop_budget != UNLIMITED_BUDGET).then_some(self.loop_budget)
    }

    /// Replaces the per-dispatch loop budget (`None`: no budget) for the evaluations from now
    /// on. Tests use a small budget to cut a sector's steps into dispatches that start inside
    /// a step; a budget above [`LOOP_BUDGET`] on an adapter whose driver cuts loops gives wrong
    /// numbers.
    #[doc(hidden)]
    pub fn set_loop_budget(&mut self, budget: Option<u64>) {
        self.loop_budget = budget.unwrap_or(UNLIMITED_BUDGET);
    }

    /// Changes the TCM kernel variant and the runtime checks of the modules built from now on
    /// (tests and benchmarks compare them on one device); the next evaluation re-uploads its
    /// sector.
    pub fn set_kernel_options(&mut self, tcm: Option<TcmVariant>, checked: bool) {
        if self.options.checked != checked {
            self.pipelines.clear();
        }
        self.options.tcm = tcm;
        self.options.checked = checked;
        self.sector = None;
    }

    /// Builds the kernels from now on with subgroup operations where the device has them
    /// (`on`) or without (tests compare the two; the numbers are the same); the next
    /// evaluation re-uploads its sector.
    pub fn set_subgroups(&mut self, on: bool) {
        if self.options.without_subgroups == on {
            self.pipelines.clear();
        }
        self.options.without_subgroups = !on;
        self.sector = None;
    }

    /// Whether the kernels are built with subgroup operations: the device has them and the
    /// options do not rule them out.
    pub fn uses_subgroups(&self) -> bool {
        self.ctx.has_subgroups() && !self.options.without_subgroups
    }

    /// The layout `problem` runs with on this device: the TCM variant of the options or, by
    /// default, the register-tiled kernel where it fits, the panel kernel (with the largest
    /// block its workgroup memory holds) beyond, and the device-memory kernel `global` where
    /// neither fits. Fails, naming the limit and the largest map that fits, when none does.
    pub fn layout(&self, problem: &SectorProblem) -> Result<KernelLayout> {
        self.fit().layout(problem)
    }

    /// What fits this device, with the evaluator's options and loop budget.
    fn fit(&self) -> Fit<'_> {
        Fit {
            ctx: &self.ctx,
            options: &self.options,
            loop_budget: self.loop_budget,
        }
    }

    fn pipelines(&mut self, layout: KernelLayout) -> Result<&Pipelines> {
        if !self.pipelines.contains_key(&layout) {
            if let Some(why) = self.fit().misfit(&layout) {
                return Err(Error::Gpu(self.fit().does_not_fit(&layout, &why)));
            }
            let pipelines = Pipelines::build(
                &self.ctx,
                &self.pipeline_layout,
                self.pipeline_cache.as_ref(),
                layout,
                self.options.checked,
                self.uses_subgroups(),
            )?;
            self.pipelines.insert(layout, pipelines);
            if let Some(c) = &self.pipeline_cache {
                c.save();
            }
        }
        Ok(&self.pipelines[&layout])
    }

    /// Uploads the sector's tables unless they are already on the device.
    /// Uploads the tables of `problems` (those not already up, in order, each distinct problem
    /// once) and returns each problem's uniform with its table offsets. All must share one
    /// layout (the caller groups them).
    fn ensure_sectors(&mut self, problems: &[&SectorProblem]) -> Result<Vec<SectorUniform>> {
        let fingerprints: Vec<u64> = problems.iter().map(|p| fingerprint(p)).collect();
        if let Some(u) = self.sector.as_ref().and_then(|s| s.uniforms(&fingerprints)) {
            return Ok(u);
        }
        let layout = self.layout(problems[0])?;
        self.pipelines(layout)?;
        let l = self.ctx.device.limits();
        let (sector, tables) = SectorState::build(problems, &fingerprints, layout, &l)?;
        let bytes = 4 * tables.len() as u64;
        self.buffers.tables.ensure(&self.ctx.device, bytes);
        self.ctx.queue.write_buffer(
            &self.buffers.tables.buffer,
            0,
            bytemuck::cast_slice(&tables),
        );
        let out = sector
            .uniforms(&fingerprints)
            .expect("every problem uploaded");
        self.sector = Some(sector);
        self.ctx.check("uploading the sector's tables")?;
        Ok(out)
    }

    /// Scores `parts` in one plan of dispatches, each part one entry of the `sectors` binding;
    /// all share one layout, `samples`, `boxes` and `steps` (`evaluate_many` groups them by
    /// [`dispatch_key`]). With `details`, also collects every rollout's result (over the parts
    /// in order, in candidate, then sample order; `None` for infeasible candidates).
    fn run(
        &mut self,
        parts: &mut [Request<'_>],
        mut details: Option<&mut Vec<Option<RolloutDetail>>>,
    ) -> Result<()> {
        let total = check_parts(parts)?;
        if total == 0 {
            return Ok(());
        }
        let problems: Vec<&SectorProblem> = parts.iter().map(|r| r.problem).collect();
        let mut uniforms = self.ensure_sectors(&problems)?;
        let layout = self.sector.as_ref().expect("sector uploaded").layout;
        let m = problems[0].boxes;
        let steps = u64::from(uniforms[0].steps);
        let total_units = u64::from(uniforms[0].total_units);
        let k = problems[0].rollouts_per_candidate();
        let mut next_first = 0u64;
        for (u, r) in uniforms.iter_mut().zip(parts.iter()) {
            u.iteration = r.iteration;
            u.common_word = match r.paths {
                Paths::Own => OWN_PATHS,
                Paths::Common(w) => w,
            };
            u.part_first = next_first as u32;
            next_first += r.costs.len() as u64;
        }
        self.buffers
            .sectors
            .ensure(&self.ctx.device, SECTOR_BYTES * uniforms.len() as u64);
        self.ctx.queue.write_buffer(
            &self.buffers.sectors.buffer,
            0,
            bytemuck::cast_slice(&uniforms),
        );
        let cvar = problems.iter().any(|p| p.risk.form == RiskForm::Cvar);
        let (cand_cap, roll_cap) = self.fit().batch_sizes(layout, m)?;
        let budget = self.loop_budget;
        let prepare_chunks = layout.chunks_within(Kernel::Prepare, steps, budget)?;
        let rollout_chunks = layout.chunks_within(Kernel::Rollout, total_units, budget)?;
        let init_cost = layout.unit_cost(Kernel::Init).0;
        if init_cost > budget {
            return Err(Error::Gpu(format!("the init kernel needs {init_cost} loop iterations for state dimension {}, over the budget of {budget}", layout.n)));
        }
        let shape = PlanShape {
            one_group_per_rollout: layout.tcm(),
            prepare_chunks,
            rollout_chunks,
            parts: uniforms.len() as u32,
            samples: k,
            candidates_per_batch: cand_cap,
            rollouts_per_batch: roll_cap,
            budget,
        };
        let plan = DispatchPlan::new(&shape, total);
        let all: Vec<f32> = parts
            .iter()
            .flat_map(|r| r.candidates.iter().map(|&e| e as f32))
            .collect();
        let mut all_costs = vec![0.0f64; total as usize];
        for batch in &plan.batches {
            // Between candidate batches (each submitted and read back on its own): a long
            // evaluation stops here when asked to, instead of at the end of the CE iteration.
            crate::interrupt::check()?;
            let (c0, cn) = (batch.first, batch.candidates);
            let rollouts = batch.rollouts();
            let slots = batch.state_slots();
            // Buffers for this batch.
            let limit = self.fit().buffer_limit();
            let device = &self.ctx.device;
            let b = &mut self.buffers;
            b.eta.ensure(device, 4 * cn * m as u64);
            b.cand.ensure(device, CAND_BYTES * cn);
            b.costs.ensure(device, 4 * cn);
            if cvar {
                if 4 * rollouts > limit {
                    return Err(Error::Gpu(format!(
                        "planner.risk = \"cvar\": {rollouts} terminal costs per batch exceed the adapter's buffer limit of {limit} bytes"
                    )));
                }
                b.terminals.ensure(device, 4 * rollouts);
            }
            let slot_bytes = 4 * u64::from(layout.stride());
            b.state.ensure(device, slot_bytes * slots);
            b.readback.ensure(
                device,
                (4 * cn).max(if details.is_some() {
                    slot_bytes * slots
                } else {
                    0
                }),
            );
            let eta = &all[(c0 as usize) * m..((c0 + cn) as usize) * m];
            self.ctx
                .queue
                .write_buffer(&self.buffers.eta.buffer, 0, bytemuck::cast_slice(eta));
            // Descriptors: one per dispatch.
            self.buffers
                .chunks
                .ensure(&self.ctx.device, self.chunk_stride * batch.ops.len() as u64);
            let stride = self.chunk_stride as usize;
            self.ctx
                .queue
                .write_buffer(&self.buffers.chunks.buffer, 0, &batch.descriptors(stride));
            self.buffers.bind_group(&self.ctx.device, &self.bind_layout);
            // Without details the whole plan and the copy of the costs go in one submission
            // (state batches reuse the state buffer in order); with details each state batch
            // is submitted and read back on its own.
            let submissions = batch.submissions(details.is_some());
            for (si, sub) in submissions.iter().enumerate() {
                let last = si + 1 == submissions.len();
                let mut encoder =
                    self.ctx
                        .device
                        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                            label: Some("rollouts"),
                        });
                {
                    let pipelines = self.pipelines.get(&layout).ok_or_else(|| {
                        Error::Gpu(format!("no pipelines were built for {layout:?}"))
                    })?;
                    let bg = self.buffers.current_bind_group();
                    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("rollouts"),
                        timestamp_writes: None,
                    });
                    for slot in sub.ops.clone() {
                        let op = &batch.ops[slot];
                        pass.set_pipeline(pipelines.of(op.kernel));
                        pass.set_bind_group(0, bg, &[(slot * stride) as u32]);
                        pass.dispatch_workgroups(op.groups.max(1), 1, 1);
                    }
                }
                match details.as_deref_mut() {
                    Some(out) => {
                        let state = &batch.states[sub.states.start];
                        let detail_bytes = slot_bytes * state.rollouts;
                        encoder.copy_buffer_to_buffer(
                            &self.buffers.state.buffer,
                            0,
                            &self.buffers.readback.buffer,
                            0,
                            detail_bytes,
                        );
                        self.submit(encoder);
                        let words: Vec<f32> = self.read_back(detail_bytes)?;
                        let feasible = self.read_feasible(cn)?;
                        push_details(layout, state.first, &words, &feasible, k, out);
                        if last {
                            let mut encoder = self.ctx.device.create_command_encoder(
                                &wgpu::CommandEncoderDescriptor {
                                    label: Some("costs"),
                                },
                            );
                            self.copy_costs(&mut encoder, cn);
                            self.submit(encoder);
                        }
                    }
                    None => {
                        self.copy_costs(&mut encoder, cn);
                        self.submit(encoder);
                    }
                }
            }
            let out: Vec<f32> = self.read_back(4 * cn)?;
            for (dst, &v) in all_costs[c0 as usize..(c0 + cn) as usize]
                .iter_mut()
                .zip(&out)
            {
                *dst = f64::from(v);
            }
        }
        let mut at = 0usize;
        for r in parts.iter_mut() {
            let n = r.costs.len();
            r.costs.copy_from_slice(&all_costs[at..at + n]);
            at += n;
        }
        self.ctx.check("running the rollouts")
    }
}

/// What requests must share to run in one dispatch: the kernels (layout), the rollouts per
/// candidate, the boxes per candidate and the steps of the sector.
type DispatchKey = (KernelLayout, u64, usize, usize);

fn dispatch_key(layout: &KernelLayout, problem: &SectorProblem) -> DispatchKey {
    (
        *layout,
        problem.rollouts_per_candidate(),
        problem.boxes,
        problem.f32.steps,
    )
}

impl Evaluator for GpuEvaluator {
    fn describe(&self) -> String {
        let tcm = match self.options.tcm {
            Some(v) => format!("TCM kernel {v}"),
            None => {
                "TCM kernel tiles, panel beyond (global where its panel does not fit)".to_string()
            }
        };
        let subgroups = if self.uses_subgroups() {
            ", subgroups"
        } else {
            ""
        };
        format!("gpu ({}, f32, {tcm}{subgroups})", self.ctx.describe())
    }

    fn kind(&self) -> EvaluatorKind {
        EvaluatorKind::Gpu {
            adapter: self.ctx.info.name.clone(),
            software: self.ctx.info.device_type == wgpu::DeviceType::Cpu,
        }
    }

    fn evaluate_many(&mut self, requests: &mut [Request<'_>]) -> Result<()> {
        // Requests that share a dispatch key run together, in the order they came.
        let keys = requests
            .iter()
            .map(|r| Ok(dispatch_key(&self.layout(r.problem)?, r.problem)))
            .collect::<Result<Vec<DispatchKey>>>()?;
        let (keys, group_of) = group_by_key(&keys);
        if keys.len() == 1 {
            return self.run(requests, None);
        }
        let mut groups: Vec<Vec<Request<'_>>> = (0..keys.len()).map(|_| Vec::new()).collect();
        for (r, &g) in requests.iter_mut().zip(&group_of) {
            groups[g].push(Request {
                problem: r.problem,
                iteration: r.iteration,
                paths: r.paths,
                candidates: r.candidates,
                costs: &mut *r.costs,
            });
        }
        for group in &mut groups {
            self.run(group, None)?;
        }
        Ok(())
    }
}
