//! SIGINT and SIGTERM for the commands that stop cleanly (`run`, `study`): the first signal
//! becomes a stop request ([`ceslam::interrupt::request`]) that the work honours at its next
//! safe point, and the handler is reset to the default, so that a second signal ends the
//! process at once.

/// The handler: one atomic store, which is safe in a signal handler.
#[cfg(unix)]
extern "C" fn on_signal(signal: libc::c_int) {
    ceslam::interrupt::request(signal);
}

/// Installs the handler for SIGINT and SIGTERM. A signal that cannot be caught keeps its
/// default action (the process ends at once), which is what it did before.
#[cfg(unix)]
pub fn install() {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: `action` is fully initialised (zeroed, then the handler, an empty mask and
        // the flags set), the handler only does an atomic store, and `sigaction` is given
        // valid pointers (a null old action is allowed).
        unsafe {
            let mut action: libc::sigaction = std::mem::zeroed();
            action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as libc::sighandler_t;
            libc::sigemptyset(&mut action.sa_mask);
            // SA_RESETHAND: the second signal gets the default action (the process ends);
            // SA_RESTART: system calls the signal interrupts resume instead of failing.
            action.sa_flags = libc::SA_RESETHAND | libc::SA_RESTART;
            libc::sigaction(signal, &action, std::ptr::null_mut());
        }
    }
}

/// Without Unix signals (Windows) Ctrl-C keeps its default action.
#[cfg(not(unix))]
pub fn install() {}

/// The signal's name, for messages.
pub fn name(signal: i32) -> &'static str {
    match signal {
        ceslam::interrupt::SIGINT => "SIGINT",
        ceslam::interrupt::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}
