//! The rollout loop outside the update: what every landmark-step costs, seen or not.

use super::spirv::{Inst, Spirv, OP_FUNCTION_CALL, OP_LOOP_MERGE};
use crate::error::{Error, Result};
use crate::eval::gpu::{KernelLayout, TcmVariant, WORKGROUP_SIZE};
use crate::eval::kinds::RolloutMode;

/// The update function of `layout`'s kernel, called once per visible landmark (per block in
/// the panel kernel).
fn update_of(layout: &KernelLayout) -> &'static str {
    match layout.variant {
        TcmVariant::Tiles => "tiles_update",
        TcmVariant::Panel => "panel_block",
        TcmVariant::Workgroup | TcmVariant::Global => "joint_update",
    }
}

/// The function that holds every TCM kernel's step loop (`shaders/tcm_steps.wgsl`), and the
/// hooks it calls for a landmark's update and a step's predict.
const STEPS: &str = "tcm_steps";
const UPDATE_HOOK: &str = "tcm_update";
const PREDICT_HOOK: &str = "tcm_predict";

/// Warp instructions of the rollout loop outside the update, per landmark-step, seen or not
/// (see `ShaderRow::loop_warp_instructions`). In the step loop (`tcm_steps`, written once for
/// every TCM kernel): the loop over the work units is the innermost loop around the call of
/// the update hook; its `if (i == 0u)` is the outermost selection in it whose true side calls
/// the predict hook. Counted once, in every warp: the loop's code without that true side,
/// without the update (the panel kernel's hook only queues the landmark, which is counted),
/// without the true sides that call `flag_word` (the sights count them) and (sampled)
/// `linearise_row` (the update counts it); and the predict's side (its callee's loops by
/// their trips) over `Ñ`, without the step's sights (counted by `sights`).
pub(super) fn loop_cost(m: &Spirv, layout: &KernelLayout) -> Result<f64> {
    let entry = layout.rollout_entry();
    let body = m.alive(m.body(STEPS)?);
    let update = update_of(layout);
    let calls = |name: &str| -> Vec<usize> {
        body.iter()
            .enumerate()
            .filter(|(_, i)| i.op == OP_FUNCTION_CALL && m.callee(i) == name)
            .map(|(k, _)| k)
            .collect()
    };
    let missing = |what: &str| Error::Gpu(format!("shader report: `{entry}`: {what}"));
    let &up = calls(UPDATE_HOOK)
        .first()
        .ok_or_else(|| missing(&format!("no call of `{UPDATE_HOOK}` in `{STEPS}`")))?;
    let (_, merge_at, end) = Spirv::loops(&body)
        .into_iter()
        .filter(|&(h, _, e)| h < up && up < e)
        .max_by_key(|&(h, _, _)| h)
        .ok_or_else(|| missing("no loop around the update"))?;
    let sels = Spirv::selections(&body);
    // The outermost selection inside the loop whose true side holds a call of `name`.
    let outer_then = |name: &str| -> Vec<(usize, usize)> {
        let mut out: Vec<(usize, usize)> = Vec::new();
        for c in calls(name) {
            if let Some(s) = sels
                .iter()
                .filter(|s| s.at > merge_at && s.end <= end && s.then <= c && c < s.other)
                .min_by_key(|s| s.at)
            {
                if !out.contains(&(s.then, s.other)) {
                    out.push((s.then, s.other));
                }
            }
        }
        out
    };
    let predict_side = outer_then(PREDICT_HOOK)
        .into_iter()
        .filter(|&(a, _)| a > merge_at && a < end)
        .min_by_key(|&(a, _)| a)
        .ok_or_else(|| missing(&format!("no branch around the call of `{PREDICT_HOOK}`")))?;
    let mut dropped = vec![predict_side];
    dropped.extend(outer_then("flag_word"));
    if layout.mode == RolloutMode::Sampled {
        dropped.extend(outer_then("linearise_row"));
    }
    let keep = |k: usize| !dropped.iter().any(|&(a, b)| a <= k && k < b);
    let unit: Vec<&Inst> = (merge_at + 1..end)
        .filter(|&k| keep(k))
        .map(|k| body[k])
        .collect();
    let no_loops = |_: &str, _: usize| 1.0;
    // The tiles' and `tcm`'s update hooks are the update (and its linearisation); the
    // panel's queues the landmark, and its `tcm_landmark_done` runs the block's update.
    let hook = if layout.variant == TcmVariant::Panel {
        update
    } else {
        UPDATE_HOOK
    };
    let skip = [
        hook,
        update,
        "linearise_row",
        "flag_word",
        "sampled_step",
        "sampled_sights",
        "expected_sights",
    ];
    let own = m.count_insts(STEPS, &unit, &no_loops, &skip)?;
    if unit.iter().any(|i| i.op == OP_LOOP_MERGE) {
        return Err(missing(
            "a loop in the landmark unit (the report has no trips for it)",
        ));
    }
    let w = f64::from(layout.rollout_threads() / 32);
    let n = layout.n;
    let rows = f64::from((n.saturating_sub(3)).div_ceil(WORKGROUP_SIZE));
    let trips = move |f: &str, k: usize| match (f, k) {
        ("predict_cov", 0) => 6.0,
        ("predict_cov", 1) => rows,
        ("predict_cov", 2) => 3.0,
        ("predict_cov", 3) => 4.0,
        _ => 1.0,
    };
    let side: Vec<&Inst> = (predict_side.0..predict_side.1).map(|k| body[k]).collect();
    let step = m.count_insts(STEPS, &side, &trips, &skip)?;
    Ok(w * (own.instructions + step.instructions / f64::from(layout.landmarks.max(1))))
}
