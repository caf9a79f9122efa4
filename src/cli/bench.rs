//! `marvel bench rollout TASK`: rollout speed against a plain loop of `mj_step`, measured in
//! the same run.
//!
//! Three measurements on the same model, each repeated `--rounds` times (the best round
//! counts, which filters out interference from other processes on a shared machine):
//!
//! * **plain loop**: one thread, raw FFI ([`crate::rollout::replay`]): for each rollout of the
//!   batch, reset to the same initial state (untimed), then for each of its steps copy the
//!   batch's action into `ctrl` and call `mj_step` `frame_skip` times (timed). The replay must end in the batch's final
//!   states bit for bit, which proves the physics work is identical; nothing is recorded;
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
use crate::rollout::replay::RawReplay;
use crate::rollout::{sample, Batch, RolloutConfig};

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
    /// Symbolic rollout + loss, and + gradient, on the linearized cart-pole (release build).
    Verify(super::bench_verify::Args),
    /// The sweep runner's overhead per cell against direct processes, and its use of the cores.
    Sweep(super::bench_sweep::Args),
    /// Off-screen rendering speed (OSMesa): frames per second of `marvel render`'s renderer.
    Render(super::bench_render::Args),
    /// Rollout log size and write speed: the ragged, compressed layout against the padded one.
    Log(super::bench_log::Args),
    /// The whole `marvel rollout` process against gymnasium's Python loop on the same tasks,
    /// per thread, with each side's bare mj_step loop (needs .venv from .ci/install-deps).
    Gym(super::bench_gym::Args),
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
    #[arg(long, default_value_t = 5)]
    pub rounds: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Run every rollout to the horizon (longer episodes, fewer resets).
    #[arg(long)]
    pub ignore_termination: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Rollout(a) => bench_rollout(a),
        What::Tvlg(a) => super::bench_tvlg::bench_tvlg(a),
        What::Verify(a) => super::bench_verify::run(a),
        What::Sweep(a) => super::bench_sweep::run(a),
        What::Render(a) => super::bench_render::run(a),
        What::Log(a) => super::bench_log::run(a),
        What::Gym(a) => super::bench_gym::run(a),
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

/// The 1-minute load average (other processes compete for the cores on a shared machine).
pub(super) fn load_average() -> String {
    std::fs::read_to_string("/proc/loadavg")
        .ok()
        .and_then(|s| s.split_whitespace().next().map(str::to_string))
        .unwrap_or_else(|| "?".into())
}

/// Wall-clock and process CPU time. CPU time (all threads of the process) is what another
/// process on a shared machine cannot inflate, so it measures marvel's overhead per step
/// robustly; wall time is what the thread scaling is about.
#[derive(Debug, Clone, Copy)]
struct Times {
    wall: f64,
    cpu: f64,
}

fn process_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec out-pointer; CLOCK_PROCESS_CPUTIME_ID always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

struct Stopwatch {
    wall: Instant,
    cpu: f64,
}

impl Stopwatch {
    fn start() -> Stopwatch {
        Stopwatch {
            wall: Instant::now(),
            cpu: process_cpu_seconds(),
        }
    }
    fn stop(&self) -> Times {
        Times {
            wall: self.wall.elapsed().as_secs_f64(),
            cpu: process_cpu_seconds() - self.cpu,
        }
    }
}

impl Times {
    const NONE: Times = Times {
        wall: f64::INFINITY,
        cpu: f64::INFINITY,
    };
    fn add(self, other: Times) -> Times {
        Times {
            wall: self.wall + other.wall,
            cpu: self.cpu + other.cpu,
        }
    }
    fn best(self, other: Times) -> Times {
        Times {
            wall: self.wall.min(other.wall),
            cpu: self.cpu.min(other.cpu),
        }
    }
}

