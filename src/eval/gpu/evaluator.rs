//! [`GpuEvaluator`]: the pipelines of each kernel shape, the sector's uploads, the plan of
//! dispatches of an evaluation, and the readback of costs and rollout details.

use std::collections::HashMap;
use std::hash::{Hash, Hasher};
use std::path::{Path, PathBuf};

use bytemuck::Pod;

use super::abi::{BindingKind, BINDINGS, CAND_BYTES, CHUNK_BYTES, OWN_PATHS, SECTOR_BYTES};
use super::buffers::Grow;
use super::device::unusable;
use super::shape::div_ceil;
use super::*;
use crate::error::{Error, Result};
use crate::eval::kinds::{CostKind, Feasibility, RiskForm, RolloutMode};
use crate::eval::problem::SectorProblem;
use crate::eval::{Evaluator, EvaluatorKind, Paths, Request};
use crate::model::orbit::POSE;

/// How [`GpuEvaluator::new`] picks and uses a device.
#[derive(Clone, Debug, Default)]
pub struct GpuOptions {
    /// Accept software (CPU) adapters such as lavapipe. Off, only hardware adapters are used
    /// (the CLI's `auto` backend); on, a software adapter is taken when no hardware one is
    /// available (`--backend gpu`).
    pub allow_software: bool,
    /// An upper bound, in bytes, on each per-candidate and per-rollout buffer, below the
    /// device's own limits. Smaller values force more batches (tests use it).
    pub max_buffer_bytes: Option<u64>,
    /// The TCM kernel variant; `None` picks the register-tiled kernel where it fits the
    /// adapter and the device-memory one elsewhere ([`GpuEvaluator::layout`]).
    pub tcm: Option<TcmVariant>,
    /// Create shader modules with wgpu's runtime checks (index clamps, loop counters) also
    /// where they are provably unnecessary. Off, modules are created trusted except on GL,
    /// where unchecked modules gave wrong numbers.
    pub checked: bool,
    /// Where compiled pipelines are kept between processes, on adapters with a pipeline cache
    /// (Vulkan): `None` takes [`default_pipeline_cache_dir`].
    pub pipeline_cache: Option<PipelineCacheDir>,
}

/// The folder of the pipeline cache.
#[derive(Clone, Debug, PartialEq, Eq)]
pub enum PipelineCacheDir {
    /// No cache: every process compiles its pipelines.
    Off,
    /// This folder (made when first written).
    At(PathBuf),
}

/// The pipeline cache's folder when [`GpuOptions::pipeline_cache`] is `None`:
/// `$CESLAM_PIPELINE_CACHE` (a folder, or `off`), else `$XDG_CACHE_HOME/ceslam`, else
/// `$HOME/.cache/ceslam`, else none.
pub fn default_pipeline_cache_dir() -> PipelineCacheDir {
    let var = |k: &str| std::env::var_os(k).filter(|v| !v.is_empty());
    if let Some(v) = var("CESLAM_PIPELINE_CACHE") {
        if v == "off" {
            return PipelineCacheDir::Off;
        }
        return PipelineCacheDir::At(PathBuf::from(v));
    }
    if let Some(x) = var("XDG_CACHE_HOME") {
        return PipelineCacheDir::At(PathBuf::from(x).join("ceslam"));
    }
    match var("HOME") {
        Some(h) => PipelineCacheDir::At(PathBuf::from(h).join(".cache").join("ceslam")),
        None => PipelineCacheDir::Off,
    }
}

/// A pipeline cache file larger than this is not read (it is rebuilt instead).
const MAX_PIPELINE_CACHE_BYTES: u64 = 256 << 20;

/// The device's pipeline cache and the file it is kept in.
struct PipelineCache {
    cache: wgpu::PipelineCache,
    file: PathBuf,
}

