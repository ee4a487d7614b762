//! Helpers shared by the integration tests (`mod common;` in each file that uses them).
//!
//! The GPU skip policy lives here once. A GPU test is marked
//! `#[cfg_attr(skip_gpu_tests, ignore = "no GPU adapter found at build time")]`: `build.rs`
//! sets `skip_gpu_tests` where it finds no Vulkan driver (never with `CESLAM_REQUIRE_GPU=1`),
//! so `cargo test` reports those tests as ignored. Where the probe was wrong (a driver
//! file but no usable adapter), the test itself finds no adapter at run time and
//! [`skip_gpu`] says so on stderr, or fails with `CESLAM_REQUIRE_GPU=1`.

#![allow(dead_code, reason = "each test file uses a part of the helpers")]

/// Whether a missing GPU adapter is a failure (`CESLAM_REQUIRE_GPU=1`, set by `.ci/run`).
pub(crate) fn gpu_required() -> bool {
    std::env::var("CESLAM_REQUIRE_GPU").as_deref() == Ok("1")
}

/// Writes a line to the process's stderr directly, past the test harness's output capture, so
/// that a skip shows in a normal `cargo test` run.
pub(crate) fn visible(line: &str) {
    use std::io::Write;
    let _ = writeln!(std::io::stderr().lock(), "{line}");
}

/// The run-time skip of GPU test `test` for want of an adapter (`why`): a panic with
/// `CESLAM_REQUIRE_GPU=1`, else a `SKIPPED` line on stderr.
pub(crate) fn skip_gpu(test: &str, why: &str) {
    if gpu_required() {
        panic!("{test}: CESLAM_REQUIRE_GPU=1 but no GPU adapter ({why})");
    }
    visible(&format!(
        "{test}: SKIPPED (no GPU adapter: {why}; set CESLAM_REQUIRE_GPU=1 to fail instead)"
    ));
}

/// A GPU evaluator on any adapter, software (lavapipe) included, or `None` after
/// [`skip_gpu`].
#[cfg(feature = "gpu")]
pub(crate) fn gpu_evaluator(test: &str) -> Option<ceslam::eval::gpu::GpuEvaluator> {
    use ceslam::eval::gpu::{GpuEvaluator, GpuOptions};
    match GpuEvaluator::new(GpuOptions {
        allow_software: true,
        ..GpuOptions::default()
    }) {
        Ok(ev) => Some(ev),
        Err(e) => {
            skip_gpu(test, &e.report());
            None
        }
    }
}

/// Whether a usable GPU adapter (software included) is listed; after [`skip_gpu`] if not.
#[cfg(feature = "gpu")]
pub(crate) fn gpu_listed(test: &str) -> bool {
    let usable = ceslam::eval::gpu::list_adapters()
        .unwrap()
        .iter()
        .any(|a| a.unusable.is_none());
    if !usable {
        skip_gpu(test, "none of the listed adapters is usable");
    }
    usable
}

/// A test's scratch folder under the system's temporary folder, `ceslam-{suite}-{name}-{pid}`:
/// emptied when made, removed when the test passes (dropped without a panic), kept when it
/// fails so that its files can be read. Dereferences to its path.
pub(crate) struct Scratch(std::path::PathBuf);

impl Scratch {
    pub(crate) fn new(suite: &str, name: &str) -> Scratch {
        let dir =
            std::env::temp_dir().join(format!("ceslam-{suite}-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        Scratch(dir)
    }
}

impl std::ops::Deref for Scratch {
    type Target = std::path::Path;
    fn deref(&self) -> &std::path::Path {
        &self.0
    }
}

impl AsRef<std::path::Path> for Scratch {
    fn as_ref(&self) -> &std::path::Path {
        &self.0
    }
}

impl Drop for Scratch {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.0);
        }
    }
}

/// The binary under test, run with `args` in the test's own folder; its output, whatever its
/// status.
pub(crate) fn ceslam(args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args(args)
        .output()
        .unwrap()
}

/// Fails the test (with both streams) unless `out` is a success; its stdout.
pub(crate) fn stdout_of_success(out: &std::process::Output) -> String {
    assert!(
        out.status.success(),
        "ceslam failed ({}): {}\n{}",
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8_lossy(&out.stdout).into_owned()
}

/// [`stdout_of_success`], returning the stderr instead (where the notes are).
pub(crate) fn stderr_of_success(out: &std::process::Output) -> String {
    stdout_of_success(out);
    String::from_utf8_lossy(&out.stderr).into_owned()
}

/// [`ceslam`] of `args`, failing the test unless it succeeds; its stdout.
pub(crate) fn ceslam_succeeds(args: &[&str]) -> String {
    stdout_of_success(&ceslam(args))
}

/// The binary under test, run with `args` in folder `dir`; its output, whatever its status.
pub(crate) fn ceslam_in(dir: &std::path::Path, args: &[&str]) -> std::process::Output {
    std::process::Command::new(env!("CARGO_BIN_EXE_ceslam"))
        .args(args)
        .current_dir(dir)
        .output()
        .unwrap()
}

/// [`ceslam_in`], failing the test (with both streams) unless the binary exits 0; its stdout.
pub(crate) fn ceslam_ok(dir: &std::path::Path, args: &[&str]) -> String {
    let out = ceslam_in(dir, args);
    assert!(
        out.status.success(),
        "ceslam {}: {}\nstdout: {}\nstderr: {}",
        args.join(" "),
        out.status,
        String::from_utf8_lossy(&out.stdout),
        String::from_utf8_lossy(&out.stderr)
    );
    String::from_utf8(out.stdout).unwrap()
}

/// [`ceslam_in`] expecting a refusal: exits `code`, writes nothing on stdout; its stderr.
pub(crate) fn ceslam_refused(dir: &std::path::Path, args: &[&str], code: i32) -> String {
    let out = ceslam_in(dir, args);
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert_eq!(
        out.status.code(),
        Some(code),
        "ceslam {}: {stderr}",
        args.join(" ")
    );
    assert!(
        out.stdout.is_empty(),
        "ceslam {}: stdout {:?}",
        args.join(" "),
        String::from_utf8_lossy(&out.stdout)
    );
    stderr
}
