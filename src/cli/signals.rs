//! Stopping a long run cleanly on SIGINT (Ctrl-C), SIGTERM (`kill`, a batch system's time
//! limit) and SIGHUP (the terminal closed): the first such signal sets a flag the training loops
//! read after each iteration, so the run ends with its state written and can be resumed. The
//! handler is installed with `SA_RESETHAND`, so a second signal of the same kind ends marvel at
//! once with the default action (the atomic writes keep the run directory readable then too).

use std::sync::atomic::{AtomicBool, AtomicI32, Ordering};
use std::sync::Once;

/// Set by the first stopping signal.
static STOP: AtomicBool = AtomicBool::new(false);
/// The number of the signal that set [`STOP`] (0: none).
static RECEIVED: AtomicI32 = AtomicI32::new(0);

extern "C" fn on_signal(signal: libc::c_int) {
    // Only atomic stores: async-signal-safe.
    RECEIVED.store(signal, Ordering::SeqCst);
    STOP.store(true, Ordering::SeqCst);
}

/// The signals that stop a run after its current iteration.
pub const STOPPING: [libc::c_int; 3] = [libc::SIGINT, libc::SIGTERM, libc::SIGHUP];

/// Installs the handler (once per process) and returns the flag it sets.
pub fn stop_flag() -> &'static AtomicBool {
    static INSTALL: Once = Once::new();
    INSTALL.call_once(|| {
        for signal in STOPPING {
            // SAFETY: a zeroed sigaction with a handler that only stores to atomics; the
            // handler function lives for the whole program.
            unsafe {
                let mut action: libc::sigaction = std::mem::zeroed();
                action.sa_sigaction = on_signal as extern "C" fn(libc::c_int) as usize;
                action.sa_flags = libc::SA_RESETHAND | libc::SA_RESTART;
                libc::sigemptyset(&mut action.sa_mask);
                // Without a handler the signal ends the process, which the atomic writes
                // also survive.
                let _ = libc::sigaction(signal, &action, std::ptr::null_mut());
            }
        }
    });
    &STOP
}

/// The signal that stopped the run, if one did.
pub fn received() -> Option<libc::c_int> {
    match RECEIVED.load(Ordering::SeqCst) {
        0 => None,
        s => Some(s),
    }
}

/// The exit status of a run stopped by `signal`: 128 + its number, as a shell reports a
/// process the signal ended (130 SIGINT, 129 SIGHUP, 143 SIGTERM).
pub fn exit_code(signal: libc::c_int) -> u8 {
    u8::try_from(128 + signal).unwrap_or(1)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn exit_codes_are_128_plus_the_signal() {
        assert_eq!(exit_code(libc::SIGINT), 130);
        assert_eq!(exit_code(libc::SIGHUP), 129);
        assert_eq!(exit_code(libc::SIGTERM), 143);
    }
}