/// The plain loop ([`RawReplay`]): raw `mj_step` on one thread replaying the batch's controls
/// from the same initial states (the episode resets are marvel's, so the physics work is
/// exactly the batch's; only the stepping loop is timed). Returns the seconds taken and whether
/// every replayed episode ended in the batch's final state (it must: same start, same controls).
fn plain_loop(
    env: &mut MujocoEnv,
    batch: &Batch,
    frame_skip: usize,
) -> anyhow::Result<(Times, bool)> {
    let mut replay = RawReplay::new(env, batch, frame_skip).map_err(anyhow::Error::msg)?;
    let mut same = true;
    let mut secs = Times {
        wall: 0.0,
        cpu: 0.0,
    };
    for i in 0..batch.n {
        replay.reset(i)?;
        let watch = Stopwatch::start();
        replay.step(i);
        secs = secs.add(watch.stop());
        same &= replay.ends_as_recorded(i);
    }
    Ok((secs, same))
}

fn bench_rollout(args: RolloutArgs) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.n >= 1 && args.rounds >= 1,
        "--n and --rounds must be at least 1"
    );
    let load_before = load_average();
    let (info, model) = load_task_model(&args.task, None)?;
    let policy = match &args.policy {
        Some(_) => crate::jobs::load_policy(args.policy.as_deref(), info, &model.ctrl_range())?.0,
        None => default_policy(info, &model.ctrl_range()),
    };
    let horizon = args.horizon.unwrap_or(info.max_episode_steps);
    anyhow::ensure!(horizon >= 1, "--horizon must be at least 1");
    let config = |threads| RolloutConfig {
        n: args.n,
        horizon,
        seed: args.seed,
        threads,
        ignore_termination: args.ignore_termination,
    };
    let run_marvel = |threads| -> anyhow::Result<(Times, Batch)> {
        let watch = Stopwatch::start();
        let batch = sample(
            || MujocoEnv::new(info, model.clone()),
            &policy,
            config(threads),
            &|| {},
        )?;
        Ok((watch.stop(), batch))
    };
    // Warm-up (page faults, thread start) and the batch whose controls the plain loop replays.
    let (_, reference) = run_marvel(1)?;
    let steps = reference.total_steps();
    anyhow::ensure!(steps > 0, "the batch has no steps to time");
    let mut replay_env = MujocoEnv::new(info, model.clone())?;
    let (mut plain, mut one, mut two) = (Times::NONE, Times::NONE, Times::NONE);
    for round in 0..args.rounds {
        let (t0, same) = plain_loop(&mut replay_env, &reference, info.frame_skip)?;
        anyhow::ensure!(
            same,
            "round {round}: the plain loop did not reproduce the batch's final states"
        );
        plain = plain.best(t0);
        let (t1, b1) = run_marvel(1)?;
        let (t2, b2) = run_marvel(2)?;
        anyhow::ensure!(
            b1 == reference && b2 == reference,
            "round {round}: batches differ between runs"
        );
        one = one.best(t1);
        two = two.best(t2);
    }
    let rate = |secs: f64| steps as f64 / secs;
    println!(
        "bench rollout {}: {} rollouts x horizon {} = {} env steps ({} physics steps each), best of {} rounds",
        info.name, args.n, horizon, steps, info.frame_skip, args.rounds
    );
    println!("                                    wall clock         process CPU time");
    let row = |name: &str, t: Times| {
        println!(
            "  {name:<30} {:>9.0} env steps/s {:>9.0} env steps/CPU-s",
            rate(t.wall),
            rate(t.cpu)
        )
    };
    row("plain mj_step loop, 1 thread", plain);
    row("marvel rollout, 1 thread", one);
    row("marvel rollout, 2 threads", two);
    println!(
        "  plain loop: {:.0} physics steps/s",
        rate(plain.wall) * info.frame_skip as f64
    );
    println!(
        "  per-thread ratio marvel(1)/plain    = {:.3} wall, {:.3} CPU (goal >= 0.9)",
        plain.wall / one.wall,
        plain.cpu / one.cpu
    );
    println!(
        "  scaling ratio    marvel(2)/marvel(1) = {:.3} wall (goal >= 1.8); CPU per step 2 vs 1 thread = {:.3}",
        one.wall / two.wall,
        two.cpu / one.cpu
    );
    println!(
        "  1-minute load average before/after: {load_before} / {}",
        load_average()
    );
    Ok(())
}
