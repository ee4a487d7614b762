//! Choosing the evaluator: `--backend auto|gpu|cpu`.

use serde::{Deserialize, Serialize};

use super::cpu::{CpuEvaluator, Precision};
use super::gpu::{GpuEvaluator, GpuOptions};
use super::Evaluator;
use crate::error::Result;

/// Which evaluator scores the rollouts.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq, Serialize, Deserialize, clap::ValueEnum)]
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

impl std::fmt::Display for Backend {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Backend::Auto => "auto",
            Backend::Gpu => "gpu",
            Backend::Cpu => "cpu",
        })
    }
}

/// Builds the evaluator for `backend`. `precision` and `threads` apply to the CPU path. In
/// `auto` mode the reason a GPU was not used is returned beside the CPU evaluator.
pub fn make_evaluator(
    backend: Backend,
    precision: Precision,
    threads: usize,
) -> Result<(Box<dyn Evaluator>, Option<String>)> {
    match backend {
        Backend::Cpu => Ok((Box::new(CpuEvaluator::new(precision, threads)?), None)),
        Backend::Gpu => Ok((
            Box::new(GpuEvaluator::new(GpuOptions {
                allow_software: true,
                ..GpuOptions::default()
            })?),
            None,
        )),
        Backend::Auto => match GpuEvaluator::new(GpuOptions::default()) {
            Ok(gpu) => Ok((Box::new(gpu), None)),
            Err(e) => Ok((
                Box::new(CpuEvaluator::new(precision, threads)?),
                Some(e.to_string()),
            )),
        },
    }
}
