//! `ceslam config`: the commented default file and the effective configuration of a file and sets.

use super::*;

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

#[test]
fn config_prints_the_effective_configuration_of_file_and_sets() {
    let dir = temp_dir("config-set");
    std::fs::write(dir.join("c.toml"), "[planner]\ncandidates = 40\n").unwrap();
    let out = ceslam(
        &dir,
        &[
            "config",
            "-c",
            "c.toml",
            "--set",
            "planner.iterations=3",
            "--set",
            "planner.cost=tcm",
            "--set",
            "filter.measurement_sigma[1]=0.01",
        ],
    );
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let text = String::from_utf8(out.stdout).unwrap();
    assert!(text.contains("# Elite fraction"), "commented form: {text}");
    let c = ceslam::Config::from_toml(&text, Path::new("stdout")).unwrap();
    let mut want = ceslam::Config::default();
    want.planner.candidates = 40;
    want.planner.iterations = 3;
    want.planner.cost = ceslam::config::CostKind::Tcm;
    want.filter.measurement_sigma[1] = 0.01;
    assert_eq!(c, want);
}
