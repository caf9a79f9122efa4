//! Where a TVLG abstract safety loss comes from (the diagnostic behind the README's floor
//! breakdowns): the loss of a policy under a model recomputed with parts of the widening
//! switched off, per constrained variable, and how the policy does in the real environment.
//!
//! ```text
//! cargo run --release --example loss_breakdown -- BENCH POLICY.json MODEL.json [--corners]
//! ```
//!
//! - **mean boxes only**: coverage n = 0, the hull of the means (Eq. 5) alone;
//! - **no Σ_t**: the fitted transition noise set to 0 (what is left widens by the policy noise);
//! - **no policy noise**: σ = 0 (what is left widens by the fitted `Σ_t`);
//! - **real**: 200 rollouts of the stochastic policy as the loop samples them: how many leave
//!   φ_safe, how often the mean action lies outside the actuator limits;
//! - `--corners` (MuJoCo tasks whose verification state sets the simulator state): deterministic
//!   rollouts of the mean policy, actions clipped, from the 2^n corners of S0 and 2000 uniform
//!   points in it. A corner that leaves φ_safe is a real counterexample: no model can verify it.

use std::path::Path;

use anyhow::Context;
use marvel::dynamics::tvlg::Tvlg;
use marvel::env::{Env, MujocoEnv};
use marvel::learn::unknown::{Plant, UnknownBenchmark};
use marvel::linalg::Vector;
use marvel::policy::Policy;
use marvel::spec::Property;
use marvel::verify::tvlg::{
    symbolic_rollout, tvlg_rollout_loss, Controller, LinearGaussianPolicy, TvlgRollout,
};
use rand::{Rng, SeedableRng};

fn main() -> anyhow::Result<()> {
    let args: Vec<String> = std::env::args().collect();
    anyhow::ensure!(
        args.len() >= 4,
        "usage: loss_breakdown BENCH POLICY.json MODEL.json [--corners]"
    );
    let bench = UnknownBenchmark::resolve(&args[1])?
        .ok_or_else(|| anyhow::anyhow!("{}: not an unknown-dynamics benchmark", args[1]))?;
    let policy = Policy::load(Path::new(&args[2]))?;
    let model = Tvlg::load(Path::new(&args[3]))?;
    let lg = LinearGaussianPolicy::from_policy(&policy)
        .map_err(|e| anyhow::anyhow!("{}: {e}", args[2]))?;
    let (n, horizon) = (bench.settings.coverage, bench.horizon);
    println!(
        "K = {:?}, k = {:?}, sigma = {:?}; model horizon {}",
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
        "loss {full:.4}: mean boxes only {mean:.4}, no Sigma_t {sigma0:.4}, no policy noise {noise0:.4}"
    );
    // Per variable: the atoms of φ_safe that constrain it.
    let mut atoms = Vec::new();
    flatten(&bench.safe, &mut atoms);
    for (i, v) in bench.variables.iter().enumerate() {
        let mine: Vec<Property> = atoms
            .iter()
            .filter(|a| matches!(a, Property::Atom(at) if at.coeffs[i] != 0.0))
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
    println!("{}", real(&bench, &policy)?);
    if args.iter().any(|a| a == "--corners") {
        println!("{}", corners(&bench, &lg)?);
    }
    Ok(())
}

fn flatten(p: &Property, out: &mut Vec<Property>) {
    match p {
        Property::And(v) => v.iter().for_each(|q| flatten(q, out)),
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

/// 200 rollouts as the loop samples them.
fn real(bench: &UnknownBenchmark, policy: &Policy) -> anyhow::Result<String> {
    let count = 200;
    let s = bench.sample(policy, count, 12345)?;
    let left = s.episode_terminated.iter().filter(|x| **x).count();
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
fn corners(bench: &UnknownBenchmark, p: &LinearGaussianPolicy) -> anyhow::Result<String> {
    let Plant::Mujoco { benchmark, model } = &bench.plant else {
        anyhow::bail!("--corners: a MuJoCo benchmark is needed");
    };
    let mut env = MujocoEnv::new(benchmark.task, model.clone())?;
    let limits = bench.action_limits();
    let dim = bench.state_dim;
    anyhow::ensure!(dim <= 12, "--corners: 2^{dim} corners are too many");
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
    let corner_count = 1usize << dim;
    let (mut bad_corners, mut bad_points) = (0, 0);
    let points = 2000;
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
        env.set_verification_state(&start)
            .context("--corners: this task's verification state does not set its state")??;
        let mut s = vec![0.0; dim];
        let mut safe = true;
        for _ in 0..bench.horizon {
            env.verification_state(&mut s);
            let mut u = &p.gain * Vector::from_column_slice(&s) + &p.bias;
            if let Some((lo, hi)) = &limits {
                for (j, a) in u.iter_mut().enumerate() {
                    *a = a.clamp(lo[j], hi[j]);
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
