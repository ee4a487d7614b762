//! `ceslam bench --shader-report`: the TCM kernels' cost per landmark update, from naga's
//! SPIR-V, as a table or JSON (method: `docs/PERFORMANCE.md`); and `--shader-source`, the
//! WGSL module one kernel's pipeline is created from.

use ceslam::config::{CostKind, RolloutMode};
use ceslam::eval::gpu::shader_report::{report, REPORT_WORKGROUP_BYTES};
use ceslam::eval::gpu::tcm_panel::fit_block;
use ceslam::eval::gpu::{KernelLayout, TcmVariant, PANEL_BLOCK};

/// What `--shader-source` takes besides the TCM kernels' names.
const TUO: &str = "tuo";

/// Prints the complete WGSL module of `kernel` (a [`TcmVariant`] name or `tuo`) at
/// `landmarks` landmarks in `mode` (the panel's block sized for [`REPORT_WORKGROUP_BYTES`]): a
/// comment naming the layout, its block and its entry point, then
/// exactly the text the pipeline is created from, with subgroup operations where `subgroups`.
pub fn print_source(
    kernel: &str,
    landmarks: u32,
    mode: RolloutMode,
    subgroups: bool,
) -> anyhow::Result<()> {
    let (cost, variant) = if kernel == TUO {
        (CostKind::Tuo, TcmVariant::Workgroup)
    } else {
        let names: Vec<&str> = TcmVariant::ALL.iter().map(|v| v.name()).collect();
        match kernel.parse::<TcmVariant>() {
            Ok(v) => (CostKind::Tcm, v),
            Err(_) => anyhow::bail!(
                "--shader-source {kernel}: unknown kernel; allowed: {}, {TUO}",
                names.join(", ")
            ),
        }
    };
    let n = landmarks
        .checked_mul(3)
        .and_then(|v| v.checked_add(5))
        .ok_or_else(|| anyhow::anyhow!("--landmarks {landmarks}: too many for one state"))?;
    let layout = KernelLayout {
        n,
        landmarks,
        cost,
        mode,
        variant,
        block: PANEL_BLOCK,
    };
    // The panel's block as the report sizes it (the adapter's limit decides on a device).
    let layout = if variant == TcmVariant::Panel {
        fit_block(layout, REPORT_WORKGROUP_BYTES)
    } else {
        layout
    };
    println!(
        "// ceslam bench --shader-source {kernel}: {cost} {mode}, {landmarks} landmarks{}, entry point `{}`{}",
        if variant == TcmVariant::Panel {
            format!(", blocks of {} (a workgroup memory of {REPORT_WORKGROUP_BYTES} B)", layout.block)
        } else {
            String::new()
        },
        layout.rollout_entry(),
        if subgroups {
            ", with subgroup operations"
        } else {
            ""
        }
    );
    print!("{}", layout.source_with(subgroups));
    Ok(())
}

/// A fraction of the FMA peak as a percentage (`>999 %` where nothing moves).
fn pct(f: f64) -> String {
    if f > 9.99 {
        ">999 %".to_string()
    } else {
        format!("{:.1} %", 100.0 * f)
    }
}

pub fn print(landmarks: &[u32], json: bool) -> anyhow::Result<()> {
    let rows = report(landmarks)?;
    if json {
        println!("{}", serde_json::to_string_pretty(&rows)?);
        return Ok(());
    }
    println!(
        "per landmark update (both sides of every branch counted; H100 SXM model: docs/PERFORMANCE.md)\n\
         kernel     mode      checks   landmarks     n  threads  update instr  loop instr  total instr  useful warp FMA  barriers  workgroup B  P registers  issue (update)  issue (loop)"
    );
    for r in &rows {
        println!(
            "{:<10} {:<9} {:<8} {:>9} {:>5} {:>8} {:>13.0} {:>11.0} {:>12.0} {:>16.0} {:>9.0} {:>12} {:>12} {:>15} {:>13}",
            r.kernel,
            r.mode,
            if r.checked { "checked" } else { "trusted" },
            r.landmarks,
            r.n,
            r.threads,
            r.warp_instructions,
            r.loop_warp_instructions,
            r.total_warp_instructions,
            r.useful_warp_fmas,
            r.barriers,
            r.workgroup_bytes,
            r.p_registers,
            pct(r.fma_fraction),
            pct(r.issue_fraction),
        );
        println!(
            "           H100: live registers {} (at {}, {} in variables), allocated {} of cap {}{}; \
             {} rollouts/SM ({} warps, {} bind); per update L2 {:.0} B, HBM {:.0} B \
             (resident P {:.1} MB vs L2 50 MB); occupancy-adjusted {}, bandwidth {}; \
             binding: {} of peak, {}",
            r.live_registers,
            r.live_at,
            r.live_in_variables,
            r.registers_allocated,
            r.register_cap,
            if r.spills { ", SPILLS" } else { "" },
            r.rollouts_per_sm,
            r.resident_warps,
            r.rollout_limit,
            r.l2_bytes,
            r.device_bytes,
            r.resident_p_bytes as f64 / 1e6,
            pct(r.occupancy_fraction),
            pct(r.bandwidth_fraction),
            pct(r.binding_fraction),
            r.binds,
        );
        println!(
            "           sights per landmark-step, seen or not: {:.0} warp instr ({:.0} with subgroups), {:.2} barriers",
            r.sight_warp_instructions, r.sight_warp_instructions_subgroups, r.sight_barriers
        );
        if r.parts.len() > 1 {
            let parts: Vec<String> = r
                .parts
                .iter()
                .map(|(name, n)| format!("{name} {n:.0}"))
                .collect();
            println!("           parts: {}", parts.join(", "));
        }
    }
    Ok(())
}
