//! Long calls: the work on a worker thread with the GIL released, the calling thread polling
//! for signals, so that other Python threads run and Ctrl-C stops the work.
//!
//! On a signal (`KeyboardInterrupt` from `check_signals`) the library is asked to stop
//! ([`ceslam::interrupt::request`]); the worker returns at its next safe point, its half-written
//! output is removed by the library's own guards (a run folder's `.partial`), the request is
//! cleared and the `KeyboardInterrupt` is raised.

use std::sync::mpsc::{self, RecvTimeoutError};
use std::sync::Mutex;
use std::time::Duration;

use pyo3::exceptions::{PyKeyboardInterrupt, PyRuntimeError};
use pyo3::prelude::*;

use crate::errors::to_py;

/// How often the calling thread looks for a signal while the work runs.
const POLL: Duration = Duration::from_millis(50);

/// Runs `work` on a worker thread without the GIL and returns its result; a signal while it
/// runs stops it and raises the signal's exception (`KeyboardInterrupt` for Ctrl-C), whether
/// the work stopped early or finished. A stop request left pending by an earlier call is
/// cleared first, so it does not stop this one.
pub(crate) fn interruptible<T, F>(py: Python<'_>, work: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce() -> ceslam::Result<T> + Send,
{
    ceslam::interrupt::clear();
    let (done_tx, done_rx) = mpsc::channel::<()>();
    // Behind a mutex so that the waiting closure, which runs without the GIL, may borrow it.
    let done_rx = Mutex::new(done_rx);
    let (joined, signal) = std::thread::scope(|s| {
        let handle = s.spawn(move || {
            let result = work();
            let _ = done_tx.send(());
            result
        });
        let mut signal: Option<PyErr> = None;
        loop {
            // Disconnected: the worker ended without sending (it panicked).
            let finished = py.detach(|| {
                let rx = done_rx.lock().unwrap_or_else(|e| e.into_inner());
                !matches!(rx.recv_timeout(POLL), Err(RecvTimeoutError::Timeout))
            });
            if finished {
                break;
            }
            if signal.is_none() {
                if let Err(e) = py.check_signals() {
                    ceslam::interrupt::request(ceslam::interrupt::SIGINT);
                    signal = Some(e);
                }
            }
        }
        // A signal that came in the last moments of the work is raised now, not in whatever
        // Python code runs next.
        if signal.is_none() {
            if let Err(e) = py.check_signals() {
                signal = Some(e);
            }
        }
        (handle.join(), signal)
    });
    let stopped = matches!(joined, Ok(Err(ceslam::Error::Interrupted { .. })));
    if signal.is_some() || stopped {
        ceslam::interrupt::clear();
    }
    match (joined, signal) {
        (Err(_), _) => Err(PyRuntimeError::new_err(
            "ceslam: the work panicked (a bug; the message is on stderr)",
        )),
        (Ok(_), Some(e)) => Err(e),
        (Ok(Err(ceslam::Error::Interrupted { .. })), None) => {
            Err(PyKeyboardInterrupt::new_err("interrupted"))
        }
        (Ok(r), None) => r.map_err(to_py),
    }
}
