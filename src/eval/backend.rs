//! Choosing the evaluator: `--backend auto|gpu|cpu`.

use serde::{Deserialize, Serialize};

use super::cpu::{CpuEvaluator, Precision};
#[cfg(feature = "gpu")]
use super::gpu::GpuEvaluator;
#[cfg(feature = "gpu")]
pub use super::gpu::GpuOptions;
use super::Evaluator;
#[cfg(feature = "gpu")]
use super::{EvaluatorKind, Request};
use crate::error::Result;

/// The GPU evaluator's options in a build without the `gpu` feature: there are none.
#[cfg(not(feature = "gpu"))]
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GpuOptions {}

/// Why a build without the `gpu` feature has no GPU path (the error of `--backend gpu`).
pub const NO_GPU_FEATURE: &str = "this ceslam was built without the gpu feature \
     (cargo build --no-default-features); rebuild with the default features for the GPU path";

/// Which evaluator scores the rollouts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Backend {
    /// A hardware GPU if one exists, else the CPU path. Never a software adapter: lavapipe
    /// is slower than the CPU path.
    #[default]
    Auto,
    /// The GPU path on any adapter, software adapters (lavapipe) included; an error if none.
    Gpu,
    /// The CPU path.
    Cpu,
}

crate::named::named!(Backend, "unknown backend", Backend::Auto => "auto", Backend::Gpu => "gpu", Backend::Cpu => "cpu");

/// Builds the evaluator for `backend`. `precision` and `threads` apply to the CPU path. In
/// `auto` mode the reason a GPU was not used is returned beside the CPU evaluator; an invalid
/// `WGPU_BACKEND` or a `WGPU_ADAPTER_NAME` that matches no adapter is an error in every mode
/// that may use the GPU.
pub fn make_evaluator(
    backend: Backend,
    precision: Precision,
    threads: usize,
) -> Result<(Box<dyn Evaluator + Send>, Option<String>)> {
    make_evaluator_with(backend, precision, threads, GpuOptions::default())
}

/// [`make_evaluator`] with the GPU options given (`allow_software` is set by `backend`).
pub fn make_evaluator_with(
    backend: Backend,
    precision: Precision,
    threads: usize,
    gpu: GpuOptions,
) -> Result<(Box<dyn Evaluator + Send>, Option<String>)> {
    #[cfg(not(feature = "gpu"))]
    let _ = gpu;
    match backend {
        Backend::Cpu => Ok((Box::new(CpuEvaluator::new(precision, threads)?), None)),
        #[cfg(not(feature = "gpu"))]
        Backend::Gpu => Err(crate::Error::Gpu(format!(
            "--backend gpu: {NO_GPU_FEATURE}"
        ))),
        #[cfg(not(feature = "gpu"))]
        Backend::Auto => Ok((
            Box::new(CpuEvaluator::new(precision, threads)?),
            Some(NO_GPU_FEATURE.to_string()),
        )),
        #[cfg(feature = "gpu")]
        Backend::Gpu => Ok((
            Box::new(GpuEvaluator::new(GpuOptions {
                allow_software: true,
                ..gpu
            })?),
            None,
        )),
        // An invalid choice in the environment is refused, not replaced by the CPU path: the
        // user asked for an adapter, and a note (silent under --quiet) would be easy to miss.
        #[cfg(feature = "gpu")]
        Backend::Auto => {
            super::gpu::check_env_choice()?;
            match GpuEvaluator::new(GpuOptions {
                allow_software: false,
                ..gpu
            }) {
                Ok(gpu) => Ok((
                    Box::new(AutoEvaluator {
                        gpu,
                        cpu: None,
                        precision,
                        threads,
                        said: Vec::new(),
                    }),
                    None,
                )),
                Err(e) => Ok((
                    Box::new(CpuEvaluator::new(precision, threads)?),
                    Some(e.to_string()),
                )),
            }
        }
    }
}

/// `--backend auto` on a machine with a GPU: the GPU path for every problem it can take,
/// the CPU path for the others, with one line on stderr per reason.
#[cfg(feature = "gpu")]
struct AutoEvaluator {
    gpu: GpuEvaluator,
    cpu: Option<CpuEvaluator>,
    precision: Precision,
    threads: usize,
    said: Vec<String>,
}

#[cfg(feature = "gpu")]
impl Evaluator for AutoEvaluator {
    fn describe(&self) -> String {
        format!("{} (CPU path where it cannot)", self.gpu.describe())
    }

    fn kind(&self) -> EvaluatorKind {
        self.gpu.kind()
    }

    fn evaluate_many(&mut self, requests: &mut [Request<'_>]) -> Result<()> {
        let mut on_gpu = Vec::new();
        let mut on_cpu = Vec::new();
        for r in requests.iter_mut() {
            let part = Request {
                problem: r.problem,
                iteration: r.iteration,
                paths: r.paths,
                candidates: r.candidates,
                costs: &mut *r.costs,
            };
            match self.gpu.layout(r.problem) {
                Ok(_) => on_gpu.push(part),
                Err(why) => {
                    let why = why.to_string();
                    if !self.said.contains(&why) {
                        eprintln!("note: this sector runs on the CPU path; {why}");
                        self.said.push(why);
                    }
                    on_cpu.push(part);
                }
            }
        }
        if !on_gpu.is_empty() {
            self.gpu.evaluate_many(&mut on_gpu)?;
        }
        if !on_cpu.is_empty() {
            if self.cpu.is_none() {
                self.cpu = Some(CpuEvaluator::new(self.precision, self.threads)?);
            }
            let cpu = self.cpu.as_mut().expect("just made");
            cpu.evaluate_many(&mut on_cpu)?;
        }
        Ok(())
    }
}

#[cfg(all(test, not(feature = "gpu")))]
mod tests {
    use super::*;

    /// A CPU-only build refuses `--backend gpu` with the reason and falls back in `auto`.
    #[test]
    fn cpu_only_build_names_the_missing_feature() {
        let e = make_evaluator(Backend::Gpu, Precision::F64, 1)
            .err()
            .expect("no GPU path");
        assert!(
            e.to_string().contains("built without the gpu feature"),
            "{e}"
        );
        let (cpu, why) = make_evaluator(Backend::Auto, Precision::F64, 1).unwrap();
        assert!(cpu.describe().starts_with("cpu"), "{}", cpu.describe());
        assert!(why.unwrap().contains("built without the gpu feature"));
    }
}
