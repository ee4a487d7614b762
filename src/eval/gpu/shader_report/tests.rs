//! Tests of the shader report against closed forms and hand counts.

use super::*;

fn layout(landmarks: u32, variant: TcmVariant) -> KernelLayout {
    KernelLayout {
        n: 5 + 3 * landmarks,
        landmarks,
        cost: CostKind::Tcm,
        mode: RolloutMode::Expected,
        variant,
        block: PANEL_BLOCK,
    }
}

/// The counter against closed forms: a tile's rank-3 update is 36 entries × 3 FMAs (the
/// corrected gains of its rows and columns are formed once per index, 3 FMAs each, by
/// `correct_row`); one gain row is 24 FMAs.
#[test]
fn counts_match_the_closed_forms() {
    let l = layout(30, TcmVariant::Tiles);
    let m = Spirv::parse(&spirv(&l, false).unwrap()).unwrap();
    let one = |_: &str, _: usize| 1.0;
    let rank3 = m.count("tile_rank3", &one, &[]).unwrap();
    assert_eq!(rank3.fmas, 36.0 * 3.0);
    assert_eq!(m.count("correct_row", &one, &[]).unwrap().fmas, 3.0);
    assert_eq!(m.count("gain_row", &one, &[]).unwrap().fmas, 24.0);
    // The chain on the published gains: 6 dot products of 8, 8 + 16 corrections.
    let chain = m.count("scalar_chain", &one, &[]).unwrap();
    assert_eq!(chain.fmas, 6.0 * 8.0 + 8.0 + 16.0);
}

/// Sampled mode: a visible landmark's update has one barrier more than in expected mode
/// in both kernels (`tiles`: the closing one, before the next linearisation reads the mean;
/// `workgroup`: the one that publishes H), and in both modes the step's sights cost two
/// barriers per 32 landmarks (one `workgroupUniformLoad`), not two per landmark as when
/// thread 0 ran them; expected mode's sights (the table's flags) cost less than the
/// truth's move, sights and noise of sampled mode.
#[test]
fn sights_cost_two_barriers_per_32_landmarks() {
    for variant in [TcmVariant::Tiles, TcmVariant::Workgroup] {
        let expected = row(&layout(30, variant), false).unwrap();
        let mut l = layout(30, variant);
        l.mode = RolloutMode::Sampled;
        let sampled = row(&l, false).unwrap();
        assert_eq!(sampled.barriers, expected.barriers + 1.0, "{variant}");
        for r in [&sampled, &expected] {
            assert_eq!(r.sight_barriers, 2.0 / 30.0, "{variant} {}", r.mode);
            assert!(r.sight_warp_instructions > 0.0, "{variant} {}", r.mode);
        }
        assert!(
            expected.sight_warp_instructions < sampled.sight_warp_instructions,
            "{variant}"
        );
        // With subgroups (32 lanes) the flag word is one flag a lane and one `subgroupOr` in
        // every warp instead of thread 0's loop over 30 flags: fewer instructions per step.
        for r in [&sampled, &expected] {
            assert!(
                r.sight_warp_instructions_subgroups < r.sight_warp_instructions,
                "{variant} {}: {} with subgroups, {} without",
                r.mode,
                r.sight_warp_instructions_subgroups,
                r.sight_warp_instructions
            );
        }
        for mode in [RolloutMode::Expected, RolloutMode::Sampled] {
            let mut l = layout(40, variant);
            l.mode = mode;
            assert_eq!(
                row(&l, false).unwrap().sight_barriers,
                4.0 / 40.0,
                "{variant} {mode:?}"
            );
        }
    }
}

