//! `marvel bench rollout TASK`: rollout speed against a plain loop of `mj_step`, measured in
//! the same run.
//!
//! Three measurements on the same model, each repeated `--rounds` times (the best round
//! counts, which filters out interference from other processes on a shared machine):
//!
//! * **plain loop**: one thread, raw FFI, no marvel code: for each rollout of the batch,
//!   `mj_resetData`, then for each of its steps copy the batch's action into `ctrl` and call
//!   `mj_step` `frame_skip` times. Same physics work as the batch (same episode lengths and
//!   controls), nothing recorded;
//! * **marvel, 1 thread**: `rollout::sample` with the policy evaluated, reset noise, rewards,
//!   termination, divergence checks and the whole batch recorded;
//! * **marvel, 2 threads**: the same batch on two threads.
//!
//! Reported: environment steps per second for each, the per-thread ratio marvel(1) / plain,
//! and the scaling ratio marvel(2) / marvel(1).

use std::path::PathBuf;
use std::time::Instant;

use crate::env::mujoco::load_task_model;
use crate::env::{MujocoEnv, TaskInfo};
use crate::linalg::{Matrix, Vector};
use crate::policy::Policy;
use crate::rollout::{sample, Batch, RolloutConfig};
use crate::sim::{ffi, Model};

/// Benchmarks.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// Rollout throughput against a plain mj_step loop (release build recommended).
    Rollout(RolloutArgs),
    /// One Marvel iteration on Hopper: TVLG fit (GMM prior) vs baselines, symbolic rollout with
    /// gradient, Eq. 7 step, and each phase's share (release build).
    Tvlg(super::bench_tvlg::TvlgArgs),
}

#[derive(Debug, clap::Args)]
pub struct RolloutArgs {
    /// Task name (see `marvel tasks`).
    pub task: String,
    /// Policy JSON file (default: zero-mean Gaussian, σ = 0.1 of the action range).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Rollouts per measurement.
    #[arg(long, default_value_t = 200)]
    pub n: usize,
    /// Maximum steps per rollout (default: the task's episode length).
    #[arg(long)]
    pub horizon: Option<usize>,
    /// Repetitions of each measurement; the best counts.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Rollout(a) => bench_rollout(a),
        What::Tvlg(a) => super::bench_tvlg::bench_tvlg(a),
    }
}

/// Zero-mean linear-Gaussian policy with σ = 0.1 · (half the control range).
fn default_policy(info: &TaskInfo, ctrl_range: &[(f64, f64)]) -> Policy {
    let mut p = Policy::linear(
        Matrix::zeros(info.act_dim, info.obs_dim),
        Vector::zeros(info.act_dim),
    );
    let log_std = ctrl_range.iter().map(|(lo, hi)| {
        let half = if lo.is_finite() && hi.is_finite() {
            0.5 * (hi - lo)
        } else {
            1.0
        };
        (0.1 * half).ln()
    });
    p.log_std = Some(Vector::from_iterator(info.act_dim, log_std));
    p
}

/// The plain loop: raw MuJoCo on one thread replaying the batch's controls.
fn plain_loop(model: &Model, batch: &Batch, frame_skip: usize) -> anyhow::Result<f64> {
    let m = model.raw();
    // SAFETY: a valid model; the data is freed below; ctrl has nu = act_dim entries (the
    // task check guarantees it).
    unsafe {
        let d = ffi::mj_makeData(m);
        anyhow::ensure!(!d.is_null(), "mj_makeData failed");
        let start = Instant::now();
        for i in 0..batch.n {
            ffi::mj_resetData(m, d);
            for t in 0..batch.lengths[i] {
                let a = batch.action(i, t);
                std::ptr::copy_nonoverlapping(a.as_ptr(), (*d).ctrl, a.len());
                for _ in 0..frame_skip {
                    ffi::mj_step(m, d);
                }
            }
        }
        let secs = start.elapsed().as_secs_f64();
        ffi::mj_deleteData(d);
        Ok(secs)
    }
}

fn bench_rollout(args: RolloutArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.n >= 1 && args.rounds >= 1,
        "--n and --rounds must be at least 1"
    );
    let (info, model) = load_task_model(&args.task, None)?;
    let policy = match &args.policy {
        Some(_) => super::load_policy(args.policy.as_deref(), info, &model.ctrl_range())?.0,
        None => default_policy(info, &model.ctrl_range()),
    };
    let horizon = args.horizon.unwrap_or(info.max_episode_steps);
    anyhow::ensure!(horizon >= 1, "--horizon must be at least 1");
    let config = |threads| RolloutConfig {
        n: args.n,
        horizon,
        seed: args.seed,
        threads,
    };
    let run_marvel = |threads| -> anyhow::Result<(f64, Batch)> {
        let start = Instant::now();
        let batch = sample(
            || MujocoEnv::new(info, model.clone()),
            &policy,
            config(threads),
            &|| {},
        )?;
        Ok((start.elapsed().as_secs_f64(), batch))
    };
    // Warm-up (page faults, thread start) and the batch whose controls the plain loop replays.
    let (_, reference) = run_marvel(1)?;
    let steps = reference.total_steps();
    anyhow::ensure!(steps > 0, "the batch has no steps to time");
    let (mut plain, mut one, mut two) = (f64::INFINITY, f64::INFINITY, f64::INFINITY);
    for round in 0..args.rounds {
        plain = plain.min(plain_loop(&model, &reference, info.frame_skip)?);
        let (t1, b1) = run_marvel(1)?;
        let (t2, b2) = run_marvel(2)?;
        anyhow::ensure!(
            b1 == reference && b2 == reference,
            "round {round}: batches differ between runs"
        );
        one = one.min(t1);
        two = two.min(t2);
    }
    let rate = |secs: f64| steps as f64 / secs;
    println!(
        "bench rollout {}: {} rollouts x horizon {} = {} env steps ({} physics steps each), best of {} rounds",
        info.name, args.n, horizon, steps, info.frame_skip, args.rounds
    );
    println!(
        "  plain mj_step loop, 1 thread : {:>10.0} env steps/s ({:.0} physics steps/s)",
        rate(plain),
        rate(plain) * info.frame_skip as f64
    );
    println!(
        "  marvel rollout,     1 thread : {:>10.0} env steps/s",
        rate(one)
    );
    println!(
        "  marvel rollout,     2 threads: {:>10.0} env steps/s",
        rate(two)
    );
    println!(
        "  per-thread ratio marvel(1)/plain    = {:.3} (goal >= 0.9)",
        plain / one
    );
    println!(
        "  scaling ratio    marvel(2)/marvel(1) = {:.3} (goal >= 1.8)",
        one / two
    );
    Ok(())
}
