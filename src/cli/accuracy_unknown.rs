//! Model accuracy for an unknown-dynamics benchmark simulated natively (e.g. `cartpole-unknown`):
//! the same measurement as `marvel accuracy` on MuJoCo tasks (paper Sec. 2.4, 5.2), with the
//! policy acting on the verification state as in the Marvel loop. Fresh rollouts of the real
//! (simulated) environment are counted against the TVLG symbolic rollout's boxes at coverage n.

use std::path::Path;
use std::time::Instant;

use crate::absint::IntervalBox;
use crate::accuracy::{count_outside, AccuracyCounts};
use crate::dynamics::tvlg::{FitOptions, Trajectories, Tvlg};
use crate::learn::unknown::{Samples, UnknownBenchmark};
use crate::policy::Policy;
use crate::verify::tvlg::{symbolic_rollout, Controller, LinearGaussianPolicy, TvlgRollout};

/// What one measurement produced.
pub struct UnknownAccuracy {
    pub model: Tvlg,
    pub rollout: TvlgRollout,
    pub fresh: Samples,
    pub counts: AccuracyCounts,
    pub seconds_sampling: f64,
    pub seconds_fitting: f64,
}

/// Loads a model and checks it fits the benchmark: its layout and dimensions.
pub fn load_model(path: &Path, bench: &UnknownBenchmark) -> anyhow::Result<Tvlg> {
    let m = Tvlg::load(path)?;
    bench.check_model_layout(&m, &path.display().to_string())?;
    anyhow::ensure!(
        m.state_dim == bench.state_dim && m.action_dim == bench.action_dim,
        "model {} has state_dim {} and action_dim {}, benchmark {} has {} and {}",
        path.display(),
        m.state_dim,
        m.action_dim,
        bench.name,
        bench.state_dim,
        bench.action_dim
    );
    Ok(m)
}

/// The linear-Gaussian policy of a policy file, over the benchmark's state.
pub fn linear_policy(
    policy: &Policy,
    file: &str,
    bench: &UnknownBenchmark,
) -> anyhow::Result<LinearGaussianPolicy> {
    let lg =
        LinearGaussianPolicy::from_policy(policy).map_err(|e| anyhow::anyhow!("{file}: {e}"))?;
    anyhow::ensure!(
        lg.gain.ncols() == bench.state_dim && lg.gain.nrows() == bench.action_dim,
        "{file}: expected a policy from {} states to {} actions, found {} to {}",
        bench.state_dim,
        bench.action_dim,
        lg.gain.ncols(),
        lg.gain.nrows()
    );
    Ok(lg)
}

/// Fits a model from `fit_rollouts` rollouts (seed `seed`) unless `model` is given, runs the
/// symbolic rollout of the policy at `coverage` and counts `rollouts` fresh rollouts (seed
/// `seed + 1`) against its boxes.
#[allow(clippy::too_many_arguments)]
pub fn measure(
    bench: &UnknownBenchmark,
    policy: &Policy,
    policy_name: &str,
    model: Option<Tvlg>,
    fit_rollouts: usize,
    rollouts: usize,
    coverage: f64,
    horizon: usize,
    seed: u64,
) -> anyhow::Result<UnknownAccuracy> {
    let lg = linear_policy(policy, policy_name, bench)?;
    let (mut seconds_sampling, mut seconds_fitting) = (0.0, 0.0);
    let model = match model {
        Some(m) => m,
        None => {
            anyhow::ensure!(fit_rollouts >= 1, "--fit-rollouts must be at least 1");
            let clock = Instant::now();
            let fit = bench.sample(policy, fit_rollouts, seed)?;
            seconds_sampling += clock.elapsed().as_secs_f64();
            let clock = Instant::now();
            let m = Tvlg::fit(
                &Trajectories::from_batch(&fit.batch),
                &FitOptions {
                    seed,
                    // The loop's fit: the file's regulariser, not the default.
                    regularization: bench.settings.fit_regularization,
                    ..FitOptions::default()
                },
            )?;
            seconds_fitting = clock.elapsed().as_secs_f64();
            bench.state_layout().stamp(m)
        }
    };
    let s0: &IntervalBox = &bench.s0;
    let rollout = symbolic_rollout(&model, Controller::Policy(&lg), s0, coverage, horizon);
    let clock = Instant::now();
    let fresh = bench.sample(policy, rollouts, seed.wrapping_add(1))?;
    seconds_sampling += clock.elapsed().as_secs_f64();
    let counts = count_outside(&fresh.batch, &rollout.boxes);
    Ok(UnknownAccuracy {
        model,
        rollout,
        fresh,
        counts,
        seconds_sampling,
        seconds_fitting,
    })
}