impl PipelineCache {
    /// Opens the cache of `ctx`'s adapter in `dir`, if the device has the feature.
    fn open(ctx: &GpuContext, dir: &PipelineCacheDir) -> Option<Self> {
        let PipelineCacheDir::At(dir) = dir else {
            return None;
        };
        if !ctx
            .device
            .features()
            .contains(wgpu::Features::PIPELINE_CACHE)
        {
            return None;
        }
        let file = dir.join(wgpu::util::pipeline_cache_key(&ctx.info)?);
        let data = std::fs::metadata(&file)
            .ok()
            .filter(|m| m.len() <= MAX_PIPELINE_CACHE_BYTES)
            .and_then(|_| std::fs::read(&file).ok());
        // SAFETY: the data was written by `save` from `get_data` of a cache of this adapter
        // (the file is named by wgpu's key for it); wgpu and the driver check its header,
        // and with `fallback` a cache they reject is replaced by an empty one.
        let cache = unsafe {
            ctx.device
                .create_pipeline_cache(&wgpu::PipelineCacheDescriptor {
                    label: Some("ceslam pipelines"),
                    data: data.as_deref(),
                    fallback: true,
                })
        };
        Some(PipelineCache { cache, file })
    }

    /// Writes the cache to its file (atomically); a failure costs only compile time later,
    /// so it is reported on stderr and otherwise ignored.
    fn save(&self) {
        let Some(data) = self.cache.get_data() else {
            return;
        };
        let written = std::fs::create_dir_all(crate::fsio::parent_of(&self.file))
            .map_err(|e| e.to_string())
            .and_then(|()| crate::fsio::write_atomic(&self.file, &data).map_err(|e| e.to_string()));
        if let Err(e) = written {
            eprintln!(
                "note: cannot save the GPU pipeline cache {}: {e}",
                self.file.display()
            );
        }
    }
}

/// The pipelines of one [`KernelLayout`].
struct Pipelines {
    prepare: wgpu::ComputePipeline,
    init: wgpu::ComputePipeline,
    rollout: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
}

/// The sector problems whose tables are uploaded: fingerprint and uniform (with its table
/// offsets) of each, and their shared layout.
struct SectorState {
    layout: KernelLayout,
    uploaded: Vec<(u64, SectorUniform)>,
}

/// One dispatch of an evaluation.
struct Op {
    kernel: Kernel,
    chunk: ChunkUniform,
    groups: u32,
}

/// Command submissions and readbacks since the evaluator was built
/// ([`GpuEvaluator::transfers`]).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Transfers {
    /// Command buffers submitted.
    pub submits: u64,
    /// Buffers mapped and read back.
    pub readbacks: u64,
}

/// One rollout's result, for tests and diagnostics ([`GpuEvaluator::rollout_details`]).
#[derive(Clone, Debug, PartialEq)]
pub struct RolloutDetail {
    /// Terminal cost: `trace(P)` (TCM) or minus the landmark-steps seen (TUO).
    pub terminal: f32,
    /// Landmark-steps seen.
    pub seen: u32,
    /// The final packed covariance (TCM), else empty.
    pub p: Vec<f32>,
}

