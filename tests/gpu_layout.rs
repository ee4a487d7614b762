//! The rollout shader is valid WGSL for every kernel shape, and the host structs shared with it
//! have the sizes and member offsets of their WGSL declarations. No device needed: naga
//! parses and validates the generated module exactly as wgpu would.

use std::mem::{offset_of, size_of};

use ceslam::config::{CostKind, RolloutMode};
use ceslam::eval::gpu::{
    BindingKind, CandState, ChunkUniform, KernelLayout, SectorUniform, TcmVariant, BINDINGS,
    LOOP_BUDGET, PIPELINES,
};

fn layouts() -> Vec<KernelLayout> {
    let mut out = Vec::new();
    for landmarks in [0u32, 1, 5, 30] {
        for cost in [CostKind::Tcm, CostKind::Tuo] {
            for mode in [RolloutMode::Expected, RolloutMode::Sampled] {
                for variant in TcmVariant::ALL {
                    let layout = KernelLayout {
                        n: 5 + 3 * landmarks,
                        landmarks,
                        cost,
                        mode,
                        variant,
                        block: ceslam::eval::gpu::PANEL_BLOCK,
                    };
                    if layout.with_variant(variant) == layout {
                        out.push(layout);
                    }
                }
            }
        }
    }
    out
}

fn parse(layout: &KernelLayout) -> (naga::Module, naga::valid::ModuleInfo) {
    let source = layout.source();
    let module = naga::front::wgsl::parse_str(&source)
        .unwrap_or_else(|e| panic!("{layout:?}: {}", e.emit_to_string(&source)));
    let info = naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("{layout:?}: {}", e.emit_to_string(&source)));
    (module, info)
}

/// The modules built with subgroup operations (`source_with(true)`) parse and validate with
/// the subgroup capability, and without it are refused (so the subgroup path is not what
/// `source()` gives).
#[test]
fn subgroup_modules_validate_with_the_capability() {
    use naga::valid::{Capabilities, ShaderStages, SubgroupOperationSet, ValidationFlags};
    for layout in layouts() {
        let plain = layout.source();
        let source = layout.source_with(true);
        if layout.cost == CostKind::Tuo {
            assert_eq!(source, plain, "{layout:?}: a TUO module has no flag words");
            continue;
        }
        assert_ne!(source, plain);
        assert!(source.contains("subgroupOr") && !plain.contains("subgroupOr"));
        let module = naga::front::wgsl::parse_str(&source)
            .unwrap_or_else(|e| panic!("{layout:?}: {}", e.emit_to_string(&source)));
        naga::valid::Validator::new(ValidationFlags::all(), Capabilities::SUBGROUP)
            .subgroup_stages(ShaderStages::COMPUTE)
            .subgroup_operations(SubgroupOperationSet::BASIC | SubgroupOperationSet::ARITHMETIC)
            .validate(&module)
            .unwrap_or_else(|e| panic!("{layout:?}: {}", e.emit_to_string(&source)));
        assert!(
            naga::valid::Validator::new(ValidationFlags::all(), Capabilities::empty())
                .validate(&module)
                .is_err(),
            "{layout:?}: subgroup operations validated without the capability"
        );
    }
}

/// Every shape parses and validates with all checks on, and has exactly the four entry points
/// its pipelines are created from (`prepare`, `init`, its rollout kernel, `finish`); every
/// rollout kernel of `PIPELINES` is among the shapes.
#[test]
fn shader_validates_for_every_kernel_shape() {
    let mut rollouts = std::collections::BTreeSet::new();
    for layout in layouts() {
        let (module, _) = parse(&layout);
        let mut names: Vec<&str> = module
            .entry_points
            .iter()
            .map(|e| e.name.as_str())
            .collect();
        names.sort_unstable();
        let mut want = ["prepare", "init", layout.rollout_entry(), "finish"];
        want.sort_unstable();
        assert_eq!(names, want, "{layout:?}: entry points");
        rollouts.insert(layout.rollout_entry());
    }
    let all: std::collections::BTreeSet<&str> = PIPELINES.iter().map(|(e, _)| *e).collect();
    assert_eq!(rollouts, all);
    let kernels: std::collections::BTreeSet<&str> = [
        "tcm",
        "tcm_tiles",
        "tcm_panel",
        "tuo_expected",
        "tuo_sample",
    ]
    .into_iter()
    .collect();
    assert_eq!(all, kernels);
}

