//! The panel TCM kernel's host side (`shaders/tcm_panel.wgsl`: maps too large for the register
//! tiles, with `P` in device memory and a block of landmarks in workgroup memory): the block size the
//! adapter's workgroup memory allows, and the loop count per landmark unit that bounds every
//! dispatch.
//!
//! The covariance stays in the rollout's state slot in device memory, packed as for `global`
//! (so `init`, the trace, a dispatch that resumes inside a step and the host's state layout are
//! `global`'s); per block of up to [`PANEL_BLOCK`] visible landmarks its `5 + 3B` columns sit in
//! workgroup memory. The order of the arithmetic is docs/MODEL-DECISIONS.md §6, "Blocked
//! landmark updates": the bits are `global`'s for any block size.

use super::shape::div_ceil;
use super::{KernelLayout, PANEL_BLOCK, WORKGROUP_SIZE};

/// `layout` with the largest block (at most [`PANEL_BLOCK`]) whose workgroup memory fits
/// `max_bytes`; a block of 1 when none does (the layout then does not fit, and the caller says
/// why).
pub fn fit_block(layout: KernelLayout, max_bytes: u64) -> KernelLayout {
    (1..=PANEL_BLOCK)
        .rev()
        .map(|b| layout.with_block(b))
        .find(|l| l.workgroup_bytes() <= max_bytes)
        .unwrap_or_else(|| layout.with_block(1))
}

/// Loop iterations of one invocation for one block of `m` visible landmarks
/// (`panel_block` in `shaders/tcm_panel.wgsl`, `W` threads, `R = ⌈n/W⌉` rows per thread):
/// the panel's copy `⌈n(5+3m)/W⌉`; per landmark the projection `9R`, six `pdot8` (48), the two
/// corrections `2R`, the mean `R` (sampled); the panel updates of all but the last landmark,
/// `⌈n(5+3(m−1−p))/W⌉`; the triangle pass `⌈n(n+1)/2 / W⌉` (its steps are straight-line).
pub fn block_cost(layout: &KernelLayout, m: u32) -> u64 {
    let w = u64::from(WORKGROUP_SIZE);
    let n = u64::from(layout.n);
    let rows = div_ceil(n, w);
    let m = u64::from(m);
    let copy = div_ceil(n * (5 + 3 * m), w);
    let per = 9 * rows + 6 * 8 + 2 * rows + if layout.sampled() { rows } else { 0 };
    let panel: u64 = (0..m.saturating_sub(1))
        .map(|p| div_ceil(n * (5 + 3 * (m - 1 - p)), w))
        .sum();
    copy + m * per + panel + div_ceil(u64::from(layout.packed()), w)
}

/// The loop iterations declared per landmark unit beyond the unit loop: the largest share of
/// one landmark in a block, `max over m ≤ B of ⌈cost(m)/m⌉`. A dispatch's blocks hold at most
/// as many landmarks as its landmark units, so their loops stay within the sum of the units'.
pub fn landmark_cost(layout: &KernelLayout) -> u64 {
    (1..=layout.block.clamp(1, PANEL_BLOCK))
        .map(|m| div_ceil(block_cost(layout, m), u64::from(m)))
        .max()
        .unwrap_or(0)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::eval::gpu::TcmVariant;
    use crate::eval::kinds::{CostKind, RolloutMode};

    fn layout(landmarks: u32, mode: RolloutMode) -> KernelLayout {
        KernelLayout {
            n: 5 + 3 * landmarks,
            landmarks,
            cost: CostKind::Tcm,
            mode,
            variant: TcmVariant::Panel,
            block: PANEL_BLOCK,
        }
    }

    /// The block fits the memory it is given, and shrinks as the map grows: 100 landmarks
    /// take blocks of 4 in 32 KiB, 200 landmarks blocks of 2; no block fits a tiny limit.
    #[test]
    fn the_block_is_the_largest_that_fits() {
        for mode in [RolloutMode::Expected, RolloutMode::Sampled] {
            let l100 = fit_block(layout(100, mode), 32768);
            assert_eq!(l100.block, 4);
            assert!(l100.workgroup_bytes() <= 32768);
            let l200 = fit_block(layout(200, mode), 32768);
            assert_eq!(l200.block, 2, "{mode:?}");
            assert!(l200.workgroup_bytes() <= 32768);
            assert!(l200.with_block(3).workgroup_bytes() > 32768);
            let tiny = fit_block(layout(200, mode), 1024);
            assert_eq!(tiny.block, 1);
            assert!(tiny.workgroup_bytes() > 1024);
        }
    }

    /// The declared per-landmark count bounds every block: `cost(m) ≤ m · declared`.
    #[test]
    fn every_block_is_within_its_landmarks_count() {
        for landmarks in [1, 7, 61, 100, 200] {
            for b in 1..=PANEL_BLOCK {
                let l = layout(landmarks, RolloutMode::Sampled).with_block(b);
                let declared = landmark_cost(&l);
                for m in 1..=b {
                    assert!(block_cost(&l, m) <= u64::from(m) * declared);
                }
            }
        }
    }

    /// Beyond the tiles the panel kernel's dispatches are cut about as often as `global`'s:
    /// its declared landmark unit is within 10 % of `global`'s (the copy of a one-landmark
    /// block is the difference).
    #[test]
    fn landmark_units_cost_about_what_global_declares() {
        use crate::eval::gpu::Kernel;
        for landmarks in [61, 100, 200] {
            for mode in [RolloutMode::Expected, RolloutMode::Sampled] {
                let panel = layout(landmarks, mode);
                let global = panel.with_variant(TcmVariant::Global);
                let (pp, pl) = panel.unit_cost(Kernel::Rollout);
                let (gp, gl) = global.unit_cost(Kernel::Rollout);
                assert_eq!(pp, gp, "the predict is global's");
                assert!(
                    pl >= gl && pl * 10 <= gl * 11,
                    "{landmarks} {mode:?}: panel {pl}, global {gl}"
                );
            }
        }
    }
}
