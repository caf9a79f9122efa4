//! The `marvel` subcommands. Each module has a clap `Args` struct and a `run` function; the
//! binary only parses and dispatches.

pub mod accuracy;
pub mod accuracy_unknown;
pub mod bench;
pub mod bench_render;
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

use std::path::Path;

use anyhow::Context;
use indicatif::{ProgressBar, ProgressStyle};

use crate::env::TaskInfo;
use crate::linalg::Vector;
use crate::policy::{Policy, PolicyKind};

/// The policy a command runs: the file given with `--policy`, or gym's `action_space.sample()`
/// (uniform over the control range) when none is given. Returns the policy and its
/// provenance: the file name and the SHA-256 of its bytes (of its JSON text for the default).
pub fn load_policy(
    path: Option<&Path>,
    info: &TaskInfo,
    ctrl_range: &[(f64, f64)],
) -> anyhow::Result<(Policy, String, String)> {
    match path {
        Some(p) => {
            let policy = Policy::load(p)?;
            policy
                .check_dims(info.obs_dim, info.act_dim)
                .with_context(|| {
                    format!(
                        "policy file {} does not fit task {}",
                        p.display(),
                        info.name
                    )
                })?;
            let bytes = crate::io::input::read_bytes(p, crate::io::input::POLICY_FILE)
                .with_context(|| format!("cannot read policy file {}", p.display()))?;
            Ok((
                policy,
                p.display().to_string(),
                crate::io::hdf5_log::sha256_hex(&bytes),
            ))
        }
        None => {
            let low = Vector::from_iterator(ctrl_range.len(), ctrl_range.iter().map(|r| r.0));
            let high = Vector::from_iterator(ctrl_range.len(), ctrl_range.iter().map(|r| r.1));
            let policy = Policy {
                obs_dim: info.obs_dim,
                act_dim: info.act_dim,
                kind: PolicyKind::Uniform { low, high },
                action_clip: None,
                log_std: None,
                state_layout: None,
            };
            let json = policy.to_json_string();
            Ok((
                policy,
                "(uniform random over the action range)".into(),
                crate::io::hdf5_log::sha256_hex(json.as_bytes()),
            ))
        }
    }
}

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