/// Member offsets and sizes of a WGSL struct, by name.
fn wgsl_struct(module: &naga::Module, name: &str) -> (Vec<(String, u32)>, u32) {
    for (_, ty) in module.types.iter() {
        if ty.name.as_deref() == Some(name) {
            if let naga::TypeInner::Struct { members, span } = &ty.inner {
                return (
                    members
                        .iter()
                        .map(|m| (m.name.clone().unwrap_or_default(), m.offset))
                        .collect(),
                    *span,
                );
            }
        }
    }
    panic!("struct {name} not found");
}

macro_rules! host_offsets {
    ($t:ty, $($f:ident),* $(,)?) => {
        vec![$((stringify!($f).to_string(), offset_of!($t, $f) as u32)),*]
    };
}

/// The `#[repr(C)]` twins match `Sector`, `Chunk` and `CandState` member by member.
#[test]
fn host_structs_match_wgsl_declarations() {
    let (module, _) = parse(&KernelLayout {
        n: 95,
        landmarks: 30,
        cost: CostKind::Tcm,
        mode: RolloutMode::Sampled,
        variant: TcmVariant::Tiles,
        block: ceslam::eval::gpu::PANEL_BLOCK,
    });
    let sector = host_offsets!(
        SectorUniform,
        steps,
        steps_per_box,
        boxes,
        samples,
        key_lo,
        key_hi,
        sector,
        total_units,
        off_g,
        off_sight,
        off_h,
        off_x0,
        off_p0,
        off_chol,
        risk,
        chance_threshold,
        dt,
        mean_motion,
        alpha,
        beta,
        range,
        half_az,
        half_el,
        psi0,
        theta_max,
        omega0,
        theta0,
        actuation_weight,
        i_h,
        j_h,
        k_h,
        q_lo,
        q_hi,
        q_sigma_lo,
        q_sigma_hi,
        r,
        r_sigma,
        cvar_worst,
        iteration,
        part_first,
        common_word,
        brake_step,
        brake_box,
        inv_brake_box,
        brake_tail,
    );
    let chunk = host_offsets!(
        ChunkUniform,
        parts,
        cand_base,
        candidates,
        first_rollout,
        rollouts,
        begin,
        end,
        cand_first,
        samples,
        pad0,
        pad1,
        pad2
    );
    let cand = host_offsets!(CandState, omega, theta, sum, feasible, total, observed, act, pad);
    for (name, host, size) in [
        ("Sector", sector, size_of::<SectorUniform>()),
        ("Chunk", chunk, size_of::<ChunkUniform>()),
        ("CandState", cand, size_of::<CandState>()),
    ] {
        let (wgsl, span) = wgsl_struct(&module, name);
        assert_eq!(
            wgsl, host,
            "{name}: WGSL members (left) vs host fields (right)"
        );
        assert_eq!(span as usize, size, "{name}: WGSL size vs host size");
    }
}

