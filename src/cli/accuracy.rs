//! `marvel accuracy BENCH`: how accurate a learned TVLG model is on the real environment
//! (paper Sec. 5.2). Fits a model from `--fit-rollouts` rollouts (or loads `--model`), runs the
//! TVLG symbolic rollout from S0 at coverage n, samples `--rollouts` fresh rollouts in parallel
//! and counts the states outside the symbolic rollout's interval concretization: overall, per
//! step and per coordinate, with 95 % Clopper–Pearson intervals. Everything goes to an HDF5 log.

use std::path::PathBuf;
use std::time::Instant;

use anyhow::Context;

use crate::accuracy::{clopper_pearson, count_outside, write_log, AccuracyCounts, AccuracyMeta};
use crate::benchmark::layout::StateLayout;
use crate::benchmark::mujoco::{InitialSet, MujocoBenchmark};
use crate::dynamics::tvlg::{FitOptions, FittedController, Trajectories, Tvlg};
use crate::env::mujoco::load_task_model;
use crate::env::MujocoEnv;
use crate::io::AtomicOutput;
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyKind};
use crate::rollout::{sample, Batch, RolloutConfig};
use crate::verify::tvlg::{
    symbolic_rollout, Controller, LinearGaussianPolicy, TvlgRollout, DEFAULT_COVERAGE,
};

/// Which linear-Gaussian controller closes the loop in the symbolic rollout.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum ControllerChoice {
    /// A time-varying linear-Gaussian fit of the actions the policy took in the fit rollouts
    /// (works for any policy, including ones that see gym observations).
    Fitted,
    /// The policy itself (must be `linear` over the verification state, no mean clip).
    Policy,
}

/// Which actions the model's `B_t` is regressed on.
#[derive(Debug, Clone, Copy, PartialEq, Eq, clap::ValueEnum)]
pub enum FitActions {
    /// The actions the policy sampled (before MuJoCo clamps them to the control range): the
    /// same unclipped actions the symbolic rollout feeds the model with `--controller policy`.
    Sampled,
    /// The actions the environment applied (clipped to the control range), as the Marvel loop
    /// fits its models.
    Applied,
}

/// Measure a learned TVLG model's accuracy on fresh rollouts of the real environment.
#[derive(Debug, clap::Args)]
pub struct Args {
    /// MuJoCo benchmark: an embedded name (hopper, reacher, pusher, thrower) or a TOML file.
    pub bench: String,
    /// Policy JSON file (default: Gaussian exploration around the action range's center,
    /// σ = 0.1 of the range).
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// A saved TVLG model (JSON); without it one is fitted from `--fit-rollouts` rollouts.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Fresh rollouts to measure on.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 1000)]
    pub rollouts: usize,
    /// Rollouts to fit the model from (when no `--model` is given).
    #[arg(long, value_parser = super::flags::at_least_two, default_value_t = 50)]
    pub fit_rollouts: usize,
    /// Coverage n: each step's box is widened by n·sqrt(diag Ω_t).
    #[arg(long, value_parser = super::flags::non_negative, default_value_t = DEFAULT_COVERAGE)]
    pub coverage: f64,
    #[arg(long, value_enum, default_value_t = ControllerChoice::Fitted)]
    pub controller: ControllerChoice,
    /// Steps (default: the benchmark's horizon).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub horizon: Option<usize>,
    /// Seed of the fit rollouts; the fresh rollouts use seed + 1.
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Worker threads (default: all cores).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub threads: Option<usize>,
    /// HDF5 log (default: `accuracy-BENCH.h5`).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Also write the model fitted here (JSON) to this file (not with --model).
    #[arg(long, conflicts_with = "model")]
    pub save_model: Option<PathBuf>,
    /// The actions the fit regresses on (when no `--model` is given).
    #[arg(long, value_enum, default_value_t = FitActions::Sampled)]
    pub fit_actions: FitActions,
    /// Print one JSON object (the counts with their 95 % intervals) instead of the report.
    #[arg(long)]
    pub json: bool,
}

