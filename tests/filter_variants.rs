//! `filter.variant` through the binary (MODEL-DECISIONS.md, "Filter variants"): a variant
//! runs and its run folder records it, an unknown one is refused with the allowed names, the
//! explicit default is the default run byte for byte, and on the long-sector scenario the
//! variants end as the consistency table says (seeds 14, 12 and 36).

mod common;
use std::path::Path;

const SMALL: [&str; 6] = [
    "--backend",
    "cpu",
    "--candidates",
    "20",
    "--iterations",
    "2",
];

/// `ceslam run -q` with the small planner and `extra`, into `dir/name`; its `summary.json`.
fn run(dir: &Path, name: &str, extra: &[&str]) -> serde_json::Value {
    let out = dir.join(name);
    let mut args = vec!["run", "-q", "--out", out.to_str().unwrap()];
    args.extend_from_slice(&SMALL);
    args.extend_from_slice(extra);
    common::ceslam_ok(dir, &args);
    let text = std::fs::read_to_string(out.join("summary.json")).unwrap();
    serde_json::from_str(&text).unwrap()
}

/// A mission of the long-sector set (`seed`, 3 optimisation orbits, `steps_per_box = 100`, one
/// thread, the small planner) with `filter.variant = variant`, into `dir/variant`; its
/// `summary.json`.
fn long_sector(dir: &Path, seed: u32, variant: &str) -> serde_json::Value {
    let (seed, set) = (seed.to_string(), format!("filter.variant={variant}"));
    let args = [
        "--seed",
        &seed,
        "--orbits",
        "3",
        "--threads",
        "1",
        "--set",
        "timing.steps_per_box=100",
        "--set",
        &set,
    ];
    run(dir, variant, &args)
}

fn config_toml(dir: &Path, name: &str) -> String {
    std::fs::read_to_string(dir.join(name).join("config.toml")).unwrap()
}

/// The `[filter]` section of a `config.toml`.
fn filter_section(toml: &str) -> String {
    toml.split("\n[")
        .find(|s| s.starts_with("filter]"))
        .unwrap_or_else(|| panic!("no [filter] in {toml}"))
        .to_string()
}

#[test]
fn a_variant_is_run_and_recorded_and_an_unknown_one_refused() {
    let dir = common::Scratch::new("filter-variants", "recorded");
    let default = run(&dir, "default", &[]);
    assert_eq!(default["filter_variant"], "ekf", "{default}");
    assert!(
        !config_toml(&dir, "default").contains("variant"),
        "the default is left out of config.toml"
    );
    for variant in [
        "iekf",
        "fej",
        "iekf-inflate",
        "iekf-stacked",
        "iekf-nonlinear",
        "iekf-schmidt",
    ] {
        let s = run(
            &dir,
            variant,
            &["--set", &format!("filter.variant={variant}")],
        );
        assert_eq!(s["filter_variant"], variant, "{s}");
        let written = config_toml(&dir, variant);
        assert!(
            filter_section(&written).contains(&format!("variant = \"{variant}\"")),
            "{written}"
        );
        // The run folder's config.toml runs the same variant again.
        let again = dir.join(format!("{variant}-again"));
        let cfg = dir.join(variant).join("config.toml");
        let mut args = vec![
            "run",
            "-q",
            "-c",
            cfg.to_str().unwrap(),
            "--out",
            again.to_str().unwrap(),
        ];
        args.extend_from_slice(&SMALL);
        common::ceslam_ok(&dir, &args);
        let summary = std::fs::read_to_string(again.join("summary.json")).unwrap();
        let first = std::fs::read_to_string(dir.join(variant).join("summary.json")).unwrap();
        assert_eq!(
            summary, first,
            "{variant}: the same run from its config.toml"
        );
        // A variant changes the mission filter: not the default run's numbers.
        assert_ne!(
            s["controlled"]["pose_nees"], default["controlled"]["pose_nees"],
            "{variant}"
        );
    }
    let allowed = [
        "ekf",
        "iekf",
        "fej",
        "iekf-inflate",
        "iekf-stacked",
        "iekf-nonlinear",
        "iekf-schmidt",
    ];
    let err = common::ceslam_refused(
        &dir,
        &[
            "run",
            "-q",
            "--backend",
            "cpu",
            "--set",
            "filter.variant=ukf",
        ],
        2,
    );
    assert!(
        err.contains("filter.variant") && err.contains("ukf"),
        "{err}"
    );
    for name in allowed {
        assert!(err.contains(&format!("`{name}`")), "{err} lacks {name}");
    }
    let cfg = dir.join("bad.toml");
    std::fs::write(&cfg, "[filter]\nvariant = \"EKF\"\n").unwrap();
    let err = common::ceslam_refused(&dir, &["run", "-q", "-c", cfg.to_str().unwrap()], 2);
    assert!(
        err.contains("filter.variant") && err.contains("EKF"),
        "{err}"
    );
    for name in allowed {
        assert!(err.contains(&format!("`{name}`")), "{err} lacks {name}");
    }
    assert!(!dir.join("runs").exists(), "a refused run writes nothing");
    // `ceslam config` documents the key with its values.
    let template = common::ceslam_ok(&dir, &["config"]);
    let line = template
        .lines()
        .skip_while(|l| !l.starts_with("[filter]"))
        .find(|l| l.starts_with("variant ="))
        .unwrap_or_else(|| panic!("{template}"));
    assert_eq!(line, "variant = \"ekf\"");
    for name in allowed {
        assert!(template.contains(&format!("\"{name}\"")), "{name}");
    }
}

