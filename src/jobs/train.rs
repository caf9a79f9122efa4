//! The training job: a run of either route in a run directory ([`crate::learn::run_dir`]),
//! started from [`TrainSettings`] or resumed. `marvel train` (and through it every `train` cell of
//! a sweep) and the Python module run training here; the routes' loops are
//! [`crate::learn::train`] (known dynamics) and [`crate::learn::marvel_loop`] (unknown).

use std::path::Path;
use std::sync::atomic::AtomicBool;

use crate::learn::marvel_loop;
use crate::learn::run_dir::{ProgressRow, RunDir, TrainSummary};
use crate::learn::train::{self, Outcome, RouteSettings, TrainSettings};
use crate::learn::unknown::{TrainBenchmark, UnknownBenchmark};

/// Starts a new run of `bench` with `settings` in `out` (which must not hold a run): writes
/// `config.json`, the first `state.json` and `policy.json`. The settings' route must be the
/// benchmark's ([`TrainSettings::for_benchmark`] makes such settings).
pub fn start(
    bench: &TrainBenchmark,
    settings: &TrainSettings,
    out: &Path,
) -> anyhow::Result<RunDir> {
    match (bench, &settings.route) {
        (TrainBenchmark::Known(b), RouteSettings::Known(_)) => train::start(b, settings, out),
        (TrainBenchmark::Unknown(b), RouteSettings::Unknown(_)) => {
            marvel_loop::start(b, settings, out)
        }
        (TrainBenchmark::Known(b), RouteSettings::Unknown(_)) => anyhow::bail!(
            "benchmark `{}` has known dynamics, and the settings are for the unknown-dynamics loop",
            b.name
        ),
        (TrainBenchmark::Unknown(b), RouteSettings::Known(_)) => anyhow::bail!(
            "benchmark `{}` has unknown dynamics (TVLG models), and the settings are for the \
             known-dynamics learner",
            b.name
        ),
    }
}

/// Resolves a benchmark name or file for training (read and parsed once, whichever its
/// dynamics).
pub fn resolve(name: &str) -> anyhow::Result<TrainBenchmark> {
    Ok(UnknownBenchmark::resolve_any(name)?)
}

/// Continues the run in `dir` (either route) until it ends or `stop` is set; `iters` is a new
/// budget. A run started from a policy file is refused when that file has changed
/// ([`crate::learn::start_policy::PolicyStart::check_unchanged`]). `on_iteration` sees each
/// progress row; with `show_progress` the known-dynamics sampling check draws its own bar.
/// Returns why the run returned and the iterations it has finished.
pub fn run(
    dir: &RunDir,
    iters: Option<usize>,
    stop: &AtomicBool,
    show_progress: bool,
    on_iteration: &mut dyn FnMut(&ProgressRow),
) -> anyhow::Result<(Outcome, usize)> {
    let config = dir.read_config()?;
    if let Some(start) = &config.start_policy {
        start.check_unchanged()?;
    }
    let (outcome, state) = if config.is_unknown() {
        marvel_loop::run(dir, iters, stop, on_iteration)?
    } else {
        train::run(dir, iters, stop, show_progress, on_iteration)?
    };
    Ok((outcome, state.iteration))
}

/// Starts a run of `bench` in `out` and runs it to its end: the library form of `marvel train
/// BENCH --out OUT`. Returns the outcome and, unless interrupted, the run's summary.
pub fn train(
    bench: &TrainBenchmark,
    settings: &TrainSettings,
    out: &Path,
    stop: &AtomicBool,
) -> anyhow::Result<(Outcome, Option<TrainSummary>)> {
    let dir = start(bench, settings, out)?;
    let (outcome, _) = run(&dir, None, stop, false, &mut |_| {})?;
    let summary = match outcome {
        Outcome::Interrupted => None,
        Outcome::Verified | Outcome::BudgetUsed => Some(dir.read_summary()?),
    };
    Ok((outcome, summary))
}
