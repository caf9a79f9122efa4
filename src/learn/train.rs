//! `marvel train`: a run of Marvel's CEGIS loop or the NPG baseline in a run directory
//! ([`super::run_dir`]), one iteration at a time, each iteration's state written atomically so
//! that Ctrl-C, a kill or a crash leaves a directory `--resume` continues from.
//!
//! Every random draw of iteration `i` is seeded from `(seed, i)` alone (NPG episodes, black-box
//! directions) and the reward evaluation from the seed alone, so a resumed run repeats exactly
//! what an uninterrupted run would have done, whatever the number of threads.

use std::path::PathBuf;
use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::benchmark::Benchmark;
use crate::learn::cegis::{
    cegis_step, evaluate, training_benchmark_of, CegisConfig, CegisState, Gradient,
};
use crate::learn::native_env::BenchmarkEnv;
use crate::learn::npg::{initial_state, npg_step, NpgConfig};
use crate::learn::plot::plot_losses;
use crate::learn::policy_init::{embed_linear, initial_policy, lqr_policy, zero_output_layer};
use crate::learn::run_dir::{
    DynamicsConfig, KnownConfig, KnownLearner, LearnerState, Method, ProgressRow, RunDir,
    RunDirError, TrainConfig, TrainState, TrainSummary,
};
use crate::learn::training::{PolicyInit, PolicyShape, TrainingSpec};

/// `r` of the LQR cost `Σ |s|² + r |u|²` of `init = "lqr"`.
pub const LQR_ACTION_WEIGHT: f64 = 1.0;
use crate::policy::{Policy, PolicyDomain};
use crate::verify::certificate::Certificate;
use crate::verify::{summarize, verify, VerifyOptions, DEFAULT_ORDER};

/// The settings a user chooses for a new run of either route (the rest comes from the
/// benchmark): what both routes share are fields of this type, what one route alone takes is
/// the field [`TrainSettings::route`]. `marvel train`, the sweep runner (through it) and
/// [`crate::jobs::train`] start every run from one of these.
#[derive(Debug, Clone)]
pub struct TrainSettings {
    pub method: Method,
    pub seed: u64,
    /// Iteration budget.
    pub iters: usize,
    /// A policy file (marvel's JSON or ONNX) the run starts from instead of the route's own
    /// start (known dynamics: `training.init`; unknown dynamics: the zero-mean Gaussian).
    pub policy: Option<PathBuf>,
    /// The settings of the route the benchmark's dynamics take.
    pub route: RouteSettings,
}

/// The route-specific part of [`TrainSettings`].
#[derive(Debug, Clone)]
pub enum RouteSettings {
    /// Known dynamics: Marvel's CEGIS loop or NPG on the benchmark's equations.
    Known(KnownSettings),
    /// Unknown dynamics: the Marvel loop on TVLG models fitted to sampled rollouts.
    Unknown(UnknownSettings),
}

/// The settings of the known-dynamics learners; `None` takes the benchmark's `[training]` value.
#[derive(Debug, Clone)]
pub struct KnownSettings {
    pub gradient: Gradient,
    /// Overrides the benchmark's `training.learning_rate`.
    pub learning_rate: Option<f64>,
    /// Overrides the benchmark's `training.max_parts`.
    pub max_parts: Option<usize>,
    /// Overrides the benchmark's `training.patience`.
    pub patience: Option<usize>,
    pub npg_every: Option<usize>,
    /// Overrides the benchmark's `training.margin`.
    pub margin: Option<f64>,
    pub npg: NpgConfig,
    pub domain: PolicyDomain,
    /// Overrides the benchmark's `training.init` (excludes [`TrainSettings::policy`]).
    pub init: Option<PolicyInit>,
}

impl Default for KnownSettings {
    fn default() -> KnownSettings {
        KnownSettings {
            gradient: Gradient::WhiteBox,
            learning_rate: None,
            max_parts: None,
            patience: None,
            npg_every: None,
            margin: None,
            npg: NpgConfig::default(),
            domain: PolicyDomain::DeepPoly,
            init: None,
        }
    }
}

/// The settings of the unknown-dynamics loop; `None` takes the benchmark's `[tvlg]` value.
#[derive(Debug, Clone, Default)]
pub struct UnknownSettings {
    /// Overrides `tvlg.coverage` (the n of the TVLG boxes).
    pub coverage: Option<f64>,
    /// Overrides `tvlg.rollouts` (rollouts per iteration).
    pub rollouts: Option<usize>,
    /// Overrides `tvlg.stop_when_safe`.
    pub stop_when_safe: Option<bool>,
}

/// The iteration budget of a known-dynamics run when none is given.
pub const KNOWN_DEFAULT_ITERS: usize = 2000;
/// The iteration budget of an unknown-dynamics run when none is given.
pub const UNKNOWN_DEFAULT_ITERS: usize = 200;

