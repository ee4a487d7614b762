//! The portable build: one binary gives the same run folder on every x86-64 CPU.
//!
//! The test binary's `ceslam` (the default build: the architecture's baseline, vector kernels
//! chosen at run time, `src/simd.rs`) runs a small mission of each cost and rollout mode on this
//! CPU, then under `qemu-x86_64 -cpu Nehalem` (SSE4.2: no AVX, no FMA, so the portable kernels
//! and a CPU on which an instruction from a later set would kill the process) and `-cpu Haswell`
//! (AVX2 and FMA, no AVX-512), and on this CPU with glibc's own per-CPU choices masked
//! (`GLIBC_TUNABLES`, which changed the bits before `src/math.rs`), and on this CPU with the
//! kernels capped by `CESLAM_SIMD` at `portable` and `avx2+fma`. Every file of the run
//! folders but `timing.json` must be byte-identical, and `timing.json` must name the kernel
//! level the emulated CPU allows.
//!
//! Where the build found no `qemu-x86_64` on PATH (Debian: `qemu-user`) the emulated test is
//! reported as ignored; `CESLAM_REQUIRE_QEMU=1` (set by `.ci/run`) makes it run, and fail
//! without qemu.

#![cfg(all(target_arch = "x86_64", target_os = "linux"))]

mod common;
use std::path::{Path, PathBuf};
use std::process::Command;

const BIN: &str = env!("CARGO_BIN_EXE_ceslam");

fn temp_dir(name: &str) -> common::Scratch {
    common::Scratch::new("portable", name)
}

/// The small missions: both costs, both rollout modes (the sampled one runs the batched Philox
/// and the approximate pose), about 240 steps, a few seconds natively.
const MISSIONS: [(&str, &str); 3] = [("tuo", "expected"), ("tuo", "sampled"), ("tcm", "expected")];

fn mission_args(cost: &str, rollout: &str, out: &Path) -> Vec<String> {
    [
        "run",
        "--backend",
        "cpu",
        "--threads",
        "1",
        "-q",
        "--cost",
        cost,
        "--rollout",
        rollout,
        "--samples",
        "4",
        "--candidates",
        "16",
        "--iterations",
        "2",
        "--set",
        "timing.steps_per_box=4",
        "--set",
        "landmarks.count=12",
        "--out",
    ]
    .iter()
    .map(|s| s.to_string())
    .chain([out.display().to_string()])
    .collect()
}

