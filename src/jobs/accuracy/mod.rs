//! Model accuracy (paper Sec. 2.4, 5.2): a learned TVLG model is *accurate* on a real rollout's
//! state when the state lies inside the interval concretization `γ_I^n` of the symbolic rollout
//! at its step. A measurement fits a model from fit rollouts (or loads one), runs the TVLG
//! symbolic rollout from S0 at coverage n, samples fresh rollouts of the real environment and
//! counts the states outside the boxes ([`counts`]): overall, per step and per coordinate, with
//! 95 % Clopper–Pearson intervals. Everything goes to an HDF5 log.
//!
//! The fresh rollouts are sampled in one of two ways, with the same count:
//!
//! - **from the task's reset** (a MuJoCo benchmark): any policy over gym's observation (by default
//!   Gaussian exploration around the action range's center); the symbolic rollout is closed by a
//!   linear-Gaussian controller fitted to the policy's actions, or by the policy itself when it is
//!   linear over the verification state ([`ControllerChoice`]);
//! - **as the Marvel loop samples them** ([`UnknownBenchmark::sample`]): a natively simulated
//!   unknown-dynamics benchmark, or a MuJoCo benchmark whose loop starts in S0
//!   (`[tvlg] reset = "s0"`) or measured with a loop policy over the verification state where
//!   that differs from gym's observation. The linear-Gaussian policy closes the loop.

pub mod counts;
pub mod tightness;

use std::path::{Path, PathBuf};
use std::sync::Arc;
use std::time::Instant;

use anyhow::Context;
use serde::Serialize;

pub use counts::{
    clopper_pearson, count_outside, percent, write_log, AccuracyCounts, AccuracyMeta, Rates,
};
pub use tightness::{tightness, CoordinateTightness, RatioStats, Tightness};

use super::{check_layout, load_policy, Progress};
use crate::absint::IntervalBox;
use crate::benchmark::layout::StateLayout;
use crate::benchmark::mujoco::{MujocoBenchmark, RESET_SAMPLES};
use crate::dynamics::tvlg::{FitOptions, FittedController, PriorOptions, Trajectories, Tvlg};
use crate::env::MujocoEnv;
use crate::io::AtomicOutput;
use crate::learn::unknown::{Plant, ResetFrom, UnknownBenchmark, UnknownError};
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyKind};
use crate::rollout::{sample, Batch, RolloutConfig};
use crate::sim::Model;
use crate::verify::tvlg::{symbolic_rollout, Controller, LinearGaussianPolicy, TvlgRollout};

/// Which linear-Gaussian controller closes the loop in the symbolic rollout of a benchmark
/// sampled from the task's reset.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ControllerChoice {
    /// A time-varying linear-Gaussian fit of the actions the policy took in the fit rollouts.
    Fitted,
    /// The policy itself (linear over the verification state, no mean clip).
    Policy,
}

/// Which actions the model's `B_t` is regressed on (a benchmark sampled from the task's reset).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum FitActions {
    /// The actions the policy sampled (before MuJoCo clamps them to the control range).
    Sampled,
    /// The actions the environment applied (clipped to the control range).
    Applied,
}

/// One accuracy measurement.
#[derive(Debug, Clone)]
pub struct AccuracyConfig {
    /// A benchmark name or file.
    pub bench: String,
    /// The policy file; `None`: Gaussian exploration (from the task's reset only).
    pub policy: Option<PathBuf>,
    /// A saved TVLG model; `None`: one is fitted from `fit_rollouts` rollouts.
    pub model: Option<PathBuf>,
    /// Fresh rollouts counted.
    pub rollouts: usize,
    pub fit_rollouts: usize,
    /// Coverage n.
    pub coverage: f64,
    pub controller: ControllerChoice,
    /// Steps; `None`: the benchmark's horizon.
    pub horizon: Option<usize>,
    /// Seed of the fit rollouts; the fresh rollouts use `seed + 1`.
    pub seed: u64,
    pub threads: usize,
    /// The HDF5 log; `None`: `accuracy-BENCH.h5`.
    pub out: Option<PathBuf>,
    /// Where to save the model fitted here (not with `model`).
    pub save_model: Option<PathBuf>,
    pub fit_actions: FitActions,
    /// How the model is fitted (when no `model` is given).
    pub fit: FitChoices,
}

