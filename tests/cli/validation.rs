//! Every validation rule of the configuration, from files, flags and sets: a non-zero exit, an error naming
//! the field, the value and the allowed range, no standard output and no run folder.

use super::*;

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
    // The joint sector limit names the key that broke it.
    (
        "[timing]\nsectors = 65535\n",
        &["timing.sectors", "65535 × (1 + 1) = 131070", "at most 65535"],
    ),
    // The run's filter steps are bounded (every step is kept in memory).
    (
        "[timing]\nsteps_per_box = 6000\n[mission]\noptimisation_orbits = 100\n",
        &["timing.steps_per_box", "18180000", "at most 1000000 steps"],
    ),
    (
        "[landmarks]\ncount = 1000\n[timing]\nsteps_per_box = 1000\n[mission]\noptimisation_orbits = 9\n",
        &["landmarks.count", "at most 50000000"],
    ),
    // TOML errors name the key with its section.
    (
        "[planner]\nsamples = 1.5\n",
        &["planner.samples", "expected u32"],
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
fn arrays_of_the_wrong_length_or_type_are_refused_for_every_array_key() {
    let dir = temp_dir("arrays");
    let keys = [
        ("truth", "process_sigma", 5),
        ("truth", "measurement_sigma", 3),
        ("filter", "process_sigma", 5),
        ("filter", "measurement_sigma", 3),
        ("filter", "initial_sigma", 5),
    ];
    for (section, key, n) in keys {
        let good = vec!["0.005"; n];
        let long = [good.clone(), vec!["99"]].concat().join(", ");
        let typed = [good.clone(), vec!["99", "\"x\"", "[1]"]]
            .concat()
            .join(", ");
        let short = good[1..].join(", ");
        for (value, needle) in [
            (long, format!("invalid length {}", n + 1)),
            (typed, "invalid type".to_string()),
            (short, format!("invalid length {}", n - 1)),
        ] {
            let file = dir.join("a.toml");
            std::fs::write(&file, format!("[{section}]\n{key} = [{value}]\n")).unwrap();
            let out = ceslam(&dir, &["run", "-q", "--config", "a.toml"]);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(
                out.status.code(),
                Some(2),
                "{section}.{key} = [{value}]: {err}"
            );
            assert!(
                err.contains(&format!("`{section}.{key}`")) && err.contains(&needle),
                "{section}.{key} = [{value}]: {err}"
            );
        }
    }
    assert!(!dir.join("runs").exists());
}

#[test]
fn limits_and_flag_values_are_named_in_the_error() {
    let dir = temp_dir("limits");
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["--config", "/dev/zero"],
            &["/dev/zero", "at most 1048576 bytes"],
        ),
        (&["--threads", "5000"], &["--threads", "5000", "0 to 1024"]),
        (&["--candidates", "-1"], &["--candidates", "-1", "negative"]),
        (&["--seed", "-3"], &["--seed", "-3", "negative"]),
        (&["--threads", "-2"], &["--threads", "negative"]),
    ];
    for (flags, needles) in cases {
        let mut args = vec!["run", "--quiet"];
        args.extend_from_slice(flags);
        let out = ceslam(&dir, &args);
        let err = String::from_utf8_lossy(&out.stderr);
        assert_eq!(out.status.code(), Some(2), "{flags:?}: {err}");
        for needle in *needles {
            assert!(err.contains(needle), "{flags:?}: {err:?} lacks {needle:?}");
        }
    }
    let out = ceslam(
        &dir,
        &["study", "x.toml", "--jobs", "64", "--threads", "64"],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("jobs × threads <= 1024"), "{err}");
    // An I/O error prints the OS error once.
    let out = ceslam(&dir, &["run", "-q", "--config", "missing.toml"]);
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(err.matches("No such file or directory").count(), 1, "{err}");
    assert_eq!(files_of(&dir), Vec::<String>::new());
}