/// The wgpu evaluator (see the module docs).
pub struct GpuEvaluator {
    ctx: GpuContext,
    options: GpuOptions,
    bind_layout: wgpu::BindGroupLayout,
    pipeline_layout: wgpu::PipelineLayout,
    pipelines: HashMap<KernelLayout, Pipelines>,
    sector: Option<SectorState>,
    /// One `Sector` per part of the current dispatch.
    sectors: Grow,
    pipeline_cache: Option<PipelineCache>,
    transfers: Transfers,
    chunks: Grow,
    tables: Grow,
    eta: Grow,
    cand: Grow,
    state: Grow,
    costs: Grow,
    /// CVaR: the batch's terminal costs, one per rollout.
    terminals: Grow,
    readback: Grow,
    bind_group: Option<wgpu::BindGroup>,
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
        let entries: Vec<wgpu::BindGroupLayoutEntry> = BINDINGS
            .iter()
            .map(|&(binding, _, kind)| wgpu::BindGroupLayoutEntry {
                binding,
                visibility: wgpu::ShaderStages::COMPUTE,
                ty: wgpu::BindingType::Buffer {
                    ty: match kind {
                        BindingKind::Uniform { .. } => wgpu::BufferBindingType::Uniform,
                        BindingKind::Storage { read_only } => {
                            wgpu::BufferBindingType::Storage { read_only }
                        }
                    },
                    has_dynamic_offset: matches!(kind, BindingKind::Uniform { dynamic: true }),
                    min_binding_size: match kind {
                        BindingKind::Uniform { .. } => wgpu::BufferSize::new(CHUNK_BYTES),
                        BindingKind::Storage { .. } => None,
                    },
                },
                count: None,
            })
            .collect();
        let bind_layout = device.create_bind_group_layout(&wgpu::BindGroupLayoutDescriptor {
            label: Some("rollout bindings"),
            entries: &entries,
        });
        let pipeline_layout = device.create_pipeline_layout(&wgpu::PipelineLayoutDescriptor {
            label: Some("rollout pipeline layout"),
            bind_group_layouts: &[Some(&bind_layout)],
            immediate_size: 0,
        });
        let usage_rw = wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC;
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
            chunks: Grow::new(
                device,
                "chunks",
                wgpu::BufferUsages::UNIFORM | wgpu::BufferUsages::COPY_DST,
            ),
            tables: Grow::new(device, "tables", usage_rw),
            eta: Grow::new(device, "eta", usage_rw),
            cand: Grow::new(device, "cand", usage_rw),
            state: Grow::new(device, "state", usage_rw),
            costs: Grow::new(device, "costs", usage_rw),
            terminals: Grow::new(device, "terminals", usage_rw),
            readback: Grow::new(
                device,
                "readback",
                wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
            ),
            sectors: Grow::new(device, "sectors", usage_rw),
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
            bind_group: None,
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

