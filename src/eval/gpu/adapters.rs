//! Adapters: which exist and what the evaluator needs of them (`ceslam adapters`), the
//! backends and names chosen by the environment, and the choice among them. The opened device
//! is in `device.rs`.

use std::fmt;

use super::*;
use crate::error::{Error, Result};
use crate::eval::kinds::{CostKind, RolloutMode};
use crate::model::orbit::POSE;

/// One adapter as `ceslam adapters` lists it, with the limits this evaluator relies on.
#[derive(Clone, Debug, PartialEq)]
pub struct AdapterReport {
    /// Adapter name.
    pub name: String,
    /// Backend (Vulkan, Metal, Dx12, Gl).
    pub backend: String,
    /// Device type (DiscreteGpu, IntegratedGpu, VirtualGpu, Cpu, Other).
    pub device_type: String,
    /// Driver name.
    pub driver: String,
    /// Driver version information.
    pub driver_info: String,
    /// A software (CPU) implementation, used only with `--backend gpu`.
    pub software: bool,
    /// Whether it runs compute shaders.
    pub compute: bool,
    /// `max_compute_workgroup_storage_size`: bounds the covariance a TCM rollout keeps on chip.
    pub max_compute_workgroup_storage_size: u32,
    /// `max_compute_invocations_per_workgroup` (needs at least [`WORKGROUP_SIZE`]).
    pub max_compute_invocations_per_workgroup: u32,
    /// `max_compute_workgroup_size_x` (needs at least [`WORKGROUP_SIZE`]).
    pub max_compute_workgroup_size_x: u32,
    /// `max_compute_workgroups_per_dimension`: rollouts per dispatch.
    pub max_compute_workgroups_per_dimension: u32,
    /// `max_storage_buffer_binding_size`: bounds a batch's state and a sector's tables.
    pub max_storage_buffer_binding_size: u64,
    /// `max_buffer_size`.
    pub max_buffer_size: u64,
    /// `max_storage_buffers_per_shader_stage` (needs 6).
    pub max_storage_buffers_per_shader_stage: u32,
    /// `min_uniform_buffer_offset_alignment`: the stride of the per-dispatch descriptors.
    pub min_uniform_buffer_offset_alignment: u32,
    /// The largest landmark count the register-tiled TCM kernel takes (threads per
    /// workgroup and workgroup memory); larger maps run on the device-memory kernel.
    pub max_tcm_landmarks: u32,
    /// `None` if the evaluator can use it; else why not.
    pub unusable: Option<String>,
}

impl fmt::Display for AdapterReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let kind = if self.software { " (software)" } else { "" };
        writeln!(
            f,
            "{} [{}, {}{}]",
            self.name, self.backend, self.device_type, kind
        )?;
        writeln!(f, "  driver: {} {}", self.driver, self.driver_info)?;
        writeln!(
            f,
            "  compute shaders: {}",
            if self.compute { "yes" } else { "no" }
        )?;
        writeln!(
            f,
            "  max_compute_workgroup_storage_size: {} B (register-tiled TCM kernel up to {} landmarks, panel kernel beyond where its panel fits, else global)",
            self.max_compute_workgroup_storage_size, self.max_tcm_landmarks
        )?;
        writeln!(
            f,
            "  max_compute_invocations_per_workgroup: {}",
            self.max_compute_invocations_per_workgroup
        )?;
        writeln!(
            f,
            "  max_compute_workgroup_size_x: {}",
            self.max_compute_workgroup_size_x
        )?;
        writeln!(
            f,
            "  max_compute_workgroups_per_dimension: {}",
            self.max_compute_workgroups_per_dimension
        )?;
        writeln!(
            f,
            "  max_storage_buffer_binding_size: {} B",
            self.max_storage_buffer_binding_size
        )?;
        writeln!(f, "  max_buffer_size: {} B", self.max_buffer_size)?;
        writeln!(
            f,
            "  max_storage_buffers_per_shader_stage: {}",
            self.max_storage_buffers_per_shader_stage
        )?;
        writeln!(
            f,
            "  min_uniform_buffer_offset_alignment: {} B",
            self.min_uniform_buffer_offset_alignment
        )?;
        match &self.unusable {
            None => write!(f, "  usable: yes"),
            Some(why) => write!(f, "  usable: no ({why})"),
        }
    }
}