/// The choices of a TVLG fit that move the model's accuracy and tightness
/// ([`crate::dynamics::tvlg`]'s module docs define each): the defaults are
/// [`FitOptions::default`]'s, the regulariser the benchmark's `[tvlg] fit_regularization`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct FitChoices {
    /// `PriorOptions::strength` of the GMM prior; 0 fits every step by least squares plus the
    /// regulariser alone (the prior's formulas at strength 0, without fitting the mixture).
    pub prior_strength: f64,
    /// `PriorOptions::max_clusters` of the GMM prior.
    pub prior_clusters: usize,
    /// `FitOptions::regularization`; `None`: the benchmark's `[tvlg] fit_regularization`.
    pub regularization: Option<f64>,
    /// `FitOptions::held_out_noise`: raise each `Σ_t` to the leave-one-out error covariance.
    pub held_out_noise: bool,
    /// `FitOptions::residual_dof_correction`: scale each `Σ_t` by `N_t/(N_t − p)`.
    pub residual_dof_correction: bool,
}

impl Default for FitChoices {
    fn default() -> FitChoices {
        let d = FitOptions::default();
        let prior = d.prior.unwrap_or_default();
        FitChoices {
            prior_strength: prior.strength,
            prior_clusters: prior.max_clusters,
            regularization: None,
            held_out_noise: d.held_out_noise,
            residual_dof_correction: d.residual_dof_correction,
        }
    }
}

impl FitChoices {
    /// The fit's options, seeded with `seed`, with `bench_regularization` (the benchmark's
    /// `[tvlg] fit_regularization`) unless a regulariser was chosen.
    pub fn options(&self, seed: u64, bench_regularization: f64) -> FitOptions {
        let d = FitOptions::default();
        FitOptions {
            prior: (self.prior_strength > 0.0).then(|| PriorOptions {
                strength: self.prior_strength,
                max_clusters: self.prior_clusters,
                ..d.prior.unwrap_or_default()
            }),
            regularization: self.regularization.unwrap_or(bench_regularization),
            seed,
            held_out_noise: self.held_out_noise,
            residual_dof_correction: self.residual_dof_correction,
            ..d
        }
    }

    /// Checks the values a user can pass, naming the flag.
    pub fn check(&self) -> anyhow::Result<()> {
        anyhow::ensure!(
            self.prior_strength.is_finite() && self.prior_strength >= 0.0,
            "--prior-strength must be a finite number >= 0, got {}",
            self.prior_strength
        );
        anyhow::ensure!(
            self.prior_clusters >= 2,
            "--prior-clusters must be at least 2, got {}",
            self.prior_clusters
        );
        if let Some(r) = self.regularization {
            anyhow::ensure!(
                r.is_finite() && r > 0.0,
                "--fit-regularization must be a finite number > 0, got {r}"
            );
        }
        Ok(())
    }
}

/// What a measurement found: the fields of `marvel accuracy --json`, and (not serialized) what
/// its report prints besides.
#[derive(Debug, Clone, Serialize)]
pub struct AccuracySummary {
    pub bench: String,
    #[serde(flatten)]
    pub rates: Rates,
    pub coverage: f64,
    /// Box width over the real states' [0.1 %, 99.9 %] range, over every (step, coordinate)
    /// pair ([`tightness()`]; the module [`mod@tightness`] defines it).
    pub tightness: RatioStats,
    /// The same per coordinate, over its steps.
    pub tightness_per_coordinate: Vec<CoordinateTightness>,
    /// Steps without a tightness ratio for having fewer real states than
    /// [`tightness::MIN_STATES`], and pairs without one for a real spread of zero.
    pub tightness_steps_too_few_states: usize,
    pub tightness_degenerate_pairs: usize,
    pub fresh_rollouts: usize,
    /// Rollouts the model was fitted from (0 for a loaded model).
    pub fit_rollouts: usize,
    pub model_horizon: usize,
    /// How the model was fitted (a loaded model: as its file records).
    pub fit: FitOptions,
    /// Fresh rollouts that left φ_safe (sampled as the Marvel loop samples them).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub unsafe_rollouts: Option<usize>,
    pub seconds_sampling: f64,
    pub seconds_fitting: f64,
    /// Seconds of the symbolic rollout (sampled from the task's reset).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub seconds_verifying: Option<f64>,
    /// The semantics of the bounds (w.r.t. the learned model at coverage n).
    pub bounds_hold: String,
    /// The HDF5 log written.
    pub output: String,
    /// The counts per step and per coordinate.
    #[serde(skip)]
    pub counts: AccuracyCounts,
    /// The names of the state's coordinates.
    #[serde(skip)]
    pub coords: Vec<String>,
    /// Sampled as the Marvel loop samples (else from the task's reset).
    #[serde(skip)]
    pub loop_sampled: bool,
    /// The model file loaded, or `None` for a model fitted here.
    #[serde(skip)]
    pub model_file: Option<PathBuf>,
    /// Steps of the symbolic rollout, and of the fresh rollouts.
    #[serde(skip)]
    pub symbolic_steps: usize,
    #[serde(skip)]
    pub fresh_horizon: usize,
    /// S0 is the hull of this many seeded resets (an estimate).
    #[serde(skip)]
    pub s0_from_resets: Option<usize>,
    /// Where the fitted model was saved.
    #[serde(skip)]
    pub saved_model: Option<PathBuf>,
    /// Things the user should know about the result.
    #[serde(skip)]
    pub warnings: Vec<String>,
}

