//! The `marvel` subcommands. Each module has a clap `Args` struct and a `run` function that
//! calls the library (the one-shot jobs are [`crate::jobs`]) and prints what it returns; the
//! binary only parses and dispatches.

pub mod accuracy;
pub mod bench;
pub mod bench_gym;
pub mod bench_log;
pub mod bench_render;
pub mod bench_sweep;
pub mod bench_tvlg;
pub mod bench_verify;
pub mod benchmarks;
pub mod breakdown;
pub mod check_certificate;
pub mod experiment;
pub mod export;
pub mod flags;
pub mod plot;
pub mod render;
pub mod rollout;
pub mod signals;
pub mod sweep;
pub mod tasks;
pub mod train;
pub mod verify;

use std::sync::Mutex;

use indicatif::ProgressBar;

/// How a command ended, for the exit status (see `docs/exit-codes.md`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Status {
    /// Done (and, for a command that verifies, verified): exit 0.
    Done,
    /// Ran to the end without a verified result (not verified, refuted, no safe policy): exit 2.
    NotVerified,
    /// Stopped by this signal after a completed iteration, resumable: exit 128 + signal.
    Interrupted(i32),
}

impl Status {
    pub fn exit_code(self) -> u8 {
        match self {
            Status::Done => 0,
            Status::NotVerified => 2,
            Status::Interrupted(signal) => signals::exit_code(signal),
        }
    }
}

/// A command stopped by a signal deep inside (e.g. one run of an experiment): `main` exits with
/// 128 + the signal and prints how to continue.
#[derive(Debug, thiserror::Error)]
#[error("interrupted: {how_to_continue}")]
pub struct Interrupted {
    pub signal: i32,
    pub how_to_continue: String,
}

impl Interrupted {
    /// The stop the signal handler recorded.
    pub fn now(how_to_continue: &str) -> Interrupted {
        Interrupted {
            signal: signals::received().unwrap_or(libc::SIGINT),
            how_to_continue: how_to_continue.to_string(),
        }
    }
}

/// The line an interrupted training prints: how far it got and the command that continues it.
pub fn print_interrupted(dir: &crate::learn::run_dir::RunDir, iterations: usize) -> Status {
    let signal = signals::received().unwrap_or(libc::SIGINT);
    println!(
        "interrupted after {iterations} iterations; continue with: marvel train --resume {}",
        dir.root.display()
    );
    Status::Interrupted(signal)
}

pub use crate::progress::{progress, with_plain_lines, PLAIN_PROGRESS_EVERY};

/// A job's progress ([`crate::jobs::Progress`]) as [`progress`] bars on stderr, one per phase.
#[derive(Default)]
pub struct Bars(Mutex<Option<ProgressBar>>);

impl Bars {
    fn bar(&self) -> std::sync::MutexGuard<'_, Option<ProgressBar>> {
        self.0.lock().unwrap_or_else(|e| e.into_inner())
    }
}

impl crate::jobs::Progress for Bars {
    fn begin(&self, what: &str, len: u64) {
        if let Some(old) = self.bar().replace(progress(len, what)) {
            old.finish_and_clear();
        }
    }
    fn step(&self) {
        if let Some(bar) = self.bar().as_ref() {
            bar.inc(1);
        }
    }
    fn end(&self) {
        if let Some(bar) = self.bar().take() {
            bar.finish_and_clear();
        }
    }
}

/// Prints a job's summary as one JSON object on one line (what `--json` prints).
pub fn print_json<T: serde::Serialize>(summary: &T) -> anyhow::Result<()> {
    println!("{}", serde_json::to_string(summary)?);
    Ok(())
}

/// The default thread count: Slurm's allocation (`SLURM_CPUS_PER_TASK`) inside a Slurm job,
/// where the process may see every core of a shared node; otherwise all available cores.
pub fn default_threads() -> usize {
    sweep::slurm_cpus_per_task().unwrap_or_else(|| {
        std::thread::available_parallelism()
            .map(|n| n.get())
            .unwrap_or(1)
    })
}

/// The machine's cores, whatever Slurm allocated.
pub fn cores() -> usize {
    std::thread::available_parallelism()
        .map(|n| n.get())
        .unwrap_or(1)
}
