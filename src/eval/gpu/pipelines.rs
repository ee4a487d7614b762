//! The compute pipelines of one kernel shape ([`Pipelines`]), built from the joined WGSL
//! ([`KernelLayout::source`]), and the pipeline cache kept between processes.

use std::path::PathBuf;

use super::abi::{BindingKind, BINDINGS, CHUNK_BYTES};
use super::*;
use crate::error::{Error, Result};

/// A pipeline cache file larger than this is not read (it is rebuilt instead).
const MAX_PIPELINE_CACHE_BYTES: u64 = 256 << 20;

/// The device's pipeline cache and the file it is kept in.
pub(super) struct PipelineCache {
    pub(super) cache: wgpu::PipelineCache,
    pub(super) file: PathBuf,
}

impl PipelineCache {
    /// Opens the cache of `ctx`'s adapter in `dir`, if the device has the feature.
    pub(super) fn open(ctx: &GpuContext, dir: &PipelineCacheDir) -> Option<Self> {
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
    pub(super) fn save(&self) {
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
pub(super) struct Pipelines {
    prepare: wgpu::ComputePipeline,
    init: wgpu::ComputePipeline,
    rollout: wgpu::ComputePipeline,
    finish: wgpu::ComputePipeline,
}

impl Pipelines {
    /// The pipeline of `kernel`.
    pub(super) fn of(&self, kernel: Kernel) -> &wgpu::ComputePipeline {
        match kernel {
            Kernel::Prepare => &self.prepare,
            Kernel::Init => &self.init,
            Kernel::Rollout => &self.rollout,
            Kernel::Finish => &self.finish,
        }
    }

    /// Compiles the module of `layout` (trusted off GL unless `checked`; with subgroup
    /// operations where `subgroups`) and its four pipelines, through `cache` when there is
    /// one.
    pub(super) fn build(
        ctx: &GpuContext,
        pipeline_layout: &wgpu::PipelineLayout,
        cache: Option<&PipelineCache>,
        layout: KernelLayout,
        checked: bool,
        subgroups: bool,
    ) -> Result<Self> {
        let device = &ctx.device;
        let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
        let source = layout.source_with(subgroups);
        let desc = wgpu::ShaderModuleDescriptor {
            label: Some(layout.rollout_entry()),
            source: wgpu::ShaderSource::Wgsl(source.into()),
        };
        let module = if checked || ctx.info.backend == wgpu::Backend::Gl {
            device.create_shader_module(desc)
        } else {
            // SAFETY: every index of the kernels is in range by construction (each
            // shader's header comment and `docs/PERFORMANCE.md` give the argument;
            // `tests/gpu_rollout.rs` compares checked and trusted modules bit for bit),
            // every loop is bounded by a constant or a uniform, and every divisor is a
            // validated non-zero count.
            unsafe {
                device.create_shader_module_trusted(desc, wgpu::ShaderRuntimeChecks::unchecked())
            }
        };
        let pipeline = |entry: &str| {
            device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
                label: Some(entry),
                layout: Some(pipeline_layout),
                module: &module,
                entry_point: Some(entry),
                compilation_options: Default::default(),
                cache: cache.map(|c| &c.cache),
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
        Ok(pipelines)
    }

    /// The bind-group layout of every rollout kernel, from [`BINDINGS`], and the pipeline
    /// layout over it.
    pub(super) fn layouts(device: &wgpu::Device) -> (wgpu::BindGroupLayout, wgpu::PipelineLayout) {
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
        (bind_layout, pipeline_layout)
    }
}
