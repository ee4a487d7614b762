//! What [`GpuEvaluator`] reads back from the device: the costs' copy, the candidates'
//! feasibility, and (for tests and diagnostics) every rollout's terminal state.

use bytemuck::Pod;

use super::GpuEvaluator;
use crate::error::{Error, Result};
use crate::eval::gpu::abi::CAND_BYTES;
use crate::eval::gpu::*;
use crate::eval::problem::SectorProblem;
use crate::eval::{Paths, Request};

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

impl GpuEvaluator {
    /// Copies the batch's `cn` costs into the readback buffer.
    pub(super) fn copy_costs(&self, encoder: &mut wgpu::CommandEncoder, cn: u64) {
        encoder.copy_buffer_to_buffer(
            &self.buffers.costs.buffer,
            0,
            &self.buffers.readback.buffer,
            0,
            4 * cn,
        );
    }

    /// Submits one command buffer (counted in [`GpuEvaluator::transfers`]).
    pub(super) fn submit(&mut self, encoder: wgpu::CommandEncoder) {
        self.transfers.submits += 1;
        self.ctx.queue.submit([encoder.finish()]);
    }

    pub(super) fn read_feasible(&mut self, cn: u64) -> Result<Vec<bool>> {
        let mut encoder = self
            .ctx
            .device
            .create_command_encoder(&wgpu::CommandEncoderDescriptor {
                label: Some("feasible"),
            });
        encoder.copy_buffer_to_buffer(
            &self.buffers.cand.buffer,
            0,
            &self.buffers.readback.buffer,
            0,
            CAND_BYTES * cn,
        );
        self.submit(encoder);
        let words: Vec<CandState> = self.read_back(CAND_BYTES * cn)?;
        Ok(words.iter().map(|c| c.feasible != 0).collect())
    }

    /// Maps the first `bytes` of the readback buffer (after the last submission) and copies them.
    pub(super) fn read_back<T: Pod>(&mut self, bytes: u64) -> Result<Vec<T>> {
        self.transfers.readbacks += 1;
        let slice = self.buffers.readback.buffer.slice(..bytes);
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
        self.buffers.readback.buffer.unmap();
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

/// Appends the details of one state batch read back (`words`: its rollouts' state slots, the
/// first being batch-local rollout `first`) to `out`, `None` for infeasible candidates.
pub(super) fn push_details(
    layout: KernelLayout,
    first: u64,
    words: &[f32],
    feasible: &[bool],
    k: u64,
    out: &mut Vec<Option<RolloutDetail>>,
) {
    let s = layout.stride() as usize;
    for (r, slot) in words.chunks_exact(s).enumerate() {
        let g = first as usize + r;
        if !feasible[g / k as usize] {
            out.push(None);
            continue;
        }
        let p = if layout.tcm() {
            slot[layout.off_p() as usize..(layout.off_p() + layout.packed()) as usize].to_vec()
        } else {
            Vec::new()
        };
        out.push(Some(RolloutDetail {
            terminal: slot[3],
            seen: slot[2].to_bits(),
            p,
        }));
    }
}
