//! `ceslam study SPEC.toml` and `ceslam study merge`: grids of seeded runs into one store.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};

use clap::{Args, Subcommand};
use indicatif::{ProgressBar, ProgressStyle};

use ceslam::study::runs::RunResult;
use ceslam::study::{run_study, Shard, StudyObserver, StudyOptions, StudySpec};

use super::{integer, Estimate, MAX_THREADS};

#[derive(Args)]
#[command(args_conflicts_with_subcommands = true)]
pub struct StudyArgs {
    #[command(subcommand)]
    command: Option<StudyCommand>,
    /// The study spec (TOML); see docs/STUDIES.md.
    spec: Option<PathBuf>,
    /// Store folder; default `studies/<spec name>` (`-shard-<i>-of-<n>` appended with --shard).
    #[arg(long)]
    out: Option<PathBuf>,
    /// Continue the store in --out: finished runs are kept, the rest are run.
    #[arg(long)]
    resume: bool,
    /// Run only part `i` of `n` of the grid: the runs with `id % n == i` (0 <= i < n).
    #[arg(long, allow_hyphen_values = true, value_parser = shard)]
    shard: Option<Shard>,
    /// Runs at a time (0: one per core with the CPU backend, up to 32 on a GPU, whose CE
    /// batches are then scored together, 1 for `auto` without a GPU), at most 1024.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = integer::<usize>(0, MAX_THREADS))]
    jobs: usize,
    /// CPU threads per run (0: cores / jobs); jobs × threads at most 1024.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = integer::<usize>(0, MAX_THREADS))]
    threads: usize,
    /// No progress bar and no closing lines.
    #[arg(long, short)]
    quiet: bool,
    /// Sets one key of the spec's base configuration, dotted (`planner.candidates=500`);
    /// repeatable, applied after `base` and `[config]`. Part of the spec's identity: a resumed
    /// or merged store needs the same `--set`s.
    #[arg(long = "set", value_name = "KEY=VALUE")]
    sets: Vec<String>,
}

#[derive(Subcommand)]
enum StudyCommand {
    /// Compare every arm of the stores with a reference arm, paired by seed: mean and median
    /// differences with their intervals, Wilcoxon signed-rank and Holm-adjusted p-values,
    /// wins/ties/losses; writes compare.csv and compare.json (see docs/STUDIES.md).
    Compare(super::compare::CompareArgs),
    /// Join shard stores of one spec into one store (refuses duplicates and other specs).
    Merge {
        /// The merged store (must not exist or be empty; built beside it and renamed into
        /// place, so a killed or failed merge leaves it as it was: run the same merge again).
        #[arg(long)]
        out: PathBuf,
        /// The shard stores.
        #[arg(required = true)]
        stores: Vec<PathBuf>,
    },
}

/// The clap parser of `--shard i/n`: [`Shard`]'s own, with a value that starts with `-` (which
/// clap would read as an unknown flag without `allow_hyphen_values`) named a negative number.
fn shard(s: &str) -> Result<Shard, String> {
    let t = s.trim();
    if t.starts_with('-') && t[1..].starts_with(|c: char| c.is_ascii_digit()) {
        return Err("a negative number; allowed: i/n with integers 0 <= i < n (e.g. 0/4)".into());
    }
    t.parse()
}

struct Progress {
    bar: Option<ProgressBar>,
    quiet: bool,
    estimate: Estimate,
    ran: usize,
    pending: usize,
    /// Runs the store held when the study started.
    held: usize,
    /// Runs in the store's part of the grid.
    part: usize,
}

impl StudyObserver for Progress {
    fn started(&mut self, pending: usize, done: usize, part: usize) {
        if !self.quiet && done > 0 {
            eprintln!("resuming: {done} of {part} runs already in the store, {pending} to run");
        }
        if let Some(bar) = &self.bar {
            bar.set_length(pending as u64);
        }
        self.pending = pending;
        (self.held, self.part) = (done, part);
        self.estimate = Estimate::new("run");
    }
    fn run_done(&mut self, _result: &RunResult) {
        self.ran += 1;
        match &self.bar {
            Some(bar) => bar.inc(1),
            None => {
                if let Some(line) = self.estimate.line(self.ran, self.pending) {
                    eprintln!("{line}");
                }
            }
        }
    }
    fn note(&mut self, message: &str) {
        if !self.quiet {
            match &self.bar {
                Some(bar) => bar.println(format!("note: {message}")),
                None => eprintln!("note: {message}"),
            }
        }
    }
}

