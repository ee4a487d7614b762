//! `ceslam run`: a mission and its uncontrolled twin, the run folder and the summary table.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use clap::Args;
use indicatif::{ProgressBar, ProgressStyle};

use ceslam::config::MAX_SEED;
use ceslam::config::{CostKind, RolloutMode};
use ceslam::eval::backend::{make_evaluator, Backend};
use ceslam::eval::cpu::Precision;
use ceslam::eval::EvaluatorKind;
use ceslam::mission::{run_mission, MissionObserver, SectorRecord};
use ceslam::planning::ce::CeIteration;
use ceslam::Config;

use super::{choice, integer, key_integer, number, ConfigArgs, Estimate, MAX_THREADS};

/// What `--elite-fraction` allows (the rule `planner.elite_fraction`'s check names too).
const ELITE_FRACTION_RULE: &str = "0 < elite_fraction <= 1 (`planner.elite_fraction`)";

#[derive(Args)]
pub struct RunArgs {
    #[command(flatten)]
    source: ConfigArgs,
    /// Seed (`seed`), 0 to 2^63 − 1.
    #[arg(long, allow_negative_numbers = true, value_parser = integer::<u64>(0, MAX_SEED))]
    seed: Option<u64>,
    /// Cost function (`planner.cost`).
    #[arg(long, value_parser = choice::<CostKind>(CostKind::NAMES))]
    cost: Option<CostKind>,
    /// Rollout mode (`planner.rollout`).
    #[arg(long, value_parser = choice::<RolloutMode>(RolloutMode::NAMES))]
    rollout: Option<RolloutMode>,
    /// Monte Carlo samples per candidate (`planner.samples`).
    #[arg(long, allow_negative_numbers = true, value_parser = key_integer("planner.samples", ceslam::config::SAMPLES))]
    samples: Option<u32>,
    /// Candidates per CE iteration (`planner.candidates`).
    #[arg(long, allow_negative_numbers = true, value_parser = key_integer("planner.candidates", ceslam::config::CANDIDATES))]
    candidates: Option<u32>,
    /// Largest number of CE iterations (`planner.iterations`; old name `--ce-iterations`).
    #[arg(long, alias = "ce-iterations", allow_negative_numbers = true, value_parser = key_integer("planner.iterations", ceslam::config::ITERATIONS))]
    iterations: Option<u32>,
    /// Elite fraction ρ (`planner.elite_fraction`), 0 < ρ <= 1.
    #[arg(long, allow_hyphen_values = true, value_parser = number(ELITE_FRACTION_RULE))]
    elite_fraction: Option<f64>,
    /// Optimisation orbits (`mission.optimisation_orbits`; short name `--orbits`).
    #[arg(long, alias = "orbits", allow_negative_numbers = true, value_parser = key_integer("mission.optimisation_orbits", ceslam::config::OPTIMISATION_ORBITS))]
    optimisation_orbits: Option<u32>,
    /// CPU threads (0: one per core), at most 1024.
    #[arg(long, default_value_t = 0, allow_negative_numbers = true, value_parser = integer::<usize>(0, MAX_THREADS))]
    threads: usize,
    /// Evaluator: a hardware GPU if there is one (`auto`), the GPU path on any adapter
    /// including software ones (`gpu`), or the CPU path (`cpu`).
    #[arg(long, default_value_t = Backend::Auto, value_parser = choice::<Backend>(Backend::NAMES))]
    pub backend: Backend,
    /// Arithmetic of the CPU evaluator.
    #[arg(long, default_value_t = Precision::F64, value_parser = choice::<Precision>(Precision::NAMES))]
    precision: Precision,
    /// Run folder (must not exist or be empty); default
    /// `runs/<cost>-seed<seed>[-<keys>][-cpu|-gpu][-f32][-k]`, named from every key away from
    /// its default and the evaluator flags away from theirs (README, "Outputs").
    #[arg(long)]
    out: Option<PathBuf>,
    /// No progress bar and no summary table.
    #[arg(long, short)]
    quiet: bool,
    /// Also draw the run's figures into `<run folder>/figures` (SVG and PNG).
    #[arg(long)]
    plots: bool,
    /// Print `{"run_folder": ..., "summary": <summary.json>}` on stdout instead of the table and
    /// the `run folder:` line (a script needs no parsing); with `-q`, nothing else is printed.
    #[arg(long)]
    json: bool,
}

