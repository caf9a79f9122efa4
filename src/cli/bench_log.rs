//! `marvel bench log TASK`: the size and write speed of a rollout log, the ragged layout
//! `marvel rollout` writes (chunked, shuffle + deflate) against the padded layout (every
//! rollout padded with zeros to the horizon, contiguous, uncompressed), measured in the same
//! run on the same batch.
//!
//! One batch is sampled (untimed); then each round writes it in both layouts, alternating
//! which goes first, and the best round of each counts (filters interference on a shared
//! machine). The ragged file is read back and must equal the batch. Reported: file bytes, bytes
//! per 1,000 environment steps, and write throughput (environment steps per second, and MB/s of
//! the steps' own values: states, observations, actions, rewards).

use std::path::PathBuf;
use std::time::Instant;

use crate::env::mujoco::load_task_model;
use crate::env::MujocoEnv;
use crate::io::AtomicOutput;
use crate::rollout::hdf5_log::{read_batch, write_batch, write_batch_padded, BatchMeta};
use crate::rollout::{sample, RolloutConfig};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task name (see `marvel tasks`).
    #[arg(default_value = "hopper")]
    pub task: String,
    /// Rollouts in the batch.
    #[arg(long, default_value_t = 200, value_parser = super::flags::at_least_one)]
    pub n: usize,
    /// Maximum steps per rollout (default: the task's episode length).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub horizon: Option<usize>,
    /// Repetitions of each write; the best counts.
    #[arg(long, default_value_t = 5, value_parser = super::flags::at_least_one)]
    pub rounds: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Directory for the files written, kept (default: a directory under the system's temporary
    /// directory, removed at the end).
    #[arg(long)]
    pub dir: Option<PathBuf>,
}

/// One layout's measurement.
struct Written {
    bytes: u64,
    best_seconds: f64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (info, model) = load_task_model(&args.task, None)?;
    let horizon = args.horizon.unwrap_or(info.max_episode_steps);
    let policy = crate::jobs::accuracy::exploration_policy(info.obs_dim, &model.ctrl_range());
    let batch = sample(
        || MujocoEnv::new(info, model.clone()),
        &policy,
        RolloutConfig {
            n: args.n,
            horizon,
            seed: args.seed,
            threads: super::default_threads(),
            ignore_termination: false,
        },
        &|| {},
    )?;
    let meta = BatchMeta {
        policy_file: "(Gaussian exploration: action-range center, σ = 0.1 of the range)".into(),
        policy_sha256: policy.content_hash(),
        state_coords: info.verif_coords.iter().map(|s| s.to_string()).collect(),
        gym_id: info.gym_id.into(),
        mjcf_file: format!("models/{}", info.model_file),
        mjcf_sha256: crate::io::sha256_hex(info.model_xml.as_bytes()),
        mujoco_version: String::new(),
        marvel_version: env!("CARGO_PKG_VERSION").into(),
        flags: String::new(),
    };
    let dir = args.dir.clone().unwrap_or_else(|| {
        std::env::temp_dir().join(format!("marvel-bench-log-{}", std::process::id()))
    });
    std::fs::create_dir_all(&dir)
        .map_err(|e| anyhow::anyhow!("{}: cannot create the directory: {e}", dir.display()))?;
    let result = measure(&args, &dir, &batch, &meta, info.name, horizon);
    if args.dir.is_none() {
        let _ = std::fs::remove_dir_all(&dir);
    }
    result
}

/// Writes `batch` in both layouts into `dir`, reads the ragged file back and prints the table.
fn measure(
    args: &Args,
    dir: &std::path::Path,
    batch: &crate::rollout::Batch,
    meta: &BatchMeta,
    task: &str,
    horizon: usize,
) -> anyhow::Result<()> {
    let steps = batch.total_steps();
    let ragged_path = dir.join(format!("{task}-ragged.h5"));
    let padded_path = dir.join(format!("{task}-padded.h5"));
    let mut ragged = Written {
        bytes: 0,
        best_seconds: f64::INFINITY,
    };
    let mut padded = Written {
        bytes: 0,
        best_seconds: f64::INFINITY,
    };
    for round in 0..args.rounds {
        for k in 0..2 {
            let (path, w, is_ragged) = if (round + k) % 2 == 0 {
                (&ragged_path, &mut ragged, true)
            } else {
                (&padded_path, &mut padded, false)
            };
            let start = Instant::now();
            let out = AtomicOutput::new(path)?;
            if is_ragged {
                write_batch(out, batch, meta)?;
            } else {
                write_batch_padded(out, batch, meta)?;
            }
            w.best_seconds = w.best_seconds.min(start.elapsed().as_secs_f64());
            w.bytes = std::fs::metadata(path)?.len();
        }
    }
    let (back, _) = read_batch(&ragged_path)?;
    anyhow::ensure!(
        back == *batch,
        "{}: the ragged log does not read back as the batch written",
        ragged_path.display()
    );
    // The steps' own values: n + S states and observations, S actions and rewards.
    let values =
        (batch.n + steps) * (batch.state_dim + batch.obs_dim) + steps * (batch.act_dim + 1);
    let data_mb = 8.0 * values as f64 / 1e6;
    let padded_values =
        batch.states.len() + batch.observations.len() + batch.actions.len() + batch.rewards.len();
    println!(
        "{}: {} rollouts, horizon {horizon}, {steps} env steps ({:.1} % of the padded arrays are padding); best of {} rounds, written alternately",
        task,
        batch.n,
        100.0 * (1.0 - values as f64 / padded_values as f64),
        args.rounds
    );
    println!(
        "{:<36} {:>12} {:>16} {:>14} {:>10}",
        "layout", "bytes", "bytes/1000 steps", "steps/s", "MB/s"
    );
    for (name, w) in [
        ("padded (version 1, uncompressed)", &padded),
        ("ragged (version 2, shuffle+deflate)", &ragged),
    ] {
        println!(
            "{:<36} {:>12} {:>16.0} {:>14.0} {:>10.1}",
            name,
            w.bytes,
            1000.0 * w.bytes as f64 / steps as f64,
            steps as f64 / w.best_seconds,
            data_mb / w.best_seconds
        );
    }
    println!(
        "ragged / padded: size {:.4}, write time {:.3}",
        ragged.bytes as f64 / padded.bytes as f64,
        ragged.best_seconds / padded.best_seconds
    );
    Ok(())
}