/// The loop counts stay within the budget at paper scale and the cuts cover every unit once.
#[test]
fn chunks_cover_the_units_within_the_budget() {
    use ceslam::eval::gpu::Kernel;
    for layout in layouts().into_iter().chain([KernelLayout {
        n: 95,
        landmarks: 30,
        cost: CostKind::Tcm,
        mode: RolloutMode::Sampled,
        variant: TcmVariant::Tiles,
        block: ceslam::eval::gpu::PANEL_BLOCK,
    }]) {
        let total = 300 * u64::from(layout.units_per_step());
        let chunks = layout.chunks(Kernel::Rollout, total).unwrap();
        let (predict, landmark) = layout.unit_cost(Kernel::Rollout);
        let pack = layout.pack_cost(Kernel::Rollout);
        let ups = layout.units_per_step();
        let mut next = 0;
        for &(b, e) in &chunks {
            assert_eq!(b, next);
            assert!(e > b);
            // Worst case of the chunk, unit by unit: a predict unit, or a landmark unit, which
            // packs the flags of landmarks lm .. lm + 31 when lm is a multiple of 32; a chunk
            // that starts inside a step packs its first word once more (in `fixed_cost`).
            let cost = layout.fixed_cost(Kernel::Rollout)
                + (b..e)
                    .map(|u| match u % ups {
                        0 => predict,
                        i if (i - 1) % 32 == 0 => {
                            landmark + pack.min(u64::from(layout.landmarks - (i - 1)))
                        }
                        _ => landmark,
                    })
                    .sum::<u64>();
            assert!(
                cost <= LOOP_BUDGET,
                "{layout:?}: chunk {b}..{e} costs {cost}"
            );
            next = e;
        }
        assert_eq!(u64::from(next), total);
    }
}

/// The generated float constants reach the shader bit for bit.
#[test]
fn float_constants_keep_their_bits() {
    let (module, _) = parse(&KernelLayout {
        n: 20,
        landmarks: 5,
        cost: CostKind::Tcm,
        mode: RolloutMode::Expected,
        variant: TcmVariant::Global,
        block: ceslam::eval::gpu::PANEL_BLOCK,
    });
    let pi = std::f32::consts::PI;
    let want = [
        ("PI_F32", pi),
        ("TAU_F32", pi + pi),
        ("TWO_M24", 1.0f32 / 16_777_216.0),
    ];
    for (name, value) in want {
        let (_, c) = module
            .constants
            .iter()
            .find(|(_, c)| c.name.as_deref() == Some(name))
            .unwrap_or_else(|| panic!("{name} missing"));
        match module.global_expressions[c.init] {
            naga::Expression::Literal(naga::Literal::F32(v)) => {
                assert_eq!(v.to_bits(), value.to_bits(), "{name}")
            }
            ref other => panic!("{name}: {other:?}"),
        }
    }
}

/// The loop probe shader validates too.
#[test]
fn loop_probe_validates() {
    let source = ceslam::eval::gpu::LOOP_PROBE_SOURCE;
    let module = naga::front::wgsl::parse_str(source)
        .unwrap_or_else(|e| panic!("{}", e.emit_to_string(source)));
    naga::valid::Validator::new(
        naga::valid::ValidationFlags::all(),
        naga::valid::Capabilities::empty(),
    )
    .validate(&module)
    .unwrap_or_else(|e| panic!("{}", e.emit_to_string(source)));
}

/// The workgroup memory the host checks against the adapter (`KernelLayout::workgroup_bytes`)
/// covers what the cooperative entry points really use, by naga's reflection: the sizes of the
/// workgroup variables each touches, laid out by naga, never exceed the host's figure, which
/// for TCM overestimates by alignment slack only.
#[test]
fn workgroup_bytes_cover_the_entry_points_use() {
    for layout in layouts()
        .into_iter()
        .filter(|l| l.cost == CostKind::Tcm || l.mode == RolloutMode::Sampled)
    {
        let (module, info) = parse(&layout);
        let mut layouter = naga::proc::Layouter::default();
        layouter.update(module.to_ctx()).unwrap();
        // The cooperative kernels: the rollout entry point and `init` (whose normals use `wb`).
        let mut used = 0u64;
        for name in [layout.rollout_entry(), "init"] {
            let (index, _) = module
                .entry_points
                .iter()
                .enumerate()
                .find(|(_, e)| e.name == name)
                .unwrap();
            let uses = info.get_entry_point(index);
            let mut bytes = 0u64;
            for (handle, var) in module.global_variables.iter() {
                if var.space == naga::AddressSpace::WorkGroup && !uses[handle].is_empty() {
                    let l = &layouter[var.ty];
                    bytes =
                        bytes.next_multiple_of(u64::from(l.alignment * 1u32)) + u64::from(l.size);
                }
            }
            used = used.max(bytes);
        }
        let host = layout.workgroup_bytes();
        assert!(
            used <= host,
            "{layout:?}: the entry point uses {used} bytes of workgroup memory, the host counts {host}"
        );
        // TCM: the host's figure is the kernel's own, up to alignment (TUO's `init` uses only
        // `wb` and the flag, which the host's all-arrays figure overestimates).
        if layout.cost == CostKind::Tcm {
            assert!(
                host - used <= 64,
                "{layout:?}: the host counts {host} bytes, the entry point uses {used}"
            );
        }
    }
}