impl TrainSettings {
    /// A known-dynamics run with the benchmark's `[training]` settings.
    pub fn known(method: Method, seed: u64, iters: usize) -> TrainSettings {
        TrainSettings {
            method,
            seed,
            iters,
            policy: None,
            route: RouteSettings::Known(KnownSettings::default()),
        }
    }

    /// An unknown-dynamics run with the benchmark's `[tvlg]` settings.
    pub fn unknown(method: Method, seed: u64, iters: usize) -> TrainSettings {
        TrainSettings {
            method,
            seed,
            iters,
            policy: None,
            route: RouteSettings::Unknown(UnknownSettings::default()),
        }
    }

    /// The known-dynamics part, if the settings are for that route.
    pub fn known_part(&self) -> Option<&KnownSettings> {
        match &self.route {
            RouteSettings::Known(k) => Some(k),
            RouteSettings::Unknown(_) => None,
        }
    }

    /// The known-dynamics part, mutable.
    pub fn known_part_mut(&mut self) -> Option<&mut KnownSettings> {
        match &mut self.route {
            RouteSettings::Known(k) => Some(k),
            RouteSettings::Unknown(_) => None,
        }
    }

    /// The unknown-dynamics part, if the settings are for that route.
    pub fn unknown_part(&self) -> Option<&UnknownSettings> {
        match &self.route {
            RouteSettings::Unknown(u) => Some(u),
            RouteSettings::Known(_) => None,
        }
    }

    /// Settings with the defaults of `bench`'s route: its `[training]` or `[tvlg]` settings and
    /// the route's iteration budget when `iters` is `None`.
    pub fn for_benchmark(
        bench: &crate::learn::unknown::TrainBenchmark,
        method: Method,
        seed: u64,
        iters: Option<usize>,
    ) -> TrainSettings {
        match bench {
            crate::learn::unknown::TrainBenchmark::Known(_) => {
                TrainSettings::known(method, seed, iters.unwrap_or(KNOWN_DEFAULT_ITERS))
            }
            crate::learn::unknown::TrainBenchmark::Unknown(_) => {
                TrainSettings::unknown(method, seed, iters.unwrap_or(UNKNOWN_DEFAULT_ITERS))
            }
        }
    }

    /// The unknown-dynamics part, mutable.
    pub fn unknown_part_mut(&mut self) -> Option<&mut UnknownSettings> {
        match &mut self.route {
            RouteSettings::Unknown(u) => Some(u),
            RouteSettings::Known(_) => None,
        }
    }
}

/// Why `run` returned.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Outcome {
    /// Marvel found a verified policy.
    Verified,
    /// The iteration budget is used up (the NPG baseline always ends so).
    BudgetUsed,
    /// Stopped by the `stop` flag (Ctrl-C); the directory can be resumed.
    Interrupted,
}

/// The seed of iteration `i` of a run seeded with `seed`.
pub(crate) fn mix(seed: u64, i: u64) -> u64 {
    // SplitMix64 of (seed, i): distinct, well-spread seeds per iteration.
    let mut z = seed
        ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15)
            .wrapping_add(0xD1B5_4A32_D192_ED03);
    z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
    z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
    z ^ (z >> 31)
}

fn domain_name(d: PolicyDomain) -> String {
    d.name().to_string()
}

fn parse_domain(name: &str, dir: &RunDir) -> Result<PolicyDomain, RunDirError> {
    match name {
        "deeppoly" => Ok(PolicyDomain::DeepPoly),
        "deepz" => Ok(PolicyDomain::DeepZ),
        other => Err(RunDirError::Invalid {
            path: dir.path("config.json").display().to_string(),
            message: format!(
                "field `domain`: expected \"deeppoly\" or \"deepz\", found \"{other}\""
            ),
        }),
    }
}

/// Everything a run works with: the benchmark (parsed once from `config.json`'s text, or the
/// one a new run was started with) and what its settings make of it.
struct Context {
    benchmark: Benchmark,
    /// The benchmark with the tightened training specification.
    train: Benchmark,
    spec: TrainingSpec,
    options: VerifyOptions,
}

impl Context {
    fn new(
        benchmark: Benchmark,
        spec: TrainingSpec,
        known: &KnownConfig,
        dir: &RunDir,
    ) -> Result<Context, RunDirError> {
        let options = VerifyOptions {
            domain: parse_domain(&known.domain, dir)?,
            order: known.order,
            max_parts: known.cegis.max_parts,
        };
        Ok(Context {
            train: training_benchmark_of(&benchmark, &known.cegis),
            benchmark,
            spec,
            options,
        })
    }

