//! The binary's command line, by what it is tested for: `ceslam config`, the validation of
//! files, flags and sets, run folders, what a run folder holds, and `--set`.

#[path = "../common/mod.rs"]
mod common;

mod config_command;
mod outputs;
mod run_folders;
mod sets;
mod validation;

use std::path::Path;
use std::process::Command;

use common::ceslam_in as ceslam;

fn temp_dir(name: &str) -> common::Scratch {
    common::Scratch::new("cli", name)
}

/// A fresh folder whose runs are short.
const FAST: &[&str] = &[
    "--candidates",
    "10",
    "--ce-iterations",
    "1",
    "--backend",
    "cpu",
];

fn run_args<'a>(extra: &[&'a str]) -> Vec<&'a str> {
    let mut args = vec!["run", "--quiet"];
    args.extend_from_slice(FAST);
    args.extend_from_slice(extra);
    args
}

const RUN_FILES: [&str; 9] = [
    "ce_costs.csv",
    "ce_history.csv",
    "config.toml",
    "landmarks.csv",
    "measurements.csv",
    "sectors.csv",
    "summary.json",
    "timing.json",
    "trajectory.csv",
];

fn files_of(dir: &Path) -> Vec<String> {
    let mut names: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().to_string_lossy().to_string())
        .collect();
    names.sort();
    names
}

fn assert_complete_run(dir: &Path) {
    assert_eq!(files_of(dir), RUN_FILES, "{}", dir.display());
}

/// A pid that no process has now (a child that ran and was reaped).
fn dead_pid() -> u32 {
    let mut child = Command::new("true").spawn().unwrap();
    let pid = child.id();
    child.wait().unwrap();
    pid
}

/// Column `name` of a CSV text, as strings, with the rows of run `run`.
fn column(text: &str, run: &str, name: &str) -> Vec<String> {
    let mut lines = text.lines();
    let head: Vec<&str> = lines.next().unwrap().split(',').collect();
    let (r, c) = (
        head.iter().position(|h| *h == "run").unwrap(),
        head.iter()
            .position(|h| *h == name)
            .unwrap_or_else(|| panic!("no {name}")),
    );
    lines
        .map(|l| l.split(',').collect::<Vec<_>>())
        .filter(|f| f[r] == run)
        .map(|f| f[c].to_string())
        .collect()
}