/// The counts as JSON: states outside their box with the 95 % Clopper-Pearson interval, in
/// percent, and the same per coordinate-sample.
pub fn counts_json(c: &AccuracyCounts) -> serde_json::Value {
    let percent = |k: u64, n: u64| {
        let (lo, hi) = crate::accuracy::clopper_pearson(k, n, 0.95);
        let rate = if n == 0 { 0.0 } else { k as f64 / n as f64 };
        (100.0 * rate, 100.0 * lo, 100.0 * hi)
    };
    let (p, lo, hi) = percent(c.states_outside, c.states);
    let (k, n) = c.coordinate_rate();
    let (cp, clo, chi) = percent(k, n);
    serde_json::json!({
        "states": c.states,
        "states_outside": c.states_outside,
        "percent_outside": p,
        "percent_outside_ci_low": lo,
        "percent_outside_ci_high": hi,
        "coordinate_samples": n,
        "coordinate_samples_outside": k,
        "percent_coordinates_outside": cp,
        "percent_coordinates_outside_ci_low": clo,
        "percent_coordinates_outside_ci_high": chi,
    })
}

/// Everything one accuracy measurement produced.
pub struct AccuracyRun {
    pub bench: MujocoBenchmark,
    pub policy_file: String,
    pub model: Tvlg,
    pub rollout: TvlgRollout,
    pub fresh: Batch,
    pub counts: AccuracyCounts,
    /// Seconds spent sampling (fit + fresh), fitting, and in the symbolic rollout.
    pub seconds_sampling: f64,
    pub seconds_fitting: f64,
    pub seconds_verifying: f64,
}

/// The default policy: `N(center of the action range, (0.1·range)²)`, ignoring the state.
pub fn exploration_policy(obs_dim: usize, ctrl_range: &[(f64, f64)]) -> Policy {
    let m = ctrl_range.len();
    Policy {
        obs_dim,
        act_dim: m,
        kind: PolicyKind::Linear {
            gain: Matrix::zeros(m, obs_dim),
            bias: Vector::from_iterator(m, ctrl_range.iter().map(|r| 0.5 * (r.0 + r.1))),
        },
        action_clip: None,
        log_std: Some(Vector::from_iterator(
            m,
            ctrl_range
                .iter()
                .map(|r| (0.1 * (r.1 - r.0)).max(1e-6).ln()),
        )),
        state_layout: None,
    }
}

