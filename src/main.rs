//! The `ceslam` command line. Each subcommand lives in `src/cli/<name>.rs`.

mod cli;

use clap::{Parser, Subcommand};

/// EKF-SLAM of a non-cooperative target with cross-entropy sensor planning
/// (Antonello & Tsiotras, IAC-16-A6).
#[derive(Parser)]
#[command(name = "ceslam", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run a mission (recognition orbits, then CE-planned orbits) and its uncontrolled twin.
    Run(cli::run::RunArgs),
    /// Print the default configuration file, one comment per key.
    Config,
}

fn main() -> std::process::ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Run(args) => cli::run::run(args),
        Command::Config => {
            print!("{}", ceslam::config::default_toml());
            Ok(())
        }
    };
    match result {
        Ok(()) => std::process::ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e:#}");
            std::process::ExitCode::from(2)
        }
    }
}