impl RunArgs {
    pub fn config(&self) -> anyhow::Result<Config> {
        let mut c = self.source.file()?;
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
        if let Some(v) = self.iterations {
            p.iterations = v;
        }
        if let Some(v) = self.elite_fraction {
            p.elite_fraction = v;
        }
        if let Some(v) = self.optimisation_orbits {
            c.mission.optimisation_orbits = v;
        }
        self.source.apply(&c)
    }
}

/// The progress bar: one tick per CE iteration of every planned sector.
struct Progress {
    bar: Option<ProgressBar>,
    iterations: u64,
    done: u64,
    estimate: Estimate,
    /// CE iterations run in the current sector.
    in_sector: u64,
    total: usize,
}

impl MissionObserver for Progress {
    fn sector_started(&mut self, index: usize, total: usize) {
        (self.in_sector, self.total) = (0, total);
        if let Some(bar) = &self.bar {
            bar.set_length(total as u64 * self.iterations);
            bar.set_message(format!("sector {}/{total}", index + 1));
        }
    }
    fn ce_iteration(&mut self, _record: &CeIteration) {
        self.in_sector += 1;
        match &self.bar {
            Some(bar) => bar.inc(1),
            None => {
                // Counted against the most iterations the sectors can take (CE may stop early,
                // so the estimate is an upper bound).
                let total = self.total as u64 * self.iterations;
                let done = self.done + self.in_sector.min(self.iterations);
                if let Some(line) = self.estimate.line(done as usize, total as usize) {
                    eprintln!("{line} at most");
                }
            }
        }
    }
    fn sector_done(&mut self, _record: &SectorRecord) {
        self.done += self.iterations;
        self.in_sector = 0;
        if let Some(bar) = &self.bar {
            bar.set_position(self.done);
        }
    }
}

/// Upper bounds of a run's work: filter steps per twin, rollouts, steps per rollout
/// (saturating: the largest valid configurations exceed `u64`).
fn work(c: &Config) -> (u64, u64, u64) {
    let (t, m, p) = (&c.timing, &c.mission, &c.planner);
    let per_sector = u64::from(t.boxes) * u64::from(t.steps_per_box);
    let orbits = u64::from(m.recognition_orbits) + u64::from(m.optimisation_orbits);
    let samples = match p.rollout {
        RolloutMode::Sampled => u64::from(p.samples),
        RolloutMode::Expected => 1,
    };
    let rollouts = [
        u64::from(t.sectors),
        u64::from(p.iterations),
        u64::from(p.candidates),
        samples,
    ]
    .into_iter()
    .fold(u64::from(m.optimisation_orbits), u64::saturating_mul);
    (
        orbits * u64::from(t.sectors) * per_sector,
        rollouts,
        per_sector,
    )
}

/// Flops of one visibility test of a landmark in a TUO rollout step (range, azimuth and
/// elevation against the field of view): a rough count, the note needs no more.
const TUO_TEST_FLOPS: f64 = 8.0;

/// A run is large, and says so before the work, from this many flops on (about 20 s or more
/// on one core).
const LARGE_RUN_FLOPS: f64 = 2e11;