    /// The context of a run from its `config.json`.
    fn of_run(config: &TrainConfig, known: &KnownConfig, dir: &RunDir) -> anyhow::Result<Context> {
        let source = format!("{} (benchmark text)", dir.path("config.json").display());
        let benchmark = Benchmark::parse(&config.benchmark_text, &source)?;
        let spec = TrainingSpec::of(&benchmark)?;
        Ok(Context::new(benchmark, spec, known, dir)?)
    }
}

fn the_policy(
    ctx: &Context,
    config: &TrainConfig,
    known: &KnownConfig,
    theta: Option<&[f64]>,
) -> anyhow::Result<Policy> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut policy = initial_policy(
        &ctx.spec.policy,
        ctx.benchmark.state_dim(),
        ctx.benchmark.action_dim(),
        &mut rng,
    );
    let init = known.init.unwrap_or(ctx.spec.init);
    if init == PolicyInit::Zero {
        zero_output_layer(&mut policy);
    }
    if init == PolicyInit::Lqr {
        let lqr = lqr_policy(&ctx.benchmark, LQR_ACTION_WEIGHT).map_err(anyhow::Error::msg)?;
        match ctx.spec.policy {
            PolicyShape::Linear => {
                let theta: Vec<f64> = (lqr.params() + policy.params()).iter().copied().collect();
                policy.set_params(&theta);
            }
            PolicyShape::Mlp { .. } => embed_linear(&lqr, &mut policy, &ctx.benchmark.s0)
                .map_err(|e| anyhow::anyhow!("benchmark {}: {e}", ctx.benchmark.name))?,
        }
    }
    let Some(theta) = theta else {
        return Ok(policy);
    };
    if theta.len() != policy.num_params() {
        anyhow::bail!(
            "state.json: field `theta`: expected {} parameters for the benchmark's policy, found {}",
            policy.num_params(),
            theta.len()
        );
    }
    policy.set_params(theta);
    Ok(policy)
}

/// Starts a new run in `dir`: writes `config.json`, the initial `state.json` and `policy.json`
/// (and `start_policy.json` when the run starts from a policy file).
pub fn start(
    benchmark: &Benchmark,
    settings: &TrainSettings,
    out: &std::path::Path,
) -> anyhow::Result<RunDir> {
    let Some(route) = settings.known_part() else {
        anyhow::bail!(
            "benchmark `{}` has known dynamics, and the settings are for the unknown-dynamics loop",
            benchmark.name
        );
    };
    if settings.policy.is_some() && route.init.is_some() {
        anyhow::bail!("--policy and --init both set where the policy starts: give one");
    }
    let file_spec = TrainingSpec::of(benchmark)?;
    let spec = file_spec.for_init(route.init);
    if settings.iters == 0 {
        anyhow::bail!("--iters must be at least 1");
    }
    let known = KnownConfig {
        cegis: CegisConfig {
            gradient: route.gradient,
            learning_rate: route.learning_rate.unwrap_or(spec.learning_rate),
            max_parts: route.max_parts.unwrap_or(spec.max_parts),
            patience: route.patience.unwrap_or(spec.patience).max(1),
            npg_every: route.npg_every.filter(|k| *k >= 2),
            margin: route.margin.unwrap_or(spec.margin),
            output_scale: spec.output_scale,
            normalise_atoms: spec.normalise_atoms,
            log_loss: spec.log_loss,
            horizon_start: spec.horizon_start,
            restart_every: spec.restart_every,
            adam_betas: spec.adam_betas,
        },
        npg: route.npg,
        domain: domain_name(route.domain),
        order: DEFAULT_ORDER,
        episode_steps: benchmark.horizon,
        reward_episodes: 20,
        init: route.init,
    };
    // The policy file is read and checked before anything is created.
    let from_file = settings
        .policy
        .as_deref()
        .map(crate::learn::start_policy::read)
        .transpose()?;
    // Nothing is created before every check has passed.
    let ctx = Context::new(benchmark.clone(), file_spec, &known, &RunDir::new(out))?;
    let mut config = TrainConfig::new(
        &benchmark.name,
        &benchmark.source_text,
        settings.method,
        settings.seed,
        settings.iters,
        DynamicsConfig::Known(known.clone()),
    );
    let mut policy = the_policy(&ctx, &config, &known, None)?;
    if let (Some((file, record)), Some(path)) = (&from_file, &settings.policy) {
        let source = path.display().to_string();
        let theta = crate::learn::start_policy::known_theta(file, &source, benchmark, &policy)?;
        policy.set_params(theta.as_slice());
        config.start_policy = Some(record.clone());
    }
    let dir = RunDir::create(out)?;
    let env = BenchmarkEnv {
        benchmark: &ctx.benchmark,
        reward: &ctx.spec.reward,
        episode_steps: known.episode_steps,
    };
    let mut cegis = CegisState::new(&ctx.benchmark, policy.num_params());
    if config.start_policy.is_some() && settings.method == Method::Marvel {
        seed_verified_partition(&mut cegis, &ctx, &policy);
    }
    let state = TrainState {
        iteration: 0,
        theta: policy.params().iter().copied().collect(),
        best_abstract_loss: f64::MAX,
        seconds: 0.0,
        done: false,
        history: Vec::new(),
        learner: LearnerState::Known(KnownLearner {
            cegis,
            npg: initial_state(&env),
            verified_at: None,
        }),
    };
    dir.write_json("config.json", &config)?;
    if config.start_policy.is_some() {
        policy.save(&dir.path(START_POLICY_FILE))?;
    }
    policy.save(&dir.path("policy.json"))?;
    dir.write_progress(&[])?;
    dir.write_json("state.json", &state)?;
    Ok(dir)
}