/// `marvel accuracy BENCH` for a natively simulated unknown-dynamics benchmark: prints the
/// inaccuracy overall, per coordinate and per step, and writes the HDF5 log.
pub fn run(args: &super::accuracy::Args, bench: &UnknownBenchmark) -> anyhow::Result<()> {
    let out_path = args.out.clone().unwrap_or_else(|| {
        std::path::PathBuf::from(format!(
            "accuracy-{}.h5",
            bench.name.replace(['/', '.'], "_")
        ))
    });
    let out = crate::io::AtomicOutput::new(&out_path)?;
    anyhow::ensure!(args.rollouts >= 1, "--rollouts must be at least 1");
    anyhow::ensure!(
        args.coverage.is_finite() && args.coverage >= 0.0,
        "--coverage must be a finite number >= 0, got {}",
        args.coverage
    );
    let Some(policy_path) = &args.policy else {
        anyhow::bail!(
            "{}: give the linear-Gaussian policy with --policy (e.g. a run's safe/iter-N/policy.json)",
            bench.name
        );
    };
    let policy = Policy::load(policy_path)?;
    let policy_name = policy_path.display().to_string();
    // The policy acts on the benchmark's state (as in the Marvel loop).
    bench.check_policy_layout(&policy, &policy_name)?;
    let model = args
        .model
        .as_ref()
        .map(|p| load_model(p, bench))
        .transpose()?;
    let horizon = args.horizon.unwrap_or(bench.horizon);
    anyhow::ensure!(horizon >= 1, "--horizon must be at least 1");
    let r = measure(
        bench,
        &policy,
        &policy_name,
        model,
        args.fit_rollouts,
        args.rollouts,
        args.coverage,
        horizon,
        args.seed,
    )?;
    let c = &r.counts;
    // The real environment's verdict, whatever the model says (a crash in ACC).
    let unsafe_rollouts = r.fresh.unsafe_rollouts();
    if !args.json {
        println!(
            "{}: model from {} (horizon {}), symbolic rollout of {} steps at coverage n = {}; {} fresh rollouts",
            bench.name,
            args.model.as_ref().map_or_else(|| format!("{} fit rollouts", args.fit_rollouts), |p| p.display().to_string()),
            r.model.horizon(),
            r.rollout.boxes.len() - 1,
            args.coverage,
            r.fresh.batch.n
        );
        super::accuracy::print_counts(c, &bench.variables, 12);
        println!(
            "unsafe rollouts (the real state leaves phi_safe within {} steps): {}",
            r.fresh.batch.horizon,
            super::accuracy::percent_with_ci(unsafe_rollouts as u64, r.fresh.batch.n as u64)
        );
        println!(
            "time: sampling {:.2} s, fitting {:.2} s",
            r.seconds_sampling, r.seconds_fitting
        );
        println!("bounds hold {}", r.rollout.semantics());
    }
    let meta = crate::accuracy::AccuracyMeta {
        benchmark: bench.name.clone(),
        policy_file: policy_name,
        model_file: args.model.as_ref().map_or_else(
            || "(fitted in this run)".into(),
            |p| p.display().to_string(),
        ),
        state_coords: bench.variables.clone(),
        fit_rollouts: if args.model.is_some() {
            0
        } else {
            args.fit_rollouts
        },
    };
    if let Some(p) = &args.save_model {
        // (clap refuses it with --model: only a model fitted here is saved.)
        r.model.save(p)?;
        if !args.json {
            println!("wrote {}", p.display());
        }
    }
    crate::accuracy::write_log(out, &r.fresh.batch, &r.rollout, c, &meta)?;
    if args.json {
        let mut j = super::accuracy::counts_json(c);
        j["bench"] = bench.name.clone().into();
        j["coverage"] = args.coverage.into();
        j["fresh_rollouts"] = r.fresh.batch.n.into();
        j["fit_rollouts"] = meta.fit_rollouts.into();
        j["model_horizon"] = r.model.horizon().into();
        j["unsafe_rollouts"] = unsafe_rollouts.into();
        j["seconds_sampling"] = r.seconds_sampling.into();
        j["seconds_fitting"] = r.seconds_fitting.into();
        j["bounds_hold"] = r.rollout.semantics().to_string().into();
        j["output"] = out_path.display().to_string().into();
        println!("{j}");
    } else {
        println!("wrote {}", out_path.display());
    }
    Ok(())
}