/// Storage buffers the kernels bind (counted from [`BINDINGS`](super::BINDINGS)).
pub(super) const STORAGE_BINDINGS: u32 = {
    let mut n = 0;
    let mut i = 0;
    while i < super::abi::BINDINGS.len() {
        if let super::abi::BindingKind::Storage { .. } = super::abi::BINDINGS[i].2 {
            n += 1;
        }
        i += 1;
    }
    n
};

/// Why the evaluator cannot use an adapter, if it cannot.
pub(super) fn unusable(adapter: &wgpu::Adapter) -> Option<String> {
    let l = adapter.limits();
    let compute = adapter
        .get_downlevel_capabilities()
        .flags
        .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS);
    if !compute {
        return Some("no compute shaders".into());
    }
    if l.max_compute_invocations_per_workgroup < WORKGROUP_SIZE {
        return Some(format!(
            "max_compute_invocations_per_workgroup {} < {WORKGROUP_SIZE}",
            l.max_compute_invocations_per_workgroup
        ));
    }
    if l.max_compute_workgroup_size_x < WORKGROUP_SIZE {
        return Some(format!(
            "max_compute_workgroup_size_x {} < {WORKGROUP_SIZE}",
            l.max_compute_workgroup_size_x
        ));
    }
    if l.max_storage_buffers_per_shader_stage < STORAGE_BINDINGS {
        return Some(format!(
            "max_storage_buffers_per_shader_stage {} < {STORAGE_BINDINGS}",
            l.max_storage_buffers_per_shader_stage
        ));
    }
    None
}

pub(super) fn report(adapter: &wgpu::Adapter) -> AdapterReport {
    let info = adapter.get_info();
    let l = adapter.limits();
    let compute = adapter
        .get_downlevel_capabilities()
        .flags
        .contains(wgpu::DownlevelFlags::COMPUTE_SHADERS);
    let mut max_tcm_landmarks = 0;
    for landmarks in 0..=1000u32 {
        let layout = KernelLayout {
            n: POSE as u32 + 3 * landmarks,
            landmarks,
            cost: CostKind::Tcm,
            mode: RolloutMode::Sampled,
            variant: TcmVariant::Tiles,
            block: PANEL_BLOCK,
        };
        let most = l
            .max_compute_invocations_per_workgroup
            .min(l.max_compute_workgroup_size_x)
            .min(MAX_TILE_THREADS);
        if layout.rollout_threads() > most {
            break;
        }
        if layout.workgroup_bytes() > u64::from(l.max_compute_workgroup_storage_size) {
            break;
        }
        max_tcm_landmarks = landmarks;
    }
    AdapterReport {
        name: info.name.clone(),
        backend: format!("{:?}", info.backend),
        device_type: format!("{:?}", info.device_type),
        driver: info.driver.clone(),
        driver_info: info.driver_info.clone(),
        software: info.device_type == wgpu::DeviceType::Cpu,
        compute,
        max_compute_workgroup_storage_size: l.max_compute_workgroup_storage_size,
        max_compute_invocations_per_workgroup: l.max_compute_invocations_per_workgroup,
        max_compute_workgroup_size_x: l.max_compute_workgroup_size_x,
        max_compute_workgroups_per_dimension: l.max_compute_workgroups_per_dimension,
        max_storage_buffer_binding_size: l.max_storage_buffer_binding_size,
        max_buffer_size: l.max_buffer_size,
        max_storage_buffers_per_shader_stage: l.max_storage_buffers_per_shader_stage,
        min_uniform_buffer_offset_alignment: l.min_uniform_buffer_offset_alignment,
        max_tcm_landmarks,
        unusable: unusable(adapter),
    }
}

/// The wgpu instance over the backends `WGPU_BACKEND` names, or the primary ones (Vulkan, Metal,
/// DX12) when it is unset: GL only on request, since it is slow here and its EGL start-up
/// prints warnings on machines without a display.
pub(super) fn instance() -> Result<(wgpu::Instance, wgpu::Backends)> {
    let backends = backends_from_env()?;
    let mut desc = wgpu::InstanceDescriptor::new_without_display_handle();
    desc.backends = backends;
    desc.flags = wgpu::InstanceFlags::from_build_config().with_env();
    Ok((wgpu::Instance::new(desc), backends))
}