/// Starts CEGIS from a given policy that already verifies where the verifier found it safe: on
/// the partition of S0 that `marvel verify` finds for it (up to the run's `max_parts`), at the
/// full horizon. Why: such a run is then verified at iteration 0, instead of training a safe
/// policy again over S0 as one part (and over the curriculum's short horizons, where a part
/// whose return time exceeds the horizon stays undecided). The partition only decides where
/// the loss is evaluated; the verdict is the symbolic rollout of every part either way, so
/// this cannot make a verdict wrong. A policy that does not verify starts as any start does
/// (S0 as one part), so a run continued from a partly trained policy goes on as that policy's
/// run would have.
fn seed_verified_partition(cegis: &mut CegisState, ctx: &Context, policy: &Policy) {
    let Ok(v) = verify(&ctx.benchmark, policy, &ctx.options) else {
        return;
    };
    if !v.verified {
        return;
    }
    cegis.parts = v
        .parts
        .iter()
        .map(|p| {
            (
                p.s0.lower.as_slice().to_vec(),
                p.s0.upper.as_slice().to_vec(),
            )
        })
        .collect();
    cegis.curriculum = None;
    cegis.curriculum_begun = true;
}

/// The policy a run started from a policy file starts with, as the learner took it (in
/// marvel's JSON, whatever the file's format).
pub const START_POLICY_FILE: &str = "start_policy.json";

/// Reads a known-dynamics run's configuration and state (of the one format, or converted from
/// the per-route one), with clear errors for a missing, corrupt or unknown-dynamics directory.
pub fn load(dir: &RunDir) -> Result<(TrainConfig, TrainState), RunDirError> {
    let (config, state) = dir.load()?;
    config.known(dir)?;
    Ok((config, state))
}

