//! The dispatch plan of one evaluation: which candidate batches go up, which state batches
//! each runs, and every dispatch (kernel, `Chunk` descriptor, workgroups) in submission order.
//! Plain data, built without a device from the numbers the evaluator reads off the device's
//! limits ([`PlanShape`]); the evaluator only executes it ([`super::GpuEvaluator`]).
//!
//! An evaluation of `total` candidates is cut into candidate batches of at most
//! [`PlanShape::candidates_per_batch`] (each uploaded, run and read back on its own). Each
//! candidate batch runs `prepare` over the sector's steps in chunks, then its `samples ×
//! candidates` rollouts in state batches of at most [`PlanShape::rollouts_per_batch`] (the
//! state buffer is reused batch after batch): per state batch `init`, the rollout kernel over
//! the units in chunks, and `finish` over the batch's rollouts in chunks within the loop
//! budget.

use std::ops::Range;

use super::abi::ChunkUniform;
use super::shape::{div_ceil, Kernel};
use super::SINGLE_WORKGROUP_SIZE;

/// What a plan is made from: the kernel shape's chunks and the batch sizes the device allows.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct PlanShape {
    /// The rollout kernel runs one workgroup per rollout (TCM); else one thread per rollout.
    pub one_group_per_rollout: bool,
    /// `prepare`'s chunks of the sector's steps, `[begin, end)`.
    pub prepare_chunks: Vec<(u32, u32)>,
    /// The rollout kernel's chunks of the sector's units, `[begin, end)`.
    pub rollout_chunks: Vec<(u32, u32)>,
    /// Parts (entries of the `sectors` binding) of the evaluation.
    pub parts: u32,
    /// Rollouts per candidate (1 in expected mode).
    pub samples: u64,
    /// The most candidates per candidate batch the buffers and dispatch size allow.
    pub candidates_per_batch: u64,
    /// The most rollouts per state batch the state buffer and dispatch size allow.
    pub rollouts_per_batch: u64,
    /// Loop iterations per invocation and dispatch (`finish` folds this many rollouts at most).
    pub budget: u64,
}

/// One dispatch.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(super) struct Op {
    /// Which pipeline.
    pub kernel: Kernel,
    /// Its descriptor (one `Chunk` slot per dispatch).
    pub chunk: ChunkUniform,
    /// Workgroups dispatched (at least 1).
    pub groups: u32,
}

/// Rollouts that share the state buffer in one pass: batch-local indices `first..first +
/// rollouts`, and their dispatches (a range of [`CandidateBatch::ops`]).
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct StateBatch {
    /// Batch-local index of the rollout in state slot 0.
    pub first: u64,
    /// Rollouts in the state buffer.
    pub rollouts: u64,
    /// Its dispatches: `init`, the rollout chunks, the `finish` chunks.
    pub ops: Range<usize>,
}

/// Candidates uploaded, run and read back together.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct CandidateBatch {
    /// Index, among the evaluation's candidates, of the batch's first candidate.
    pub first: u64,
    /// Candidates in the batch.
    pub candidates: u64,
    /// Every dispatch in submission order: the `prepare` chunks, then each state batch's.
    pub ops: Vec<Op>,
    /// The state batches, in order.
    pub states: Vec<StateBatch>,
}

/// One command buffer: a run of dispatches and the state batches they complete.
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct Submission {
    /// Dispatches, a range of [`CandidateBatch::ops`].
    pub ops: Range<usize>,
    /// State batches it completes, a range of [`CandidateBatch::states`].
    pub states: Range<usize>,
}

/// The plan of one evaluation (see the module docs).
#[derive(Clone, Debug, PartialEq, Eq)]
pub(super) struct DispatchPlan {
    /// The candidate batches, in order; empty for no candidates.
    pub batches: Vec<CandidateBatch>,
}

impl PlanShape {
    /// Candidates per batch: within the device's cap, and few enough that a batch's rollouts
    /// are numbered in 32 bits.
    fn candidates_cap(&self) -> u64 {
        self.candidates_per_batch
            .min(u64::from(u32::MAX) / self.samples.max(1))
            .max(1)
    }
}