/// What one measurement produced, before it is logged.
pub struct Measurement {
    pub model: Tvlg,
    pub rollout: TvlgRollout,
    pub fresh: Batch,
    pub counts: AccuracyCounts,
    /// Fresh rollouts that left φ_safe (sampled as the Marvel loop samples them).
    pub unsafe_rollouts: Option<usize>,
    /// Seconds spent sampling (fit + fresh), fitting, and in the symbolic rollout (timed when
    /// sampled from the task's reset).
    pub seconds_sampling: f64,
    pub seconds_fitting: f64,
    pub seconds_verifying: Option<f64>,
    pub warnings: Vec<String>,
}

/// How a benchmark's fresh rollouts are sampled (see the module docs).
enum Sampling {
    Reset {
        bench: Box<MujocoBenchmark>,
        model: Arc<Model>,
        s0: IntervalBox,
        /// The file's `[tvlg] fit_regularization`.
        regularization: f64,
    },
    Loop(Box<UnknownBenchmark>),
}

/// Reads the benchmark once and decides how it is sampled.
fn sampling(config: &AccuracyConfig) -> anyhow::Result<Sampling> {
    // (An error in a MuJoCo file's [tvlg] table or its `reset = "s0"` S0 is the user's to see:
    // ignoring it would measure from gym's reset what the file says starts in S0; a native
    // file's own error, e.g. `rollouts = -3` in its [tvlg] table, is the one to report, as
    // `marvel train` does.)
    let bench = match UnknownBenchmark::resolve(&config.bench) {
        Ok(Some(bench)) => bench,
        // A known-dynamics file without [tvlg], or a name no reader knows: the MuJoCo reader's
        // error says what was expected.
        Ok(None) | Err(UnknownError::Benchmark(crate::benchmark::BenchmarkError::Unknown(_))) => {
            MujocoBenchmark::resolve(&config.bench)?;
            anyhow::bail!("{}: not a MuJoCo benchmark", config.bench)
        }
        Err(e) => return Err(e.into()),
    };
    let Plant::Mujoco { benchmark, model } = &bench.plant else {
        return Ok(Sampling::Loop(Box::new(bench)));
    };
    // A loop policy over the verification state where that differs from gym's observation (the
    // double pendulum's 6 coordinates against 11).
    let loop_policy = config.policy.as_ref().is_some_and(|p| {
        Policy::load(p).is_ok_and(|pol| {
            pol.obs_dim == bench.state_dim && benchmark.task.obs_dim != benchmark.task.verif_dim
        })
    });
    if bench.settings.reset == ResetFrom::S0 || loop_policy {
        return Ok(Sampling::Loop(Box::new(bench)));
    }
    Ok(Sampling::Reset {
        bench: benchmark.clone(),
        model: model.clone(),
        s0: bench.s0.clone(),
        regularization: bench.settings.fit_regularization,
    })
}

/// Runs one measurement and writes its HDF5 log.
pub fn run(config: &AccuracyConfig, progress: &dyn Progress) -> anyhow::Result<AccuracySummary> {
    match sampling(config)? {
        Sampling::Reset {
            bench,
            model,
            s0,
            regularization,
        } => run_from_reset(config, &bench, model, &s0, regularization, progress),
        Sampling::Loop(bench) => run_as_loop(config, &bench),
    }
}

/// `accuracy-NAME.h5`, with the path separators and dots of `name` replaced.
fn default_out(name: &str) -> PathBuf {
    PathBuf::from(format!("accuracy-{}.h5", name.replace(['/', '.'], "_")))
}