/// Continues the run in `dir` until it is verified, its budget (`iters`, or the configured one)
/// is used up, or `stop` is set. `on_iteration` sees each progress row (for a progress bar);
/// with `show_progress` the final sampling check shows its own ([`crate::progress`]).
pub fn run(
    dir: &RunDir,
    iters: Option<usize>,
    stop: &AtomicBool,
    show_progress: bool,
    on_iteration: &mut dyn FnMut(&ProgressRow),
) -> anyhow::Result<(Outcome, TrainState)> {
    let (mut config, mut state) = load(dir)?;
    let verified_at = |s: &TrainState| s.learner.known().and_then(|l| l.verified_at);
    // A verified run is complete whatever the budget: nothing continues, nothing is
    // rewritten. Any other run continues up to a new budget above the iterations it has done.
    if let Some(n) = iters.filter(|_| verified_at(&state).is_none()) {
        config.iters = n;
        dir.write_json("config.json", &config)?;
    }
    // A run that ended by its budget reopens when the budget is now larger (also when a run
    // was stopped after the new budget was written, before its first new iteration).
    if state.done && verified_at(&state).is_none() && state.iteration < config.iters {
        state.done = false;
    }
    let known = config.known(dir)?;
    let ctx = Context::of_run(&config, known, dir)?;
    let mut policy = the_policy(&ctx, &config, known, Some(&state.theta))?;
    let env = BenchmarkEnv {
        benchmark: &ctx.benchmark,
        reward: &ctx.spec.reward,
        episode_steps: known.episode_steps,
    };
    let mut outcome = if verified_at(&state).is_some() {
        Outcome::Verified
    } else {
        Outcome::BudgetUsed
    };
    while !state.done && verified_at(&state).is_none() && state.iteration < config.iters {
        let started = Instant::now();
        let i = state.iteration;
        let Some(learner) = state.learner.known_mut() else {
            return Err(dir.wrong_route("state.json", "known").into());
        };
        let reward = env.mean_return(&policy, known.reward_episodes, config.seed);
        let (loss, parts, verified) = match config.method {
            Method::Marvel => {
                let npg_turn = known.cegis.npg_every.is_some_and(|k| i % k == k - 1);
                if npg_turn {
                    let e = evaluate(
                        &ctx.benchmark,
                        &ctx.train,
                        &policy,
                        &learner.cegis.boxes(),
                        &ctx.options,
                        false,
                    )?;
                    let parts = learner.cegis.parts.len();
                    if !e.verified {
                        npg_step(
                            &env,
                            &mut policy,
                            &mut learner.npg,
                            &known.npg,
                            mix(config.seed, i as u64),
                        );
                    }
                    (e.loss, parts, e.verified)
                } else {
                    let it = cegis_step(
                        &ctx.benchmark,
                        &ctx.train,
                        &mut policy,
                        &mut learner.cegis,
                        &known.cegis,
                        &ctx.options,
                        mix(config.seed, i as u64),
                    )?;
                    (it.evaluation.loss, it.parts, it.evaluation.verified)
                }
            }
            Method::Npg => {
                // The baseline's abstract loss is measured as Marvel's is: the mean over a
                // partition of S0 refined up to the same cap (the verifier's, which splits the
                // worst part first). Over the unpartitioned S0 the wrapping effect of one box
                // dominates it: NPG's final Satellite policy has loss 1.4e4 on S0 as one box and
                // 0.17 over 64 parts, so the numbers would not be comparable with
                // Marvel's or the paper's. The loss is that of the mean policy, the policy the
                // verifier would certify (the Gaussian noise is exploration only).
                // A baseline policy that verifies ends the run as Marvel's does: it is the
                // policy the run reports and certifies, not the one a further step makes.
                // Measured every `npg.verify_every`-th iteration and at the last; the rows
                // between repeat the last measurement.
                let every = known.npg.verify_every.max(1);
                let measured = match state.history.last() {
                    Some(_) if i % every != 0 && i + 1 < config.iters => None,
                    _ => Some(verify(&ctx.benchmark, &policy, &ctx.options)?),
                };
                let (loss, parts, verified) = match (&measured, state.history.last()) {
                    (Some(e), _) => (e.loss, e.parts.len(), e.verified),
                    (None, Some(r)) => (r.abstract_loss, r.parts, false),
                    (None, None) => (f64::INFINITY, 0, false),
                };
                if !verified {
                    npg_step(
                        &env,
                        &mut policy,
                        &mut learner.npg,
                        &known.npg,
                        mix(config.seed, i as u64),
                    );
                }
                (loss, parts, verified)
            }
        };
        state.seconds += started.elapsed().as_secs_f64();
        state.best_abstract_loss =
            state
                .best_abstract_loss
                .min(if loss.is_finite() { loss } else { f64::MAX });
        let row = ProgressRow {
            iteration: i,
            // JSON has no infinity: a failed abstraction is recorded as f64::MAX.
            abstract_loss: if loss.is_finite() { loss } else { f64::MAX },
            reward: if reward.is_finite() { reward } else { f64::MIN },
            parts,
            seconds: state.seconds,
            model: None,
        };
        state.history.push(row.clone());
        state.iteration += 1;
        if verified {
            // The loss at iteration i is 0: the policy after i steps is verified (for NPG too:
            // the baseline's mean policy verified without verification feedback).
            learner.verified_at = Some(i);
            outcome = Outcome::Verified;
        }
        let theta: Vec<f64> = policy.params().iter().copied().collect();
        if !crate::numbers::all_finite(&theta) {
            // Nothing of this iteration is written: the directory keeps the state after the
            // last good iteration, which `--resume` continues from.
            anyhow::bail!(
                "{}: iteration {i}: the policy's parameters are no longer finite (the step diverged); \
                 the run directory keeps the state after {i} iteration(s); a smaller learning rate may help",
                dir.root.display()
            );
        }
        state.theta = theta;
        policy.save(&dir.path("policy.json"))?;
        dir.write_progress(&state.history)?;
        dir.write_json("state.json", &state)?;
        on_iteration(&row);
        if stop.load(Ordering::SeqCst)
            && verified_at(&state).is_none()
            && state.iteration < config.iters
        {
            plot_run(dir, &config, &state);
            return Ok((Outcome::Interrupted, state));
        }
    }
    if !state.done {
        let summary = finish(dir, &config, known, &ctx, &policy, &state, show_progress)?;
        state.done = true;
        dir.write_json("summary.json", &summary)?;
        dir.write_json("state.json", &state)?;
    }
    plot_run(dir, &config, &state);
    Ok((outcome, state))
}

fn plot_run(dir: &RunDir, config: &TrainConfig, state: &TrainState) {
    let points: Vec<(f64, f64)> = state
        .history
        .iter()
        .map(|r| (r.iteration as f64, r.abstract_loss))
        .collect();
    let title = format!(
        "{} ({}, seed {}): abstract safety loss",
        config.benchmark,
        config.method.name(),
        config.seed
    );
    // A plot is a convenience: a failure to draw it (e.g. no font) does not fail the run.
    let _ = plot_losses(
        &dir.path("plots/loss.png"),
        &title,
        &[(config.method.name(), &points)],
    );
}

