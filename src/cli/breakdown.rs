//! `marvel breakdown BENCH --policy P --model M`: where a TVLG abstract safety loss comes from
//! (the job: [`crate::jobs::breakdown`]); prints the breakdown as text, or with `--json` as one
//! JSON object.

use std::path::PathBuf;

use crate::jobs::breakdown::{Breakdown, BreakdownJob, LossParts};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// An unknown-dynamics benchmark (a MuJoCo task's file or a file with a `[tvlg]` table).
    pub bench: String,
    /// The linear-Gaussian policy over the verification state (e.g. a run's policy.json).
    #[arg(long)]
    pub policy: PathBuf,
    /// The TVLG model (e.g. the run's model.json, fitted for model_policy.json).
    #[arg(long)]
    pub model: PathBuf,
    /// Coverage n (default: the benchmark's `tvlg.coverage`).
    #[arg(long, value_parser = super::flags::non_negative)]
    pub coverage: Option<f64>,
    /// Real rollouts of the stochastic policy to sample.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 200)]
    pub rollouts: usize,
    /// Also run the mean policy deterministically from S0's corners and uniform points
    /// (MuJoCo tasks whose verification state sets the simulator state).
    #[arg(long)]
    pub corners: bool,
    /// Uniform points in S0 for --corners.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 2000)]
    pub points: usize,
    /// Seed of the sampled rollouts and points.
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
    /// Print one JSON object instead of the report.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let b = crate::jobs::breakdown::run(&BreakdownJob {
        bench: args.bench,
        policy: args.policy,
        model: args.model,
        coverage: args.coverage,
        rollouts: args.rollouts,
        corners: args.corners.then_some(args.points),
        seed: args.seed,
    })?;
    if args.json {
        return super::print_json(&b);
    }
    print_report(&b);
    Ok(())
}

fn print_report(b: &Breakdown) {
    println!(
        "K = {:?}, k = {:?}, sigma = {:?}; model horizon {} of {}",
        b.gain, b.bias, b.sigma, b.model_horizon, b.horizon
    );
    let LossParts {
        full,
        mean_boxes_only: mean,
        no_sigma_t: sigma0,
        no_policy_noise: noise0,
    } = b.loss;
    println!(
        "loss {full:.4} (n = {}): mean boxes only {mean:.4}, no Sigma_t {sigma0:.4}, no policy noise {noise0:.4}",
        b.coverage
    );
    for v in &b.per_variable {
        let l = v.loss;
        println!(
            "  {}: {:.4}; mean boxes only {:.4}, no Sigma_t {:.4}, no policy noise {:.4}",
            v.variable, l.full, l.mean_boxes_only, l.no_sigma_t, l.no_policy_noise
        );
    }
    for step in &b.boxes {
        let cells: Vec<String> = step
            .variables
            .iter()
            .map(|c| {
                format!(
                    "{} [{:.3}, {:.3}] ±{:.3}",
                    c.variable, c.lower, c.upper, c.widening
                )
            })
            .collect();
        println!("  t = {}: {}", step.t, cells.join(", "));
    }
    let r = &b.real;
    println!(
        "real: {}/{} rollouts leave phi_safe (mean safe length {:.1} steps), \
         {:.1} % of the sampled actions outside the actuator limits, mean return {:.1}",
        r.left_safe, r.rollouts, r.mean_safe_length, r.saturated_percent, r.mean_return
    );
    if let Some(c) = &b.corners {
        println!(
            "deterministic real rollouts leaving phi_safe: {}/{} corners of S0, \
             {}/{} uniform points in S0",
            c.bad_corners, c.corners, c.bad_points, c.points
        );
    }
}