/// An upper bound of a run's arithmetic, in flops ([`ceslam::eval::flops`]): the filter's
/// steps (a predict and up to one update per landmark each step, the updates quadratic in the
/// state; the recognition orbits once, the optimisation orbits for each twin) and the
/// rollouts' steps (TCM: the same on the rollout's covariance; TUO: a visibility test of every
/// landmark each step, so it too grows with the map).
fn run_flops(c: &Config) -> f64 {
    use ceslam::eval::flops::{joint_update, predict};
    let (_, rollouts, per) = work(c);
    let t = &c.timing;
    let per_orbit = f64::from(t.sectors) * per as f64;
    let filter_steps = (f64::from(c.mission.recognition_orbits)
        + 2.0 * f64::from(c.mission.optimisation_orbits))
        * per_orbit;
    let landmarks = u64::from(c.landmarks.count);
    let n = 5 + 3 * landmarks;
    let ekf_step = predict(n) as f64 + landmarks as f64 * joint_update(n) as f64;
    let rollout_step = match c.planner.cost {
        CostKind::Tcm => ekf_step,
        CostKind::Tuo => TUO_TEST_FLOPS * landmarks as f64,
    };
    filter_steps * ekf_step + rollouts as f64 * per as f64 * rollout_step
}

/// Whether to say up front how large the run is: no progress bar shows it, and the work is
/// large ([`run_flops`], with either cost: the filter's updates alone make a large map slow).
fn progress_bar_absent_and_large(c: &Config, no_bar: bool) -> bool {
    no_bar && run_flops(c) >= LARGE_RUN_FLOPS
}

fn work_note(c: &Config) -> String {
    let (steps, rollouts, per) = work(c);
    format!(
        "note: a large run: {steps} filter steps per twin with {} landmarks, up to {rollouts} rollouts of {per} steps ({} cost); an estimate of the time left follows the first CE iteration (after the recognition orbits)",
        c.landmarks.count, c.planner.cost
    )
}

/// The error of a run that ended before its folder was written: a stop request or a
/// numerical failure says that nothing was written (the [`ceslam::output::RunFolder`] removes
/// `<dir>.partial` and `<dir>.lock` as the error leaves [`run`]); other errors pass unchanged.
fn unfinished(e: ceslam::Error, dir: &Path) -> anyhow::Error {
    let d = dir.display();
    let what = match &e {
        ceslam::Error::Interrupted { .. } => "the run did not finish",
        ceslam::Error::Numerical(_) => "the run cannot go on",
        _ => return e.into(),
    };
    anyhow::Error::new(e).context(format!(
        "{what}; no run folder was written ({d}.partial and {d}.lock removed)"
    ))
}

