//! `marvel._native`: the compiled half of marvel's Python package. It calls the library's own
//! entries (`jobs::verify::run`, `jobs::rollout::run`, `learn::train`, `learn::marvel_loop`,
//! `env::MujocoEnv`) and converts their results to Python objects; nothing here computes a
//! result a second way. The Python half (`python/marvel/`) adds the gymnasium classes on top.
//!
//! Every call that can take long runs on a worker thread with the GIL released
//! ([`calls::run_detached`]): the calling thread waits for it, watching for Ctrl-C, and
//! errors (marvel's, and panics) come back as Python exceptions ([`errors`]).

mod calls;
mod envs;
mod errors;
mod jobs;

use pyo3::prelude::*;

/// The module `marvel._native`.
#[pymodule]
fn _native(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    m.add_function(wrap_pyfunction!(jobs::verify, m)?)?;
    m.add_function(wrap_pyfunction!(jobs::rollout, m)?)?;
    m.add_function(wrap_pyfunction!(jobs::train, m)?)?;
    m.add_function(wrap_pyfunction!(envs::tasks, m)?)?;
    m.add_function(wrap_pyfunction!(envs::physics_steps, m)?)?;
    m.add_class::<jobs::Certificate>()?;
    m.add_class::<envs::NativeEnv>()?;
    m.add_class::<envs::NativeVectorEnv>()?;
    m.add_class::<envs::EnvRenderer>()?;
    Ok(())
}
