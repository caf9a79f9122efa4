//! The `marvel` subcommands. Each module has a clap `Args` struct and a `run` function that
//! calls the library (the one-shot jobs are [`crate::jobs`]) and prints what it returns; the
//! binary only parses and dispatches.

pub mod accuracy;
pub mod bench;
pub mod bench_sweep;
pub mod bench_tvlg;
pub mod bench_verify;
pub mod benchmarks;
pub mod breakdown;
pub mod check_certificate;
pub mod experiment;
pub mod flags;
pub mod plot;
pub mod render;
pub mod rollout;
pub mod signals;
pub mod sweep;
pub mod tasks;
pub mod train;
pub mod train_unknown;
pub mod verify;

use std::sync::Mutex;

use indicatif::{ProgressBar, ProgressStyle};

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

/// A progress bar on stderr. When stderr is not a terminal (a Slurm log file, a pipe), the bar
/// is not drawn; a plain line with the same counts is printed every few seconds instead.
pub fn progress(len: u64, what: &str) -> ProgressBar {
    let style = ProgressStyle::with_template(&format!(
        "{{spinner}} {what} [{{bar:30}}] {{pos}}/{{len}} ({{eta}})"
    ))
    .unwrap_or_else(|_| ProgressStyle::default_bar());
    with_plain_lines(ProgressBar::new(len).with_style(style), what)
}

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

/// How often a plain progress line is printed when stderr is not a terminal.
pub const PLAIN_PROGRESS_EVERY: std::time::Duration = std::time::Duration::from_secs(5);

/// `bar` as it is on a terminal; elsewhere hidden, with a line `what: pos/len msg (elapsed)` on
/// stderr every [`PLAIN_PROGRESS_EVERY`] until the bar is finished.
pub fn with_plain_lines(bar: ProgressBar, what: &str) -> ProgressBar {
    use std::io::IsTerminal;
    if bar.is_hidden() || std::io::stderr().is_terminal() {
        return bar;
    }
    bar.set_draw_target(indicatif::ProgressDrawTarget::hidden());
    let watched = bar.clone();
    let what = what.to_string();
    std::thread::spawn(move || {
        let mut last = std::time::Instant::now();
        while !watched.is_finished() {
            std::thread::sleep(std::time::Duration::from_millis(100));
            if last.elapsed() < PLAIN_PROGRESS_EVERY || watched.is_finished() {
                continue;
            }
            last = std::time::Instant::now();
            let len = watched.length().map_or(String::new(), |l| format!("/{l}"));
            let msg = watched.message();
            eprintln!(
                "{what}: {}{len}{} ({:.0} s)",
                watched.position(),
                if msg.is_empty() {
                    String::new()
                } else {
                    format!(" {msg}")
                },
                watched.elapsed().as_secs_f64()
            );
        }
    });
    bar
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