/// `filter.variant = "ekf"` set explicitly is the default run: every file byte for byte but
/// `timing.json` (config.toml included: the default is left out).
#[test]
fn the_explicit_ekf_is_the_default_run() {
    let dir = common::Scratch::new("filter-variants", "explicit");
    run(&dir, "default", &[]);
    run(&dir, "ekf", &["--set", "filter.variant=ekf"]);
    let mut names: Vec<String> = std::fs::read_dir(dir.join("default"))
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .filter(|n| n != "timing.json")
        .collect();
    names.sort();
    assert!(names.contains(&"summary.json".to_string()), "{names:?}");
    for name in &names {
        let a = std::fs::read(dir.join("default").join(name)).unwrap();
        let b = std::fs::read(dir.join("ekf").join(name)).unwrap();
        assert!(a == b, "{name} differs");
    }
}

/// The long-sector scenario of the consistency table (`timing.steps_per_box = 100`, 3
/// optimisation orbits), seed 14: the paper's EKF gates more than 0.5 % of each twin's
/// measurements (measured: 7.0 % and 17.9 %) and ends with both landmark NEES outside the
/// 95 % interval; the stacked update gates at most 0.5 % in both twins (0.00 % and 0.10 %) and
/// ends inside both intervals in both (docs/MODEL-DECISIONS.md, "Filter variants", measured
/// 2026-12-24).
#[test]
fn the_stacked_update_holds_the_long_sector_seed_14() {
    let dir = common::Scratch::new("filter-variants", "long-sector");
    let gated = |t: &serde_json::Value| {
        let r = t["gate_rejected"].as_f64().unwrap();
        r / (r + t["updates"].as_f64().unwrap())
    };
    let ekf = long_sector(&dir, 14, "ekf");
    let stacked = long_sector(&dir, 14, "iekf-stacked");
    for twin in ["controlled", "uncontrolled"] {
        let t = &ekf[twin];
        assert!(gated(t) > 0.005, "{twin}: {t}");
        assert_eq!(t["consistency"]["landmark_inside"], false, "{twin}: {t}");
    }
    for twin in ["controlled", "uncontrolled"] {
        let t = &stacked[twin];
        assert!(gated(t) <= 0.005, "{twin}: {t}");
        assert_eq!(t["consistency"]["pose_inside"], true, "{twin}: {t}");
        assert_eq!(t["consistency"]["landmark_inside"], true, "{twin}: {t}");
    }
}

/// The long-sector set's seed 12 (3 optimisation orbits, `steps_per_box = 100`, the small
/// planner): the uncontrolled twin of `iekf-nonlinear` ends with its map overconfident
/// (landmark NEES 152.8 over 90 dof, outside the 95 % interval), moved in its common mode at a
/// re-sighting after a blind stretch; `iekf-schmidt`, whose iterated steps leave the map alone,
/// ends inside both intervals with nothing gated (pose NEES 4.85, landmark NEES 93.4;
/// docs/MODEL-DECISIONS.md, "Filter variants", measured 2026-12-25).
#[test]
fn the_schmidt_update_keeps_the_long_sector_seed_12_map() {
    let dir = common::Scratch::new("filter-variants", "schmidt");
    let with = |variant: &str| long_sector(&dir, 12, variant)["uncontrolled"].clone();
    let nonlinear = with("iekf-nonlinear");
    assert_eq!(
        nonlinear["consistency"]["landmark_inside"], false,
        "{nonlinear}"
    );
    let nees = nonlinear["landmark_nees"].as_f64().unwrap();
    let upper = nonlinear["consistency"]["landmark_nees_interval"][1]
        .as_f64()
        .unwrap();
    assert!(nees > upper, "overconfident: {nonlinear}");
    let schmidt = with("iekf-schmidt");
    assert_eq!(schmidt["consistency"]["pose_inside"], true, "{schmidt}");
    assert_eq!(schmidt["consistency"]["landmark_inside"], true, "{schmidt}");
    assert_eq!(schmidt["gate_rejected"], 0, "{schmidt}");
}

/// The long-sector set's seed 36: after 2,848 blind steps the uncontrolled twin re-sights the
/// map with its heading 2.9σ off, and within a few steps its pose is confidently wrong. Without
/// relocalisation `iekf-schmidt` kept it so (pose NEES 1.2e4, 39 % of the measurements gated,
/// measured 2026-12-25 before it relocalised); it now widens the pose's prior at the step whose
/// gate rejects half its measurements, and ends inside both intervals with at most 0.5 %
/// gated (measured: one relocalisation, pose NEES 9.7, landmark NEES 91.9, 3 of 49,355
/// gated; docs/MODEL-DECISIONS.md, "Filter variants").
#[test]
fn the_schmidt_update_relocalises_the_long_sector_seed_36_pose() {
    let dir = common::Scratch::new("filter-variants", "relocalise");
    let schmidt = long_sector(&dir, 36, "iekf-schmidt")["uncontrolled"].clone();
    assert!(
        schmidt["relocalisations"].as_u64().unwrap() >= 1,
        "{schmidt}"
    );
    assert_eq!(schmidt["consistency"]["pose_inside"], true, "{schmidt}");
    assert_eq!(schmidt["consistency"]["landmark_inside"], true, "{schmidt}");
    let rejected = schmidt["gate_rejected"].as_f64().unwrap();
    let updates = schmidt["updates"].as_f64().unwrap();
    assert!(rejected <= 0.005 * (rejected + updates), "{schmidt}");
    // Every other variant reports the field, as 0.
    let ekf = run(&dir, "ekf", &["--seed", "36"]);
    assert_eq!(ekf["uncontrolled"]["relocalisations"], 0, "{ekf}");
}
