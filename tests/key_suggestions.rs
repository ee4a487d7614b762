//! Unknown configuration keys, through the binary: the closest keys are suggested and the
//! full list is left to `ceslam config`.

mod common;

use std::path::Path;

/// `ceslam ARGS` in `dir`: exit status and stderr.
fn ceslam(dir: &Path, args: &[&str]) -> (i32, String) {
    let o = std::process::Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .current_dir(dir)
        .args(args)
        .output()
        .unwrap();
    (
        o.status.code().unwrap(),
        String::from_utf8(o.stderr).unwrap(),
    )
}

const HINT: &str = "`ceslam config` lists every key";

#[test]
fn a_misspelt_set_key_suggests_the_key_in_a_short_message() {
    let dir = common::Scratch::new("keys", "set");
    let (code, err) = ceslam(&dir, &["run", "--set", "planner.candidate=5"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("`planner.candidate`"), "{err}");
    assert!(err.contains("did you mean `planner.candidates`?"), "{err}");
    assert!(err.trim_end().ends_with(HINT), "{err}");
    assert!(err.len() < 300, "{} characters: {err}", err.len());
    // Nothing was run.
    assert!(!dir.join("runs").exists());
}

#[test]
fn a_key_left_out_of_the_written_configuration_is_suggested() {
    let dir = common::Scratch::new("keys", "left-out");
    let (code, err) = ceslam(&dir, &["run", "--set", "planner.risc=mean"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("did you mean `planner.risk`?"), "{err}");
    assert!(err.len() < 300, "{err}");
}

#[test]
fn a_key_with_nothing_close_gets_only_the_hint() {
    let dir = common::Scratch::new("keys", "far");
    let (code, err) = ceslam(&dir, &["config", "--set", "zzz.qqqqqq=1"]);
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("`zzz.qqqqqq`"), "{err}");
    assert!(!err.contains("did you mean"), "{err}");
    assert!(err.trim_end().ends_with(HINT), "{err}");
    assert!(!err.contains("orbit.mean_motion"), "{err}");
}

/// Writes `spec.toml` into `dir` and runs `ceslam study` on it.
fn study(dir: &Path, spec: &str) -> (i32, String) {
    std::fs::write(dir.join("spec.toml"), spec).unwrap();
    let out = dir.join("store");
    ceslam(dir, &["study", "spec.toml", "--out", out.to_str().unwrap()])
}

#[test]
fn a_misspelt_sweep_key_suggests_the_key() {
    let dir = common::Scratch::new("keys", "sweep");
    let (code, err) = study(
        &dir,
        "kind = \"mission\"\nseeds = 1\n[[sweep]]\nkey = \"planner.candidate\"\nvalues = [10, 20]\n",
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("sweep key `planner.candidate` is not a configuration key"),
        "{err}"
    );
    assert!(err.contains("did you mean `planner.candidates`?"), "{err}");
    assert!(err.trim_end().ends_with(HINT), "{err}");
    assert!(!err.contains("orbit.mean_motion"), "{err}");
    assert!(!dir.join("store").exists());
}

#[test]
fn a_misspelt_arm_key_suggests_the_key() {
    let dir = common::Scratch::new("keys", "arm");
    let (code, err) = study(
        &dir,
        "kind = \"mission\"\nseeds = 1\n[[arm]]\nname = \"x\"\nset = { \"planner.candidate\" = 10 }\n",
    );
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("arm `x`: `set` key `planner.candidate` is not a configuration key"),
        "{err}"
    );
    assert!(err.contains("did you mean `planner.candidates`?"), "{err}");
    assert!(err.trim_end().ends_with(HINT), "{err}");
    // A key of a spec's [config] table likewise.
    let (code, err) = study(
        &dir,
        "kind = \"mission\"\nseeds = 1\n[config]\nplanner.risc = \"mean\"\n",
    );
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("did you mean `planner.risk`?"), "{err}");
}
