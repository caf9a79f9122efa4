//! `marvel.verify`, `marvel.rollout` and `marvel.train`: the jobs of `marvel verify`,
//! `marvel rollout` and `marvel train`, called with the same settings types.

use std::path::{Path, PathBuf};

use numpy::{PyArray1, PyArrayMethods};
use pyo3::prelude::*;
use pyo3::types::{PyDict, PyList};

use marvel::jobs::rollout::RolloutJob;
use marvel::jobs::train as train_job;
use marvel::jobs::verify::{VerifyJob, VerifySummary};
use marvel::jobs::NoProgress;
use marvel::learn::run_dir::{Method, RunDir};
use marvel::learn::train::{Outcome, TrainSettings};
use marvel::learn::unknown::TrainBenchmark;
use marvel::policy::PolicyDomain;
use marvel::verify::scope::Time;
use marvel::verify::{VerifyOptions, DEFAULT_ORDER};

use crate::calls::run_detached;
use crate::errors::value_error;

/// A JSON value as the Python object `json.loads` would make of it.
pub fn json_to_py<'py>(py: Python<'py>, value: &serde_json::Value) -> PyResult<Bound<'py, PyAny>> {
    let json = py.import("json")?;
    json.call_method1("loads", (value.to_string(),))
}

/// The verdict of `marvel.verify`: the fields of `marvel verify --json`.
#[pyclass(module = "marvel._native", frozen)]
pub struct Certificate {
    summary: VerifySummary,
}

#[pymethods]
impl Certificate {
    /// The policy is verified (the verdict holds within `scope`).
    #[getter]
    fn verified(&self) -> bool {
        self.summary.verified
    }
    /// The mean abstract safety loss over the parts of S0 (0 when verified; NaN when not a
    /// number).
    #[getter]
    fn loss(&self) -> f64 {
        self.summary.loss
    }
    /// Steps to return into S0 (an inductive benchmark) or to reach φ_reach (reach-avoid), when
    /// verified; `None` otherwise and for a bounded-horizon verdict.
    #[getter]
    fn k(&self) -> Option<usize> {
        match self.summary.scope.as_ref().map(|s| &s.time) {
            Some(Time::Inductive { k }) | Some(Time::ReachAvoid { k }) => Some(*k),
            _ => None,
        }
    }
    /// What the verdict covers (time, model, actions), as a dict; `None` when not verified.
    #[getter]
    fn scope<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let value = serde_json::to_value(self.summary.scope)
            .map_err(|e| value_error(format!("scope: {e}")))?;
        json_to_py(py, &value)
    }
    /// The verdict line: `VERIFIED <scope>`, or `not verified: <reason>`.
    #[getter]
    fn verdict(&self) -> &str {
        &self.summary.verdict
    }
    /// Why the policy is not verified (`None` when verified).
    #[getter]
    fn reason(&self) -> Option<&str> {
        self.summary.reason.as_deref()
    }
    /// The certificate file written (verified, with `out` given), else `None`.
    #[getter]
    fn certificate(&self) -> Option<&str> {
        self.summary.certificate.as_deref()
    }
    /// Every field, as a dict.
    fn to_dict<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        json_to_py(py, &self.json()?)
    }
    /// Every field as the JSON text of `marvel verify --json`.
    fn to_json(&self) -> PyResult<String> {
        Ok(self.json()?.to_string())
    }
    fn __repr__(&self) -> String {
        format!(
            "Certificate({}: {}, {}/{} parts, loss {})",
            self.summary.benchmark,
            self.summary.verdict,
            self.summary.verified_parts,
            self.summary.parts,
            self.summary.loss
        )
    }
}

impl Certificate {
    fn json(&self) -> PyResult<serde_json::Value> {
        serde_json::to_value(&self.summary).map_err(|e| value_error(format!("summary: {e}")))
    }
}

fn parse_domain(domain: &str) -> PyResult<PolicyDomain> {
    match domain {
        "deeppoly" => Ok(PolicyDomain::DeepPoly),
        "deepz" => Ok(PolicyDomain::DeepZ),
        other => Err(value_error(format!(
            "domain: expected \"deeppoly\" or \"deepz\", found {other:?}"
        ))),
    }
}

