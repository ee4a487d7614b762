//! A request to stop, raised from outside the computation (a signal handler in the binary, the
//! Python binding's Ctrl-C) and honoured at the next safe point.
//!
//! The request is one process-wide flag: the work checks it with [`check`] where stopping loses
//! nothing (between CE iterations, between sectors, between a study's runs) and returns
//! [`Error::Interrupted`] from there; whoever started the work removes what was half written and
//! calls [`clear`] before the next call. The flag holds the signal number (2 for SIGINT, 15 for
//! SIGTERM), so that the binary can exit with `128 + signal` as shells expect.

use std::sync::atomic::{AtomicI32, Ordering};

use crate::error::{Error, Result};

/// 0: no request; otherwise the signal number of the request.
static REQUESTED: AtomicI32 = AtomicI32::new(0);

/// SIGINT, the number [`request`] takes for Ctrl-C.
pub const SIGINT: i32 = 2;
/// SIGTERM.
pub const SIGTERM: i32 = 15;

/// Asks the running work to stop at its next safe point. Safe to call from a signal handler
/// (one atomic store). `signal` must be positive; the first request is kept.
pub fn request(signal: i32) {
    let signal = signal.max(1);
    let _ = REQUESTED.compare_exchange(0, signal, Ordering::SeqCst, Ordering::SeqCst);
}

/// The signal number of the pending request, if there is one.
pub fn requested() -> Option<i32> {
    match REQUESTED.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// [`Error::Interrupted`] when a request is pending; called at every safe point.
pub fn check() -> Result<()> {
    match requested() {
        None => Ok(()),
        Some(signal) => Err(Error::Interrupted { signal }),
    }
}

/// Forgets a pending request (after the interrupted work has been cleaned up).
pub fn clear() {
    REQUESTED.store(0, Ordering::SeqCst);
}