fn check_config(config: &AccuracyConfig) -> anyhow::Result<()> {
    anyhow::ensure!(config.rollouts >= 1, "--rollouts must be at least 1");
    anyhow::ensure!(
        config.coverage.is_finite() && config.coverage >= 0.0,
        "--coverage must be a finite number >= 0, got {}",
        config.coverage
    );
    anyhow::ensure!(config.threads >= 1, "--threads must be at least 1");
    config.fit.check()
}

/// Writes the log and puts the summary together.
fn finish(
    config: &AccuracyConfig,
    out: AtomicOutput,
    m: Measurement,
    meta: AccuracyMeta,
) -> anyhow::Result<AccuracySummary> {
    let output = out.target().display().to_string();
    let tight = tightness(&m.fresh, &m.rollout.boxes);
    write_log(out, &m.fresh, &m.rollout, &m.counts, &tight, &meta)?;
    Ok(AccuracySummary {
        bench: meta.benchmark,
        rates: Rates::of(&m.counts),
        coverage: config.coverage,
        tightness: tight.overall,
        tightness_per_coordinate: meta
            .state_coords
            .iter()
            .zip(&tight.per_coordinate)
            .map(|(c, s)| CoordinateTightness {
                coord: c.clone(),
                stats: *s,
            })
            .collect(),
        tightness_steps_too_few_states: tight.steps_too_few_states,
        tightness_degenerate_pairs: tight.degenerate_pairs,
        fresh_rollouts: m.fresh.n,
        fit_rollouts: meta.fit_rollouts,
        model_horizon: m.model.horizon(),
        fit: m.model.fit,
        unsafe_rollouts: m.unsafe_rollouts,
        seconds_sampling: m.seconds_sampling,
        seconds_fitting: m.seconds_fitting,
        seconds_verifying: m.seconds_verifying,
        bounds_hold: m.rollout.semantics(),
        output,
        counts: m.counts,
        coords: meta.state_coords,
        loop_sampled: m.unsafe_rollouts.is_some(),
        model_file: config.model.clone(),
        symbolic_steps: m.rollout.boxes.len() - 1,
        fresh_horizon: m.fresh.horizon,
        s0_from_resets: None,
        saved_model: None,
        warnings: m.warnings,
    })
}

