//! `marvel rollout`: sample N rollouts of a policy in parallel and log them to HDF5.

use std::path::PathBuf;
use std::time::Instant;

use crate::env::mujoco::load_task_model;
use crate::env::MujocoEnv;
use crate::io::AtomicOutput;
use crate::rollout::hdf5_log::{write_batch, BatchMeta};
use crate::rollout::{sample, RolloutConfig};

/// Sample rollouts of a policy on a MuJoCo task and write them to an HDF5 file.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task name (see `marvel tasks`).
    pub task: String,
    /// Policy JSON file; without it actions are uniform over the action range.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Number of rollouts.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 100)]
    pub n: usize,
    /// Maximum steps per rollout (default: the task's episode length).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub horizon: Option<usize>,
    /// Seed; rollout i uses stream i of this seed, whatever the thread count.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub threads: Option<usize>,
    /// Output HDF5 file.
    #[arg(long)]
    pub out: PathBuf,
    /// Run every rollout to the horizon even after the task's termination rule fires (the
    /// `terminated` flag then says whether it fired at any step).
    #[arg(long)]
    pub ignore_termination: bool,
    /// Use this MJCF file instead of the built-in model of the task.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Print one JSON object instead of the summary line.
    #[arg(long)]
    pub json: bool,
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

pub fn run(args: Args) -> anyhow::Result<()> {
    let (info, model) = load_task_model(&args.task, args.model.as_deref())?;
    let (policy, policy_file, policy_sha256) =
        super::load_policy(args.policy.as_deref(), info, &model.ctrl_range())?;
    let horizon = args.horizon.unwrap_or(info.max_episode_steps);
    anyhow::ensure!(horizon >= 1, "--horizon must be at least 1");
    anyhow::ensure!(args.n >= 1, "--n must be at least 1");
    let threads = args.threads.unwrap_or_else(super::default_threads);
    anyhow::ensure!(threads >= 1, "--threads must be at least 1");
    let bytes = batch_bytes(args.n, horizon, info.verif_dim + info.obs_dim, info.act_dim);
    anyhow::ensure!(
        bytes <= MAX_BATCH_BYTES,
        "--n {} x --horizon {horizon} needs {:.1} GiB of memory for the batch (limit {} GiB); sample fewer or shorter rollouts",
        args.n,
        bytes / GIB,
        MAX_BATCH_BYTES / GIB
    );
    // Reserve the output first: an unwritable path fails before any sampling.
    let out = AtomicOutput::new(&args.out)?;
    let bar = super::progress(args.n as u64, "rollouts");
    let start = Instant::now();
    let batch = sample(
        || MujocoEnv::new(info, model.clone()),
        &policy,
        RolloutConfig {
            n: args.n,
            horizon,
            seed: args.seed,
            threads,
            ignore_termination: args.ignore_termination,
        },
        &|| bar.inc(1),
    )?;
    bar.finish_and_clear();
    let elapsed = start.elapsed().as_secs_f64();
    let meta = BatchMeta {
        policy_file,
        policy_sha256,
        state_coords: info.verif_coords.iter().map(|s| s.to_string()).collect(),
    };
    write_batch(out, &batch, &meta)?;
    let terminated = batch.terminated.iter().filter(|&&b| b).count();
    let diverged = batch.diverged.iter().filter(|&&b| b).count();
    let mean_return = (0..batch.n).map(|i| batch.episode_return(i)).sum::<f64>() / batch.n as f64;
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "task": info.name,
                "rollouts": batch.n,
                "horizon": horizon,
                "env_steps": batch.total_steps(),
                "terminated": terminated,
                "diverged": diverged,
                "mean_return": mean_return,
                "seconds": elapsed,
                "threads": threads,
                "output": args.out.display().to_string(),
            })
        );
        return Ok(());
    }
    println!(
        "{}: {} rollouts (horizon {}), {} env steps, {} terminated, {} diverged, mean return {:.3}; {:.2} s on {} threads; wrote {}",
        info.name,
        batch.n,
        horizon,
        batch.total_steps(),
        terminated,
        diverged,
        mean_return,
        elapsed,
        threads,
        args.out.display()
    );
    Ok(())
}
