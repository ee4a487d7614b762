//! A sharded study through the shipped Slurm job-array script, for real: submit, wait, merge
//! (the dependent job), compare with the single-process study. Needs a running Slurm
//! (`scripts/ci/slurm-up.sh`). Reported as ignored where the build found no `sbatch` and
//! `sinfo` on PATH, unless `CESLAM_REQUIRE_SLURM=1`; a Slurm that is installed but does not
//! answer is a visible skip, or a failure with `CESLAM_REQUIRE_SLURM=1`.

mod common;

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

const BIN: &str = env!("CARGO_BIN_EXE_ceslam");

/// Whether the installed Slurm answers; if not, a failure with `CESLAM_REQUIRE_SLURM=1`, else
/// a `SKIPPED` line past the harness's capture (Slurm installed but stopped).
fn slurm_answers() -> bool {
    let ok = |cmd: &str, args: &[&str]| {
        Command::new(cmd)
            .args(args)
            .output()
            .is_ok_and(|o| o.status.success())
    };
    let answers = ok("sbatch", &["--version"]) && ok("sinfo", &["-h"]);
    if !answers {
        assert!(
            std::env::var("CESLAM_REQUIRE_SLURM").as_deref() != Ok("1"),
            "CESLAM_REQUIRE_SLURM=1 but Slurm does not answer (sbatch --version, sinfo -h); run scripts/ci/slurm-up.sh"
        );
        common::visible(
            "study_slurm: SKIPPED (Slurm is installed but does not answer: start it with scripts/ci/slurm-up.sh)",
        );
    }
    answers
}

fn csv_rows_without_wall(path: &Path) -> Vec<String> {
    std::fs::read_to_string(path)
        .unwrap()
        .lines()
        .map(|l| l.rsplit_once(',').unwrap().0.to_string())
        .collect()
}

#[test]
#[cfg_attr(
    skip_slurm_tests,
    ignore = "sbatch and sinfo not on PATH at build time (scripts/ci/slurm-up.sh installs a one-node Slurm)"
)]
fn a_sharded_study_on_slurm_equals_the_single_process_study() {
    if !slurm_answers() {
        return;
    }
    let dir = Path::new(env!("CARGO_TARGET_TMPDIR")).join("study-slurm");
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    let spec = dir.join("spec.toml");
    std::fs::write(
        &spec,
        "kind = \"mission\"\nseeds = 2\nbackend = \"cpu\"\n\
         [config]\nplanner.cost = \"tuo\"\nplanner.candidates = 50\nplanner.iterations = 2\n\
         [[sweep]]\nkey = \"planner.elite_fraction\"\nvalues = [0.1, 0.2]\n\
         [[sweep]]\nkey = \"planner.candidates\"\nvalues = [40, 80]\n",
    )
    .unwrap();
    let store = dir.join("slurm");
    let script = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("scripts/slurm/submit-study.sh");
    let out = Command::new(&script)
        .args([spec.to_str().unwrap(), "3", store.to_str().unwrap()])
        .env("CESLAM_BIN", BIN)
        .env("CESLAM_PLOT", "0")
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "submit failed: {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let ids: Vec<String> = String::from_utf8_lossy(&out.stdout)
        .split_whitespace()
        .map(String::from)
        .collect();
    assert_eq!(ids.len(), 2, "array and merge job ids");
    eprintln!("submitted array job {} and merge job {}", ids[0], ids[1]);
    let start = Instant::now();
    loop {
        let q = Command::new("squeue")
            .args(["-h", "-o", "%i %T", "-j", &ids.join(",")])
            .output()
            .unwrap();
        let text = String::from_utf8_lossy(&q.stdout).to_string();
        if text.trim().is_empty() {
            break;
        }
        assert!(
            !text.contains("DependencyNeverSatisfied"),
            "an array task failed: {text}"
        );
        assert!(
            start.elapsed() < Duration::from_secs(180),
            "jobs still queued: {text}"
        );
        std::thread::sleep(Duration::from_millis(200));
    }
    let merged = store.join("merged");
    assert!(
        merged.join("aggregate.csv").exists(),
        "the merge job left no complete store; logs in {}",
        store.display()
    );
    for i in 0..3 {
        assert!(store.join(format!("shard-{i}-of-3/aggregate.csv")).exists());
    }
    let whole = dir.join("whole");
    let out = Command::new(BIN)
        .args([
            "study",
            spec.to_str().unwrap(),
            "--out",
            whole.to_str().unwrap(),
            "-q",
        ])
        .output()
        .unwrap();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    assert_eq!(
        csv_rows_without_wall(&merged.join("runs.csv")),
        csv_rows_without_wall(&whole.join("runs.csv"))
    );
    assert_eq!(
        std::fs::read(merged.join("aggregate.csv")).unwrap(),
        std::fs::read(whole.join("aggregate.csv")).unwrap()
    );
}