/// The command that continues the study: the same spec, store, `--set`s and shard.
fn resume_command(spec: &Path, out: &Path, sets: &[String], shard: Option<Shard>) -> String {
    let mut words = vec![
        "ceslam study".to_string(),
        spec.display().to_string(),
        format!("--out {}", out.display()),
    ];
    words.extend(sets.iter().map(|s| format!("--set {s}")));
    if let Some(s) = shard {
        words.push(format!("--shard {s}"));
    }
    words.push("--resume".to_string());
    words.join(" ")
}

fn default_out(spec: &Path, shard: Option<Shard>) -> PathBuf {
    let stem = spec
        .file_stem()
        .map_or("study".into(), |s| s.to_string_lossy().to_string());
    let name = match shard {
        Some(s) => format!("{stem}-shard-{}-of-{}", s.index, s.count),
        None => stem,
    };
    PathBuf::from("studies").join(name)
}

pub fn run(args: StudyArgs) -> anyhow::Result<()> {
    if let Some(StudyCommand::Compare(compare)) = args.command {
        return super::compare::run(compare, args.quiet);
    }
    if let Some(StudyCommand::Merge { out, stores }) = args.command {
        let report = ceslam::study::merge(&out, &stores)?;
        for dir in &report.unverified {
            if let Some(note) = ceslam::study::Integrity::Unverified.note(dir) {
                eprintln!("note: {note}; so is the merged store");
            }
        }
        if !args.quiet {
            println!(
                "merged {} stores into {}: {} runs{}",
                stores.len(),
                out.display(),
                report.runs,
                if report.missing == 0 {
                    ", complete; aggregate.csv written".to_string()
                } else {
                    format!(
                        "; {} runs missing (finish them with `ceslam study SPEC --out {} --resume`)",
                        report.missing,
                        out.display()
                    )
                }
            );
        }
        return Ok(());
    }
    super::signals::install();
    let Some(spec_path) = args.spec else {
        anyhow::bail!("give a study spec (ceslam study SPEC.toml) or `ceslam study merge`");
    };
    if (args.jobs.max(1) as u64) * (args.threads.max(1) as u64) > MAX_THREADS {
        anyhow::bail!(
            "--jobs {} × --threads {} = {} threads; allowed: jobs × threads <= {MAX_THREADS}",
            args.jobs,
            args.threads,
            args.jobs * args.threads
        );
    }
    let spec = StudySpec::from_file_with_sets(&spec_path, &args.sets)?;
    let out = args
        .out
        .clone()
        .unwrap_or_else(|| default_out(&spec_path, args.shard));
    let show = !args.quiet && std::io::stderr().is_terminal();
    let bar = show.then(|| {
        let bar = ProgressBar::new(0);
        bar.set_style(
            ProgressStyle::with_template(
                "{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} runs, {per_sec}, eta {eta}",
            )
            .expect("template"),
        );
        bar
    });
    let mut progress = Progress {
        bar,
        quiet: args.quiet,
        estimate: Estimate::new("run"),
        ran: 0,
        pending: 0,
        held: 0,
        part: 0,
    };
    let options = StudyOptions {
        shard: args.shard,
        resume: args.resume,
        jobs: args.jobs,
        threads: args.threads,
    };
    let start = std::time::Instant::now();
    let outcome = run_study(&spec, &out, &options, &mut progress);
    if let Some(bar) = &progress.bar {
        bar.finish_and_clear();
    }
    let outcome = match outcome {
        Err(e @ ceslam::Error::Interrupted { .. }) => {
            return Err(anyhow::Error::new(e).context(format!(
                "the store {} holds {} of its {} runs, each complete; `{}` runs the rest",
                out.display(),
                progress.held + progress.ran,
                progress.part,
                resume_command(&spec_path, &out, &args.sets, args.shard)
            )))
        }
        other => other?,
    };
    if !args.quiet {
        println!(
            "ceslam study: {} kind, {} grid points{} × {} seeds = {} runs{}; ran {} in {:.1} s; store {} holds {}/{}{}",
            spec.kind,
            spec.grid_points(),
            match spec.arms.len() {
                0 => String::new(),
                n => format!(" ({n} arms)"),
            },
            spec.seeds,
            spec.runs(),
            args.shard.map_or(String::new(), |s| format!(", shard {s}")),
            outcome.ran,
            start.elapsed().as_secs_f64(),
            out.display(),
            outcome.done,
            outcome.part,
            if outcome.complete { ", complete: aggregate.csv written" } else { "" }
        );
    }
    Ok(())
}
