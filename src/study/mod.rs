//! Studies: many seeded runs over a grid of settings, one results store (`docs/STUDIES.md`).
//!
//! [`spec`] parses the spec and expands its grid; [`runs`] runs one mission or one sector plan
//! and gives its metrics; [`store`] is the crash-safe store (append-only `runs.csv`, resume,
//! shards, merge, `aggregate.csv`); [`stats`] the per-grid-point statistics. [`run_study`]
//! runs a store's pending runs on worker threads, each with an evaluator built once.
//!
//! A run's metrics depend only on its configuration and seed (the library's evaluators are
//! deterministic for any thread count), so the order runs finish in, the number of workers and
//! the sharding change nothing but the wall time.

pub mod compare;
pub mod paired;
pub mod runs;
pub mod signed_rank;
pub mod spec;
pub mod stats;
pub mod store;

use std::path::Path;
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::sync::mpsc;

pub use spec::{StudyKind, StudySpec};
pub use store::{merge, verify_store, Integrity, MergeReport, Shard, Store, StoreData};

use crate::error::Result;
use crate::eval::backend::{make_evaluator, Backend};
use crate::eval::gather::Gather;
use crate::eval::Evaluator;
use runs::RunResult;

/// How a study process runs.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct StudyOptions {
    /// The part of the grid this process runs (`None`: all of it).
    pub shard: Option<Shard>,
    /// Continue the store in the output folder instead of refusing it.
    pub resume: bool,
    /// Runs at a time (0: one per core with the CPU backend; on a GPU up to [`GPU_JOBS`],
    /// whose batches are scored together; 1 for `auto` without a GPU).
    pub jobs: usize,
    /// CPU threads per run's evaluator (0: cores / jobs).
    pub threads: usize,
}

/// Progress of a study; every hook defaults to nothing.
pub trait StudyObserver {
    /// The runs start: `pending` to run, `done` already in the store, `part` in all.
    fn started(&mut self, _pending: usize, _done: usize, _part: usize) {}
    /// A run finished and was written.
    fn run_done(&mut self, _result: &RunResult) {}
    /// A remark for the user (e.g. the CPU fallback of `--backend auto`).
    fn note(&mut self, _message: &str) {}
}

impl StudyObserver for () {}

/// What [`run_study`] did.
#[derive(Clone, Debug, PartialEq)]
pub struct StudyOutcome {
    /// Runs this process ran.
    pub ran: usize,
    /// Runs the store holds now.
    pub done: usize,
    /// Runs the store is meant to hold (its shard of the grid).
    pub part: usize,
    /// Whether the store is complete (then `aggregate.csv` was written).
    pub complete: bool,
}

enum Message {
    Note(String),
    Done(Result<RunResult>),
}

/// Runs at a time on a GPU by default: their CE batches are scored together, one dispatch per
/// kernel layout ([`Gather`]), so a study of many seeds fills a large device.
pub const GPU_JOBS: usize = 32;

/// The number of workers and evaluator threads for `options`.
pub fn workers(backend: Backend, options: &StudyOptions, pending: usize) -> (usize, usize) {
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let jobs = match (options.jobs, backend) {
        (0, Backend::Cpu) => cores,
        (0, _) => 1,
        (j, _) => j,
    }
    .clamp(1, pending.max(1));
    let threads = match options.threads {
        0 => (cores / jobs).max(1),
        t => t,
    };
    (jobs, threads)
}

/// Writes the finished runs of `messages` to `store` as they come, until the workers are done;
/// returns the runs written and the first error. A failed run or a stop request sets `stop`
/// (no new run starts) but the runs that finish afterwards are still written, so a resumed
/// study does not redo them; only a failure of the store itself ends the writing.
fn collect(
    messages: impl IntoIterator<Item = Message>,
    spec: &StudySpec,
    store: &mut Store,
    observer: &mut dyn StudyObserver,
    stop: &AtomicBool,
) -> (usize, Option<crate::Error>) {
    let mut ran = 0;
    let mut first_error = None;
    let mut store_failed = false;
    for message in messages {
        match message {
            Message::Note(n) => observer.note(&n),
            Message::Done(Ok(r)) if !store_failed => match store.append(spec, &r) {
                Ok(()) => {
                    ran += 1;
                    observer.run_done(&r);
                }
                Err(e) => {
                    stop.store(true, Ordering::Relaxed);
                    store_failed = true;
                    first_error.get_or_insert(e);
                }
            },
            Message::Done(Ok(_)) => {}
            Message::Done(Err(e)) => {
                stop.store(true, Ordering::Relaxed);
                first_error.get_or_insert(e);
            }
        }
    }
    (ran, first_error)
}