/// Runs one measurement (the work of `marvel accuracy`, without printing).
pub fn measure(args: &Args) -> anyhow::Result<AccuracyRun> {
    let bench = MujocoBenchmark::resolve(&args.bench)?;
    let (info, model) = load_task_model(bench.task.name, None)?;
    let (policy, policy_file) = match &args.policy {
        Some(p) => {
            let (pol, file, _) = super::load_policy(Some(p), info, &model.ctrl_range())?;
            (pol, file)
        }
        None => (
            exploration_policy(info.obs_dim, &model.ctrl_range()),
            "(Gaussian exploration: action-range center, σ = 0.1 of the range)".to_string(),
        ),
    };
    if args.controller == ControllerChoice::Policy {
        // The policy acts on the verification state in the symbolic rollout: it must be over
        // this task's layout (as a loop policy is checked in `accuracy_unknown`), checked
        // before anything is sampled.
        StateLayout::of_task(info).check(&policy_file, policy.state_layout.as_deref())?;
    }
    let horizon = args.horizon.unwrap_or(bench.horizon);
    anyhow::ensure!(horizon >= 1, "--horizon must be at least 1");
    anyhow::ensure!(args.rollouts >= 1, "--rollouts must be at least 1");
    anyhow::ensure!(
        args.coverage.is_finite() && args.coverage >= 0.0,
        "--coverage must be a finite number >= 0, got {}",
        args.coverage
    );
    let threads = args.threads.unwrap_or_else(super::default_threads);
    anyhow::ensure!(threads >= 1, "--threads must be at least 1");
    let s0 = bench.s0_box(&mut MujocoEnv::new(info, model.clone())?)?;
    let mut seconds_sampling = 0.0;
    let mut seconds_fitting = 0.0;
    let tvlg = match &args.model {
        Some(path) => {
            let m = Tvlg::load(path)?;
            // The model is over the task's verification state (what `sample` records).
            StateLayout::of_task(info)
                .check(&path.display().to_string(), m.state_layout.as_deref())?;
            anyhow::ensure!(
                m.state_dim == info.verif_dim && m.action_dim == info.act_dim,
                "model {} has state_dim {} and action_dim {}, task {} has {} and {}",
                path.display(),
                m.state_dim,
                m.action_dim,
                info.name,
                info.verif_dim,
                info.act_dim
            );
            m
        }
        None => {
            anyhow::ensure!(args.fit_rollouts >= 1, "--fit-rollouts must be at least 1");
            let start = Instant::now();
            let bar = super::progress(args.fit_rollouts as u64, "fit rollouts");
            let batch = sample(
                || MujocoEnv::new(info, model.clone()),
                &policy,
                RolloutConfig {
                    n: args.fit_rollouts,
                    ignore_termination: false,
                    horizon,
                    seed: args.seed,
                    threads,
                },
                &|| bar.inc(1),
            )?;
            bar.finish_and_clear();
            seconds_sampling += start.elapsed().as_secs_f64();
            let start = Instant::now();
            let mut data = Trajectories::from_batch(&batch);
            let applied: Vec<f64>;
            if args.fit_actions == FitActions::Applied {
                let range = model.ctrl_range();
                let m = range.len();
                applied = batch
                    .actions
                    .iter()
                    .enumerate()
                    .map(|(k, a)| {
                        let (lo, hi) = range[k % m];
                        if lo < hi {
                            a.clamp(lo, hi)
                        } else {
                            *a
                        }
                    })
                    .collect();
                data.actions = &applied;
            }
            let mut m = Tvlg::fit(
                &data,
                &FitOptions {
                    seed: args.seed,
                    ..FitOptions::default()
                },
            )
            .with_context(|| format!("fitting a TVLG model of {}", info.name))?;
            let mut fitted = FittedController::fit(&data, m.horizon(), &m.fit)
                .with_context(|| format!("fitting the controller of {}", info.name))?;
            fitted.policy_sha256 = Some(policy.content_hash());
            m.controller = Some(fitted);
            let m = StateLayout::of_task(info).stamp(m);
            seconds_fitting = start.elapsed().as_secs_f64();
            if let Some(p) = &args.save_model {
                m.save(p)?;
            }
            m
        }
    };
    let start = Instant::now();
    let linear;
    let controller = match args.controller {
        ControllerChoice::Fitted => {
            let fitted = tvlg.controller.as_ref().ok_or_else(|| {
                anyhow::anyhow!("the model has no fitted controller; use --controller policy with a linear policy, or fit a model here (omit --model)")
            })?;
            // The fitted controller stands in for the policy in the symbolic rollout, while the
            // fresh rollouts run `policy`: they must be the same policy, or the count compares
            // two different closed loops.
            let given = policy.content_hash();
            match &fitted.policy_sha256 {
                Some(h) if *h != given => anyhow::bail!(
                    "the model's fitted controller was fitted to another policy (sha256 {h}), not {policy_file} (sha256 {given}); pass that policy, fit a model here (omit --model), or use --controller policy"
                ),
                Some(_) => {}
                None => eprintln!(
                    "marvel: warning: the model does not record which policy its controller was fitted to; the result assumes it was {policy_file}"
                ),
            }
            Controller::Fitted(fitted)
        }
        ControllerChoice::Policy => {
            linear = LinearGaussianPolicy::from_policy(&policy)
                .map_err(|e| anyhow::anyhow!("{policy_file}: {e}"))?;
            anyhow::ensure!(
                linear.gain.ncols() == info.verif_dim,
                "{policy_file}: --controller policy needs a policy over the {}-dimensional verification state, it takes {} inputs",
                info.verif_dim,
                linear.gain.ncols()
            );
            Controller::Policy(&linear)
        }
    };
    let rollout = symbolic_rollout(&tvlg, controller, &s0, args.coverage, horizon);
    let seconds_verifying = start.elapsed().as_secs_f64();
    let start = Instant::now();
    let bar = super::progress(args.rollouts as u64, "fresh rollouts");
    let fresh = sample(
        || MujocoEnv::new(info, model.clone()),
        &policy,
        RolloutConfig {
            n: args.rollouts,
            ignore_termination: false,
            horizon,
            seed: args.seed.wrapping_add(1),
            threads,
        },
        &|| bar.inc(1),
    )?;
    bar.finish_and_clear();
    seconds_sampling += start.elapsed().as_secs_f64();
    let counts = count_outside(&fresh, &rollout.boxes);
    Ok(AccuracyRun {
        bench,
        policy_file,
        model: tvlg,
        rollout,
        fresh,
        counts,
        seconds_sampling,
        seconds_fitting,
        seconds_verifying,
    })
}

