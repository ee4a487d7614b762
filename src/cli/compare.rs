//! `ceslam study compare STORE... --reference KEY=VALUE[,...] [--metric NAME]...`: the paired
//! comparison of a study's arms ([`ceslam::study::compare`]), printed and written beside the
//! first store (or into `--out`).

use std::path::PathBuf;

use clap::Args;

use ceslam::fsio::write_atomic;
use ceslam::study::compare::{parse_selector, Comparison};
use ceslam::study::StoreData;

#[derive(Args)]
pub struct CompareArgs {
    /// The stores (one, or several of other specs run on the same seeds).
    #[arg(required = true)]
    stores: Vec<PathBuf>,
    /// The reference arm: KEY=VALUE pairs that name exactly one arm (`arm=NAME` for a spec's
    /// named arm, a swept key's value, `store=FOLDER` for a store without axes).
    #[arg(long, value_name = "KEY=VALUE[,KEY=VALUE...]")]
    reference: String,
    /// A metric of runs.csv to compare (repeatable); `NAME:lower` or `NAME:higher` gives the
    /// direction of one that has none. Default: tuo_controlled, trace_controlled,
    /// rmse_controlled, realised_cost (missions); ce_best, improvement, null_cost (sectors).
    #[arg(long = "metric", value_name = "NAME")]
    metrics: Vec<String>,
    /// Folder to write compare.csv and compare.json into (default: the first store; `ceslam
    /// plot STORE` then draws the forest plot).
    #[arg(long)]
    out: Option<PathBuf>,
}

pub fn run(args: CompareArgs, quiet: bool) -> anyhow::Result<()> {
    let reference = parse_selector(&args.reference)?;
    let stores = args
        .stores
        .iter()
        .map(|s| StoreData::read(s))
        .collect::<ceslam::error::Result<Vec<_>>>()?;
    for s in &stores {
        if let Some(note) = s.integrity.note(&s.dir) {
            eprintln!("note: {note}");
        }
    }
    let comparison = Comparison::new(&stores, &reference, &args.metrics)?;
    let out = args.out.unwrap_or_else(|| args.stores[0].clone());
    std::fs::create_dir_all(&out).map_err(|e| {
        ceslam::error::Error::io(format!("cannot make the folder {}", out.display()), e)
    })?;
    write_atomic(&out.join("compare.csv"), comparison.csv().as_bytes())?;
    write_atomic(&out.join("compare.json"), comparison.json().as_bytes())?;
    print!("{}", comparison.table());
    if !quiet {
        println!();
    }
    println!(
        "written: {} and compare.json",
        out.join("compare.csv").display()
    );
    Ok(())
}
