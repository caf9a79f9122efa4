//! Sampling a policy's rollouts on a MuJoCo task in parallel into an HDF5 log (`marvel rollout`).

use std::path::PathBuf;
use std::time::Instant;

use serde::Serialize;

use super::{load_policy, Progress};
use crate::env::mujoco::load_task_model;
use crate::env::MujocoEnv;
use crate::io::AtomicOutput;
use crate::rollout::hdf5_log::{write_batch, BatchMeta};
use crate::rollout::{sample, RolloutConfig};

/// One batch of rollouts to sample and log.
#[derive(Debug, Clone)]
pub struct RolloutJob {
    /// Task name.
    pub task: String,
    /// Policy file; `None`: actions uniform over the action range.
    pub policy: Option<PathBuf>,
    /// Rollouts.
    pub n: usize,
    /// Steps per rollout at most; `None`: the task's episode length.
    pub horizon: Option<usize>,
    /// Rollout i uses stream i of this seed, whatever the thread count.
    pub seed: u64,
    pub threads: usize,
    /// The HDF5 log.
    pub out: PathBuf,
    /// Run every rollout to the horizon even after the task's termination rule fires.
    pub ignore_termination: bool,
    /// An MJCF file in place of the task's built-in model.
    pub model: Option<PathBuf>,
}

/// What was sampled: the fields of `marvel rollout --json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RolloutSummary {
    pub task: String,
    pub rollouts: usize,
    pub horizon: usize,
    pub env_steps: usize,
    /// Rollouts whose termination rule fired.
    pub terminated: usize,
    pub diverged: usize,
    pub mean_return: f64,
    pub seconds: f64,
    pub threads: usize,
    /// The HDF5 log written.
    pub output: String,
}

const GIB: f64 = 1024.0 * 1024.0 * 1024.0;
/// Largest batch held in memory (the machine class marvel targets has 24 GiB).
const MAX_BATCH_BYTES: f64 = 16.0 * GIB;

/// Bytes of a batch's arrays: states and observations `[N, T+1, .]`, actions and rewards
/// `[N, T, .]`.
fn batch_bytes(n: usize, horizon: usize, per_state: usize, act_dim: usize) -> f64 {
    8.0 * n as f64
        * ((horizon as f64 + 1.0) * per_state as f64 + horizon as f64 * (act_dim as f64 + 1.0))
}

/// MuJoCo's version as `major.minor.patch` (the library checked against the headers at load).
fn mujoco_version() -> String {
    // SAFETY: mj_version has no preconditions.
    let v = unsafe { crate::sim::ffi::mj_version() };
    format!("{}.{}.{}", v / 100, v / 10 % 10, v % 10)
}

/// The options that decide a batch's content, as one JSON object (the thread count is left
/// out: a batch is the same on any number of threads).
fn flags(job: &RolloutJob, horizon: usize) -> String {
    serde_json::json!({
        "task": job.task,
        "policy": job.policy.as_ref().map(|p| p.display().to_string()),
        "n": job.n,
        "horizon": horizon,
        "seed": job.seed,
        "ignore_termination": job.ignore_termination,
        "model": job.model.as_ref().map(|p| p.display().to_string()),
    })
    .to_string()
}

/// Samples the rollouts and writes the log.
pub fn run(job: &RolloutJob, progress: &dyn Progress) -> anyhow::Result<RolloutSummary> {
    let (info, model) = load_task_model(&job.task, job.model.as_deref())?;
    let (policy, policy_file, policy_sha256) =
        load_policy(job.policy.as_deref(), info, &model.ctrl_range())?;
    let horizon = job.horizon.unwrap_or(info.max_episode_steps);
    anyhow::ensure!(horizon >= 1, "--horizon must be at least 1");
    anyhow::ensure!(job.n >= 1, "--n must be at least 1");
    anyhow::ensure!(job.threads >= 1, "--threads must be at least 1");
    let bytes = batch_bytes(job.n, horizon, info.verif_dim + info.obs_dim, info.act_dim);
    anyhow::ensure!(
        bytes <= MAX_BATCH_BYTES,
        "--n {} x --horizon {horizon} needs {:.1} GiB of memory for the batch (limit {} GiB); sample fewer or shorter rollouts",
        job.n,
        bytes / GIB,
        MAX_BATCH_BYTES / GIB
    );
    // Reserve the output first: an unwritable path fails before any sampling.
    let out = AtomicOutput::new(&job.out)?;
    progress.begin("rollouts", job.n as u64);
    let start = Instant::now();
    let batch = sample(
        || MujocoEnv::new(info, model.clone()),
        &policy,
        RolloutConfig {
            n: job.n,
            horizon,
            seed: job.seed,
            threads: job.threads,
            ignore_termination: job.ignore_termination,
        },
        &|| progress.step(),
    )?;
    progress.end();
    let seconds = start.elapsed().as_secs_f64();
    let meta =
        BatchMeta {
            policy_file,
            policy_sha256,
            state_coords: info.verif_coords.iter().map(|s| s.to_string()).collect(),
            gym_id: info.gym_id.to_string(),
            mjcf_file: model.path().display().to_string(),
            mjcf_sha256: match &job.model {
                Some(p) => crate::io::sha256_hex(&std::fs::read(p).map_err(|e| {
                    anyhow::anyhow!("{}: cannot read the MJCF file: {e}", p.display())
                })?),
                None => crate::io::sha256_hex(info.model_xml.as_bytes()),
            },
            mujoco_version: mujoco_version(),
            marvel_version: env!("CARGO_PKG_VERSION").to_string(),
            flags: flags(job, horizon),
        };
    write_batch(out, &batch, &meta)?;
    Ok(RolloutSummary {
        task: info.name.to_string(),
        rollouts: batch.n,
        horizon,
        env_steps: batch.total_steps(),
        terminated: batch.terminated.iter().filter(|&&b| b).count(),
        diverged: batch.diverged.iter().filter(|&&b| b).count(),
        mean_return: (0..batch.n).map(|i| batch.episode_return(i)).sum::<f64>() / batch.n as f64,
        seconds,
        threads: job.threads,
        output: job.out.display().to_string(),
    })
}