fn meta(
    config: &AccuracyConfig,
    benchmark: &str,
    policy_file: String,
    coords: Vec<String>,
) -> AccuracyMeta {
    AccuracyMeta {
        benchmark: benchmark.to_string(),
        policy_file,
        model_file: config.model.as_ref().map_or_else(
            || "(fitted in this run)".into(),
            |p| p.display().to_string(),
        ),
        state_coords: coords,
        fit_rollouts: if config.model.is_some() {
            0
        } else {
            config.fit_rollouts
        },
    }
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

/// A measurement on a MuJoCo benchmark sampled from the task's reset.
fn run_from_reset(
    config: &AccuracyConfig,
    bench: &MujocoBenchmark,
    model: Arc<Model>,
    s0: &IntervalBox,
    bench_regularization: f64,
    progress: &dyn Progress,
) -> anyhow::Result<AccuracySummary> {
    // Reserve the output first: an unwritable path fails before any sampling.
    let out = AtomicOutput::new(
        &config
            .out
            .clone()
            .unwrap_or_else(|| default_out(&config.bench)),
    )?;
    let info = bench.task;
    let (policy, policy_file) = match &config.policy {
        Some(p) => {
            let (pol, file, _) = load_policy(Some(p), info, &model.ctrl_range())?;
            (pol, file)
        }
        None => (
            exploration_policy(info.obs_dim, &model.ctrl_range()),
            "(Gaussian exploration: action-range center, σ = 0.1 of the range)".to_string(),
        ),
    };
    let layout = StateLayout::of_task(info);
    if config.controller == ControllerChoice::Policy && config.policy.is_some() {
        // The policy acts on the verification state in the symbolic rollout: it must be over
        // this task's layout, checked before anything is sampled.
        check_layout(&layout, &policy_file, policy.state_layout.as_deref())?;
    }
    let horizon = config.horizon.unwrap_or(bench.horizon);
    anyhow::ensure!(horizon >= 1, "--horizon must be at least 1");
    check_config(config)?;
    let mut seconds_sampling = 0.0;
    let mut seconds_fitting = 0.0;
    let mut warnings = Vec::new();
    let tvlg = match &config.model {
        Some(path) => {
            let m = Tvlg::load(path)?;
            // The model is over the task's verification state (what `sample` records).
            check_layout(
                &layout,
                &path.display().to_string(),
                m.state_layout.as_deref(),
            )?;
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
            anyhow::ensure!(
                config.fit_rollouts >= 1,
                "--fit-rollouts must be at least 1"
            );
            let start = Instant::now();
            progress.begin("fit rollouts", config.fit_rollouts as u64);
            let batch = sample(
                || MujocoEnv::new(info, model.clone()),
                &policy,
                RolloutConfig {
                    n: config.fit_rollouts,
                    ignore_termination: false,
                    horizon,
                    seed: config.seed,
                    threads: config.threads,
                },
                &|| progress.step(),
            )?;
            progress.end();
            seconds_sampling += start.elapsed().as_secs_f64();
            let start = Instant::now();
            let mut data = Trajectories::from_batch(&batch);
            let applied: Vec<f64>;
            if config.fit_actions == FitActions::Applied {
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
                &config.fit.options(config.seed, bench_regularization),
            )
            .with_context(|| format!("fitting a TVLG model of {}", info.name))?;
            let mut fitted = FittedController::fit(&data, m.horizon(), &m.fit)
                .with_context(|| format!("fitting the controller of {}", info.name))?;
            fitted.policy_sha256 = Some(policy.content_hash());
            m.controller = Some(fitted);
            let m = layout.stamp(m);
            seconds_fitting = start.elapsed().as_secs_f64();
            if let Some(p) = &config.save_model {
                m.save(p)?;
            }
            m
        }
    };
    let start = Instant::now();
    let linear;
    let controller = match config.controller {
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
                None => warnings.push(format!(
                    "the model does not record which policy its controller was fitted to; the result assumes it was {policy_file}"
                )),
            }
            Controller::Fitted(fitted)
        }
        ControllerChoice::Policy => {
            // The exploration policy ignores the state: over the verification state it is the
            // same Gaussian, exactly.
            let over_state;
            let policy = if config.policy.is_none() {
                over_state = exploration_policy(info.verif_dim, &model.ctrl_range());
                &over_state
            } else {
                &policy
            };
            linear = LinearGaussianPolicy::from_policy(policy)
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
    let rollout = symbolic_rollout(&tvlg, controller, s0, config.coverage, horizon);
    let seconds_verifying = start.elapsed().as_secs_f64();
    let start = Instant::now();
    progress.begin("fresh rollouts", config.rollouts as u64);
    let fresh = sample(
        || MujocoEnv::new(info, model.clone()),
        &policy,
        RolloutConfig {
            n: config.rollouts,
            ignore_termination: false,
            horizon,
            seed: config.seed.wrapping_add(1),
            threads: config.threads,
        },
        &|| progress.step(),
    )?;
    progress.end();
    seconds_sampling += start.elapsed().as_secs_f64();
    let counts = count_outside(&fresh, &rollout.boxes);
    let measurement = Measurement {
        model: tvlg,
        rollout,
        fresh,
        counts,
        unsafe_rollouts: None,
        seconds_sampling,
        seconds_fitting,
        seconds_verifying: Some(seconds_verifying),
        warnings,
    };
    let coords = info.verif_coords.iter().map(|s| s.to_string()).collect();
    let meta = meta(config, &bench.name, policy_file, coords);
    let mut summary = finish(config, out, measurement, meta)?;
    if matches!(bench.s0, crate::benchmark::mujoco::InitialSet::Reset) {
        summary.s0_from_resets = Some(RESET_SAMPLES);
    }
    summary.saved_model = config.save_model.clone().filter(|_| config.model.is_none());
    Ok(summary)
}

/// Loads a model and checks that it fits the benchmark: its `state_layout` and dimensions.
pub fn load_model(path: &Path, bench: &UnknownBenchmark) -> anyhow::Result<Tvlg> {
    let m = Tvlg::load(path)?;
    check_layout(
        &bench.state_layout(),
        &path.display().to_string(),
        m.state_layout.as_deref(),
    )?;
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

/// Loads a loop policy (one that acts on the benchmark's state) and checks its `state_layout`.
pub fn load_loop_policy(path: &Path, bench: &UnknownBenchmark) -> anyhow::Result<Policy> {
    let policy = Policy::load(path)?;
    check_layout(
        &bench.state_layout(),
        &path.display().to_string(),
        policy.state_layout.as_deref(),
    )?;
    Ok(policy)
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

/// A measurement sampled as the Marvel loop samples: fits a model from `fit_rollouts`
/// rollouts (seed `seed`) unless `model` is given, runs the symbolic rollout of the policy at
/// `coverage` and counts `rollouts` fresh rollouts (seed `seed + 1`) against its boxes.
#[allow(clippy::too_many_arguments)]
pub fn measure_as_loop(
    bench: &UnknownBenchmark,
    policy: &Policy,
    policy_name: &str,
    model: Option<Tvlg>,
    fit_rollouts: usize,
    rollouts: usize,
    coverage: f64,
    horizon: usize,
    seed: u64,
) -> anyhow::Result<Measurement> {
    measure_as_loop_with(
        bench,
        policy,
        policy_name,
        model,
        fit_rollouts,
        rollouts,
        coverage,
        horizon,
        seed,
        &FitChoices::default(),
    )
}

/// [`measure_as_loop`] with the fit's choices (when `model` is `None`).
#[allow(clippy::too_many_arguments)]
pub fn measure_as_loop_with(
    bench: &UnknownBenchmark,
    policy: &Policy,
    policy_name: &str,
    model: Option<Tvlg>,
    fit_rollouts: usize,
    rollouts: usize,
    coverage: f64,
    horizon: usize,
    seed: u64,
    fit: &FitChoices,
) -> anyhow::Result<Measurement> {
    let lg = linear_policy(policy, policy_name, bench)?;
    let (mut seconds_sampling, mut seconds_fitting) = (0.0, 0.0);
    let model = match model {
        Some(m) => m,
        None => {
            anyhow::ensure!(fit_rollouts >= 1, "--fit-rollouts must be at least 1");
            let clock = Instant::now();
            let samples = bench.sample(policy, fit_rollouts, seed)?;
            seconds_sampling += clock.elapsed().as_secs_f64();
            let clock = Instant::now();
            let m = Tvlg::fit(
                &Trajectories::from_batch(&samples.batch),
                // The loop's fit: the file's regulariser unless another was chosen.
                &fit.options(seed, bench.settings.fit_regularization),
            )?;
            seconds_fitting = clock.elapsed().as_secs_f64();
            bench.state_layout().stamp(m)
        }
    };
    let rollout = symbolic_rollout(
        &model,
        Controller::Policy(&lg),
        &bench.s0,
        coverage,
        horizon,
    );
    let clock = Instant::now();
    let fresh = bench.sample(policy, rollouts, seed.wrapping_add(1))?;
    seconds_sampling += clock.elapsed().as_secs_f64();
    let counts = count_outside(&fresh.batch, &rollout.boxes);
    Ok(Measurement {
        model,
        rollout,
        unsafe_rollouts: Some(fresh.unsafe_rollouts()),
        fresh: fresh.batch,
        counts,
        seconds_sampling,
        seconds_fitting,
        seconds_verifying: None,
        warnings: Vec::new(),
    })
}

/// A measurement on a benchmark sampled as the Marvel loop samples it.
fn run_as_loop(
    config: &AccuracyConfig,
    bench: &UnknownBenchmark,
) -> anyhow::Result<AccuracySummary> {
    let out = AtomicOutput::new(
        &config
            .out
            .clone()
            .unwrap_or_else(|| default_out(&bench.name)),
    )?;
    check_config(config)?;
    let Some(policy_path) = &config.policy else {
        anyhow::bail!(
            "{}: give the linear-Gaussian policy with --policy (e.g. a run's safe/iter-N/policy.json)",
            bench.name
        );
    };
    // The policy acts on the benchmark's state (as in the Marvel loop).
    let policy = load_loop_policy(policy_path, bench)?;
    let policy_name = policy_path.display().to_string();
    let model = config
        .model
        .as_ref()
        .map(|p| load_model(p, bench))
        .transpose()?;
    let horizon = config.horizon.unwrap_or(bench.horizon);
    anyhow::ensure!(horizon >= 1, "--horizon must be at least 1");
    let m = measure_as_loop_with(
        bench,
        &policy,
        &policy_name,
        model,
        config.fit_rollouts,
        config.rollouts,
        config.coverage,
        horizon,
        config.seed,
        &config.fit,
    )?;
    let saved_model = match &config.save_model {
        Some(p) if config.model.is_none() => {
            m.model.save(p)?;
            Some(p.clone())
        }
        _ => None,
    };
    let meta = meta(config, &bench.name, policy_name, bench.variables.clone());
    let mut summary = finish(config, out, m, meta)?;
    summary.saved_model = saved_model;
    Ok(summary)
}
