//! SIGINT and SIGTERM as a request to stop: the long offline commands (`ppt run`, `ppt track`)
//! check [`received`] between messages, stop reading, commit what they have (the open dataset
//! shard, the bag's summary and `metadata.yaml`) and exit 130 or 143 (128 + the signal), as a
//! shell expects. A second signal ends the process at once.

use std::sync::atomic::{AtomicI32, Ordering};

/// The first signal received, 0 before any.
static SIGNAL: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(signal: libc::c_int) {
    // Async-signal-safe only: an atomic store and signal(2).
    SIGNAL.store(signal, Ordering::SeqCst);
    // SAFETY: restoring the default disposition is async-signal-safe and touches no memory.
    unsafe {
        libc::signal(signal, libc::SIG_DFL);
    }
}

/// Installs the handlers for SIGINT and SIGTERM.
pub fn install() {
    for signal in [libc::SIGINT, libc::SIGTERM] {
        // SAFETY: the handler only stores to an atomic and resets its disposition.
        unsafe {
            libc::signal(signal, on_signal as *const () as libc::sighandler_t);
        }
    }
}

/// The signal that asked the command to stop, if one did.
pub fn received() -> Option<Interrupted> {
    match SIGNAL.load(Ordering::SeqCst) {
        0 => None,
        s => Some(Interrupted(s)),
    }
}

/// The error a command returns after stopping on a signal, once everything it had is
/// committed; the binary exits with 128 + the signal.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
#[error("stopped by {} after committing what was done", signal_name(*.0))]
pub struct Interrupted(pub i32);

impl Interrupted {
    /// The exit status: 128 + the signal (130 for SIGINT, 143 for SIGTERM).
    pub fn exit_code(self) -> u8 {
        u8::try_from(128 + self.0).unwrap_or(1)
    }
}

fn signal_name(signal: i32) -> &'static str {
    match signal {
        libc::SIGINT => "SIGINT",
        libc::SIGTERM => "SIGTERM",
        _ => "a signal",
    }
}
