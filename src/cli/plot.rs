//! `ceslam plot DIR`: the figures of a run folder or a study store, as SVG and PNG.

use std::path::PathBuf;

use clap::Args;

#[derive(Args)]
pub struct PlotArgs {
    /// A run folder (from `ceslam run`) or a study store (from `ceslam study`).
    dir: PathBuf,
    /// Folder for the figures; default `<DIR>/figures`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// Do not list the files written.
    #[arg(long, short)]
    quiet: bool,
}

pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    let files = ceslam::plot::plot_dir(&args.dir, args.out.as_deref())?;
    if !args.quiet {
        for f in files {
            println!("{}", f.display());
        }
    }
    Ok(())
}
