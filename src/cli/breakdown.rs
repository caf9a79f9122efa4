//! `marvel breakdown`: where a TVLG abstract safety loss comes from (the diagnostic behind the
//! loss breakdowns in `results/unknown/README.md`). The loss of a policy under a model is recomputed with parts of
//! the widening switched off, per constrained variable, and the policy is run in the real
//! environment:
//!
//! - **mean boxes only**: coverage n = 0, the hull of the means (Eq. 5) alone;
//! - **no Σ_t**: the fitted transition noise set to 0 (what is left widens by the policy noise);
//! - **no policy noise**: σ = 0 (what is left widens by the fitted `Σ_t`);
//! - **real**: `--rollouts` rollouts of the stochastic policy as the loop samples them: how many
//!   leave φ_safe, how often the action lies outside the actuator limits;
//! - `--corners` (MuJoCo tasks whose verification state sets the simulator state):
//!   deterministic rollouts of the mean policy, actions clipped, from the 2^n corners of S0 and
//!   `--points` uniform points in it. A corner that leaves φ_safe is a real counterexample: no
//!   model can verify that policy.
//!
//! If the mean boxes alone carry most of the loss, the policy itself does not contract S0 into
//! the property (a policy problem); if Σ_t does, the model's noise is (more data or a smaller
//! coverage would help); a real counterexample ends the question.

use std::path::PathBuf;

use anyhow::Context;
use rand::{Rng, SeedableRng};

use crate::dynamics::tvlg::Tvlg;
use crate::env::{Env, MujocoEnv};
use crate::jobs::accuracy::{linear_policy, load_loop_policy, load_model};
use crate::learn::unknown::{Plant, UnknownBenchmark};
use crate::linalg::Vector;
use crate::policy::Policy;
use crate::spec::Property;
use crate::verify::tvlg::{
    symbolic_rollout, tvlg_rollout_loss, Controller, LinearGaussianPolicy, TvlgRollout,
};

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
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let bench = UnknownBenchmark::resolve(&args.bench)?.ok_or_else(|| {
        anyhow::anyhow!(
            "{}: not an unknown-dynamics benchmark (a MuJoCo task or a file with a [tvlg] table)",
            args.bench
        )
    })?;
    anyhow::ensure!(args.rollouts >= 1, "--rollouts must be at least 1");
    let n = args.coverage.unwrap_or(bench.settings.coverage);
    anyhow::ensure!(
        n.is_finite() && n >= 0.0,
        "--coverage must be a finite number >= 0, got {n}"
    );
    let policy = load_loop_policy(&args.policy, &bench)?;
    let lg = linear_policy(&policy, &args.policy.display().to_string(), &bench)?;
    let model = load_model(&args.model, &bench)?;
    let horizon = bench.horizon;
    println!(
        "K = {:?}, k = {:?}, sigma = {:?}; model horizon {} of {horizon}",
        lg.gain.as_slice(),
        lg.bias.as_slice(),
        lg.log_std.map(f64::exp).as_slice(),
        model.horizon()
    );

    let loss = |m: &Tvlg, p: &LinearGaussianPolicy, coverage: f64, prop: &Property| {
        let ro = symbolic_rollout(m, Controller::Policy(p), &bench.s0, coverage, horizon);
        (
            tvlg_rollout_loss(&ro, horizon, prop, bench.reach.as_ref()).total,
            ro,
        )
    };
    let mut no_sigma = model.clone();
    no_sigma.steps.iter_mut().for_each(|s| s.sigma.fill(0.0));
    let mut deterministic = lg.clone();
    deterministic.log_std.fill(f64::NEG_INFINITY);
    let parts = |prop: &Property| {
        [
            loss(&model, &lg, n, prop).0,
            loss(&model, &lg, 0.0, prop).0,
            loss(&no_sigma, &lg, n, prop).0,
            loss(&model, &deterministic, n, prop).0,
        ]
    };
    let [full, mean, sigma0, noise0] = parts(&bench.safe);
    println!(
        "loss {full:.4} (n = {n}): mean boxes only {mean:.4}, no Sigma_t {sigma0:.4}, no policy noise {noise0:.4}"
    );
    // Per variable: the atoms of φ_safe that constrain it.
    let mut atoms = Vec::new();
    conjuncts(&bench.safe, &mut atoms);
    for (i, v) in bench.variables.iter().enumerate() {
        let mine: Vec<Property> = atoms
            .iter()
            .filter(
                |a| matches!(a, Property::Atom(at) if at.coeffs.get(i).is_some_and(|c| *c != 0.0)),
            )
            .cloned()
            .collect();
        if !mine.is_empty() {
            let [f, m, s, p] = parts(&Property::And(mine));
            println!(
                "  {v}: {f:.4}; mean boxes only {m:.4}, no Sigma_t {s:.4}, no policy noise {p:.4}"
            );
        }
    }
    print_boxes(&bench, &loss(&model, &lg, n, &bench.safe).1, n);
    println!("{}", real(&bench, &policy, args.rollouts, args.seed)?);
    if args.corners {
        println!("{}", corners(&bench, &lg, args.points, args.seed)?);
    }
    Ok(())
}