/// The end of a run: the verified policy and its certificate (re-checked), the sampling check,
/// `summary.json`.
fn finish(
    dir: &RunDir,
    config: &TrainConfig,
    known: &KnownConfig,
    ctx: &Context,
    policy: &Policy,
    state: &TrainState,
    show_progress: bool,
) -> anyhow::Result<TrainSummary> {
    let learner = state
        .learner
        .known()
        .ok_or_else(|| dir.wrong_route("state.json", "known"))?;
    // The policy exactly as a reader of the JSON file sees it.
    let policy = Policy::from_json_str(&policy.to_json_string(), "policy.json")?;
    let (verification, parts) = match config.method {
        Method::Marvel => {
            let boxes = learner.cegis.boxes();
            let e = evaluate(
                &ctx.benchmark,
                &ctx.benchmark,
                &policy,
                &boxes,
                &ctx.options,
                false,
            )?;
            let n = boxes.len();
            (
                summarize(
                    &ctx.benchmark,
                    e.parts.into_iter().map(|p| p.result).collect(),
                ),
                n,
            )
        }
        // The baseline gets the verifier's own partitioning, up to the same cap.
        Method::Npg => {
            let v = verify(&ctx.benchmark, &policy, &ctx.options)?;
            let n = v.parts.len();
            (v, n)
        }
    };
    let mut certificate_confirmed = false;
    let (mut sampled, mut sample_violations) = (0, 0);
    if verification.verified {
        policy.save(&dir.path("verified_policy.json"))?;
        let cert = Certificate::new(&ctx.benchmark, &policy, &ctx.options, &verification);
        cert.save(&dir.path("certificate.json"))?;
        certificate_confirmed = Certificate::load(&dir.path("certificate.json"))?
            .check()
            .is_ok();
        let bar = if show_progress {
            crate::progress::progress(SAMPLING_CHECK_ROLLOUTS as u64, "sampling check")
        } else {
            indicatif::ProgressBar::hidden()
        };
        let check = sampling_check(
            &ctx.benchmark,
            &policy,
            &ctx.options,
            SAMPLING_CHECK_ROLLOUTS,
            config.seed,
            &bar,
        )?;
        bar.finish_and_clear();
        sampled = check.0;
        sample_violations = check.1;
    }
    Ok(TrainSummary {
        benchmark: config.benchmark.clone(),
        method: config.method,
        seed: config.seed,
        dims: ctx.benchmark.state_dim(),
        verified: verification.verified,
        iterations: learner.verified_at.unwrap_or(state.iteration),
        k: verification.max_k(),
        parts,
        best_abstract_loss: state.best_abstract_loss,
        final_reward: BenchmarkEnv {
            benchmark: &ctx.benchmark,
            reward: &ctx.spec.reward,
            episode_steps: known.episode_steps,
        }
        .mean_return(&policy, known.reward_episodes, config.seed),
        seconds: state.seconds,
        certificate_confirmed,
        sampled,
        sample_violations,
        scope: verification.scope(&ctx.benchmark, &policy),
        benchmark_label: Some(ctx.benchmark.label()),
        model: None,
    })
}

/// Rollouts of the sampling check at the end of a verified run.
pub const SAMPLING_CHECK_ROLLOUTS: usize = 100_000;

pub use crate::verify::sampling::sampling_check;

#[cfg(test)]
mod tests {
    use super::*;

    fn satellite() -> Benchmark {
        Benchmark::resolve("satellite").unwrap()
    }

    fn never() -> AtomicBool {
        AtomicBool::new(false)
    }

    fn hidden() -> indicatif::ProgressBar {
        indicatif::ProgressBar::hidden()
    }

    #[test]
    fn marvel_verifies_the_satellite_quickly_and_the_policy_passes_the_sampling_check() {
        let tmp = tempfile::tempdir().unwrap();
        let out = tmp.path().join("run");
        let dir = start(
            &satellite(),
            &TrainSettings::known(Method::Marvel, 0, 400),
            &out,
        )
        .unwrap();
        let (outcome, state) = run(&dir, None, &never(), false, &mut |_| {}).unwrap();
        assert_eq!(outcome, Outcome::Verified);
        let summary = dir.read_summary().unwrap();
        assert!(summary.verified && summary.iterations < 400, "{summary:?}");
        assert_eq!(state.history.last().unwrap().abstract_loss, 0.0);
        assert!(summary.certificate_confirmed);
        assert_eq!((summary.sampled, summary.sample_violations), (100_000, 0));
        // The verified policy file is the one the certificate is about.
        let cert = Certificate::load(&dir.path("certificate.json")).unwrap();
        assert!(cert.check().is_ok());
        let verified = Policy::load(&dir.path("verified_policy.json")).unwrap();
        let (n, bad) = sampling_check(
            &satellite(),
            &verified,
            &VerifyOptions::default(),
            1000,
            7,
            &hidden(),
        )
        .unwrap();
        assert_eq!((n, bad), (1000, 0));
        assert!(dir.path("plots/loss.png").is_file());
    }