/// `k / n` as a percentage with its 95 % Clopper–Pearson interval.
pub fn percent_with_ci(k: u64, n: u64) -> String {
    let (lo, hi) = clopper_pearson(k, n, 0.95);
    let rate = if n == 0 { 0.0 } else { k as f64 / n as f64 };
    format!(
        "{:.3} % [{:.3}, {:.3}] ({k}/{n})",
        100.0 * rate,
        100.0 * lo,
        100.0 * hi
    )
}

pub fn run(args: Args) -> anyhow::Result<()> {
    // A natively simulated unknown-dynamics benchmark (e.g. cartpole-unknown).
    if crate::benchmark::mujoco::MujocoBenchmark::resolve(&args.bench).is_err() {
        // A native file's own error (e.g. `rollouts = -3` in its [tvlg] table) is the one to
        // report, as `marvel train` does; only a name neither parser knows, or a known-dynamics
        // file without [tvlg], goes on to the MuJoCo parser's error below.
        match crate::learn::unknown::UnknownBenchmark::resolve(&args.bench) {
            Ok(Some(bench)) => return super::accuracy_unknown::run(&args, &bench),
            Ok(None)
            | Err(crate::learn::unknown::UnknownError::Benchmark(
                crate::benchmark::BenchmarkError::Unknown(_),
            )) => {}
            Err(e) => return Err(e.into()),
        }
    } else if let Some(bench) = crate::learn::unknown::UnknownBenchmark::resolve(&args.bench)? {
        // (An error in the file's [tvlg] table or its `reset = "s0"` S0 is the user's to see:
        // ignoring it would measure from gym's reset what the file says starts in S0.)
        // A MuJoCo benchmark measured as the Marvel loop samples it: when its rollouts start in
        // S0 (`[tvlg] reset = "s0"`), or for a loop policy over the verification state where
        // that differs from gym's observation (the double pendulum's 6 coordinates against 11).
        let loop_policy = args.policy.as_ref().is_some_and(|p| {
            Policy::load(p).is_ok_and(|pol| {
                pol.obs_dim == bench.state_dim
                    && matches!(&bench.plant, crate::learn::unknown::Plant::Mujoco { benchmark, .. }
                        if benchmark.task.obs_dim != benchmark.task.verif_dim)
            })
        });
        if bench.settings.reset == crate::learn::unknown::ResetFrom::S0 || loop_policy {
            return super::accuracy_unknown::run(&args, &bench);
        }
    }
    let out_path = args.out.clone().unwrap_or_else(|| {
        PathBuf::from(format!(
            "accuracy-{}.h5",
            args.bench.replace(['/', '.'], "_")
        ))
    });
    // Reserve the output first: an unwritable path fails before any sampling.
    let out = AtomicOutput::new(&out_path)?;
    let r = measure(&args)?;
    let info = r.bench.task;
    let c = &r.counts;
    if !args.json {
        println!(
            "{}: model from {} (horizon {}), symbolic rollout of {} steps at coverage n = {}; {} fresh rollouts",
            r.bench.name,
            args.model.as_ref().map_or_else(|| format!("{} fit rollouts", args.fit_rollouts), |p| p.display().to_string()),
            r.model.horizon(),
            r.rollout.boxes.len() - 1,
            args.coverage,
            r.fresh.n
        );
        if matches!(r.bench.s0, InitialSet::Reset) {
            println!(
                "S0: the hull of {} seeded resets (an estimate)",
                crate::benchmark::mujoco::RESET_SAMPLES
            );
        }
        print_counts(c, info.verif_coords, 28);
        println!(
            "time: sampling {:.2} s, fitting {:.2} s, symbolic rollout {:.4} s",
            r.seconds_sampling, r.seconds_fitting, r.seconds_verifying
        );
        println!("bounds hold {}", r.rollout.semantics());
    }
    let meta = AccuracyMeta {
        benchmark: r.bench.name.clone(),
        policy_file: r.policy_file.clone(),
        model_file: args.model.as_ref().map_or_else(
            || "(fitted in this run)".into(),
            |p| p.display().to_string(),
        ),
        state_coords: info.verif_coords.iter().map(|s| s.to_string()).collect(),
        fit_rollouts: if args.model.is_some() {
            0
        } else {
            args.fit_rollouts
        },
    };
    write_log(out, &r.fresh, &r.rollout, c, &meta)?;
    if args.json {
        let mut j = counts_json(c);
        j["bench"] = r.bench.name.clone().into();
        j["coverage"] = args.coverage.into();
        j["fresh_rollouts"] = r.fresh.n.into();
        j["fit_rollouts"] = meta.fit_rollouts.into();
        j["model_horizon"] = r.model.horizon().into();
        j["seconds_sampling"] = r.seconds_sampling.into();
        j["seconds_fitting"] = r.seconds_fitting.into();
        j["seconds_verifying"] = r.seconds_verifying.into();
        j["bounds_hold"] = r.rollout.semantics().to_string().into();
        j["output"] = out_path.display().to_string().into();
        println!("{j}");
    } else {
        println!("wrote {}", out_path.display());
    }
    Ok(())
}

