//! marvel's errors as Python exceptions: a missing file is `FileNotFoundError`, a bad input
//! (a file's content, a name, a shape, an option) is `ValueError`, anything else
//! `RuntimeError`. The message is marvel's own, with its causes, so it names the file and field.

use pyo3::exceptions::{PyFileNotFoundError, PyRuntimeError, PyValueError};
use pyo3::PyErr;

use marvel::benchmark::mujoco::MujocoBenchmarkError;
use marvel::benchmark::BenchmarkError;
use marvel::env::EnvError;
use marvel::learn::run_dir::RunDirError;
use marvel::learn::unknown::UnknownError;
use marvel::policy::PolicyError;

/// The message with every cause not already part of it (as the command line prints it).
fn message(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.contains(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

fn is_not_found(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        if let Some(io) = c.downcast_ref::<std::io::Error>() {
            return io.kind() == std::io::ErrorKind::NotFound;
        }
        if let Some(BenchmarkError::Read(_, io)) = c.downcast_ref::<BenchmarkError>() {
            return io.kind() == std::io::ErrorKind::NotFound;
        }
        false
    })
}

fn is_bad_input(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.is::<PolicyError>()
            || c.is::<BenchmarkError>()
            || c.is::<MujocoBenchmarkError>()
            || c.is::<UnknownError>()
            || c.is::<RunDirError>()
            || matches!(
                c.downcast_ref::<EnvError>(),
                Some(
                    EnvError::UnknownTask { .. }
                        | EnvError::ModelMismatch { .. }
                        | EnvError::ActionShape { .. }
                        | EnvError::StartOutsideS0 { .. }
                )
            )
    })
}

/// The Python exception of a marvel error.
pub fn to_py(e: anyhow::Error) -> PyErr {
    let text = message(&e);
    if is_not_found(&e) {
        PyFileNotFoundError::new_err(text)
    } else if is_bad_input(&e) || text.contains("must be at least") {
        PyValueError::new_err(text)
    } else {
        PyRuntimeError::new_err(text)
    }
}

/// A failed argument check, as `ValueError`.
pub fn value_error(text: impl Into<String>) -> PyErr {
    PyValueError::new_err(text.into())
}