/// The host's bind-group table (`BINDINGS`, from which the evaluator builds its layout) is the
/// shader's: for every kernel shape, each `@group(0)` variable naga reflects has the host's
/// binding number, name and kind (uniform or storage, and its access), and every host binding
/// is declared. The `Sector` and `Chunk` types behind them are checked by
/// `host_structs_match_wgsl_declarations`.
#[test]
fn bind_group_layout_matches_the_shader() {
    for layout in layouts() {
        let (module, _) = parse(&layout);
        let mut seen = Vec::new();
        for (_, var) in module.global_variables.iter() {
            let Some(rb) = &var.binding else { continue };
            assert_eq!(
                rb.group, 0,
                "{layout:?}: {:?} is in group {}",
                var.name, rb.group
            );
            let name = var.name.as_deref().unwrap_or("?");
            let kind = match var.space {
                naga::AddressSpace::Uniform => BindingKind::Uniform { dynamic: true },
                naga::AddressSpace::Storage { access } => BindingKind::Storage {
                    read_only: !access.contains(naga::StorageAccess::STORE),
                },
                other => panic!("{layout:?}: {name} is bound in address space {other:?}"),
            };
            let host = BINDINGS
                .iter()
                .find(|b| b.0 == rb.binding)
                .unwrap_or_else(|| panic!("{layout:?}: the host has no binding {}", rb.binding));
            assert_eq!(host.1, name, "{layout:?}: binding {}", rb.binding);
            // The shader cannot say whether a uniform is bound at a dynamic offset; every
            // host uniform is (one `Chunk` per dispatch).
            assert_eq!(host.2, kind, "{layout:?}: binding {} ({name})", rb.binding);
            seen.push(rb.binding);
        }
        seen.sort();
        let host: Vec<u32> = BINDINGS.iter().map(|b| b.0).collect();
        assert_eq!(seen, host, "{layout:?}: declared bindings");
    }
}