    /// The largest per-candidate or per-rollout buffer the evaluator will allocate, bytes.
    fn buffer_limit(&self) -> u64 {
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
    fn misfit(&self, layout: &KernelLayout) -> Option<String> {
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

    /// The layout `problem` runs with on this device: the TCM variant of the options or, by
    /// default, the register-tiled kernel where it fits, the panel kernel (with the largest
    /// block its workgroup memory holds) beyond, and the device-memory kernel `global` where
    /// neither fits. Fails, naming the limit and the largest map that fits, when none does.
    pub fn layout(&self, problem: &SectorProblem) -> Result<KernelLayout> {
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
            "{} {} {} rollout of state dimension {} ({} landmarks) does not fit {}: {}; the largest that fits has {} landmarks",
            article(base.mode),
            base.mode,
            base.cost,
            base.n,
            base.landmarks,
            self.ctx.describe(),
            why.join("; "),
            largest.map_or("no".to_string(), |l| l.to_string())
        )))
    }

    /// A panel layout with the largest block the workgroup memory holds; others unchanged.
    fn with_block(&self, layout: KernelLayout) -> KernelLayout {
        if layout.panel() {
            let limit = self.ctx.device.limits().max_compute_workgroup_storage_size;
            super::tcm_panel::fit_block(layout, u64::from(limit))
        } else {
            layout
        }
    }

    fn pipelines(&mut self, layout: KernelLayout) -> Result<&Pipelines> {
        if !self.pipelines.contains_key(&layout) {
            if let Some(why) = self.misfit(&layout) {
                return Err(Error::Gpu(format!(
                    "{} {} {} rollout of state dimension {} ({} landmarks) does not fit {}: {why}",
                    article(layout.mode),
                    layout.mode,
                    layout.cost,
                    layout.n,
                    layout.landmarks,
                    self.ctx.describe()
                )));
            }
            let device = &self.ctx.device;
            let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
            let source = layout.source();
            let desc = wgpu::ShaderModuleDescriptor {
                label: Some(layout.rollout_entry()),
                source: wgpu::ShaderSource::Wgsl(source.into()),
            };
            let module = if self.options.checked || self.ctx.info.backend == wgpu::Backend::Gl {
                device.create_shader_module(desc)
            } else {
                // SAFETY: every index of the kernels is in range by construction (each
                // shader's header comment and `docs/PERFORMANCE.md` give the argument;
                // `tests/gpu_rollout.rs` compares checked and trusted modules bit for bit),
                // every loop is bounded by a constant or a uniform, and every divisor is a
                // validated non-zero count.
                unsafe {
                    device
                        .create_shader_module_trusted(desc, wgpu::ShaderRuntimeChecks::unchecked())
                }
            };
            let pipeline = |entry: &str| {
                device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                    label: Some(entry),
                    layout: Some(&self.pipeline_layout),
                    module: &module,
                    entry_point: Some(entry),
                    compilation_options: Default::default(),
                    cache: self.pipeline_cache.as_ref().map(|c| &c.cache),
                })
            };
            let pipelines = Pipelines {
                prepare: pipeline("prepare"),
                init: pipeline("init"),
                rollout: pipeline(layout.rollout_entry()),
                finish: pipeline("finish"),
            };
            if let Some(e) = pollster::block_on(scope.pop()) {
                return Err(Error::wgpu(
                    format!("building the rollout pipelines for {layout:?}"),
                    e,
                ));
            }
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
        if let Some(s) = self.sector.as_ref() {
            if let Some(u) = fingerprints
                .iter()
                .map(|f| s.uploaded.iter().find(|(g, _)| g == f).map(|(_, u)| *u))
                .collect::<Option<Vec<_>>>()
            {
                return Ok(u);
            }
        }
        let layout = self.layout(problems[0])?;
        self.pipelines(layout)?;
        let mut tables: Vec<f32> = Vec::new();
        let mut uploaded: Vec<(u64, SectorUniform)> = Vec::new();
        for (problem, &f) in problems.iter().zip(&fingerprints) {
            if uploaded.iter().any(|(g, _)| *g == f) {
                continue;
            }
            let uniform = push_tables(problem, layout, &mut tables)?;
            uploaded.push((f, uniform));
        }
        let bytes = 4 * tables.len() as u64;
        let l = self.ctx.device.limits();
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
        if self.tables.ensure(&self.ctx.device, bytes) {
            self.bind_group = None;
        }
        self.ctx
            .queue
            .write_buffer(&self.tables.buffer, 0, bytemuck::cast_slice(&tables));
        let out = fingerprints
            .iter()
            .map(|f| uploaded.iter().find(|(g, _)| g == f).expect("uploaded").1)
            .collect();
        self.sector = Some(SectorState { layout, uploaded });
        self.ctx.check("uploading the sector's tables")?;
        Ok(out)
    }

    fn bind_group(&mut self) -> &wgpu::BindGroup {
        if self.bind_group.is_none() {
            fn entire(g: &Grow) -> wgpu::BindingResource<'_> {
                g.buffer.as_entire_binding()
            }
            let bg = self
                .ctx
                .device
                .create_bind_group(&wgpu::BindGroupDescriptor {
                    label: Some("rollout bind group"),
                    layout: &self.bind_layout,
                    entries: &[
                        wgpu::BindGroupEntry {
                            binding: 0,
                            resource: entire(&self.sectors),
                        },
                        wgpu::BindGroupEntry {
                            binding: 1,
                            resource: wgpu::BindingResource::Buffer(wgpu::BufferBinding {
                                buffer: &self.chunks.buffer,
                                offset: 0,
                                size: wgpu::BufferSize::new(CHUNK_BYTES),
                            }),
                        },
                        wgpu::BindGroupEntry {
                            binding: 2,
                            resource: entire(&self.tables),
                        },
                        wgpu::BindGroupEntry {
                            binding: 3,
                            resource: entire(&self.eta),
                        },
                        wgpu::BindGroupEntry {
                            binding: 4,
                            resource: entire(&self.cand),
                        },
                        wgpu::BindGroupEntry {
                            binding: 5,
                            resource: entire(&self.state),
                        },
                        wgpu::BindGroupEntry {
                            binding: 6,
                            resource: entire(&self.costs),
                        },
                        wgpu::BindGroupEntry {
                            binding: 7,
                            resource: entire(&self.terminals),
                        },
                        wgpu::BindGroupEntry {
                            binding: 8,
                            resource: entire(&self.tables),
                        },
                    ],
                });
            self.bind_group = Some(bg);
        }
        self.bind_group.as_ref().expect("just built")
    }

    /// Candidates per batch and rollouts per state batch for the current sector.
    fn batch_sizes(&self, layout: KernelLayout, boxes: usize) -> Result<(u64, u64)> {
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

    /// Scores `parts` in one plan of dispatches, each part one entry of the `sectors` binding;
    /// all share one layout, `samples`, `boxes` and `steps` (`evaluate_many` groups them by
    /// [`dispatch_key`]). With `details`, also collects every rollout's result (over the parts
    /// in order, in candidate, then sample order; `None` for infeasible candidates).
    fn run(
        &mut self,
        parts: &mut [Request<'_>],
        mut details: Option<&mut Vec<Option<RolloutDetail>>>,
    ) -> Result<()> {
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
        if total == 0 {
            return Ok(());
        }
        // Candidate and rollout indices are 32-bit on the device (and key the random numbers):
        // a batch never holds more than 2³² − 1 rollouts, and the candidates of one
        // evaluation are numbered below 2³².
        if total > u64::from(u32::MAX) {
            return Err(Error::Gpu(format!(
                "{total} candidates in one evaluation; the GPU path numbers candidates in 32 bits: at most {}",
                u32::MAX
            )));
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
        if self
            .sectors
            .ensure(&self.ctx.device, SECTOR_BYTES * uniforms.len() as u64)
        {
            self.bind_group = None;
        }
        self.ctx
            .queue
            .write_buffer(&self.sectors.buffer, 0, bytemuck::cast_slice(&uniforms));
        let cvar = problems.iter().any(|p| p.risk.form == RiskForm::Cvar);
        let (cand_cap, roll_cap) = self.batch_sizes(layout, m)?;
        let budget = self.loop_budget;
        let prepare_chunks = layout.chunks_within(Kernel::Prepare, steps, budget)?;
        let rollout_chunks = layout.chunks_within(Kernel::Rollout, total_units, budget)?;
        let init_cost = layout.unit_cost(Kernel::Init).0;
        if init_cost > budget {
            return Err(Error::Gpu(format!("the init kernel needs {init_cost} loop iterations for state dimension {}, over the budget of {budget}", layout.n)));
        }
        let all: Vec<f32> = parts
            .iter()
            .flat_map(|r| r.candidates.iter().map(|&e| e as f32))
            .collect();
        let mut all_costs = vec![0.0f64; total as usize];
        let cand_cap = cand_cap.min(u64::from(u32::MAX) / k).max(1);
        let mut c0 = 0u64;
        while c0 < total {
            // Between candidate batches (each submitted and read back on its own): a long
            // evaluation stops here when asked to, instead of at the end of the CE iteration.
            crate::interrupt::check()?;
            let cn = (total - c0).min(cand_cap);
            let rollouts = cn * k;
            let rn_max = rollouts.min(roll_cap);
            // Buffers for this batch.
            let device = &self.ctx.device;
            let mut fresh = false;
            fresh |= self.eta.ensure(device, 4 * cn * m as u64);
            fresh |= self.cand.ensure(device, CAND_BYTES * cn);
            fresh |= self.costs.ensure(device, 4 * cn);
            if cvar {
                if 4 * rollouts > self.buffer_limit() {
                    return Err(Error::Gpu(format!(
                        "planner.risk = \"cvar\": {rollouts} terminal costs per batch exceed the adapter's buffer limit of {} bytes",
                        self.buffer_limit()
                    )));
                }
                fresh |= self.terminals.ensure(device, 4 * rollouts);
            }
            fresh |= self
                .state
                .ensure(device, 4 * u64::from(layout.stride()) * rn_max);
            self.readback.ensure(
                device,
                (4 * cn).max(if details.is_some() {
                    4 * u64::from(layout.stride()) * rn_max
                } else {
                    0
                }),
            );
            let eta = &all[(c0 as usize) * m..((c0 + cn) as usize) * m];
            self.ctx
                .queue
                .write_buffer(&self.eta.buffer, 0, bytemuck::cast_slice(eta));
            let base = ChunkUniform {
                parts: uniforms.len() as u32,
                cand_base: c0 as u32,
                candidates: cn as u32,
                samples: k as u32,
                ..Default::default()
            };
            let single = |items: u64| div_ceil(items, u64::from(SINGLE_WORKGROUP_SIZE)) as u32;
            // Plan: prepare, then per state batch init, rollout chunks, finish chunks.
            let mut ops = Vec::new();
            for &(b, e) in &prepare_chunks {
                ops.push(Op {
                    kernel: Kernel::Prepare,
                    chunk: ChunkUniform {
                        begin: b,
                        end: e,
                        ..base
                    },
                    groups: single(cn),
                });
            }
            let mut batches = Vec::new();
            let mut g0 = 0u64;
            while g0 < rollouts {
                let rn = (rollouts - g0).min(roll_cap);
                let batch = ChunkUniform {
                    first_rollout: g0 as u32,
                    rollouts: rn as u32,
                    ..base
                };
                let mut batch_ops = vec![Op {
                    kernel: Kernel::Init,
                    chunk: batch,
                    groups: rn as u32,
                }];
                let groups = if layout.tcm() { rn as u32 } else { single(rn) };
                for &(b, e) in &rollout_chunks {
                    batch_ops.push(Op {
                        kernel: Kernel::Rollout,
                        chunk: ChunkUniform {
                            begin: b,
                            end: e,
                            ..batch
                        },
                        groups,
                    });
                }
                let mut f = g0;
                while f < g0 + rn {
                    let fe = (f + budget).min(g0 + rn);
                    let first_c = f / k;
                    let last_c = (fe - 1) / k;
                    batch_ops.push(Op {
                        kernel: Kernel::Finish,
                        chunk: ChunkUniform {
                            begin: f as u32,
                            end: fe as u32,
                            cand_first: first_c as u32,
                            ..batch
                        },
                        groups: single(last_c - first_c + 1),
                    });
                    f = fe;
                }
                batches.push((g0, rn, batch_ops));
                g0 += rn;
            }
            // Descriptors: one per dispatch.
            let n_ops = ops.len() + batches.iter().map(|b| b.2.len()).sum::<usize>();
            if self
                .chunks
                .ensure(&self.ctx.device, self.chunk_stride * n_ops as u64)
            {
                fresh = true;
            }
            if fresh {
                self.bind_group = None;
            }
            let stride = self.chunk_stride as usize;
            let mut blob = vec![0u8; stride * n_ops];
            let mut offsets = Vec::with_capacity(n_ops);
            for (slot, op) in ops
                .iter()
                .chain(batches.iter().flat_map(|b| b.2.iter()))
                .enumerate()
            {
                blob[slot * stride..slot * stride + CHUNK_BYTES as usize]
                    .copy_from_slice(bytemuck::bytes_of(&op.chunk));
                offsets.push((slot * stride) as u32);
            }
            self.ctx.queue.write_buffer(&self.chunks.buffer, 0, &blob);
            self.bind_group();
            // Without details the whole plan and the copy of the costs go in one submission
            // (state batches reuse the state buffer in order); with details each state batch
            // is submitted and read back on its own.
            let groups: Vec<Vec<usize>> = if details.is_some() {
                (0..batches.len()).map(|b| vec![b]).collect()
            } else {
                vec![(0..batches.len()).collect()]
            };
            let mut next = 0usize;
            // The prepare ops go with the first submission.
            let mut pending: Vec<&Op> = ops.iter().collect();
            for (gi, group) in groups.iter().enumerate() {
                let last_group = gi + 1 == groups.len();
                let mut encoder =
                    self.ctx
                        .device
                        .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                            label: Some("rollouts"),
                        });
                {
                    let pipelines = &self.pipelines[&layout];
                    let bg = self.bind_group.as_ref().expect("bind group");
                    let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
                        label: Some("rollouts"),
                        timestamp_writes: None,
                    });
                    let batch_ops = group.iter().flat_map(|&b| batches[b].2.iter());
                    for op in pending.drain(..).chain(batch_ops) {
                        let pipeline = match op.kernel {
                            Kernel::Prepare => &pipelines.prepare,
                            Kernel::Init => &pipelines.init,
                            Kernel::Rollout => &pipelines.rollout,
                            Kernel::Finish => &pipelines.finish,
                        };
                        pass.set_pipeline(pipeline);
                        pass.set_bind_group(0, bg, &[offsets[next]]);
                        pass.dispatch_workgroups(op.groups.max(1), 1, 1);
                        next += 1;
                    }
                }
                if let Some(out) = details.as_deref_mut() {
                    let (g0, rn, _) = &batches[group[0]];
                    let detail_bytes = 4 * u64::from(layout.stride()) * rn;
                    encoder.copy_buffer_to_buffer(
                        &self.state.buffer,
                        0,
                        &self.readback.buffer,
                        0,
                        detail_bytes,
                    );
                    self.submit(encoder);
                    let words: Vec<f32> = self.read_back(detail_bytes)?;
                    let feasible = self.read_feasible(cn)?;
                    let s = layout.stride() as usize;
                    for r in 0..*rn as usize {
                        let g = *g0 as usize + r;
                        if !feasible[g / k as usize] {
                            out.push(None);
                            continue;
                        }
                        let slot = &words[r * s..(r + 1) * s];
                        let p = if layout.tcm() {
                            slot[layout.off_p() as usize
                                ..(layout.off_p() + layout.packed()) as usize]
                                .to_vec()
                        } else {
                            Vec::new()
                        };
                        out.push(Some(RolloutDetail {
                            terminal: slot[3],
                            seen: slot[2].to_bits(),
                            p,
                        }));
                    }
                    if last_group {
                        let mut encoder = self.ctx.device.create_command_encoder(
                            &wgpu::CommandEncoderDescriptor {
                                label: Some("costs"),
                            },
                        );
                        encoder.copy_buffer_to_buffer(
                            &self.costs.buffer,
                            0,
                            &self.readback.buffer,
                            0,
                            4 * cn,
                        );
                        self.submit(encoder);
                    }
                } else {
                    encoder.copy_buffer_to_buffer(
                        &self.costs.buffer,
                        0,
                        &self.readback.buffer,
                        0,
                        4 * cn,
                    );
                    self.submit(encoder);
                }
            }
            let out: Vec<f32> = self.read_back(4 * cn)?;
            for (dst, &v) in all_costs[c0 as usize..(c0 + cn) as usize]
                .iter_mut()
                .zip(&out)
            {
                *dst = f64::from(v);
            }
            c0 += cn;
        }
        let mut at = 0usize;
        for r in parts.iter_mut() {
            let n = r.costs.len();
            r.costs.copy_from_slice(&all_costs[at..at + n]);
            at += n;
        }
        self.ctx.check("running the rollouts")
    }

    /// Submits one command buffer (counted in [`GpuEvaluator::transfers`]).
    fn submit(&mut self, encoder: wgpu::CommandEncoder) {
        self.transfers.submits += 1;
        self.ctx.queue.submit([encoder.finish()]);
    }

    fn read_feasible(&mut self, cn: u64) -> Result<Vec<bool>> {
        let mut encoder = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("feasible"),
            });
        encoder.copy_buffer_to_buffer(
            &self.cand.buffer,
            0,
            &self.readback.buffer,
            0,
            CAND_BYTES * cn,
        );
        self.submit(encoder);
        let words: Vec<CandState> = self.read_back(CAND_BYTES * cn)?;
        Ok(words.iter().map(|c| c.feasible != 0).collect())
    }

    /// Maps the first `bytes` of the readback buffer (after the last submission) and copies them.
    fn read_back<T: Pod>(&mut self, bytes: u64) -> Result<Vec<T>> {
        self.transfers.readbacks += 1;
        let slice = self.readback.buffer.slice(..bytes);
        let (tx, rx) = std::sync::mpsc::channel();
        slice.map_async(wgpu::MapMode::Read, move |r| {
            let _ = tx.send(r);
        });
        self.ctx
            .device
            .poll(wgpu::PollType::wait_indefinitely())
            .map_err(|e| Error::wgpu("waiting for the device", e))?;
        rx.recv()
            .map_err(|e| Error::wgpu("readback callback dropped", e))?
            .map_err(|e| Error::wgpu("mapping the readback buffer", e))?;
        let out = {
            let view = slice
                .get_mapped_range()
                .map_err(|e| Error::wgpu("reading the readback buffer", e))?;
            bytemuck::cast_slice::<u8, T>(&view).to_vec()
        };
        self.readback.buffer.unmap();
        self.ctx.check("reading results back")?;
        Ok(out)
    }

    /// Every rollout's terminal cost, landmark-steps and final covariance (TCM), in candidate
    /// then sample order, `None` for infeasible candidates; also writes the costs. For tests
    /// and diagnostics: it reads the whole state back after each batch.
    pub fn rollout_details(
        &mut self,
        problem: &SectorProblem,
        iteration: u32,
        candidates: &[f64],
        costs: &mut [f64],
    ) -> Result<Vec<Option<RolloutDetail>>> {
        let mut out = Vec::new();
        let mut part = [Request {
            problem,
            iteration,
            paths: Paths::Own,
            candidates,
            costs,
        }];
        self.run(&mut part, Some(&mut out))?;
        Ok(out)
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

/// "an expected", "a sampled".
fn article(mode: RolloutMode) -> &'static str {
    match mode {
        RolloutMode::Expected => "an",
        RolloutMode::Sampled => "a",
    }
}