/// At 100 landmarks the panel kernel issues about the instructions of `global` per update
/// (the same arithmetic, on workgroup memory instead of device memory) and touches device
/// memory far less: its copy and triangle pass read each packed entry once per block.
#[test]
fn panel_rows_are_reported() {
    let panel = fit_block(layout(100, TcmVariant::Panel), REPORT_WORKGROUP_BYTES);
    assert_eq!(panel.block, 4);
    let p = row(&panel, false).unwrap();
    let g = row(&layout(100, TcmVariant::Global), false).unwrap();
    assert_eq!(p.kernel, "panel/4");
    assert!(p.workgroup_bytes <= REPORT_WORKGROUP_BYTES);
    assert!(p.workgroup_bytes > 4 * 17 * 305);
    assert!(p.fma_fraction > 0.0 && p.fma_fraction < 1.0);
    assert!(
        p.warp_instructions < 1.5 * g.warp_instructions,
        "panel {} vs global {}",
        p.warp_instructions,
        g.warp_instructions
    );
}

/// The register-tiled kernel issues fewer instructions per update than the workgroup-memory
/// kernel with as many barriers (tiles: the publish, the gains, the chain and the corrected
/// gains), and trusted modules fewer than checked ones.
#[test]
fn tiles_beat_the_workgroup_kernel() {
    let tiles = row(&layout(30, TcmVariant::Tiles), false).unwrap();
    let checked = row(&layout(30, TcmVariant::Tiles), true).unwrap();
    let shared = row(&layout(30, TcmVariant::Workgroup), false).unwrap();
    assert_eq!(tiles.barriers, 4.0);
    assert_eq!(shared.barriers, 4.0);
    assert!(tiles.warp_instructions * 3.0 < shared.warp_instructions);
    assert!(tiles.warp_instructions < checked.warp_instructions);
    assert!(tiles.fma_fraction > 0.1 && tiles.fma_fraction < 1.0);
}
/// Peak live registers against hand counts on small modules. Straight code: four loaded
/// scalars are live at the first add. A loop: `a`, read first in the body, stays live round
/// the back edge, so at `x + y` the live values are `x`, `y`, `z`, the store's index
/// `i + 20` (naga computes it before the stored value), `a`, `b` (used after the loop) and
/// the counter `i` (a variable): 7, of which 1 in variables; without the loop rule `a`
/// would end at its last use in the body (6). A `vec4` is 4 registers and its
/// components none of their own.
#[test]
fn liveness_matches_hand_counts() {
    let head = "@group(0) @binding(0) var<storage, read_write> buf: array<f32>;\n\
                @compute @workgroup_size(1)\nfn main() {\n";
    let peak = |body: &str| {
        let src = format!("{head}{body}}}\n");
        let m = Spirv::parse(&spirv::spirv_of(&src, "main", false).unwrap()).unwrap();
        liveness(&m, "main").unwrap()
    };
    let straight = peak(
        "let a = buf[0]; let b = buf[1]; let c = buf[2]; let d = buf[3];\n\
         buf[4] = a + b + c + d;\n",
    );
    assert_eq!((straight.peak, straight.in_variables), (4, 0));
    assert_eq!(straight.at, "main");
    let looped = peak(
        "let a = buf[0]; let b = buf[1];\n\
         for (var i = 0u; i < 8u; i = i + 1u) {\n\
           let x = buf[i] * a; let y = buf[i + 1u]; let z = buf[i + 2u];\n\
           buf[i + 20u] = x + y + z;\n\
         }\n\
         buf[30] = b;\n",
    );
    assert_eq!((looped.peak, looped.in_variables), (7, 1));
    let vector = peak(
        "let v = vec4<f32>(buf[0], buf[1], buf[2], buf[3]); let s = buf[4];\n\
         buf[5] = v.x * s + v.y * s + v.z * s + v.w * s;\n",
    );
    // At the first partial sum: `v` (needed for `v.z`, `v.w`), `s`, and the two products.
    assert_eq!(vector.peak, 4 + 1 + 2);
}

/// Callees are expanded at their calls with their own values: a function holding three
/// values live, called where two of the caller's are live, peaks at 2 + 3 (+ its argument).
#[test]
fn liveness_expands_callees() {
    let src = "@group(0) @binding(0) var<storage, read_write> buf: array<f32>;\n\
               fn f(k: u32) -> f32 {\n\
                 let p = buf[k]; let q = buf[k + 1u]; let r = buf[k + 2u];\n\
                 return p * q + r;\n\
               }\n\
               @compute @workgroup_size(1)\nfn main() {\n\
                 let a = buf[0]; let b = buf[1];\n\
                 buf[9] = f(4u) + a + b;\n\
               }\n";
    let m = Spirv::parse(&spirv::spirv_of(src, "main", false).unwrap()).unwrap();
    let l = liveness(&m, "main").unwrap();
    assert_eq!((l.peak, l.at.as_str()), (5, "f"));
}

