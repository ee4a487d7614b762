//! `ceslam run`: a mission and its uncontrolled twin, the run folder and the summary table.

use std::io::IsTerminal;
use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use ceslam::config::{CostKind, RolloutMode};
use ceslam::eval::backend::{make_evaluator, Backend};
use ceslam::eval::cpu::Precision;
use ceslam::mission::{run_mission, MissionObserver, SectorRecord};
use ceslam::planning::ce::CeIteration;
use ceslam::Config;

#[derive(Args)]
pub struct RunArgs {
    /// Configuration file (TOML); flags below override its values.
    #[arg(long, short)]
    config: Option<PathBuf>,
    /// Seed (`seed`).
    #[arg(long)]
    seed: Option<u64>,
    /// Cost function (`planner.cost`).
    #[arg(long, value_enum)]
    cost: Option<CostKind>,
    /// Rollout mode (`planner.rollout`).
    #[arg(long, value_enum)]
    rollout: Option<RolloutMode>,
    /// Monte Carlo samples per candidate (`planner.samples`).
    #[arg(long)]
    samples: Option<u32>,
    /// Candidates per CE iteration (`planner.candidates`).
    #[arg(long)]
    candidates: Option<u32>,
    /// Largest number of CE iterations (`planner.iterations`).
    #[arg(long)]
    ce_iterations: Option<u32>,
    /// Elite fraction ρ (`planner.elite_fraction`).
    #[arg(long, allow_negative_numbers = true)]
    elite_fraction: Option<f64>,
    /// Optimisation orbits (`mission.optimisation_orbits`).
    #[arg(long)]
    orbits: Option<u32>,
    /// CPU threads (0: one per core).
    #[arg(long, default_value_t = 0)]
    threads: usize,
    /// Evaluator: a hardware GPU if there is one (`auto`), the GPU path on any adapter
    /// including software ones (`gpu`), or the CPU path (`cpu`).
    #[arg(long, value_enum, default_value_t = Backend::Auto)]
    pub backend: Backend,
    /// Arithmetic of the CPU evaluator.
    #[arg(long, value_enum, default_value_t = Precision::F64)]
    precision: Precision,
    /// Run folder (must not exist or be empty); default `runs/seed-<seed>-<cost>-<rollout>[-k]`.
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar and no summary table.
    #[arg(long, short)]
    quiet: bool,
    /// Also draw the run's figures into `<run folder>/figures` (SVG and PNG).
    #[arg(long)]
    plots: bool,
}

impl RunArgs {
    pub fn config(&self) -> anyhow::Result<Config> {
        let mut c = match &self.config {
            Some(path) => Config::from_file(path)?,
            None => Config::default(),
        };
        let p = &mut c.planner;
        if let Some(v) = self.seed {
            c.seed = v;
        }
        if let Some(v) = self.cost {
            p.cost = v;
        }
        if let Some(v) = self.rollout {
            p.rollout = v;
        }
        if let Some(v) = self.samples {
            p.samples = v;
        }
        if let Some(v) = self.candidates {
            p.candidates = v;
        }
        if let Some(v) = self.ce_iterations {
            p.iterations = v;
        }
        if let Some(v) = self.elite_fraction {
            p.elite_fraction = v;
        }
        if let Some(v) = self.orbits {
            c.mission.optimisation_orbits = v;
        }
        c.validate()?;
        Ok(c)
    }
}

/// The progress bar: one tick per CE iteration of every planned sector.
struct Progress {
    bar: Option<ProgressBar>,
    iterations: u64,
    done: u64,
}

impl MissionObserver for Progress {
    fn sector_started(&mut self, index: usize, total: usize) {
        if let Some(bar) = &self.bar {
            bar.set_length(total as u64 * self.iterations);
            bar.set_message(format!("sector {}/{total}", index + 1));
        }
    }
    fn ce_iteration(&mut self, _record: &CeIteration) {
        if let Some(bar) = &self.bar {
            bar.inc(1);
        }
    }
    fn sector_done(&mut self, _record: &SectorRecord) {
        self.done += self.iterations;
        if let Some(bar) = &self.bar {
            bar.set_position(self.done);
        }
    }
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    let config = args.config()?;
    let name = format!(
        "seed-{}-{}-{}",
        config.seed, config.planner.cost, config.planner.rollout
    );
    let dir = ceslam::output::choose_folder(args.out.as_deref(), &name)?;
    let (mut evaluator, fallback) = make_evaluator(args.backend, args.precision, args.threads)?;
    if let (Some(why), false) = (fallback, args.quiet) {
        eprintln!("note: using the CPU path; {why}");
    }
    let show = !args.quiet && std::io::stderr().is_terminal();
    let bar = show.then(|| {
        let bar = ProgressBar::new(0);
        bar.set_style(ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} CE iterations, {msg}, eta {eta}").expect("template"));
        bar
    });
    let mut progress = Progress {
        bar,
        iterations: u64::from(config.planner.iterations),
        done: 0,
    };
    let start = Instant::now();
    let report = run_mission(&config, evaluator.as_mut(), &mut progress)?;
    let wall_s = start.elapsed().as_secs_f64();
    if let Some(bar) = &progress.bar {
        bar.finish_and_clear();
    }
    let timing = ceslam::output::Timing {
        evaluator: report.evaluator.clone(),
        wall_s,
        rollouts: report.rollouts,
        rollouts_per_s: report.rollouts as f64 / wall_s,
    };
    ceslam::output::write_run(&dir, &report, &timing)
        .with_context(|| format!("writing the run folder {}", dir.display()))?;
    for warning in ceslam::output::consistency_warnings(&report) {
        eprintln!("warning: {warning}");
    }
    if !args.quiet {
        print!("{}", ceslam::output::summary_table(&report, &timing));
        println!("run folder: {}", dir.display());
    }
    if args.plots {
        ceslam::plot::run_figures(&dir, None).context("drawing the run's figures")?;
    }
    Ok(())
}