/// Workgroups of a one-thread-per-item kernel over `items`.
fn single(items: u64) -> u32 {
    div_ceil(items, u64::from(SINGLE_WORKGROUP_SIZE)) as u32
}

impl DispatchPlan {
    /// The plan of `total` candidates (the caller has checked that they number below 2³²).
    pub(super) fn new(shape: &PlanShape, total: u64) -> Self {
        let k = shape.samples.max(1);
        let cap = shape.candidates_cap();
        let roll_cap = shape.rollouts_per_batch.max(1);
        let budget = shape.budget.max(1);
        let mut batches = Vec::new();
        let mut c0 = 0u64;
        while c0 < total {
            let cn = (total - c0).min(cap);
            let rollouts = cn * k;
            let base = ChunkUniform {
                parts: shape.parts,
                cand_base: c0 as u32,
                candidates: cn as u32,
                samples: k as u32,
                ..Default::default()
            };
            let mut ops: Vec<Op> = shape
                .prepare_chunks
                .iter()
                .map(|&(b, e)| Op {
                    kernel: Kernel::Prepare,
                    chunk: ChunkUniform {
                        begin: b,
                        end: e,
                        ..base
                    },
                    groups: single(cn),
                })
                .collect();
            let mut states = Vec::new();
            let mut g0 = 0u64;
            while g0 < rollouts {
                let rn = (rollouts - g0).min(roll_cap);
                let start = ops.len();
                let batch = ChunkUniform {
                    first_rollout: g0 as u32,
                    rollouts: rn as u32,
                    ..base
                };
                ops.push(Op {
                    kernel: Kernel::Init,
                    chunk: batch,
                    groups: rn as u32,
                });
                let groups = if shape.one_group_per_rollout {
                    rn as u32
                } else {
                    single(rn)
                };
                ops.extend(shape.rollout_chunks.iter().map(|&(b, e)| Op {
                    kernel: Kernel::Rollout,
                    chunk: ChunkUniform {
                        begin: b,
                        end: e,
                        ..batch
                    },
                    groups,
                }));
                let mut f = g0;
                while f < g0 + rn {
                    let fe = (f + budget).min(g0 + rn);
                    let (first_c, last_c) = (f / k, (fe - 1) / k);
                    ops.push(Op {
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
                states.push(StateBatch {
                    first: g0,
                    rollouts: rn,
                    ops: start..ops.len(),
                });
                g0 += rn;
            }
            batches.push(CandidateBatch {
                first: c0,
                candidates: cn,
                ops,
                states,
            });
            c0 += cn;
        }
        DispatchPlan { batches }
    }
}

impl CandidateBatch {
    /// The most rollouts any of its state batches holds (the state buffer's size in slots).
    pub(super) fn state_slots(&self) -> u64 {
        self.states.iter().map(|s| s.rollouts).max().unwrap_or(0)
    }

    /// Its rollouts, over all state batches.
    pub(super) fn rollouts(&self) -> u64 {
        self.states.iter().map(|s| s.rollouts).sum()
    }

    /// The command buffers it is submitted in: all dispatches in one, or with `details`
    /// (every state batch read back before the next overwrites it) one per state batch, the
    /// `prepare` dispatches with the first.
    pub(super) fn submissions(&self, details: bool) -> Vec<Submission> {
        if !details || self.states.is_empty() {
            return vec![Submission {
                ops: 0..self.ops.len(),
                states: 0..self.states.len(),
            }];
        }
        self.states
            .iter()
            .enumerate()
            .map(|(b, s)| Submission {
                ops: if b == 0 { 0 } else { s.ops.start }..s.ops.end,
                states: b..b + 1,
            })
            .collect()
    }

    /// The descriptors of its dispatches, one per `stride` bytes in op order (the dynamic
    /// offset of op `i` is `i · stride`).
    pub(super) fn descriptors(&self, stride: usize) -> Vec<u8> {
        let size = std::mem::size_of::<ChunkUniform>();
        assert!(stride >= size, "a descriptor slot holds one Chunk");
        let mut blob = vec![0u8; stride * self.ops.len()];
        for (slot, op) in self.ops.iter().enumerate() {
            blob[slot * stride..slot * stride + size]
                .copy_from_slice(bytemuck::bytes_of(&op.chunk));
        }
        blob
    }
}

/// Groups equal keys, in the order they first come: the distinct keys and, per item, the
/// index of its group (requests that share a dispatch key run in one plan).
pub(super) fn group_by_key<K: PartialEq + Clone>(keys: &[K]) -> (Vec<K>, Vec<usize>) {
    let mut distinct: Vec<K> = Vec::new();
    let group_of = keys
        .iter()
        .map(|k| match distinct.iter().position(|d| d == k) {
            Some(g) => g,
            None => {
                distinct.push(k.clone());
                distinct.len() - 1
            }
        })
        .collect();
    (distinct, group_of)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shape(k: u64, cand_cap: u64, roll_cap: u64, budget: u64) -> PlanShape {
        PlanShape {
            one_group_per_rollout: true,
            prepare_chunks: vec![(0, 30), (30, 50)],
            rollout_chunks: vec![(0, 100), (100, 250), (250, 310)],
            parts: 2,
            samples: k,
            candidates_per_batch: cand_cap,
            rollouts_per_batch: roll_cap,
            budget,
        }
    }

    /// Every candidate in exactly one batch, in order, each batch within the cap.
    #[test]
    fn candidate_batches_cover_the_evaluation_in_order() {
        for (total, cap) in [(0, 5), (1, 5), (5, 5), (13, 5), (64, 64), (100, 7)] {
            let plan = DispatchPlan::new(&shape(3, cap, 1000, 16_384), total);
            let mut next = 0;
            for b in &plan.batches {
                assert_eq!(b.first, next);
                assert!(b.candidates >= 1 && b.candidates <= cap);
                next += b.candidates;
            }
            assert_eq!(next, total, "total {total}, cap {cap}");
            assert_eq!(plan.batches.len() as u64, total.div_ceil(cap));
        }
    }

    /// Each batch's rollouts in state batches within the cap, each with init, every rollout
    /// chunk and finish chunks that cover its rollouts within the budget.
    #[test]
    fn state_batches_run_every_rollout_once_within_the_budget() {
        let (k, roll_cap, budget) = (4u64, 10u64, 3u64);
        let plan = DispatchPlan::new(&shape(k, 7, roll_cap, budget), 9);
        for b in &plan.batches {
            assert_eq!(b.rollouts(), b.candidates * k);
            assert!(b.state_slots() <= roll_cap);
            let prepare: Vec<_> = b.ops[..b.states[0].ops.start].to_vec();
            assert_eq!(prepare.len(), 2);
            assert!(prepare.iter().all(|o| o.kernel == Kernel::Prepare
                && o.groups == single(b.candidates)
                && o.chunk.cand_base == b.first as u32));
            let mut next = 0;
            for s in &b.states {
                assert_eq!(s.first, next);
                next += s.rollouts;
                let ops = &b.ops[s.ops.clone()];
                assert_eq!(ops[0].kernel, Kernel::Init);
                assert_eq!(ops[0].groups, s.rollouts as u32);
                let chunks: Vec<_> = ops[1..4]
                    .iter()
                    .map(|o| (o.chunk.begin, o.chunk.end))
                    .collect();
                assert_eq!(chunks, vec![(0, 100), (100, 250), (250, 310)]);
                assert!(ops[1..4]
                    .iter()
                    .all(|o| o.kernel == Kernel::Rollout && o.groups == s.rollouts as u32));
                let mut f = s.first;
                for o in &ops[4..] {
                    assert_eq!(o.kernel, Kernel::Finish);
                    assert_eq!(u64::from(o.chunk.begin), f);
                    assert!(u64::from(o.chunk.end - o.chunk.begin) <= budget);
                    assert_eq!(u64::from(o.chunk.cand_first), f / k);
                    let cands = u64::from(o.chunk.end - 1) / k - f / k + 1;
                    assert_eq!(o.groups, single(cands));
                    f = u64::from(o.chunk.end);
                }
                assert_eq!(f, s.first + s.rollouts);
                for o in ops {
                    assert_eq!(
                        (
                            o.chunk.first_rollout,
                            o.chunk.rollouts,
                            o.chunk.samples,
                            o.chunk.parts
                        ),
                        (s.first as u32, s.rollouts as u32, k as u32, 2)
                    );
                }
            }
            assert_eq!(next, b.rollouts());
        }
    }

    /// One thread per rollout: the rollout kernel's workgroups cover the batch's rollouts.
    #[test]
    fn thread_per_rollout_kernels_dispatch_whole_workgroups() {
        let mut s = shape(1, 1000, 1000, 16_384);
        s.one_group_per_rollout = false;
        let plan = DispatchPlan::new(&s, 130);
        let b = &plan.batches[0];
        let groups: Vec<u32> = b
            .ops
            .iter()
            .filter(|o| o.kernel == Kernel::Rollout)
            .map(|o| o.groups)
            .collect();
        assert_eq!(groups, vec![130u32.div_ceil(SINGLE_WORKGROUP_SIZE); 3]);
    }

    /// A batch's rollouts stay numbered in 32 bits whatever the device allows.
    #[test]
    fn candidates_per_batch_keep_rollout_numbers_in_32_bits() {
        let s = shape(1 << 20, u64::MAX, u64::MAX, 16_384);
        assert_eq!(s.candidates_cap(), u64::from(u32::MAX) >> 20);
        assert_eq!(shape(1, 0, 10, 10).candidates_cap(), 1);
    }

    /// Without details one submission holds every dispatch; with details one per state batch,
    /// the prepare dispatches with the first, and together they hold every dispatch once.
    #[test]
    fn submissions_cover_every_dispatch_once() {
        let plan = DispatchPlan::new(&shape(2, 50, 7, 16_384), 20);
        let b = &plan.batches[0];
        assert_eq!(b.states.len(), 6);
        assert_eq!(
            b.submissions(false),
            vec![Submission {
                ops: 0..b.ops.len(),
                states: 0..6
            }]
        );
        let subs = b.submissions(true);
        assert_eq!(subs.len(), 6);
        let mut next = 0;
        for (i, s) in subs.iter().enumerate() {
            assert_eq!(s.ops.start, next);
            assert_eq!(s.states, i..i + 1);
            assert_eq!(s.ops.end, b.states[i].ops.end);
            next = s.ops.end;
        }
        assert_eq!(next, b.ops.len());
    }

    /// The descriptors blob holds each op's Chunk at its slot, zeros between.
    #[test]
    fn descriptors_sit_at_their_dynamic_offsets() {
        let plan = DispatchPlan::new(&shape(1, 10, 10, 16_384), 3);
        let b = &plan.batches[0];
        let stride = 256;
        let blob = b.descriptors(stride);
        assert_eq!(blob.len(), stride * b.ops.len());
        let size = std::mem::size_of::<ChunkUniform>();
        for (i, op) in b.ops.iter().enumerate() {
            let c: ChunkUniform =
                bytemuck::pod_read_unaligned(&blob[i * stride..i * stride + size]);
            assert_eq!(c, op.chunk);
            assert!(blob[i * stride + size..(i + 1) * stride]
                .iter()
                .all(|&x| x == 0));
        }
    }

    /// Keys group in the order they first come.
    #[test]
    fn keys_group_in_first_come_order() {
        let (keys, of) = group_by_key(&["b", "a", "b", "c", "a"]);
        assert_eq!(keys, vec!["b", "a", "c"]);
        assert_eq!(of, vec![0, 1, 0, 2, 1]);
        let (keys, of) = group_by_key::<u8>(&[]);
        assert!(keys.is_empty() && of.is_empty());
    }
}