/// `ceslam bench --shader-source KERNEL` prints, after one comment line naming the layout and
/// its entry point, exactly the module a pipeline is created from, and that module is valid
/// WGSL (with `--subgroups`, the module of a device with subgroup operations); an unknown
/// kernel is refused with the allowed names (exit 2).
#[test]
fn shader_source_prints_the_pipelines_module() {
    let cases = [
        (
            "tiles",
            30u32,
            RolloutMode::Expected,
            CostKind::Tcm,
            TcmVariant::Tiles,
        ),
        (
            "panel",
            100,
            RolloutMode::Expected,
            CostKind::Tcm,
            TcmVariant::Panel,
        ),
        (
            "global",
            61,
            RolloutMode::Sampled,
            CostKind::Tcm,
            TcmVariant::Global,
        ),
        (
            "workgroup",
            5,
            RolloutMode::Expected,
            CostKind::Tcm,
            TcmVariant::Workgroup,
        ),
        (
            "tuo",
            30,
            RolloutMode::Sampled,
            CostKind::Tuo,
            TcmVariant::Workgroup,
        ),
    ];
    for (kernel, landmarks, mode, cost, variant) in cases {
        let out = std::process::Command::new(env!("CARGO_BIN_EXE_ceslam"))
            .args(["bench", "--shader-source", kernel, "--landmarks"])
            .arg(landmarks.to_string())
            .args(["--rollout", &mode.to_string()])
            .output()
            .unwrap();
        assert!(
            out.status.success(),
            "{kernel}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
        let text = String::from_utf8(out.stdout).unwrap();
        let (comment, module) = text.split_once('\n').unwrap();
        let layout = KernelLayout {
            n: 5 + 3 * landmarks,
            landmarks,
            cost,
            mode,
            variant,
            block: ceslam::eval::gpu::PANEL_BLOCK,
        };
        let layout = if variant == TcmVariant::Panel {
            ceslam::eval::gpu::tcm_panel::fit_block(
                layout,
                ceslam::eval::gpu::shader_report::REPORT_WORKGROUP_BYTES,
            )
        } else {
            layout
        };
        assert!(
            comment.starts_with("// ceslam bench --shader-source"),
            "{comment}"
        );
        assert!(comment.contains(layout.rollout_entry()), "{comment}");
        assert_eq!(
            module,
            layout.source(),
            "{kernel}: not the pipeline's module"
        );
        let parsed = naga::front::wgsl::parse_str(module).expect("valid WGSL");
        naga::valid::Validator::new(
            naga::valid::ValidationFlags::all(),
            naga::valid::Capabilities::empty(),
        )
        .validate(&parsed)
        .unwrap_or_else(|e| panic!("{kernel}: {e:?}"));
    }
    // `--subgroups`: the module a device with subgroup operations builds.
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args([
            "bench",
            "--shader-source",
            "tiles",
            "--subgroups",
            "--landmarks",
            "30",
        ])
        .output()
        .unwrap();
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    let (comment, module) = text.split_once('\n').unwrap();
    assert!(comment.ends_with(", with subgroup operations"), "{comment}");
    let layout = KernelLayout {
        n: 95,
        landmarks: 30,
        cost: CostKind::Tcm,
        mode: RolloutMode::Expected,
        variant: TcmVariant::Tiles,
        block: ceslam::eval::gpu::PANEL_BLOCK,
    };
    assert_eq!(module, layout.source_with(true));
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args(["bench", "--shader-source", "tile"])
        .output()
        .unwrap();
    assert_eq!(out.status.code(), Some(2));
    let err = String::from_utf8_lossy(&out.stderr);
    let names: Vec<&str> = TcmVariant::ALL.iter().map(|v| v.name()).collect();
    let allowed = format!("allowed: {}, tuo", names.join(", "));
    assert!(
        err.contains("--shader-source tile: unknown kernel") && err.contains(&allowed),
        "{err}"
    );
}

/// `bench --shader-report --json` carries the model's columns, consistent with each other
/// (the binding fraction is the least of the occupancy-adjusted and bandwidth-bound ones,
/// the loop is in the total), and a landmark count out of range is an error, not a panic.
#[test]
fn shader_report_json_has_the_model_columns() {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args([
            "bench",
            "--shader-report",
            "--landmarks",
            "30,100",
            "--json",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let rows: Vec<serde_json::Value> = serde_json::from_slice(&out.stdout).unwrap();
    assert_eq!(rows.len(), 2 * 2 * 4 * 2);
    for r in &rows {
        let f = |k: &str| r[k].as_f64().unwrap_or_else(|| panic!("{k} in {r}"));
        let total =
            f("warp_instructions") + f("loop_warp_instructions") + f("sight_warp_instructions");
        // serde_json parses floats to within an ulp, not always exactly.
        let same = |a: f64, b: f64| (a - b).abs() <= 1e-12 * b.abs();
        assert!(same(f("total_warp_instructions"), total), "{r}");
        assert!(f("loop_warp_instructions") > 0.0);
        assert!(f("live_registers") > 0.0 && f("rollouts_per_sm") >= 0.0);
        let least = f("occupancy_fraction").min(f("bandwidth_fraction"));
        if f("rollouts_per_sm") > 0.0 {
            assert!(same(f("binding_fraction"), least), "{r}");
        }
        assert!(f("binding_fraction") <= f("issue_fraction") * (1.0 + 1e-12));
        assert!(r["binds"].is_string() && r["rollout_limit"].is_string());
        assert!(f("device_bytes") <= f("l2_bytes"));
    }
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args(["bench", "--shader-report", "--landmarks", "0"])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(
        err.contains("--landmarks 0") && !err.contains("panicked"),
        "{err}"
    );
}
