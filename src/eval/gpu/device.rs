//! The device: the chosen adapter opened with its error sink ([`GpuContext`]), and the loop
//! probe that detects a driver's loop limit. Which adapter is chosen: `adapters.rs`.

use std::sync::{Arc, Mutex};

use super::adapters::{one_line, select_adapter};
use super::*;
use crate::error::{Error, Result};

/// An adapter, its device and queue, and the validation errors the device reported.
pub struct GpuContext {
    pub(super) _instance: wgpu::Instance,
    /// The adapter.
    pub adapter: wgpu::Adapter,
    /// The device, created with the adapter's own limits.
    pub device: wgpu::Device,
    /// Its queue.
    pub queue: wgpu::Queue,
    pub(super) info: wgpu::AdapterInfo,
    pub(super) errors: Arc<Mutex<Vec<String>>>,
}

impl GpuContext {
    /// Selects an adapter (see [`GpuOptions`], `WGPU_BACKEND`, `WGPU_ADAPTER_NAME`) and opens a
    /// device with all of its limits.
    pub fn new(options: &GpuOptions) -> Result<Self> {
        let (instance, adapter) = select_adapter(options)?;
        let desc = wgpu::DeviceDescriptor {
            label: Some("ceslam rollouts"),
            // A pipeline cache where the adapter has one (Vulkan): the kernels compile once
            // per driver, not once per process (`GpuOptions::pipeline_cache`); subgroup
            // operations where it has them (`GpuOptions::without_subgroups`).
            required_features: adapter.features()
                & (wgpu::Features::PIPELINE_CACHE | wgpu::Features::SUBGROUP),
            required_limits: adapter.limits(),
            memory_hints: wgpu::MemoryHints::Performance,
            ..Default::default()
        };
        let (device, queue) = pollster::block_on(adapter.request_device(&desc)).map_err(|e| {
            Error::wgpu(format!("cannot open a device on {}", one_line(&adapter)), e)
        })?;
        let errors = Arc::new(Mutex::new(Vec::new()));
        let sink = errors.clone();
        device.on_uncaptured_error(Arc::new(move |e: wgpu::Error| {
            sink.lock().expect("error sink").push(e.to_string());
        }));
        let info = adapter.get_info();
        Ok(GpuContext {
            _instance: instance,
            adapter,
            device,
            queue,
            info,
            errors,
        })
    }

    /// The adapter's description.
    pub fn info(&self) -> &wgpu::AdapterInfo {
        &self.info
    }

    /// Whether the device has subgroup operations (`Features::SUBGROUP`).
    pub fn has_subgroups(&self) -> bool {
        self.device.features().contains(wgpu::Features::SUBGROUP)
    }

    /// One line naming backend, adapter and driver.
    pub fn describe(&self) -> String {
        let i = &self.info;
        let driver = [i.driver.as_str(), i.driver_info.as_str()]
            .iter()
            .filter(|s| !s.is_empty())
            .copied()
            .collect::<Vec<_>>()
            .join(" ");
        format!(
            "{:?}: {} ({:?}{})",
            i.backend,
            i.name,
            i.device_type,
            if driver.is_empty() {
                String::new()
            } else {
                format!(", {driver}")
            }
        )
    }

    pub(super) fn check(&self, what: &str) -> Result<()> {
        let mut errors = self.errors.lock().expect("error sink");
        if errors.is_empty() {
            Ok(())
        } else {
            let all = errors.drain(..).collect::<Vec<_>>().join("; ");
            Err(Error::Gpu(format!("{what}: {all}")))
        }
    }
}

/// The WGSL source of the loop probe (`shaders/loop_probe.wgsl`).
pub const LOOP_PROBE_SOURCE: &str = include_str!("../../../shaders/loop_probe.wgsl");

/// Runs a single loop of `iterations` iterations in one invocation on `ctx`'s device and
/// returns how many it really executed (llvmpipe stops at [`LLVMPIPE_LOOP_LIMIT`]).
pub fn probe_loop(ctx: &GpuContext, iterations: u32) -> Result<u32> {
    let device = &ctx.device;
    let scope = device.push_error_scope(wgpu::ErrorFilter::Validation);
    let module = device.create_shader_module(wgpu::ShaderModuleDescriptor {
        label: Some("loop_probe.wgsl"),
        source: wgpu::ShaderSource::Wgsl(LOOP_PROBE_SOURCE.into()),
    });
    let pipeline = device.create_compute_pipeline(&wgpu::ComputePipelineDescriptor {
        label: Some("loop probe"),
        layout: None,
        module: &module,
        entry_point: Some("probe"),
        compilation_options: Default::default(),
        cache: None,
    });
    let data = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("probe data"),
        size: 16,
        usage: wgpu::BufferUsages::STORAGE
            | wgpu::BufferUsages::COPY_DST
            | wgpu::BufferUsages::COPY_SRC,
        mapped_at_creation: false,
    });
    let read = device.create_buffer(&wgpu::BufferDescriptor {
        label: Some("probe read"),
        size: 16,
        usage: wgpu::BufferUsages::MAP_READ | wgpu::BufferUsages::COPY_DST,
        mapped_at_creation: false,
    });
    ctx.queue
        .write_buffer(&data, 0, bytemuck::cast_slice(&[iterations, 0, 0, 0]));
    let bind = device.create_bind_group(&wgpu::BindGroupDescriptor {
        label: Some("probe"),
        layout: &pipeline.get_bind_group_layout(0),
        entries: &[wgpu::BindGroupEntry {
            binding: 0,
            resource: data.as_entire_binding(),
        }],
    });
    let mut encoder = device.create_command_encoder(&wgpu::CommandEncoderDescriptor {
        label: Some("probe"),
    });
    {
        let mut pass = encoder.begin_compute_pass(&wgpu::ComputePassDescriptor {
            label: Some("probe"),
            timestamp_writes: None,
        });
        pass.set_pipeline(&pipeline);
        pass.set_bind_group(0, &bind, &[]);
        pass.dispatch_workgroups(1, 1, 1);
    }
    encoder.copy_buffer_to_buffer(&data, 0, &read, 0, 16);
    ctx.queue.submit([encoder.finish()]);
    if let Some(e) = pollster::block_on(scope.pop()) {
        return Err(Error::wgpu("loop probe", e));
    }
    let slice = read.slice(..);
    let (tx, rx) = std::sync::mpsc::channel();
    slice.map_async(wgpu::MapMode::Read, move |r| {
        let _ = tx.send(r);
    });
    device
        .poll(wgpu::PollType::wait_indefinitely())
        .map_err(|e| Error::wgpu("waiting for the device", e))?;
    rx.recv()
        .map_err(|e| Error::wgpu("probe callback dropped", e))?
        .map_err(|e| Error::wgpu("mapping the probe buffer", e))?;
    let executed = {
        let view = slice
            .get_mapped_range()
            .map_err(|e| Error::wgpu("reading the probe buffer", e))?;
        bytemuck::cast_slice::<u8, u32>(&view)[1]
    };
    read.unmap();
    ctx.check("loop probe")?;
    Ok(executed)
}
