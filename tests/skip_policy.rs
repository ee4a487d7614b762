//! The tests that need a program the machine may lack (qemu-x86_64, strace, Slurm's sbatch and
//! sinfo) are reported as ignored exactly where the build found it missing and nobody asked for
//! it (`CESLAM_REQUIRE_*=1`): `build.rs` sets the `skip_*_tests` cfg that their
//! `#[cfg_attr(..., ignore)]` reads. These check the cfg against the machine the tests run on.

/// Whether `program` is an executable file in one of `PATH`'s folders.
fn on_path(program: &str) -> bool {
    use std::os::unix::fs::PermissionsExt;
    std::env::var_os("PATH").is_some_and(|paths| {
        std::env::split_paths(&paths).any(|d| {
            std::fs::metadata(d.join(program))
                .is_ok_and(|m| m.is_file() && m.permissions().mode() & 0o111 != 0)
        })
    })
}

fn required(var: &str) -> bool {
    std::env::var(var).as_deref() == Ok("1")
}

#[test]
fn the_emulated_portable_test_is_ignored_exactly_without_qemu() {
    let skip = !on_path("qemu-x86_64") && !required("CESLAM_REQUIRE_QEMU");
    assert_eq!(
        cfg!(skip_qemu_tests),
        skip,
        "rebuild: the cfg is stale (cargo clean -p ceslam)"
    );
}

#[test]
fn the_traced_durability_tests_are_ignored_exactly_without_strace() {
    let skip = !on_path("strace") && !required("CESLAM_REQUIRE_STRACE");
    assert_eq!(
        cfg!(skip_strace_tests),
        skip,
        "rebuild: the cfg is stale (cargo clean -p ceslam)"
    );
}

#[test]
fn the_slurm_test_is_ignored_exactly_without_sbatch_and_sinfo() {
    let found = on_path("sbatch") && on_path("sinfo");
    let skip = !found && !required("CESLAM_REQUIRE_SLURM");
    assert_eq!(
        cfg!(skip_slurm_tests),
        skip,
        "rebuild: the cfg is stale (cargo clean -p ceslam)"
    );
}