    #[test]
    fn mlps_started_from_the_lqr_gain_verify_magnetic_ptr_and_inver_pendulum() {
        // From the random start neither verified within 3000 iterations; from the
        // embedded LQR gain seeds 0-2 take 3 and 42-52 iterations.
        let tmp = tempfile::tempdir().unwrap();
        for (name, budget) in [("magnetic-ptr", 20), ("inver-pendulum", 150)] {
            let b = Benchmark::resolve(name).unwrap();
            assert_eq!(TrainingSpec::of(&b).unwrap().init, PolicyInit::Lqr);
            let dir = start(
                &b,
                &TrainSettings::known(Method::Marvel, 1, budget),
                &tmp.path().join(name),
            )
            .unwrap();
            let (outcome, _) = run(&dir, None, &never(), false, &mut |_| {}).unwrap();
            assert_eq!(outcome, Outcome::Verified, "{name}");
            let summary = dir.read_summary().unwrap();
            assert!(summary.certificate_confirmed, "{name}");
            assert_eq!((summary.sampled, summary.sample_violations), (100_000, 0));
        }
    }

    #[test]
    fn the_zero_policy_fails_the_sampling_check_on_the_unstable_satellite() {
        let b = satellite();
        let zero = Policy::linear(
            crate::linalg::Matrix::zeros(1, 2),
            crate::linalg::Vector::zeros(1),
        );
        let (n, bad) =
            sampling_check(&b, &zero, &VerifyOptions::default(), 1000, 1, &hidden()).unwrap();
        assert_eq!(n, 1000);
        assert!(bad > 500, "{bad}");
    }

    #[test]
    fn the_sampling_check_counts_every_sample_on_its_progress_bar() {
        let b = satellite();
        let zero = Policy::linear(
            crate::linalg::Matrix::zeros(1, 2),
            crate::linalg::Vector::zeros(1),
        );
        let bar = indicatif::ProgressBar::hidden();
        bar.set_length(300);
        let plain =
            sampling_check(&b, &zero, &VerifyOptions::default(), 300, 1, &hidden()).unwrap();
        let counted = sampling_check(&b, &zero, &VerifyOptions::default(), 300, 1, &bar).unwrap();
        assert_eq!(bar.position(), 300);
        assert_eq!(plain, counted, "the bar does not change the result");
    }

    #[test]
    fn a_rollout_that_turns_nan_counts_as_a_sampling_violation() {
        // x: 0.5 → −5e307 → +inf → inf − inf = NaN. `x <= 0 || x >= 0` holds for every number
        // (±inf included), so only the NaN state can violate it.
        let text = r#"
name = "nan"
variables = ["x"]
actions = ["u"]
s0 = "0.5 <= x <= 0.5"
safe = "x <= 0 || x >= 0"
horizon = 3
[dynamics]
A = [[1.0]]
B = [[1.0]]
"#;
        let b = Benchmark::parse(text, "nan.toml").unwrap();
        let policy = Policy::linear(
            crate::linalg::Matrix::from_element(1, 1, -1e308),
            crate::linalg::Vector::zeros(1),
        );
        let (n, bad) =
            sampling_check(&b, &policy, &VerifyOptions::default(), 10, 1, &hidden()).unwrap();
        assert_eq!((n, bad), (10, 10));
    }