fn parse_method(method: &str) -> PyResult<Method> {
    match method {
        "marvel" => Ok(Method::Marvel),
        "npg" => Ok(Method::Npg),
        other => Err(value_error(format!(
            "method: expected \"marvel\" or \"npg\", found {other:?}"
        ))),
    }
}

/// Verifies `policy` (a policy JSON file or an ONNX network) on `bench` (a built-in benchmark
/// name or a benchmark file) as `marvel verify` does, and writes the certificate to `out` when
/// it is verified.
#[pyfunction]
#[pyo3(signature = (bench, policy, *, out=None, domain="deeppoly", max_parts=64, order=DEFAULT_ORDER))]
pub fn verify(
    py: Python<'_>,
    bench: &str,
    policy: PathBuf,
    out: Option<PathBuf>,
    domain: &str,
    max_parts: usize,
    order: usize,
) -> PyResult<Certificate> {
    let job = VerifyJob {
        bench: bench.to_string(),
        policy,
        out,
        options: VerifyOptions {
            domain: parse_domain(domain)?,
            order,
            max_parts,
        },
    };
    let summary = run_detached(py, |_| marvel::jobs::verify::run(&job))?;
    Ok(Certificate { summary })
}

/// Reads every dataset and attribute of the rollout log at `path` into `out`.
fn read_log<'py>(py: Python<'py>, path: &Path, out: &Bound<'py, PyDict>) -> PyResult<()> {
    use hdf5::types::{TypeDescriptor, VarLenUnicode};
    let h5 = |e: hdf5::Error| value_error(format!("{}: {e}", path.display()));
    let file = hdf5::File::open(path).map_err(h5)?;
    let attrs = PyDict::new(py);
    for name in file.attr_names().map_err(h5)? {
        let attr = file.attr(&name).map_err(h5)?;
        let value: Bound<'py, PyAny> =
            match attr.dtype().and_then(|t| t.to_descriptor()).map_err(h5)? {
                TypeDescriptor::VarLenUnicode => attr
                    .read_scalar::<VarLenUnicode>()
                    .map_err(h5)?
                    .as_str()
                    .into_pyobject(py)?
                    .into_any(),
                TypeDescriptor::Unsigned(_) => attr
                    .read_scalar::<u64>()
                    .map_err(h5)?
                    .into_pyobject(py)?
                    .into_any(),
                TypeDescriptor::Integer(_) => attr
                    .read_scalar::<i64>()
                    .map_err(h5)?
                    .into_pyobject(py)?
                    .into_any(),
                TypeDescriptor::Float(_) => attr
                    .read_scalar::<f64>()
                    .map_err(h5)?
                    .into_pyobject(py)?
                    .into_any(),
                other => {
                    return Err(value_error(format!(
                        "{}: attribute {name}: unexpected type {other:?}",
                        path.display()
                    )))
                }
            };
        attrs.set_item(name, value)?;
    }
    let columns = PyDict::new(py);
    let units = PyDict::new(py);
    for name in file.member_names().map_err(h5)? {
        let ds = file.dataset(&name).map_err(h5)?;
        let shape = ds.shape();
        let array: Bound<'py, PyAny> = match ds
            .dtype()
            .and_then(|t| t.to_descriptor())
            .map_err(h5)?
        {
            TypeDescriptor::Float(_) => PyArray1::from_vec(py, ds.read_raw::<f64>().map_err(h5)?)
                .reshape(shape)?
                .into_any(),
            TypeDescriptor::Integer(_) => PyArray1::from_vec(py, ds.read_raw::<i64>().map_err(h5)?)
                .reshape(shape)?
                .into_any(),
            TypeDescriptor::Unsigned(_) | TypeDescriptor::Boolean => {
                PyArray1::from_vec(py, ds.read_raw::<u8>().map_err(h5)?)
                    .reshape(shape)?
                    .into_any()
            }
            other => {
                return Err(value_error(format!(
                    "{}: dataset {name}: unexpected type {other:?}",
                    path.display()
                )))
            }
        };
        for (key, into) in [("columns", &columns), ("units", &units)] {
            if ds.attr_names().map_err(h5)?.iter().any(|a| a == key) {
                let list: Vec<String> = ds
                    .attr(key)
                    .and_then(|a| a.read_raw::<VarLenUnicode>())
                    .map_err(h5)?
                    .iter()
                    .map(|s| s.as_str().to_string())
                    .collect();
                into.set_item(&name, PyList::new(py, list)?)?;
            }
        }
        out.set_item(name, array)?;
    }
    out.set_item("attrs", attrs)?;
    out.set_item("columns", columns)?;
    out.set_item("units", units)?;
    Ok(())
}

