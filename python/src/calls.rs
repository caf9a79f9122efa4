//! Running a long marvel call from Python: on a worker thread, with the GIL released, while the
//! calling thread watches for Ctrl-C.
//!
//! Python handles SIGINT by setting a flag that only the interpreter's main thread acts on, and
//! only when it runs Python code. So the caller waits for the worker in slices of
//! [`POLL`], takes the GIL between slices and asks Python whether a signal came
//! (`Python::check_signals`). When one did, the call's `stop` flag is set (training stops after
//! the current iteration, as `marvel train` does on Ctrl-C, leaving a resumable directory), the
//! worker is waited for, and the `KeyboardInterrupt` is raised. Calls with no stopping point of
//! their own (verify, rollout) finish first, then raise it.

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::mpsc;
use std::time::Duration;

use pyo3::exceptions::PyRuntimeError;
use pyo3::prelude::*;

/// How long the caller waits for the worker between two looks for a signal.
const POLL: Duration = Duration::from_millis(100);

/// Runs `work(stop)` on a worker thread with the GIL released; marvel's errors and panics come
/// back as Python exceptions, a Ctrl-C as `KeyboardInterrupt` once the worker has returned.
pub fn run_detached<T, F>(py: Python<'_>, work: F) -> PyResult<T>
where
    T: Send,
    F: FnOnce(&AtomicBool) -> anyhow::Result<T> + Send,
{
    let stop = AtomicBool::new(false);
    let (tx, mut rx) = mpsc::channel();
    std::thread::scope(|scope| {
        let stop = &stop;
        scope.spawn(move || {
            let result = catch_unwind(AssertUnwindSafe(|| work(stop)));
            // The receiver lives until this thread is joined (the end of the scope).
            let _ = tx.send(result);
        });
        let mut interrupt: Option<PyErr> = None;
        let outcome = loop {
            let (received, back) = py.allow_threads(move || (rx.recv_timeout(POLL), rx));
            rx = back;
            match received {
                Ok(outcome) => break outcome,
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    break Err(Box::new("the worker thread ended without a result"))
                }
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if interrupt.is_none() {
                        if let Err(e) = py.check_signals() {
                            stop.store(true, Ordering::SeqCst);
                            interrupt = Some(e);
                        }
                    }
                }
            }
        };
        let value = match outcome {
            Ok(Ok(value)) => value,
            Ok(Err(e)) => return Err(interrupt.unwrap_or_else(|| crate::errors::to_py(e))),
            Err(panic) => {
                let what = panic
                    .downcast_ref::<&str>()
                    .map(|s| s.to_string())
                    .or_else(|| panic.downcast_ref::<String>().cloned())
                    .unwrap_or_else(|| "unknown cause".to_string());
                return Err(PyRuntimeError::new_err(format!(
                    "marvel failed internally (a bug; please report it): {what}"
                )));
            }
        };
        match interrupt {
            Some(e) => Err(e),
            None => Ok(value),
        }
    })
}