/// The names `WGPU_BACKEND` accepts, with the backend each selects.
const BACKEND_NAMES: [(&str, wgpu::Backends); 9] = [
    ("vulkan", wgpu::Backends::VULKAN),
    ("vk", wgpu::Backends::VULKAN),
    ("metal", wgpu::Backends::METAL),
    ("mtl", wgpu::Backends::METAL),
    ("dx12", wgpu::Backends::DX12),
    ("d3d12", wgpu::Backends::DX12),
    ("gl", wgpu::Backends::GL),
    ("gles", wgpu::Backends::GL),
    ("opengl", wgpu::Backends::GL),
];

/// The backends named by `WGPU_BACKEND` (a comma-separated list, case and spaces ignored), or
/// wgpu's primary ones (Vulkan, Metal, DX12) when it is unset or empty. A name wgpu does not
/// know is an error (wgpu itself would only log it and search no backend).
pub fn backends_from_env() -> Result<wgpu::Backends> {
    let Some(value) = std::env::var_os("WGPU_BACKEND").filter(|v| !v.is_empty()) else {
        return Ok(wgpu::Backends::PRIMARY);
    };
    let text = value.to_string_lossy().to_lowercase();
    let mut backends = wgpu::Backends::empty();
    for name in text.split(',').map(str::trim) {
        match BACKEND_NAMES.iter().find(|(n, _)| *n == name) {
            Some((_, b)) => backends |= *b,
            None => {
                return Err(Error::Gpu(format!(
                    "WGPU_BACKEND=\"{}\": unknown backend \"{name}\"; allowed: a comma-separated list of vulkan (vk), metal (mtl), dx12 (d3d12), gl (gles, opengl)",
                    value.to_string_lossy()
                )))
            }
        }
    }
    Ok(backends)
}

/// The adapter name `WGPU_ADAPTER_NAME` asks for (any part of the name, case ignored), `None`
/// when it is unset or empty; a value that is not valid Unicode is refused (it could match no
/// adapter name).
pub fn adapter_name_from_env() -> Result<Option<String>> {
    match std::env::var("WGPU_ADAPTER_NAME") {
        Ok(v) if v.is_empty() => Ok(None),
        Ok(v) => Ok(Some(v)),
        Err(std::env::VarError::NotPresent) => Ok(None),
        Err(std::env::VarError::NotUnicode(v)) => Err(Error::Gpu(format!(
            "WGPU_ADAPTER_NAME={v:?} is not valid Unicode; allowed: a part of an adapter's name (`ceslam adapters` lists them), or unset for any"
        ))),
    }
}

/// The adapters whose name contains `wanted` (case ignored; all of them for `None`). A name
/// that matches none is an error naming the variable, its value and the adapters there are.
fn named<'a>(
    adapters: &'a [wgpu::Adapter],
    wanted: Option<&str>,
    backends: wgpu::Backends,
) -> Result<Vec<&'a wgpu::Adapter>> {
    let Some(w) = wanted else {
        return Ok(adapters.iter().collect());
    };
    let lower = w.to_lowercase();
    let pool: Vec<&wgpu::Adapter> = adapters
        .iter()
        .filter(|a| a.get_info().name.to_lowercase().contains(&lower))
        .collect();
    if pool.is_empty() {
        let found = if adapters.is_empty() {
            "none".to_string()
        } else {
            adapters.iter().map(one_line).collect::<Vec<_>>().join("; ")
        };
        return Err(Error::Gpu(format!(
            "WGPU_ADAPTER_NAME=\"{w}\" matches no adapter; allowed: a part of the name (case ignored) of one of the adapters on the backends {}: {found}",
            backend_names(backends)
        )));
    }
    Ok(pool)
}

/// Checks the adapter choice of the environment (`WGPU_BACKEND`, `WGPU_ADAPTER_NAME`) without
/// opening a device: an unknown backend name, or an adapter name that matches no adapter, is
/// an error naming the variable, its value and what is allowed. `--backend auto` calls it
/// first so that such a choice is refused instead of ending on the CPU path unseen.
pub fn check_env_choice() -> Result<()> {
    backends_from_env()?;
    if let Some(wanted) = adapter_name_from_env()? {
        let (instance, backends) = instance()?;
        let adapters = pollster::block_on(instance.enumerate_adapters(backends));
        named(&adapters, Some(&wanted), backends)?;
    }
    Ok(())
}

