//! [`Gather`]: one evaluator shared by the runs of a study, each in its own thread, so that
//! their batches are scored together ([`Evaluator::evaluate_many`]: one dispatch per kernel
//! layout on the GPU) instead of one small batch at a time.
//!
//! Every run holds a [`GatherClient`]. A client's evaluation waits until every client still
//! running has an evaluation waiting (or has finished); the thread that completes that set
//! scores all waiting requests in one call and hands each client its costs. A request's costs
//! are the bits it gets alone (the evaluators guarantee it), so a study's results do not
//! depend on which runs happened to be scored together.

use std::sync::{Arc, Condvar, Mutex, MutexGuard};

use super::{Evaluator, EvaluatorKind, Paths, Request, SectorProblem};
use crate::error::{Error, Result};

/// One waiting request, owning what the scoring thread needs.
struct Entry {
    ticket: u64,
    problem: Arc<SectorProblem>,
    iteration: u32,
    paths: Paths,
    candidates: Vec<f64>,
    costs: Vec<f64>,
}

struct State {
    evaluator: Box<dyn Evaluator + Send>,
    /// Clients not yet dropped.
    active: usize,
    /// Clients with an evaluation waiting to be scored.
    waiting: usize,
    pending: Vec<Entry>,
    /// Scored entries (or the error of their call), by ticket, until their client takes them.
    done: Vec<(u64, Result<Vec<f64>>)>,
    next_ticket: u64,
    /// Calls of `evaluate_many` so far, and the requests they held (for tests and logs).
    calls: u64,
    requests: u64,
}

/// The shared evaluator (see the module docs).
pub struct Gather {
    state: Mutex<State>,
    wake: Condvar,
    describe: String,
    kind: EvaluatorKind,
}

impl Gather {
    /// Shares `evaluator` among `clients` clients, which [`Gather::client`] hands out.
    pub fn new(evaluator: Box<dyn Evaluator + Send>, clients: usize) -> Arc<Self> {
        let describe = evaluator.describe();
        let kind = evaluator.kind();
        Arc::new(Gather {
            state: Mutex::new(State {
                evaluator,
                active: clients,
                waiting: 0,
                pending: Vec::new(),
                done: Vec::new(),
                next_ticket: 0,
                calls: 0,
                requests: 0,
            }),
            wake: Condvar::new(),
            describe,
            kind,
        })
    }

    /// One of the clients counted in [`Gather::new`]. Each must be dropped once its run ends
    /// (or it fails), so that the others stop waiting for it.
    pub fn client(self: &Arc<Self>) -> GatherClient {
        GatherClient {
            gather: Arc::clone(self),
            problem: None,
        }
    }

    /// `(calls of evaluate_many, requests scored)` so far.
    pub fn calls(&self) -> (u64, u64) {
        let s = self.lock();
        (s.calls, s.requests)
    }

    fn lock(&self) -> MutexGuard<'_, State> {
        // A panic in a scoring thread poisons the lock; the state is still consistent enough
        // to let the other clients leave (they see their entries unanswered and fail).
        self.state.lock().unwrap_or_else(|p| p.into_inner())
    }

    /// Scores every pending entry if every active client is waiting. Called with the lock.
    fn score_if_complete<'a>(&'a self, mut s: MutexGuard<'a, State>) -> MutexGuard<'a, State> {
        if s.waiting == 0 || s.waiting < s.active || s.pending.is_empty() {
            return s;
        }
        let mut batch = std::mem::take(&mut s.pending);
        // Every waiting client has its entries in this batch: once answered, none waits.
        s.waiting = 0;
        s.calls += 1;
        s.requests += batch.len() as u64;
        let result = {
            let mut requests: Vec<Request<'_>> = batch
                .iter_mut()
                .map(|e| Request {
                    problem: &e.problem,
                    iteration: e.iteration,
                    paths: e.paths,
                    candidates: &e.candidates,
                    costs: &mut e.costs,
                })
                .collect();
            s.evaluator.evaluate_many(&mut requests)
        };
        match result {
            Ok(()) => {
                for e in batch {
                    s.done.push((e.ticket, Ok(e.costs)));
                }
            }
            Err(err) => {
                // The first request gets the error itself, the others its whole chain as text
                // (one "GPU: " in front).
                let report = err.report();
                let message = report.strip_prefix("GPU: ").unwrap_or(&report).to_string();
                let mut first = Some(err);
                for e in batch {
                    let err = first.take().unwrap_or_else(|| Error::Gpu(message.clone()));
                    s.done.push((e.ticket, Err(err)));
                }
            }
        }
        self.wake.notify_all();
        s
    }
}

/// A run's handle on a [`Gather`]: an [`Evaluator`] whose evaluations are scored together with
/// the other clients'.
pub struct GatherClient {
    gather: Arc<Gather>,
    /// The last sector problem seen, shared with the scoring thread (cloned once per sector).
    problem: Option<Arc<SectorProblem>>,
}

impl GatherClient {
    fn shared(&mut self, problem: &SectorProblem) -> Arc<SectorProblem> {
        match &self.problem {
            Some(p) if p.id() == problem.id() => Arc::clone(p),
            _ => {
                let p = Arc::new(problem.clone());
                self.problem = Some(Arc::clone(&p));
                p
            }
        }
    }
}

impl Evaluator for GatherClient {
    fn describe(&self) -> String {
        format!(
            "{} (batches of concurrent runs scored together)",
            self.gather.describe
        )
    }

    fn kind(&self) -> EvaluatorKind {
        self.gather.kind.clone()
    }

    fn evaluate_many(&mut self, requests: &mut [Request<'_>]) -> Result<()> {
        if requests.is_empty() {
            return Ok(());
        }
        let entries: Vec<Entry> = requests
            .iter()
            .map(|r| Entry {
                ticket: 0,
                problem: self.shared(r.problem),
                iteration: r.iteration,
                paths: r.paths,
                candidates: r.candidates.to_vec(),
                costs: vec![0.0; r.costs.len()],
            })
            .collect();
        let gather = Arc::clone(&self.gather);
        let mut s = gather.lock();
        let first = s.next_ticket;
        s.next_ticket += entries.len() as u64;
        for (i, mut e) in entries.into_iter().enumerate() {
            e.ticket = first + i as u64;
            s.pending.push(e);
        }
        s.waiting += 1;
        s = gather.score_if_complete(s);
        let tickets = first..first + requests.len() as u64;
        while !s.done.iter().any(|(t, _)| tickets.contains(t)) {
            s = gather.wake.wait(s).unwrap_or_else(|p| p.into_inner());
        }
        let mut outcome = Ok(());
        for (i, r) in requests.iter_mut().enumerate() {
            let ticket = first + i as u64;
            let at = s
                .done
                .iter()
                .position(|(t, _)| *t == ticket)
                .expect("a call scores all its client's entries together");
            match s.done.swap_remove(at).1 {
                Ok(c) => r.costs.copy_from_slice(&c),
                Err(e) => {
                    if outcome.is_ok() {
                        outcome = Err(e);
                    }
                }
            }
        }
        outcome
    }
}

impl Drop for GatherClient {
    fn drop(&mut self) {
        let gather = Arc::clone(&self.gather);
        let mut s = gather.lock();
        s.active -= 1;
        // The others may now all be waiting: score them here.
        drop(gather.score_if_complete(s));
    }
}
