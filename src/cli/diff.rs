//! `ceslam diff RUN_A RUN_B`: two run folders compared (`ceslam::diff`), with exit status 0
//! when they are equal within the tolerance, 1 when they differ and 2 for bad input.

use std::path::PathBuf;
use std::process::ExitCode;

/// `ceslam diff`'s arguments.
#[derive(clap::Args)]
pub struct DiffArgs {
    /// The first run folder (as `ceslam run` writes it).
    pub a: PathBuf,
    /// The second run folder.
    pub b: PathBuf,
    /// Relative tolerance of numeric columns: `|a − b| <= atol + rtol·max(|a|, |b|)`.
    #[arg(long, default_value_t = 1e-6, value_parser = tolerance, allow_hyphen_values = true)]
    pub rtol: f64,
    /// Absolute tolerance of numeric columns.
    #[arg(long, default_value_t = 0.0, value_parser = tolerance, allow_hyphen_values = true)]
    pub atol: f64,
}

/// A tolerance: a finite number, 0 or more.
fn tolerance(s: &str) -> Result<f64, String> {
    let rule = "allowed: a finite number, 0 or more";
    let v: f64 = s
        .trim()
        .parse()
        .map_err(|_| format!("not a number; {rule}"))?;
    if v.is_finite() && v >= 0.0 {
        Ok(v)
    } else {
        Err(format!("out of range; {rule}"))
    }
}

/// `ceslam diff`: prints the comparison; 0 when equal, 1 when the runs differ, 2 for a folder
/// that is not a run folder or a file that cannot be read.
pub fn run(args: DiffArgs) -> ExitCode {
    let tolerance = ceslam::diff::Tolerance {
        rtol: args.rtol,
        atol: args.atol,
    };
    match ceslam::diff::diff_runs(&args.a, &args.b, tolerance) {
        Ok(d) => {
            print!("{}", d.report());
            if d.equal() {
                ExitCode::SUCCESS
            } else {
                ExitCode::from(1)
            }
        }
        Err(e) => {
            eprintln!("error: diff: {}", e.report().trim_end());
            ExitCode::from(2)
        }
    }
}