/// Samples `n` rollouts of `task` as `marvel rollout` does and returns the log's content: a
/// dict with one numpy array per dataset of the HDF5 file (same names, shapes and types),
/// `attrs` (the file's attributes), `columns` and `units` (per dataset, where the file names
/// them). With `out`, the HDF5 file is also kept there.
#[pyfunction]
#[pyo3(signature = (task, n, seed, policy=None, threads=None, *, horizon=None, ignore_termination=false, model=None, out=None))]
#[allow(clippy::too_many_arguments)]
pub fn rollout<'py>(
    py: Python<'py>,
    task: &str,
    n: usize,
    seed: u64,
    policy: Option<PathBuf>,
    threads: Option<usize>,
    horizon: Option<usize>,
    ignore_termination: bool,
    model: Option<PathBuf>,
    out: Option<PathBuf>,
) -> PyResult<Bound<'py, PyDict>> {
    let scratch = tempfile::tempdir()
        .map_err(|e| value_error(format!("cannot create a temporary directory: {e}")))?;
    let path = out.unwrap_or_else(|| scratch.path().join("rollouts.h5"));
    let job = RolloutJob {
        task: task.to_string(),
        policy,
        n,
        horizon,
        seed,
        threads: threads
            .unwrap_or_else(|| std::thread::available_parallelism().map_or(1, |t| t.get())),
        out: path.clone(),
        ignore_termination,
        model,
    };
    run_detached(py, |_| marvel::jobs::rollout::run(&job, &NoProgress))?;
    let dict = PyDict::new(py);
    read_log(py, &path, &dict)?;
    Ok(dict)
}

/// Trains a policy for `bench` in the new run directory `out` (or continues the run in
/// `resume`) as `marvel train` does, and returns the run's `summary.json` as a dict. Ctrl-C
/// stops after the current iteration and raises `KeyboardInterrupt`; the directory is resumable.
#[pyfunction]
#[pyo3(signature = (bench="cartpole", out=None, *, method="marvel", seed=0, iters=None, resume=None))]
pub fn train<'py>(
    py: Python<'py>,
    bench: &str,
    out: Option<PathBuf>,
    method: &str,
    seed: u64,
    iters: Option<usize>,
    resume: Option<PathBuf>,
) -> PyResult<Bound<'py, PyAny>> {
    let method = parse_method(method)?;
    if iters == Some(0) {
        return Err(value_error("iters must be at least 1"));
    }
    let target = match (&out, &resume) {
        (Some(_), Some(_)) => return Err(value_error("give either out (a new run) or resume")),
        (None, None) => {
            return Err(value_error(
                "give out=RUN_DIR for a new run or resume=RUN_DIR",
            ))
        }
        (Some(dir), None) | (None, Some(dir)) => dir.clone(),
    };
    let bench = bench.to_string();
    let summary = run_detached(py, move |stop| {
        let (dir, budget) = match &resume {
            Some(dir) => (RunDir::open(dir)?, iters),
            None => {
                let b = train_job::resolve(&bench)?;
                if let TrainBenchmark::Known(k) = &b {
                    marvel::learn::unknown::check_uniform_width(
                        &marvel::verify::s0_box(k),
                        &k.variables,
                        &bench,
                    )?;
                }
                let s = TrainSettings::for_benchmark(&b, method, seed, iters);
                (train_job::start(&b, &s, &target)?, None)
            }
        };
        let (outcome, _) = train_job::run(&dir, budget, stop, false, &mut |_| {})?;
        if outcome == Outcome::Interrupted {
            anyhow::bail!(
                "interrupted; continue with marvel.train(resume={:?})",
                dir.root.display().to_string()
            );
        }
        Ok(serde_json::to_value(dir.read_summary()?)?)
    })?;
    json_to_py(py, &summary)
}