/// The backends of `b` in words: "Vulkan, Metal, DX12".
fn backend_names(b: wgpu::Backends) -> String {
    let all = [
        (wgpu::Backends::VULKAN, "Vulkan"),
        (wgpu::Backends::METAL, "Metal"),
        (wgpu::Backends::DX12, "DX12"),
        (wgpu::Backends::GL, "GL"),
        (wgpu::Backends::BROWSER_WEBGPU, "WebGPU"),
    ];
    let names: Vec<&str> = all
        .iter()
        .filter(|(f, _)| b.contains(*f))
        .map(|(_, n)| *n)
        .collect();
    if names.is_empty() {
        "none".to_string()
    } else {
        names.join(", ")
    }
}

/// What to do when no adapter is found: where wgpu looked and how to get a driver.
pub fn no_adapter_help(backends: wgpu::Backends) -> String {
    format!(
        "no GPU adapter found on the backends {} ({}). A GPU needs its driver: on Linux a Vulkan \
         driver and loader (Debian/Ubuntu: `apt install libvulkan1 mesa-vulkan-drivers` gives \
         Mesa's drivers, lavapipe among them, a software one for tests; NVIDIA's driver brings its \
         own), on macOS Metal, on Windows DX12 or Vulkan. `ceslam adapters` lists what wgpu \
         finds; `--backend cpu` runs without a GPU",
        backend_names(backends),
        if std::env::var_os("WGPU_BACKEND").is_some_and(|v| !v.is_empty()) {
            "chosen by WGPU_BACKEND"
        } else {
            "wgpu's default; WGPU_BACKEND=vulkan,gl chooses others"
        }
    )
}

/// Every adapter of the backends `WGPU_BACKEND` allows (the primary ones when unset), for
/// `ceslam adapters`.
pub fn list_adapters() -> Result<Vec<AdapterReport>> {
    let (instance, backends) = instance()?;
    Ok(pollster::block_on(instance.enumerate_adapters(backends))
        .iter()
        .map(report)
        .collect())
}

pub(super) fn preference(info: &wgpu::AdapterInfo) -> (u8, u8) {
    let device = match info.device_type {
        wgpu::DeviceType::DiscreteGpu => 0,
        wgpu::DeviceType::IntegratedGpu => 1,
        wgpu::DeviceType::VirtualGpu => 2,
        wgpu::DeviceType::Other => 3,
        wgpu::DeviceType::Cpu => 4,
    };
    let backend = match info.backend {
        wgpu::Backend::Vulkan | wgpu::Backend::Metal | wgpu::Backend::Dx12 => 0,
        _ => 1,
    };
    (device, backend)
}

pub(super) fn one_line(a: &wgpu::Adapter) -> String {
    let i = a.get_info();
    format!("{} ({:?}, {:?})", i.name, i.backend, i.device_type)
}

/// Picks the adapter: those of `WGPU_BACKEND`'s backends whose name contains
/// `WGPU_ADAPTER_NAME` (case-insensitive; any when unset), software ones only with
/// `allow_software`, hardware before software, discrete before integrated, native APIs before GL.
pub(super) fn select_adapter(options: &GpuOptions) -> Result<(wgpu::Instance, wgpu::Adapter)> {
    let wanted = adapter_name_from_env()?;
    let (instance, backends) = instance()?;
    let adapters = pollster::block_on(instance.enumerate_adapters(backends));
    let found = || adapters.iter().map(one_line).collect::<Vec<_>>().join("; ");
    let mut pool = named(&adapters, wanted.as_deref(), backends)?;
    if adapters.is_empty() {
        return Err(Error::Gpu(no_adapter_help(backends)));
    }
    if !options.allow_software {
        pool.retain(|a| a.get_info().device_type != wgpu::DeviceType::Cpu);
        if pool.is_empty() {
            return Err(Error::Gpu(format!(
                "no hardware GPU adapter (found: {}); the automatic choice never uses a software adapter: \
                 choose `--backend gpu` to accept one, or `--backend cpu`",
                found()
            )));
        }
    }
    let reasons: Vec<String> = pool
        .iter()
        .filter_map(|a| unusable(a).map(|why| format!("{}: {why}", one_line(a))))
        .collect();
    pool.retain(|a| unusable(a).is_none());
    pool.sort_by_key(|a| preference(&a.get_info()));
    match pool.first() {
        Some(a) => {
            let a = (*a).clone();
            Ok((instance, a))
        }
        None => Err(Error::Gpu(format!(
            "no usable adapter: {}",
            reasons.join("; ")
        ))),
    }
}