    fn bits(state: &TrainState) -> Vec<u64> {
        state.theta.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn an_interrupted_and_resumed_run_ends_with_the_same_policy_as_an_uninterrupted_one() {
        let tmp = tempfile::tempdir().unwrap();
        for method in [Method::Marvel, Method::Npg] {
            let settings = TrainSettings::known(method, 3, 25);
            let a = start(
                &satellite(),
                &settings,
                &tmp.path().join(format!("a-{}", method.name())),
            )
            .unwrap();
            let (_, whole) = run(&a, None, &never(), false, &mut |_| {}).unwrap();
            let b = start(
                &satellite(),
                &settings,
                &tmp.path().join(format!("b-{}", method.name())),
            )
            .unwrap();
            // Ctrl-C during iteration 9: the run stops after it, with a consistent directory.
            let stop = AtomicBool::new(false);
            let (outcome, part) = run(&b, None, &stop, false, &mut |row| {
                if row.iteration == 9 {
                    stop.store(true, Ordering::SeqCst);
                }
            })
            .unwrap();
            assert_eq!(outcome, Outcome::Interrupted);
            assert_eq!(part.iteration, 10);
            let reopened = RunDir::open(&b.root).unwrap();
            let (resumed_outcome, resumed) =
                run(&reopened, None, &never(), false, &mut |_| {}).unwrap();
            assert_ne!(resumed_outcome, Outcome::Interrupted);
            assert_eq!(bits(&whole), bits(&resumed), "{}", method.name());
            let losses = |s: &TrainState| {
                s.history
                    .iter()
                    .map(|r| r.abstract_loss.to_bits())
                    .collect::<Vec<_>>()
            };
            assert_eq!(losses(&whole), losses(&resumed));
            assert_eq!(whole.learner, resumed.learner);
        }
    }

    #[test]
    fn an_npg_run_whose_mean_policy_verifies_stops_there_with_that_policy_certified() {
        // Helicopter's file starts from the LQR gain, which verifies at iteration 0: the baseline
        // must report and certify that policy rather than step away from it for its whole budget.
        let tmp = tempfile::tempdir().unwrap();
        let b = Benchmark::resolve("helicopter").unwrap();
        let dir = start(&b, &TrainSettings::known(Method::Npg, 0, 40), tmp.path()).unwrap();
        let (outcome, state) = run(&dir, None, &never(), false, &mut |_| {}).unwrap();
        assert_eq!(outcome, Outcome::Verified);
        assert_eq!(state.learner.known().unwrap().verified_at, Some(0));
        assert_eq!(state.iteration, 1);
        let summary = dir.read_summary().unwrap();
        assert!(summary.verified && summary.certificate_confirmed);
        assert_eq!(summary.iterations, 0);
        let verified = Policy::load(&tmp.path().join("verified_policy.json")).unwrap();
        assert_eq!(verified.params(), the_start_policy(&dir));
    }

    #[test]
    fn an_npg_run_measured_every_fourth_iteration_repeats_each_measurement_until_the_next() {
        // The same seed measured every iteration and every 4th: the NPG steps are the same, so
        // the measured rows (0, 4, 8 and the last) agree, and the rows between repeat the last
        // measurement.
        let tmp = tempfile::tempdir().unwrap();
        let mut histories = Vec::new();
        for every in [1, 4] {
            let mut settings = TrainSettings::known(Method::Npg, 3, 10);
            settings.known_part_mut().unwrap().npg.verify_every = every;
            let dir = start(
                &satellite(),
                &settings,
                &tmp.path().join(format!("e{every}")),
            )
            .unwrap();
            let (_, state) = run(&dir, None, &never(), false, &mut |_| {}).unwrap();
            histories.push(state.history);
        }
        let (all, sparse) = (&histories[0], &histories[1]);
        assert_eq!(all.len(), sparse.len());
        let last = sparse.len() - 1;
        for (i, row) in sparse.iter().enumerate() {
            let measured_at = if i == last { i } else { i - i % 4 };
            let expected = &all[measured_at];
            assert_eq!(
                (row.abstract_loss.to_bits(), row.parts),
                (expected.abstract_loss.to_bits(), expected.parts),
                "row {i}"
            );
        }
        assert!(all.iter().any(|r| r.abstract_loss != all[0].abstract_loss));
    }

    fn the_start_policy(dir: &RunDir) -> crate::linalg::Vector {
        let (config, _) = load(dir).unwrap();
        let known = config.known(dir).unwrap();
        let ctx = Context::of_run(&config, known, dir).unwrap();
        the_policy(&ctx, &config, known, None).unwrap().params()
    }

    #[test]
    fn same_seed_gives_the_same_policy_with_one_or_two_threads() {
        let tmp = tempfile::tempdir().unwrap();
        let mut results = Vec::new();
        for threads in [1, 2] {
            let pool = rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap();
            let out = tmp.path().join(format!("t{threads}"));
            let state = pool.install(|| {
                let dir = start(
                    &satellite(),
                    &TrainSettings::known(Method::Marvel, 5, 30),
                    &out,
                )
                .unwrap();
                run(&dir, None, &never(), false, &mut |_| {}).unwrap().1
            });
            results.push(bits(&state));
        }
        assert_eq!(results[0], results[1]);
    }

    #[test]
    fn a_corrupt_or_missing_run_directory_is_a_clear_error() {
        let tmp = tempfile::tempdir().unwrap();
        let e = RunDir::open(&tmp.path().join("missing"))
            .unwrap_err()
            .to_string();
        assert!(e.contains("missing: not a run directory"), "{e}");
        let dir = start(
            &satellite(),
            &TrainSettings::known(Method::Marvel, 0, 5),
            &tmp.path().join("r"),
        )
        .unwrap();
        std::fs::write(
            dir.path("state.json"),
            "{\"iteration\": 2, \"theta\": [1.0,",
        )
        .unwrap();
        let e = run(&dir, None, &never(), false, &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("state.json: line 1, column") && e.contains("corrupt run file"),
            "{e}"
        );
        std::fs::remove_file(dir.path("state.json")).unwrap();
        let e = run(&dir, None, &never(), false, &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(e.contains("state.json: cannot read"), "{e}");
    }
}
