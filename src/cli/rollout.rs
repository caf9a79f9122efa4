//! `marvel rollout`: sample N rollouts of a policy in parallel and log them to HDF5 (the job is
//! [`crate::jobs::rollout`]).

use std::path::PathBuf;

use crate::jobs::rollout::RolloutJob;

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

pub fn run(args: Args) -> anyhow::Result<()> {
    let job = RolloutJob {
        task: args.task,
        policy: args.policy,
        n: args.n,
        horizon: args.horizon,
        seed: args.seed,
        threads: args.threads.unwrap_or_else(super::default_threads),
        out: args.out,
        ignore_termination: args.ignore_termination,
        model: args.model,
    };
    let r = crate::jobs::rollout::run(&job, &super::Bars::default())?;
    if args.json {
        return super::print_json(&r);
    }
    println!(
        "{}: {} rollouts (horizon {}), {} env steps, {} terminated, {} diverged, mean return {:.3}; {:.2} s on {} threads; wrote {}",
        r.task,
        r.rollouts,
        r.horizon,
        r.env_steps,
        r.terminated,
        r.diverged,
        r.mean_return,
        r.seconds,
        r.threads,
        r.output
    );
    Ok(())
}