/// Runs `cmd`, failing the test with its output if it fails.
fn run(mut cmd: Command, what: &str) {
    let out = cmd
        .output()
        .unwrap_or_else(|e| panic!("{what}: cannot start: {e}"));
    assert!(
        out.status.success(),
        "{what}: {}\nstdout:\n{}\nstderr:\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Every file of `a` but `timing.json`, compared with `b`'s of the same name.
fn assert_same_folder(a: &Path, b: &Path, what: &str) {
    let mut names: Vec<_> = std::fs::read_dir(a)
        .unwrap()
        .map(|e| e.unwrap().file_name())
        .filter(|n| n != "timing.json")
        .collect();
    names.sort();
    assert!(
        names.len() >= 6,
        "{what}: only {names:?} in {}",
        a.display()
    );
    for name in names {
        let (x, y) = (a.join(&name), b.join(&name));
        let (x, y) = (
            std::fs::read(&x).unwrap(),
            std::fs::read(&y).unwrap_or_default(),
        );
        assert!(
            x == y,
            "{what}: {name:?} differs between {} and {}",
            a.display(),
            b.display()
        );
    }
}

fn simd_of(dir: &Path) -> String {
    let text = std::fs::read_to_string(dir.join("timing.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    json["simd"].as_str().unwrap().to_string()
}

/// `qemu-x86_64` on PATH (the test that needs it is ignored where the build found none).
fn qemu() -> PathBuf {
    let found = std::env::var_os("PATH").and_then(|paths| {
        std::env::split_paths(&paths)
            .map(|p| p.join("qemu-x86_64"))
            .find(|p| p.is_file())
    });
    found.expect("qemu-x86_64 is not on PATH (Debian: apt install qemu-user)")
}

/// Runs each mission natively into `dir`, returning each mission's name and folder.
fn native_runs(dir: &Path) -> Vec<(String, PathBuf)> {
    MISSIONS
        .iter()
        .map(|(cost, rollout)| {
            let name = format!("{cost}-{rollout}");
            let native = dir.join(format!("{name}-native"));
            let mut cmd = Command::new(BIN);
            cmd.args(mission_args(cost, rollout, &native));
            run(cmd, &format!("{name} natively"));
            (name, native)
        })
        .collect()
}

#[test]
fn one_binary_gives_the_same_run_folder_with_glibc_s_cpu_functions_masked() {
    let dir = temp_dir("glibc");
    for ((cost, rollout), (name, native)) in MISSIONS.iter().zip(native_runs(&dir)) {
        let masked = dir.join(format!("{name}-glibc-masked"));
        let mut cmd = Command::new(BIN);
        cmd.args(mission_args(cost, rollout, &masked)).env(
            "GLIBC_TUNABLES",
            "glibc.cpu.hwcaps=-AVX2,-FMA,-FMA4,-AVX,-AVX512F",
        );
        run(
            cmd,
            &format!("{name} with glibc's per-CPU functions masked"),
        );
        assert_same_folder(&native, &masked, &format!("{name}, glibc masked"));
    }
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
fn every_cap_of_the_vector_width_gives_the_same_run_folder() {
    let dir = temp_dir("cap");
    let natives = native_runs(&dir);
    let native_level = simd_of(&natives[0].1);
    for ((cost, rollout), (name, native)) in MISSIONS.iter().zip(natives) {
        for cap in ["portable", "avx2+fma"] {
            let capped = dir.join(format!("{name}-{cap}"));
            let mut cmd = Command::new(BIN);
            cmd.args(mission_args(cost, rollout, &capped))
                .env("CESLAM_SIMD", cap);
            run(cmd, &format!("{name} with CESLAM_SIMD={cap}"));
            // The lower of the cap and the CPU's level.
            let expected = if native_level == "portable" {
                "portable"
            } else {
                cap
            };
            assert_eq!(
                simd_of(&capped),
                expected,
                "{name}: kernels under the cap {cap}"
            );
            assert_same_folder(&native, &capped, &format!("{name}, CESLAM_SIMD={cap}"));
        }
    }
    // A value that names no level is refused before anything is written.
    let refused = dir.join("refused");
    let out = Command::new(BIN)
        .args(mission_args("tuo", "expected", &refused))
        .env("CESLAM_SIMD", "avx3")
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert_eq!(out.status.code(), Some(2), "{stderr}");
    assert!(
        stderr.contains("CESLAM_SIMD") && stderr.contains("avx3") && stderr.contains("avx2+fma"),
        "{stderr}"
    );
    assert!(!refused.exists(), "nothing written for a refused run");
    let _ = std::fs::remove_dir_all(&dir);
}

#[test]
#[cfg_attr(
    skip_qemu_tests,
    ignore = "qemu-x86_64 not on PATH at build time (Debian: apt install qemu-user)"
)]
fn one_binary_gives_the_same_run_folder_on_older_cpus_under_qemu() {
    let dir = temp_dir("cpus");
    let qemu = qemu();
    for ((cost, rollout), (name, native)) in MISSIONS.iter().zip(native_runs(&dir)) {
        for (cpu, level) in [("Nehalem", "portable"), ("Haswell", "avx2+fma")] {
            let emulated = dir.join(format!("{name}-{cpu}"));
            let mut cmd = Command::new(&qemu);
            cmd.args(["-cpu", cpu, BIN])
                .args(mission_args(cost, rollout, &emulated));
            run(cmd, &format!("{name} under qemu -cpu {cpu}"));
            assert_eq!(simd_of(&emulated), level, "{name}: kernels chosen on {cpu}");
            assert_same_folder(&native, &emulated, &format!("{name} on {cpu}"));
        }
    }
    let _ = std::fs::remove_dir_all(&dir);
}
