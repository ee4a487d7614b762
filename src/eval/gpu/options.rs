//! [`GpuOptions`]: how the evaluator picks and uses a device, and where its pipeline cache is
//! kept.

use std::path::PathBuf;

use super::TcmVariant;

/// How [`GpuEvaluator::new`](super::GpuEvaluator::new) picks and uses a device.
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
    /// adapter and the device-memory one elsewhere ([`GpuEvaluator::layout`](super::GpuEvaluator::layout)).
    pub tcm: Option<TcmVariant>,
    /// Create shader modules with wgpu's runtime checks (index clamps, loop counters) also
    /// where they are provably unnecessary. Off, modules are created trusted except on GL,
    /// where unchecked modules gave wrong numbers.
    pub checked: bool,
    /// Build the kernels without subgroup operations also where the device has them. Off,
    /// a device with `Features::SUBGROUP` forms the step's visibility masks by `subgroupOr`
    /// (`shaders/flag_word_subgroups.wgsl`); the numbers are the same either way.
    pub without_subgroups: bool,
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