/// The conjuncts of a property (an atom or disjunction is one conjunct).
fn conjuncts(p: &Property, out: &mut Vec<Property>) {
    match p {
        Property::And(v) => v.iter().for_each(|q| conjuncts(q, out)),
        q => out.push(q.clone()),
    }
}

/// The mean box and the n·σ widening per variable, at the first steps and every tenth.
fn print_boxes(bench: &UnknownBenchmark, ro: &TvlgRollout, n: f64) {
    let steps = ro.boxes.len();
    for t in (0..steps.min(8)).chain((10..steps).step_by(10)) {
        let b = &ro.mean_boxes[t];
        let cells: Vec<String> = bench
            .variables
            .iter()
            .enumerate()
            .map(|(i, v)| {
                format!(
                    "{v} [{:.3}, {:.3}] ±{:.3}",
                    b.lower[i],
                    b.upper[i],
                    n * ro.std[t][i]
                )
            })
            .collect();
        println!("  t = {t}: {}", cells.join(", "));
    }
}

/// `count` rollouts as the loop samples them.
fn real(
    bench: &UnknownBenchmark,
    policy: &Policy,
    count: usize,
    seed: u64,
) -> anyhow::Result<String> {
    let s = bench.sample(policy, count, seed)?;
    let left = s.unsafe_rollouts();
    let mean_len = s.episode_len.iter().sum::<usize>() as f64 / count as f64;
    let saturated = match bench.action_limits() {
        Some((lo, hi)) => {
            let m = s.batch.act_dim;
            let outside = s
                .batch
                .actions
                .iter()
                .enumerate()
                .filter(|(k, a)| **a < lo[k % m] || **a > hi[k % m])
                .count();
            100.0 * outside as f64 / s.batch.actions.len().max(1) as f64
        }
        None => 0.0,
    };
    Ok(format!(
        "real: {left}/{count} rollouts leave phi_safe (mean safe length {mean_len:.1} steps), \
         {saturated:.1} % of the sampled actions outside the actuator limits, mean return {:.1}",
        s.mean_return()
    ))
}

/// Deterministic rollouts of the mean policy from S0's corners and uniform points.
fn corners(
    bench: &UnknownBenchmark,
    p: &LinearGaussianPolicy,
    points: usize,
    seed: u64,
) -> anyhow::Result<String> {
    let Plant::Mujoco { benchmark, model } = &bench.plant else {
        anyhow::bail!("--corners: {} is not a MuJoCo benchmark", bench.name);
    };
    let mut env = MujocoEnv::new(benchmark.task, model.clone())?;
    let limits = bench.action_limits();
    let dim = bench.state_dim;
    anyhow::ensure!(
        dim <= 12,
        "--corners: S0 has 2^{dim} corners, too many (at most 12 dimensions)"
    );
    crate::learn::unknown::check_uniform_width(&bench.s0, &bench.variables, &bench.source_file)?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let corner_count = 1usize << dim;
    let (mut bad_corners, mut bad_points) = (0, 0);
    for k in 0..corner_count + points {
        let start: Vec<f64> = (0..dim)
            .map(|i| {
                let (l, h) = (bench.s0.lower[i], bench.s0.upper[i]);
                if k < corner_count {
                    if (k >> i) & 1 == 1 {
                        h
                    } else {
                        l
                    }
                } else if h > l {
                    rng.gen_range(l..=h)
                } else {
                    l
                }
            })
            .collect();
        env.reset(&mut rng)?;
        env.set_verification_state(&start).with_context(|| {
            format!(
                "--corners: the verification state of {} does not set its simulator state",
                bench.name
            )
        })??;
        let mut s = vec![0.0; dim];
        let mut safe = true;
        for _ in 0..bench.horizon {
            env.verification_state(&mut s);
            let mut u = &p.gain * Vector::from_column_slice(&s) + &p.bias;
            if let Some((lo, hi)) = &limits {
                for (j, a) in u.iter_mut().enumerate() {
                    *a = a.max(lo[j]).min(hi[j]);
                }
            }
            if env.step(u.as_slice())?.diverged {
                safe = false;
                break;
            }
            env.verification_state(&mut s);
            if !bench.safe.holds(&s) {
                safe = false;
                break;
            }
        }
        if !safe {
            if k < corner_count {
                bad_corners += 1;
            } else {
                bad_points += 1;
            }
        }
    }
    Ok(format!(
        "deterministic real rollouts leaving phi_safe: {bad_corners}/{corner_count} corners of S0, \
         {bad_points}/{points} uniform points in S0"
    ))
}