/// The landmark loop is counted, and more than the update alone: at 30 landmarks the tiles
/// kernel's loop outside the update costs every warp its counters and mask test each
/// landmark-step, and the step's sights (tested once per step, in one warp) far less; the
/// report's columns agree with each other.
#[test]
fn the_loop_and_the_binding_limit_are_reported() {
    let r = row(&layout(30, TcmVariant::Tiles), false).unwrap();
    assert!(
        r.loop_warp_instructions > 5.0 * 20.0,
        "{}",
        r.loop_warp_instructions
    );
    assert!(
        r.sight_warp_instructions > 0.0
            && r.sight_warp_instructions < 0.2 * r.loop_warp_instructions,
        "{} {}",
        r.sight_warp_instructions,
        r.loop_warp_instructions
    );
    assert_eq!(
        r.total_warp_instructions,
        r.warp_instructions + r.loop_warp_instructions + r.sight_warp_instructions
    );
    assert_eq!(
        r.issue_fraction,
        r.useful_warp_fmas / r.total_warp_instructions
    );
    assert!(r.issue_fraction < r.fma_fraction);
    assert!(
        r.live_registers > 36 && r.live_registers <= 255,
        "{}",
        r.live_registers
    );
    let o = occupancy(r.threads, r.live_registers, r.workgroup_bytes);
    assert_eq!(r.rollouts_per_sm, o.rollouts);
    assert!(r.binding_fraction <= r.issue_fraction);
    assert_eq!(r.device_bytes, 0.0);
    // `global` at 100 landmarks: P beyond the L2 for the resident rollouts, HBM binds.
    let g = row(&layout(100, TcmVariant::Global), false).unwrap();
    assert!(g.resident_p_bytes > machine::h100::L2_BYTES);
    assert_eq!(g.device_bytes, 4.0 * (2.0 * 46_665.0 + 8.0 * 305.0));
    assert_eq!(g.binds, "bandwidth (HBM)");
    assert!(g.binding_fraction < 0.05);
}

#[test]
fn bad_landmark_counts_are_errors() {
    for l in [0, MAX_REPORT_LANDMARKS + 1] {
        let e = report(&[l]).unwrap_err().to_string();
        assert!(e.contains("the report takes 1 to"), "{e}");
    }
}

/// A branch on a constant drops its dead side whether it is written `if`/`else` or as an
/// early return: `if (FLAG) { return ...; }` leaves the rest of the function dead when
/// `FLAG` is true, and the `then` side dead when it is false; both forms count alike.
#[test]
fn an_early_return_on_a_constant_drops_the_rest() {
    let count = |flag: bool, body: &str| {
        let src = format!(
            "@group(0) @binding(0) var<storage, read_write> buf: array<f32>;\n\
             const FLAG: bool = {flag};\n\
             fn g(k: u32) -> f32 {{\n{body}}}\n\
             @compute @workgroup_size(1)\nfn main() {{\n  buf[0] = g(1u);\n}}\n"
        );
        let m = Spirv::parse(&spirv::spirv_of(&src, "main", false).unwrap()).unwrap();
        m.count("g", &|_, _| 1.0, &[]).unwrap().instructions
    };
    let early = "  if (FLAG) {\n    return buf[k];\n  }\n\
                 return buf[k] * buf[k + 1u] + buf[k + 2u] * buf[k + 3u];\n";
    let split = "  if (FLAG) {\n    return buf[k];\n  } else {\n\
                 return buf[k] * buf[k + 1u] + buf[k + 2u] * buf[k + 3u];\n  }\n";
    for flag in [true, false] {
        assert_eq!(count(flag, early), count(flag, split), "FLAG = {flag}");
    }
    assert!(count(true, early) < count(false, early));
}