pub fn run(args: RunArgs) -> anyhow::Result<()> {
    super::signals::install();
    let config = args.config()?;
    let name = run_name(&config, args.backend, args.precision);
    // Claimed before the work: a target that cannot be written fails now, not after the run.
    let folder = ceslam::output::claim_folder(args.out.as_deref(), &name).with_context(|| {
        match &args.out {
            Some(out) => format!("--out {}", out.display()),
            None => "the run folder cannot be made".to_string(),
        }
    })?;
    let (mut evaluator, fallback) = make_evaluator(args.backend, args.precision, args.threads)?;
    if let (Some(why), false) = (fallback, args.quiet) {
        eprintln!("note: using the CPU path; {why}");
    }
    if let (
        EvaluatorKind::Gpu {
            adapter,
            software: true,
        },
        false,
    ) = (evaluator.kind(), args.quiet)
    {
        eprintln!("{}", software_adapter_note(&adapter, config.planner.cost));
    }
    let show = !args.quiet && std::io::stderr().is_terminal();
    let bar = show.then(|| {
        let bar = ProgressBar::new(0);
        bar.set_style(ProgressStyle::with_template("{spinner} [{elapsed_precise}] {bar:40} {pos}/{len} CE iterations, {msg}, eta {eta}").expect("template"));
        bar
    });
    if progress_bar_absent_and_large(&config, bar.is_none()) {
        eprintln!("{}", work_note(&config));
    }
    let mut progress = Progress {
        bar,
        iterations: u64::from(config.planner.iterations),
        done: 0,
        estimate: Estimate::new("CE iteration"),
        in_sector: 0,
        total: 0,
    };
    let start = Instant::now();
    let report = run_mission(&config, evaluator.as_mut(), &mut progress);
    let wall_s = start.elapsed().as_secs_f64();
    if let Some(bar) = &progress.bar {
        bar.finish_and_clear();
    }
    // A request that came after the last safe point still stops the run before the write.
    let report = report
        .and_then(|r| ceslam::interrupt::check().map(|()| r))
        .map_err(|e| unfinished(e, folder.dir()))?;
    let timing = ceslam::output::Timing::of(&report, wall_s);
    let shown = folder.dir().display().to_string();
    let dir = ceslam::output::write_run(folder, &report, &timing)
        .with_context(|| format!("writing the run folder {shown}"))?;
    for warning in ceslam::output::bound_warnings(&report)
        .into_iter()
        .chain(ceslam::output::consistency_warnings(&report))
    {
        eprintln!("warning: {warning}");
    }
    if args.json {
        let summary = std::fs::read_to_string(dir.join("summary.json"))
            .with_context(|| format!("reading back {}", dir.join("summary.json").display()))?;
        let summary: serde_json::Value = serde_json::from_str(&summary)
            .with_context(|| format!("reading back {}", dir.join("summary.json").display()))?;
        let out =
            serde_json::json!({ "run_folder": dir.display().to_string(), "summary": summary });
        println!("{}", serde_json::to_string_pretty(&out)?);
    } else {
        if !args.quiet {
            print!("{}", ceslam::output::summary_table(&report, &timing));
        }
        // Also with --quiet: scripts find the folder (the default name may carry a suffix) here.
        println!("run folder: {}", dir.display());
    }
    if args.plots {
        let d = dir.display();
        if let Err(e) = ceslam::interrupt::check() {
            return Err(anyhow::Error::new(e).context(format!(
                "the run folder {d} is complete; its figures were not drawn (`ceslam plot {d}` draws them)"
            )));
        }
        ceslam::plot::run_figures(&dir, None).with_context(|| {
            format!(
                "the run folder {d} is complete, but a figure could not be drawn; once the cause is fixed, `ceslam plot {d}` draws them all"
            )
        })?;
    }
    Ok(())
}

/// The line said when the GPU path runs on a software adapter: it runs on the CPU, far slower
/// than the CPU path (ratios measured on the 2-core development machine, docs/PERFORMANCE.md).
fn software_adapter_note(adapter: &str, cost: ceslam::config::CostKind) -> String {
    let times = match cost {
        ceslam::config::CostKind::Tcm => SOFTWARE_TCM_TIMES,
        ceslam::config::CostKind::Tuo => SOFTWARE_TUO_TIMES,
    };
    format!(
        "note: the GPU adapter `{adapter}` is a software one (it runs on the CPU): expect about \
         {times}x the CPU path's time for this cost (`--backend cpu`, or `auto` without a \
         hardware GPU, runs the CPU path)"
    )
}

/// How many times the CPU path's time a TCM mission takes on lavapipe: 53x (269 s against 5.1 s,
/// 40 candidates, 2 iterations) and 80x (450 s against 5.6 s, 100 candidates, 3 iterations).
const SOFTWARE_TCM_TIMES: &str = "50-80";
/// The same for TUO: 3.1x (4.5 s against 1.45 s, 40 candidates, 2 iterations).
const SOFTWARE_TUO_TIMES: &str = "3";

/// The default run-folder name: [`ceslam::output::default_run_name`] of the configuration, then
/// the evaluator where it is not the default (`-gpu`, `-cpu`, `-f32`), so that runs that differ
/// only in `--backend` or `--precision` are told apart by name.
fn run_name(config: &Config, backend: Backend, precision: Precision) -> String {
    let mut name = ceslam::output::default_run_name(config);
    if backend != Backend::Auto {
        name.push_str(&format!("-{backend}"));
    }
    if precision != Precision::F64 {
        name.push_str(&format!("-{precision}"));
    }
    name
}
