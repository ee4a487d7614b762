//! `--set KEY=VALUE` on `run` and `study`, and the flags that name keys.

use super::*;

#[test]
fn run_sets_keys_flags_keep_old_names_and_quiet_prints_the_folder() {
    let dir = temp_dir("run-set");
    // --ce-iterations and --orbits are the old names of --iterations and
    // --optimisation-orbits; --set comes after the named flags.
    let out = ceslam(
        &dir,
        &[
            "run",
            "-q",
            "--backend",
            "cpu",
            "--candidates",
            "10",
            "--ce-iterations",
            "1",
            "--orbits",
            "1",
            "--set",
            "planner.candidates=12",
            "--set",
            "timing.sectors=3",
            "--out",
            "A",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{err}");
    assert_eq!(String::from_utf8_lossy(&out.stdout), "run folder: A\n");
    let c = ceslam::Config::from_file(&dir.join("A/config.toml")).unwrap();
    assert_eq!(
        (c.planner.candidates, c.planner.iterations, c.timing.sectors),
        (12, 1, 3)
    );
    let out = ceslam(
        &dir,
        &[
            "run",
            "-q",
            "--backend",
            "cpu",
            "--candidates",
            "10",
            "--iterations",
            "2",
            "--optimisation-orbits",
            "0",
            "--out",
            "B",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let c = ceslam::Config::from_file(&dir.join("B/config.toml")).unwrap();
    assert_eq!(
        (c.planner.iterations, c.mission.optimisation_orbits),
        (2, 0)
    );
    // The build is recorded.
    for file in ["A/summary.json", "A/timing.json"] {
        let s: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(dir.join(file)).unwrap()).unwrap();
        assert_eq!(s["ceslam_version"], env!("CARGO_PKG_VERSION"), "{file}");
        let commit = s["git_commit"].as_str().unwrap();
        assert!(
            commit == "unknown"
                || (commit.len() == 40 && commit.chars().all(|c| c.is_ascii_hexdigit())),
            "{file}: {commit}"
        );
    }
}

#[test]
fn study_sets_keys_of_the_base_and_refuses_swept_ones() {
    let dir = temp_dir("study-set");
    std::fs::write(
        dir.join("s.toml"),
        "kind = \"sector\"\nseeds = 1\nbackend = \"cpu\"\n[config.planner]\ncandidates = 10\niterations = 1\n[[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.2, 0.5]\n",
    )
    .unwrap();
    let out = ceslam(
        &dir,
        &[
            "study",
            "s.toml",
            "-q",
            "--out",
            "S",
            "--set",
            "planner.candidates=11",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.join("S/study.json")).unwrap()).unwrap();
    assert!(
        info["identity"]["base"]
            .as_str()
            .unwrap()
            .contains("candidates = 11"),
        "{info}"
    );
    assert_eq!(info["ceslam_version"], env!("CARGO_PKG_VERSION"));
    assert!(info["git_commit"].is_string());
    // Booleans are true/false in runs.csv too, and aggregate as fractions.
    let runs = std::fs::read_to_string(dir.join("S/runs.csv")).unwrap();
    let head: Vec<&str> = runs.lines().next().unwrap().split(',').collect();
    for name in ["applied", "converged"] {
        let c = head.iter().position(|h| *h == name).unwrap();
        for l in runs.lines().skip(1) {
            let v = l.split(',').nth(c).unwrap();
            assert!(v == "true" || v == "false", "{name} = {v}");
        }
    }
    let agg = std::fs::read_to_string(dir.join("S/aggregate.csv")).unwrap();
    let applied: Vec<&str> = agg.lines().filter(|l| l.contains(",applied,")).collect();
    assert_eq!(applied.len(), 2, "{agg}");
    for l in applied {
        let mean: f64 = l.split(',').nth(4).unwrap().parse().unwrap();
        assert!(mean == 0.0 || mean == 1.0, "{l}");
    }
    let out = ceslam(
        &dir,
        &[
            "study",
            "s.toml",
            "-q",
            "--out",
            "T",
            "--set",
            "planner.elite_fraction=0.3",
        ],
    );
    let err = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{err}");
    assert!(
        err.contains("planner.elite_fraction") && err.contains("sweep"),
        "{err}"
    );
    let out = ceslam(
        &dir,
        &[
            "study",
            "s.toml",
            "-q",
            "--out",
            "T",
            "--set",
            "planner.nope=1",
        ],
    );
    assert_eq!(out.status.code(), Some(2));
    assert!(!dir.join("T").exists());
}