/// Runs the pending runs of the store at `dir` for `spec` (making the store if needed), then,
/// once the store is complete, sorts it and writes `aggregate.csv`. A failed run stops the
/// study after the runs in flight, which are still written; finished runs stay in the store.
/// A stop request ([`crate::interrupt`]) stops every run at its next safe point and returns
/// [`crate::Error::Interrupted`]: the store keeps the runs written before it, and a resumed
/// study runs the rest.
pub fn run_study(
    spec: &StudySpec,
    dir: &Path,
    options: &StudyOptions,
    observer: &mut dyn StudyObserver,
) -> Result<StudyOutcome> {
    let mut store = Store::open(dir, spec, options.shard, options.resume)?;
    if let Some(note) = store.integrity().note(dir) {
        observer.note(&note);
    }
    let pending = store.pending();
    let part = pending.len() + store.done();
    observer.started(pending.len(), store.done(), part);
    let (mut jobs, threads) = workers(spec.backend, options, pending.len());
    // On a GPU the runs share one evaluator and their batches are scored together; without
    // one (`auto`), every worker builds its own CPU evaluator.
    let mut backend = spec.backend;
    let mut gather = None;
    if backend != Backend::Cpu && !pending.is_empty() {
        let (evaluator, note) = make_evaluator(backend, spec.precision, threads)?;
        match note {
            None => {
                if options.jobs == 0 {
                    jobs = pending.len().min(GPU_JOBS);
                }
                observer.note(&format!(
                    "{jobs} runs at a time share {}; their batches are scored together",
                    evaluator.describe()
                ));
                gather = Some(Gather::new(evaluator, jobs));
            }
            Some(why) => {
                observer.note(&format!("no hardware GPU ({why}); using the CPU path"));
                backend = Backend::Cpu;
            }
        }
    }
    let next = AtomicUsize::new(0);
    let stop = AtomicBool::new(false);
    let mut first_error = None;
    let mut ran = 0;
    if !pending.is_empty() {
        let (tx, rx) = mpsc::channel::<Message>();
        std::thread::scope(|scope| {
            for worker in 0..jobs {
                let tx = tx.clone();
                let (pending, next, stop) = (&pending, &next, &stop);
                let client = gather.as_ref().map(|g| g.client());
                scope.spawn(move || {
                    let mut evaluator: Box<dyn Evaluator + Send> = match client {
                        Some(c) => Box::new(c),
                        None => match make_evaluator(backend, spec.precision, threads) {
                            Ok((e, note)) => {
                                if let (Some(why), 0) = (note, worker) {
                                    let _ = tx.send(Message::Note(format!(
                                        "no hardware GPU ({why}); using the CPU path"
                                    )));
                                }
                                e
                            }
                            Err(e) => {
                                let _ = tx.send(Message::Done(Err(e)));
                                return;
                            }
                        },
                    };
                    while !stop.load(Ordering::Relaxed) {
                        // Between runs: a stop request takes no new run (the runs in flight
                        // stop at their own next safe point).
                        if let Err(e) = crate::interrupt::check() {
                            let _ = tx.send(Message::Done(Err(e)));
                            break;
                        }
                        let i = next.fetch_add(1, Ordering::Relaxed);
                        let Some(&id) = pending.get(i) else { break };
                        let (g, seed) = spec.run_of(id);
                        let result = spec.config(g, seed).and_then(|c| {
                            runs::execute(
                                spec.kind,
                                spec.planned_sector(&c),
                                id,
                                &c,
                                evaluator.as_mut(),
                            )
                        });
                        if tx.send(Message::Done(result)).is_err() {
                            break;
                        }
                    }
                });
            }
            drop(tx);
            (ran, first_error) = collect(rx, spec, &mut store, observer, &stop);
        });
    }
    if let Some(e) = first_error {
        return Err(e);
    }
    let complete = store.finish()?;
    Ok(StudyOutcome {
        ran,
        done: store.done(),
        part,
        complete,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    fn result(spec: &StudySpec, id: u64) -> RunResult {
        RunResult {
            id,
            metrics: vec![0.5; runs::metric_names(spec.kind).len()],
            history: Vec::new(),
            costs: Vec::new(),
            distribution: Vec::new(),
            wall_s: 1.0,
        }
    }

    /// A run that fails while others are in flight stops the study, but the runs that finish
    /// after it are written: a resumed study has only the failed run left to do.
    #[test]
    fn runs_finished_after_a_failure_are_kept() {
        let dir = std::env::temp_dir().join(format!("ceslam-collect-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        let spec = StudySpec::parse("kind = \"mission\"\nseeds = 3\n", Path::new("t.toml"))
            .expect("the spec parses");
        let mut store = Store::open(&dir, &spec, None, false).expect("the store opens");
        let stop = AtomicBool::new(false);
        let messages = vec![
            Message::Done(Ok(result(&spec, 0))),
            Message::Done(Err(crate::Error::Numerical("run 1 failed".into()))),
            Message::Note("a note".into()),
            Message::Done(Ok(result(&spec, 2))),
        ];
        let (ran, error) = collect(messages, &spec, &mut store, &mut (), &stop);
        assert_eq!(ran, 2);
        assert!(matches!(error, Some(crate::Error::Numerical(_))));
        assert!(stop.load(Ordering::Relaxed));
        drop(store);
        let resumed = Store::open(&dir, &spec, None, true).expect("the store resumes");
        assert_eq!(resumed.done(), 2);
        assert_eq!(resumed.pending(), vec![1]);
        drop(resumed);
        let _ = std::fs::remove_dir_all(&dir);
    }
}
