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
    /// Study stores: the metrics to draw, comma-separated `runs.csv` columns or pair stems
    /// (`tuo` for `tuo_controlled` and `tuo_uncontrolled`); default: every metric that is not
    /// constant across the runs. An unknown name is an error that lists the allowed ones.
    #[arg(long, value_delimiter = ',', num_args = 1..)]
    metrics: Option<Vec<String>>,
    /// Run folders: draw Figs. 6 and 7 in the paper's sign, TUO as −J (the time under
    /// observation less actuation, higher is better) instead of the minimised cost.
    #[arg(long)]
    paper_sign: bool,
    /// Do not list the files written.
    #[arg(long, short)]
    quiet: bool,
}

pub fn run(args: PlotArgs) -> anyhow::Result<()> {
    // A study store is checked first: one that does not check out is refused, one without
    // digests is named unverified.
    if args.dir.join("study.json").exists() {
        if let Some(note) = ceslam::study::verify_store(&args.dir)?.note(&args.dir) {
            eprintln!("note: {note}");
        }
    }
    let opts = ceslam::plot::PlotOptions {
        metrics: args.metrics,
        paper_sign: args.paper_sign,
    };
    let files = ceslam::plot::plot_dir_with(&args.dir, args.out.as_deref(), &opts)?;
    if !args.quiet {
        for f in files {
            println!("{}", f.display());
        }
    }
    Ok(())
}