#[test]
fn bad_sets_are_refused_with_key_value_and_what_is_allowed() {
    let dir = temp_dir("bad-set");
    let cases: &[(&[&str], &[&str])] = &[
        (
            &["--set", "planner.candidatez=3"],
            &[
                "planner.candidatez",
                "planner.candidates",
                "a configuration key",
            ],
        ),
        (&["--set", "planner.candidates"], &["key=value"]),
        (
            &["--set", "planner.candidates=x"],
            &["planner.candidates", "an integer"],
        ),
        (
            &["--set", "planner.candidates=-4"],
            &["planner.candidates", "-4", "0 to 4294967295"],
        ),
        (
            &["--set", "planner.elite_fraction=2"],
            &["planner.elite_fraction", "0 < elite_fraction <= 1"],
        ),
        (
            &["--set", "planner.cost=tcx"],
            &["planner.cost", "tcx", "tcm", "tuo"],
        ),
        (
            &["--set", "truth.process_sigma=[1, 2]"],
            &["truth.process_sigma", "exactly 5"],
        ),
    ];
    for command in ["config", "run", "bench"] {
        for (flags, needles) in cases {
            let mut args = vec![command];
            args.extend_from_slice(flags);
            let out = ceslam(&dir, &args);
            let err = String::from_utf8_lossy(&out.stderr);
            assert_eq!(out.status.code(), Some(2), "{command} {flags:?}: {err}");
            assert!(out.stdout.is_empty(), "{command} {flags:?} printed");
            for needle in *needles {
                assert!(
                    err.contains(needle),
                    "{command} {flags:?}: {err:?} lacks {needle:?}"
                );
            }
        }
    }
    assert_eq!(files_of(&dir), Vec::<String>::new());
}

#[test]
fn seeds_above_2_pow_63_are_refused_before_the_work_and_the_largest_runs() {
    let dir = temp_dir("seed");
    let out = ceslam(
        &dir,
        &run_args(&["--seed", "9223372036854775808", "--out", "X"]),
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("--seed") && err.contains("9223372036854775807"),
        "{err}"
    );
    assert_eq!(
        files_of(&dir),
        Vec::<String>::new(),
        "a refused run left files"
    );
    // The largest seed runs and its config.toml holds it.
    let out = ceslam(
        &dir,
        &run_args(&["--seed", "9223372036854775807", "--out", "X"]),
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_complete_run(&dir.join("X"));
    let config = std::fs::read_to_string(dir.join("X/config.toml")).unwrap();
    assert!(config.contains("seed = 9223372036854775807"), "{config}");
    // In a file, a seed above the limit is a TOML error naming the key.
    std::fs::write(dir.join("big.toml"), "seed = 9223372036854775808\n").unwrap();
    let out = ceslam(&dir, &run_args(&["--config", "big.toml", "--out", "Y"]));
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(err.contains("`seed`"), "{err}");
    assert!(!dir.join("Y").exists());
}

/// A `WGPU_BACKEND` that names no backend is refused with the names allowed (wgpu itself only
/// logs it and searches nothing); a backend with no adapter says where it looked and how to
/// install a driver. Neither needs a GPU (but a build with the `gpu` feature).
#[cfg(feature = "gpu")]
#[test]
fn gpu_backend_choice_errors_say_what_to_do() {
    let dir = temp_dir("wgpu-backend");
    let out = Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args(["adapters"])
        .env("WGPU_BACKEND", "vulkn")
        .current_dir(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("unknown backend \"vulkn\"") && err.contains("vulkan (vk)"),
        "{err}"
    );
    // No DX12 on Linux: nothing found, and the help names the search and the driver packages.
    let out = Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args(["run", "--backend", "gpu", "--out", "never"])
        .env("WGPU_BACKEND", "dx12")
        .current_dir(&dir)
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    for needle in [
        "backends DX12",
        "WGPU_BACKEND",
        "mesa-vulkan-drivers",
        "--backend cpu",
    ] {
        assert!(err.contains(needle), "`{needle}` not in: {err}");
    }
    assert!(!dir.join("never").join("summary.json").exists());
}