/// What identifies an uploaded sector: the problem's identity (its tables are fixed at
/// construction) and every scalar key that the uniform or the kernels depend on. Computed per
/// evaluation in nanoseconds, instead of hashing the tables (~110 µs at paper scale).
fn fingerprint(problem: &SectorProblem) -> u64 {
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

impl Evaluator for GpuEvaluator {
    fn describe(&self) -> String {
        let tcm = match self.options.tcm {
            Some(v) => format!("TCM kernel {v}"),
            None => {
                "TCM kernel tiles, panel beyond (global where its panel does not fit)".to_string()
            }
        };
        format!("gpu ({}, f32, {tcm})", self.ctx.describe())
    }

    fn kind(&self) -> EvaluatorKind {
        EvaluatorKind::Gpu {
            adapter: self.ctx.info.name.clone(),
            software: self.ctx.info.device_type == wgpu::DeviceType::Cpu,
        }
    }

    fn evaluate_many(&mut self, requests: &mut [Request<'_>]) -> Result<()> {
        // Requests that share a dispatch key run together, in the order they came.
        let mut keys: Vec<DispatchKey> = Vec::new();
        let mut group_of = Vec::with_capacity(requests.len());
        for r in requests.iter() {
            let key = dispatch_key(&self.layout(r.problem)?, r.problem);
            let g = match keys.iter().position(|k| *k == key) {
                Some(g) => g,
                None => {
                    keys.push(key);
                    keys.len() - 1
                }
            };
            group_of.push(g);
        }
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
