//! Sweeps: many runs of one command over a grid of benchmarks × seeds × settings, planned from a
//! sweep file ([`mod@file`]) into a manifest ([`manifest`]), run locally in parallel or as a Slurm
//! job array ([`runner`], [`slurm`]), and collected into one table with plots ([`collect`]).
//!
//! A sweep directory holds:
//!
//! ```text
//! DIR/manifest.json        every cell: its settings, its command line, its output path
//! DIR/sweep.toml           a copy of the sweep file the manifest was planned from
//! DIR/runs/CELL/           each cell's output (a run directory for `train`)
//! DIR/status/CELL.json     each cell's state: running, done, failed or interrupted
//! DIR/logs/CELL.out|.err   each cell's standard output and error (the last attempt)
//! DIR/logs/slurm-*.out     Slurm's own logs of the array tasks (`sweep submit`)
//! DIR/results.csv|.md      `sweep collect`: one row per cell
//! DIR/plots/               `sweep collect`: per benchmark, every seed and setting
//! ```
//!
//! Every cell runs as its own `marvel` process, the same command line a user would type, so a
//! sweep runs exactly the code the single commands run, a crash or out-of-memory in one cell
//! cannot take the others with it, and every cell's thread count is its own.

pub mod collect;
pub mod experiments;
pub mod file;
pub mod manifest;
pub mod runner;
pub mod slurm;

pub use file::{SweepFile, SweepValue};
pub use manifest::{plan, CommandSpec, Manifest, PlanOutcome};

/// Errors of planning, running and collecting sweeps.
#[derive(Debug, thiserror::Error)]
pub enum SweepError {
    /// A sweep-file error at a line and key.
    #[error("{file}:{line}: {}{message}", if key.is_empty() { String::new() } else { format!("key `{key}`: ") })]
    At {
        file: String,
        line: usize,
        key: String,
        message: String,
    },
    #[error("{file}: {message}")]
    Read { file: String, message: String },
    #[error("{path}: {message}")]
    Dir { path: String, message: String },
    /// A cell's run directory (the error names the file).
    #[error(transparent)]
    Run(#[from] crate::learn::run_dir::RunDirError),
}

impl SweepError {
    pub(crate) fn dir(path: &std::path::Path, message: impl Into<String>) -> SweepError {
        SweepError::Dir {
            path: path.display().to_string(),
            message: message.into(),
        }
    }
}
