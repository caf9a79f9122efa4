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
pub mod verify;

use std::path::Path;

use anyhow::Context;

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
                crate::io::sha256_hex(&bytes),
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
                crate::io::sha256_hex(json.as_bytes()),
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

pub use crate::progress::{progress, with_plain_lines, PLAIN_PROGRESS_EVERY};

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
