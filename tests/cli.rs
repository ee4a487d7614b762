//! The binary's command line: `config` prints a parseable default, and every validation rule
//! of the configuration gives a non-zero exit, an error naming the field, the value and the
//! allowed range, no standard output and no run folder.

use std::path::Path;
use std::process::Command;

fn ceslam(dir: &Path, args: &[&str]) -> std::process::Output {
    Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

fn temp_dir(name: &str) -> std::path::PathBuf {
    let dir = std::env::temp_dir().join(format!("ceslam-cli-{name}-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

#[test]
fn config_prints_the_commented_default_file() {
    let dir = temp_dir("config");
    let out = ceslam(&dir, &["config"]);
    assert!(out.status.success());
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("[planner]") && text.contains("# Elite fraction"));
    let parsed = ceslam::Config::from_toml(&text, Path::new("stdout")).unwrap();
    assert_eq!(parsed, ceslam::Config::default());
}

/// (TOML text or flags, what the error must name)
const CASES: &[(&str, &[&str])] = &[
    (
        "[orbit]\nmean_motion = -0.38\n",
        &["orbit.mean_motion", "-0.38", "> 0"],
    ),
    ("[orbit]\nd_max = nan\n", &["orbit.d_max", "NaN", "finite"]),
    (
        "[orbit]\nd_min = 30.0\n",
        &["orbit.d_min", "30", "d_min <= d_max"],
    ),
    ("[orbit]\nd_min = 14.0\n", &["orbit.d_min", "14", "d_max/2"]),
    (
        "[timing]\nsectors = 0\n",
        &["timing.sectors", "0", "1 to 65535"],
    ),
    ("[timing]\nboxes = 65\n", &["timing.boxes", "65", "1 to 64"]),
    (
        "[timing]\nsteps_per_box = 0\n",
        &["timing.steps_per_box", "0"],
    ),
    (
        "[timing]\nboxes = 64\nsteps_per_box = 2000\n",
        &["timing.steps_per_box", "2000", "65535"],
    ),
    ("[sensor]\nrange = -1.0\n", &["sensor.range", "-1"]),
    (
        "[sensor]\nhalf_fov_azimuth_deg = 90.0\n",
        &["sensor.half_fov_azimuth_deg", "90", "0 < value < 90"],
    ),
    (
        "[sensor]\nhalf_fov_elevation_deg = 0.0\n",
        &["sensor.half_fov_elevation_deg", "0"],
    ),
    (
        "[sensor]\ntheta_max_deg = 200.0\n",
        &["sensor.theta_max_deg", "200", "<= 180"],
    ),
    ("[sensor]\na_max = 0.0\n", &["sensor.a_max", "0", "> 0"]),
    (
        "[sensor]\npsi0_deg = 400.0\n",
        &["sensor.psi0_deg", "400", "360"],
    ),
    (
        "[landmarks]\ncount = 0\n",
        &["landmarks.count", "0", "1 to 1000"],
    ),
    (
        "[landmarks]\ncube_fraction = 1.5\n",
        &["landmarks.cube_fraction", "1.5", "<= 1"],
    ),
    (
        "[truth]\nprocess_sigma = [0.005, 0.005, -0.1, 0.005, 0.005]\n",
        &["truth.process_sigma[2]", "-0.1", ">= 0"],
    ),
    (
        "[truth]\nmeasurement_sigma = [0.005, inf, 0.005]\n",
        &["truth.measurement_sigma[1]", "inf"],
    ),
    (
        "[filter]\nmeasurement_sigma = [0.0, 0.005, 0.005]\n",
        &["filter.measurement_sigma[0]", "0", "> 0"],
    ),
    (
        "[filter]\nprocess_sigma = [0.005, 0.005, 0.005, nan, 0.005]\n",
        &["filter.process_sigma[3]", "NaN"],
    ),
    (
        "[filter]\ninitial_sigma = [-1.0, 0.01, 0.01, 0.001, 0.001]\n",
        &["filter.initial_sigma[0]", "-1"],
    ),
    (
        "[planner]\nsamples = 0\n",
        &["planner.samples", "0", "1 to 65535"],
    ),
    (
        "[planner]\ncandidates = 1\n",
        &["planner.candidates", "1", "2 to 16777216"],
    ),
    (
        "[planner]\niterations = 65535\n",
        &["planner.iterations", "65535", "1 to 65534"],
    ),
    (
        "[planner]\nelite_fraction = 0.0\n",
        &["planner.elite_fraction", "0", "0 < elite_fraction <= 1"],
    ),
    (
        "[planner]\nelite_fraction = 1.01\n",
        &["planner.elite_fraction", "1.01"],
    ),
    (
        "[planner]\ntolerance = -1e-3\n",
        &["planner.tolerance", "-0.001", ">= 0"],
    ),
    (
        "[planner]\nactuation_weight = -0.5\n",
        &["planner.actuation_weight", "-0.5", ">= 0"],
    ),
    ("[planner]\ncost = \"tca\"\n", &["tca", "tcm", "tuo"]),
    (
        "[planner]\ncandidates = \"many\"\n",
        &["candidates", "expected u32"],
    ),
    (
        "[planner]\ncandidatez = 10\n",
        &["candidatez", "unknown field"],
    ),
    ("bogus = 1\n", &["bogus", "unknown field"]),
    (
        "[mission]\nrecognition_orbits = 0\n",
        &["mission.recognition_orbits", "0", "1 to 1000"],
    ),
    (
        "[mission]\noptimisation_orbits = 20000\n",
        &["mission.optimisation_orbits", "20000"],
    ),
];

#[test]
fn every_validation_rule_is_refused_with_field_value_and_range() {
    let dir = temp_dir("rules");
    for (i, (toml, needles)) in CASES.iter().enumerate() {
        let file = dir.join(format!("case{i}.toml"));
        std::fs::write(&file, toml).unwrap();
        let out = ceslam(
            &dir,
            &["run", "--config", file.to_str().unwrap(), "--quiet"],
        );
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "case {toml:?}: {err}");
        assert!(out.stdout.is_empty(), "case {toml:?} printed to stdout");
        for needle in *needles {
            assert!(
                err.contains(needle),
                "case {toml:?}: error {err:?} does not name {needle:?}"
            );
        }
    }
    assert!(
        !dir.join("runs").exists(),
        "a refused run left a run folder"
    );
}

#[test]
fn bad_flags_are_refused_like_bad_files() {
    let dir = temp_dir("flags");
    let cases: &[(&[&str], &[&str])] = &[
        (&["--candidates", "0"], &["planner.candidates", "0"]),
        (
            &["--elite-fraction", "-0.1"],
            &["planner.elite_fraction", "-0.1"],
        ),
        (
            &["--elite-fraction", "NaN"],
            &["planner.elite_fraction", "NaN"],
        ),
        (&["--samples", "70000"], &["planner.samples", "70000"]),
        (&["--ce-iterations", "0"], &["planner.iterations", "0"]),
        (&["--cost", "best"], &["best", "tcm", "tuo"]),
        (&["--rollout", "exact"], &["exact", "expected", "sampled"]),
        (&["--config", "missing.toml"], &["missing.toml"]),
    ];
    for (flags, needles) in cases {
        let mut args = vec!["run", "--quiet"];
        args.extend_from_slice(flags);
        let out = ceslam(&dir, &args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{flags:?} was accepted");
        assert!(out.stdout.is_empty());
        for needle in *needles {
            assert!(
                err.contains(needle),
                "{flags:?}: error {err:?} does not name {needle:?}"
            );
        }
    }
    assert!(!dir.join("runs").exists());
}

#[test]
fn an_existing_run_folder_is_never_overwritten() {
    let dir = temp_dir("out");
    let busy = dir.join("busy");
    std::fs::create_dir_all(&busy).unwrap();
    std::fs::write(busy.join("keep.txt"), "precious").unwrap();
    let out = ceslam(
        &dir,
        &[
            "run",
            "--quiet",
            "--out",
            "busy",
            "--candidates",
            "10",
            "--ce-iterations",
            "1",
        ],
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&out.stderr).contains("--out"));
    assert_eq!(
        std::fs::read_to_string(busy.join("keep.txt")).unwrap(),
        "precious"
    );
    assert_eq!(std::fs::read_dir(&busy).unwrap().count(), 1);
}
