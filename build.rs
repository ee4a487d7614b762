//! Records the git commit the binary is built from (`CESLAM_GIT_COMMIT`, "unknown" outside a
//! git checkout or without git), written into `summary.json`, `timing.json` and `study.json`;
//! and sets the `skip_gpu_tests`, `skip_slurm_tests`, `skip_qemu_tests` and `skip_strace_tests`
//! cfgs where no GPU driver, no Slurm, no qemu user-mode emulator or no strace is found, so that the tests needing them are
//! reported as ignored (README, "Tests").

use std::path::{Path, PathBuf};
use std::process::Command;

fn git(args: &[&str]) -> Option<String> {
    let out = Command::new("git").args(args).output().ok()?;
    if !out.status.success() {
        return None;
    }
    let s = String::from_utf8(out.stdout).ok()?.trim().to_string();
    (!s.is_empty()).then_some(s)
}

/// The folders the Vulkan loader reads driver manifests (ICD `*.json` files) from on Linux and
/// the BSDs: `$XDG_CONFIG_DIRS`, `/etc`, `$XDG_DATA_DIRS` (or `/usr/local/share:/usr/share`),
/// each with `vulkan/icd.d`.
fn icd_dirs() -> Vec<PathBuf> {
    let split = |var: &str, default: &str| -> Vec<PathBuf> {
        std::env::var(var)
            .ok()
            .filter(|v| !v.is_empty())
            .unwrap_or_else(|| default.to_string())
            .split(':')
            .filter(|s| !s.is_empty())
            .map(PathBuf::from)
            .collect()
    };
    let mut roots = split("XDG_CONFIG_DIRS", "/etc/xdg");
    roots.push(PathBuf::from("/etc"));
    roots.extend(split("XDG_DATA_DIRS", "/usr/local/share:/usr/share"));
    roots.into_iter().map(|r| r.join("vulkan/icd.d")).collect()
}

/// Whether a folder holds a driver manifest.
fn has_manifest(dir: &Path) -> bool {
    std::fs::read_dir(dir).is_ok_and(|entries| {
        entries
            .flatten()
            .any(|e| e.path().extension().is_some_and(|x| x == "json"))
    })
}

/// Whether the GPU tests can find an adapter here, as far as a build script can tell: on
/// macOS (Metal) and Windows (DX12) always; elsewhere when a Vulkan driver manifest is in the
/// loader's folders or named by `VK_DRIVER_FILES` / `VK_ICD_FILENAMES`.
fn gpu_driver_found() -> bool {
    let os = std::env::var("CARGO_CFG_TARGET_OS").unwrap_or_default();
    if os == "macos" || os == "windows" || os == "ios" {
        return true;
    }
    for var in ["VK_DRIVER_FILES", "VK_ICD_FILENAMES", "VK_ADD_DRIVER_FILES"] {
        if let Ok(v) = std::env::var(var) {
            if v.split(':').any(|f| Path::new(f).exists()) {
                return true;
            }
        }
    }
    icd_dirs().iter().any(|d| has_manifest(d))
}

/// The folders searched for the programs a test needs: `PATH` as the build sees it.
fn path_dirs() -> Vec<PathBuf> {
    std::env::var_os("PATH")
        .map(|p| std::env::split_paths(&p).collect())
        .unwrap_or_default()
}

/// Whether `program` is an executable file in one of `PATH`'s folders.
fn on_path(program: &str) -> bool {
    path_dirs().iter().any(|d| executable(&d.join(program)))
}

/// Whether `path` is a file the user may execute.
#[cfg(unix)]
fn executable(path: &Path) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::fs::metadata(path).is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
}

/// Whether `path` (or `path.exe`) is a file.
#[cfg(not(unix))]
fn executable(path: &Path) -> bool {
    path.is_file() || path.with_extension("exe").is_file()
}

/// Sets `cfg` (declared to the compiler) unless the tests it skips are required
/// (`require` = `1`) or `found`.
fn skip_unless(cfg: &str, require: &str, found: impl FnOnce() -> bool) {
    println!("cargo::rustc-check-cfg=cfg({cfg})");
    println!("cargo::rerun-if-env-changed={require}");
    if std::env::var(require).as_deref() != Ok("1") && !found() {
        println!("cargo::rustc-cfg={cfg}");
    }
}

fn main() {
    // The Slurm test, the emulated half of the portable-build test and the traced durability
    // tests: ignored where `sbatch`, `qemu-x86_64` or `strace` is not on PATH at build time, never with their `CESLAM_REQUIRE_*=1`.
    // The standard program folders are watched, so that installing either rebuilds the tests
    // (PATH itself is not: a changed PATH alone would rebuild the crate).
    skip_unless("skip_slurm_tests", "CESLAM_REQUIRE_SLURM", || {
        on_path("sbatch") && on_path("sinfo")
    });
    skip_unless("skip_qemu_tests", "CESLAM_REQUIRE_QEMU", || {
        on_path("qemu-x86_64")
    });
    skip_unless("skip_strace_tests", "CESLAM_REQUIRE_STRACE", || {
        on_path("strace")
    });
    for dir in ["/usr/bin", "/usr/local/bin"] {
        if Path::new(dir).is_dir() {
            println!("cargo::rerun-if-changed={dir}");
        }
    }

    // GPU tests: `skip_gpu_tests` marks them ignored where no driver is found, never with
    // `CESLAM_REQUIRE_GPU=1` (CI: a missing adapter must fail); `CESLAM_SKIP_GPU_TESTS=1`
    // ignores them anyway.
    println!("cargo::rustc-check-cfg=cfg(skip_gpu_tests)");
    for var in [
        "CESLAM_REQUIRE_GPU",
        "CESLAM_SKIP_GPU_TESTS",
        "VK_DRIVER_FILES",
        "VK_ICD_FILENAMES",
        "VK_ADD_DRIVER_FILES",
        "XDG_CONFIG_DIRS",
        "XDG_DATA_DIRS",
    ] {
        println!("cargo::rerun-if-env-changed={var}");
    }
    for dir in icd_dirs() {
        // Only folders that exist: a missing path would rerun this script on every build.
        if dir.is_dir() {
            println!("cargo::rerun-if-changed={}", dir.display());
        }
    }
    let required = std::env::var("CESLAM_REQUIRE_GPU").as_deref() == Ok("1");
    let forced = std::env::var("CESLAM_SKIP_GPU_TESTS").as_deref() == Ok("1");
    if !required && (forced || !gpu_driver_found()) {
        println!("cargo::rustc-cfg=skip_gpu_tests");
    }

    let commit = git(&["rev-parse", "HEAD"]).unwrap_or_else(|| "unknown".to_string());
    println!("cargo:rustc-env=CESLAM_GIT_COMMIT={commit}");
    // Rebuild when HEAD moves: HEAD itself, the branch it names and the packed refs.
    for path in ["HEAD", "packed-refs"] {
        if let Some(p) = git(&["rev-parse", "--git-path", path]) {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    if let Some(branch) = git(&["symbolic-ref", "-q", "HEAD"]) {
        if let Some(p) = git(&["rev-parse", "--git-path", &branch]) {
            println!("cargo:rerun-if-changed={p}");
        }
    }
    println!("cargo:rerun-if-changed=build.rs");
}