/// Prints the inaccuracy of `c` overall, per coordinate-sample, per dimension (`names`, padded
/// to `width`) and for the first 20 steps that have states outside their box.
pub fn print_counts<S: AsRef<str>>(c: &AccuracyCounts, names: &[S], width: usize) {
    println!(
        "inaccuracy (states with a coordinate outside its box): {}",
        percent_with_ci(c.states_outside, c.states)
    );
    let (k, n) = c.coordinate_rate();
    println!(
        "inaccuracy per coordinate-sample:                      {}",
        percent_with_ci(k, n)
    );
    println!("per dimension:");
    for (j, name) in names.iter().enumerate() {
        println!(
            "  {:>2} {:<width$} {}",
            j,
            name.as_ref(),
            percent_with_ci(c.per_dim_outside[j], c.states)
        );
    }
    let bad: Vec<usize> = (1..c.per_step_total.len())
        .filter(|&t| c.per_step_outside[t] > 0)
        .collect();
    println!(
        "per step: {} of {} steps have inaccurate states{}",
        bad.len(),
        c.per_step_total.len() - 1,
        if bad.is_empty() { "" } else { ":" }
    );
    for &t in bad.iter().take(20) {
        println!(
            "  step {:>4}: {}",
            t,
            percent_with_ci(c.per_step_outside[t], c.per_step_total[t])
        );
    }
    if bad.len() > 20 {
        println!(
            "  … {} more (all steps are in the HDF5 log)",
            bad.len() - 20
        );
    }
}
