//! The `ceslam` command line. Each subcommand lives in `src/cli/<name>.rs`.

#[allow(
    unreachable_pub,
    reason = "the subcommand modules are private to the binary: their `pub` is the binary's own interface"
)]
mod cli;

use clap::{Parser, Subcommand};

/// EKF-SLAM of a non-cooperative target with cross-entropy sensor planning
/// (Antonello & Tsiotras, IAC-16-A6).
/// The exit statuses, shown at the end of `ceslam --help`.
const EXIT_STATUSES: &str = "\
Exit status:
  0    done
  1    `ceslam diff`: the folders differ
  2    an error: bad input, a file that cannot be read or written, no usable GPU; the message
       names what is wrong and what is allowed
  3    a numerical failure: a run's truth, estimate or covariance left floating-point range
       (the message names the run, the step and the quantity); no run folder is written
  130  stopped by SIGINT (Ctrl-C), 143 by SIGTERM, at the next safe point: a run leaves no
       folder, a study keeps its finished runs (`--resume` runs the rest); a second signal
       ends the process at once";

#[derive(Parser)]
#[command(name = "ceslam", version, about, after_help = EXIT_STATUSES)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a mission (recognition orbits, then CE-planned orbits) and its uncontrolled twin.
    Run(cli::run::RunArgs),
    /// Run a study: a grid of seeded runs into one results store (or `study merge` shards).
    Study(cli::study::StudyArgs),
    /// Draw the figures of a run folder or a study store (SVG and PNG).
    Plot(cli::plot::PlotArgs),
    /// Measure rollout throughput against the floor (one table, or `--json`).
    Bench(cli::bench::BenchArgs),
    /// List every GPU adapter with the limits and features the GPU evaluator relies on.
    Adapters,
    /// Print the effective configuration (the defaults, `-c FILE`, then `--set`), one comment
    /// per key.
    Config(cli::ConfigArgs),
    /// Compare two run folders file by file and column by column (exit 0 equal, 1 differ).
    Diff(cli::diff::DiffArgs),
}

fn main() -> std::process::ExitCode {
    // On a headless machine libwayland, probed while Vulkan drivers start, prints
    // "XDG_RUNTIME_DIR is invalid or not set" to stderr; an empty runtime folder silences it.
    // Set before any thread starts.
    if std::env::var_os("XDG_RUNTIME_DIR").is_none() {
        let dir = std::env::temp_dir().join("ceslam-runtime");
        if std::fs::create_dir_all(&dir).is_ok() {
            std::env::set_var("XDG_RUNTIME_DIR", &dir);
        }
    }
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => cli::run::run(args),
        Command::Study(args) => cli::study::run(args),
        Command::Plot(args) => cli::plot::run(args),
        Command::Bench(args) => cli::bench::bench(args),
        Command::Adapters => cli::adapters(),
        Command::Config(args) => cli::config(&args),
        Command::Diff(args) => return cli::diff::run(args),
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            let status = exit_status(&e);
            // `{:#}`: the error and its sources, joined with ": " (a TOML error's own text
            // ends in a line break, so the end is trimmed).
            match interrupted(&e) {
                // The outermost message says what became of the output; the cause is the signal.
                Some(signal) => eprintln!(
                    "stopped by {} (signal {signal}): {e}",
                    cli::signals::name(signal)
                ),
                None => eprintln!("error: {}", format!("{e:#}").trim_end()),
            }
            std::process::ExitCode::from(status)
        }
    }
}

/// The signal of a stop request that ended the command, if one did.
fn interrupted(e: &anyhow::Error) -> Option<i32> {
    e.chain()
        .find_map(|cause| match cause.downcast_ref::<ceslam::Error>() {
            Some(ceslam::Error::Interrupted { signal }) => Some(*signal),
            _ => None,
        })
}

/// The exit status of a failed command ([`EXIT_STATUSES`]): `128 + signal` for a stop
/// request, 3 for a numerical failure, 2 for anything else.
fn exit_status(e: &anyhow::Error) -> u8 {
    if let Some(signal) = interrupted(e) {
        return u8::try_from(128 + signal).unwrap_or(2);
    }
    let numerical = e
        .chain()
        .any(|cause| matches!(cause.downcast_ref(), Some(ceslam::Error::Numerical(_))));
    if numerical {
        3
    } else {
        2
    }
}
