//! `marvel train`: a run of Marvel's CEGIS loop or the NPG baseline in a run directory
//! ([`super::run_dir`]), one iteration at a time, each iteration's state written atomically so
//! that Ctrl-C, a kill or a crash leaves a directory `--resume` continues from.
//!
//! Every random draw of iteration `i` is seeded from `(seed, i)` alone (NPG episodes, black-box
//! directions) and the reward evaluation from the seed alone, so a resumed run repeats exactly
//! what an uninterrupted run would have done, whatever the number of threads.

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use rand::Rng;

use crate::benchmark::Benchmark;
use crate::learn::cegis::{cegis_step, evaluate, CegisConfig, CegisState, Gradient};
use crate::learn::native_env::BenchmarkEnv;
use crate::learn::npg::{initial_state, npg_step, NpgConfig};
use crate::learn::plot::plot_losses;
use crate::learn::policy_init::initial_policy;
use crate::learn::run_dir::{Method, ProgressRow, RunConfig, RunDir, RunDirError, RunState, Summary, RUN_FORMAT};
use crate::learn::training::TrainingSpec;
use crate::policy::{Policy, PolicyDomain};
use crate::rollout::rollout_rng;
use crate::verify::certificate::Certificate;
use crate::verify::{closed_loop, summarize, verify, VerifyOptions, DEFAULT_ORDER};

/// The settings a user chooses for a new run (the rest comes from the benchmark).
#[derive(Debug, Clone)]
pub struct TrainSettings {
    pub method: Method,
    pub seed: u64,
    pub iters: usize,
    pub gradient: Gradient,
    /// Overrides the benchmark's `training.learning_rate`.
    pub learning_rate: Option<f64>,
    /// Overrides the benchmark's `training.max_parts`.
    pub max_parts: Option<usize>,
    pub patience: usize,
    pub npg_every: Option<usize>,
    pub npg: NpgConfig,
    pub domain: PolicyDomain,
}

impl TrainSettings {
    pub fn new(method: Method, seed: u64, iters: usize) -> TrainSettings {
        TrainSettings {
            method,
            seed,
            iters,
            gradient: Gradient::WhiteBox,
            learning_rate: None,
            max_parts: None,
            patience: 10,
            npg_every: None,
            npg: NpgConfig::default(),
            domain: PolicyDomain::DeepPoly,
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

fn mix(seed: u64, i: u64) -> u64 {
    // SplitMix64 of (seed, i): distinct, well-spread seeds per iteration.
    let mut z = seed ^ i.wrapping_mul(0x9E37_79B9_7F4A_7C15).wrapping_add(0xD1B5_4A32_D192_ED03);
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
            message: format!("field `domain`: expected \"deeppoly\" or \"deepz\", found \"{other}\""),
        }),
    }
}

/// Everything a run works with, rebuilt from `config.json`.
struct Context {
    benchmark: Benchmark,
    spec: TrainingSpec,
    options: VerifyOptions,
}

fn context(config: &RunConfig, dir: &RunDir) -> anyhow::Result<Context> {
    let source = format!("{} (benchmark text)", dir.path("config.json").display());
    let benchmark = Benchmark::parse(&config.benchmark_text, &source)?;
    let spec = TrainingSpec::of(&benchmark)?;
    let options = VerifyOptions {
        domain: parse_domain(&config.domain, dir)?,
        order: config.order,
        max_parts: config.cegis.max_parts,
    };
    Ok(Context {
        benchmark,
        spec,
        options,
    })
}

fn the_policy(ctx: &Context, config: &RunConfig, theta: &[f64]) -> anyhow::Result<Policy> {
    let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
    let mut policy = initial_policy(&ctx.spec.policy, ctx.benchmark.state_dim(), ctx.benchmark.action_dim(), &mut rng);
    if theta.len() != policy.num_params() {
        anyhow::bail!(
            "state.json: field `theta`: expected {} parameters for the benchmark's policy, found {}",
            policy.num_params(),
            theta.len()
        );
    }
    if !theta.is_empty() {
        policy.set_params(theta);
    }
    Ok(policy)
}

/// Starts a new run in `dir`: writes `config.json`, the initial `state.json` and `policy.json`.
pub fn start(benchmark: &Benchmark, settings: &TrainSettings, out: &std::path::Path) -> anyhow::Result<RunDir> {
    let spec = TrainingSpec::of(benchmark)?;
    if settings.iters == 0 {
        anyhow::bail!("--iters must be at least 1");
    }
    let dir = RunDir::create(out)?;
    let config = RunConfig {
        format: RUN_FORMAT.to_string(),
        marvel_version: env!("CARGO_PKG_VERSION").to_string(),
        benchmark: benchmark.name.clone(),
        benchmark_text: benchmark.source_text.clone(),
        method: settings.method,
        seed: settings.seed,
        iters: settings.iters,
        cegis: CegisConfig {
            gradient: settings.gradient,
            learning_rate: settings.learning_rate.unwrap_or(spec.learning_rate),
            max_parts: settings.max_parts.unwrap_or(spec.max_parts),
            patience: settings.patience.max(1),
            npg_every: settings.npg_every.filter(|k| *k >= 2),
        },
        npg: settings.npg,
        domain: domain_name(settings.domain),
        order: DEFAULT_ORDER,
        episode_steps: benchmark.horizon,
        reward_episodes: 20,
    };
    let ctx = context(&config, &dir)?;
    let policy = the_policy(&ctx, &config, &[])?;
    let env = BenchmarkEnv {
        benchmark: &ctx.benchmark,
        reward: &ctx.spec.reward,
        episode_steps: config.episode_steps,
    };
    let state = RunState {
        iteration: 0,
        theta: policy.params().iter().copied().collect(),
        cegis: CegisState::new(&ctx.benchmark, policy.num_params()),
        npg: initial_state(&env),
        best_abstract_loss: f64::MAX,
        verified_at: None,
        seconds: 0.0,
        done: false,
        history: Vec::new(),
    };
    dir.write_json("config.json", &config)?;
    policy.save(&dir.path("policy.json"))?;
    dir.write_progress(&[])?;
    dir.write_json("state.json", &state)?;
    Ok(dir)
}

/// Reads a run's configuration and state, with clear errors for a missing or corrupt directory.
pub fn load(dir: &RunDir) -> Result<(RunConfig, RunState), RunDirError> {
    let config: RunConfig = dir.read_json("config.json")?;
    if config.format != RUN_FORMAT {
        return Err(RunDirError::Invalid {
            path: dir.path("config.json").display().to_string(),
            message: format!("format is \"{}\", expected \"{RUN_FORMAT}\"", config.format),
        });
    }
    let state: RunState = dir.read_json("state.json")?;
    if state.history.len() != state.iteration {
        return Err(RunDirError::Invalid {
            path: dir.path("state.json").display().to_string(),
            message: format!("{} progress rows for {} iterations", state.history.len(), state.iteration),
        });
    }
    Ok((config, state))
}

/// Continues the run in `dir` until it is verified, its budget (`iters`, or the configured one)
/// is used up, or `stop` is set. `on_iteration` sees each progress row (for a progress bar).
pub fn run(
    dir: &RunDir,
    iters: Option<usize>,
    stop: &AtomicBool,
    on_iteration: &mut dyn FnMut(&ProgressRow),
) -> anyhow::Result<(Outcome, RunState)> {
    let (mut config, mut state) = load(dir)?;
    if let Some(n) = iters {
        config.iters = n;
        dir.write_json("config.json", &config)?;
    }
    let ctx = context(&config, dir)?;
    let mut policy = the_policy(&ctx, &config, &state.theta)?;
    let env = BenchmarkEnv {
        benchmark: &ctx.benchmark,
        reward: &ctx.spec.reward,
        episode_steps: config.episode_steps,
    };
    let s0 = vec![crate::verify::s0_box(&ctx.benchmark)];
    let mut outcome = if state.verified_at.is_some() { Outcome::Verified } else { Outcome::BudgetUsed };
    while !state.done && state.verified_at.is_none() && state.iteration < config.iters {
        let started = Instant::now();
        let i = state.iteration;
        let reward = env.mean_return(&policy, config.reward_episodes, config.seed);
        let (loss, parts, verified) = match config.method {
            Method::Marvel => {
                let npg_turn = config.cegis.npg_every.is_some_and(|k| i % k == k - 1);
                if npg_turn {
                    let e = evaluate(&ctx.benchmark, &policy, &state.cegis.boxes(), &ctx.options, false)?;
                    let parts = state.cegis.parts.len();
                    if !e.verified {
                        npg_step(&env, &mut policy, &mut state.npg, &config.npg, mix(config.seed, i as u64));
                    }
                    (e.loss, parts, e.verified)
                } else {
                    let it = cegis_step(
                        &ctx.benchmark,
                        &mut policy,
                        &mut state.cegis,
                        &config.cegis,
                        &ctx.options,
                        mix(config.seed, i as u64),
                    )?;
                    (it.evaluation.loss, it.parts, it.evaluation.verified)
                }
            }
            Method::Npg => {
                let e = evaluate(&ctx.benchmark, &policy, &s0, &ctx.options, false)?;
                npg_step(&env, &mut policy, &mut state.npg, &config.npg, mix(config.seed, i as u64));
                (e.loss, 1, e.verified)
            }
        };
        state.seconds += started.elapsed().as_secs_f64();
        state.best_abstract_loss = state.best_abstract_loss.min(if loss.is_finite() { loss } else { f64::MAX });
        let row = ProgressRow {
            iteration: i,
            abstract_loss: loss,
            reward,
            parts,
            seconds: state.seconds,
        };
        state.history.push(row.clone());
        state.iteration += 1;
        if verified && config.method == Method::Marvel {
            // The loss at iteration i is 0: the policy after i steps is verified.
            state.verified_at = Some(i);
            outcome = Outcome::Verified;
        }
        state.theta = policy.params().iter().copied().collect();
        policy.save(&dir.path("policy.json"))?;
        dir.write_progress(&state.history)?;
        dir.write_json("state.json", &state)?;
        on_iteration(&row);
        if stop.load(Ordering::SeqCst) && state.verified_at.is_none() && state.iteration < config.iters {
            plot_run(dir, &config, &state);
            return Ok((Outcome::Interrupted, state));
        }
    }
    if !state.done {
        let summary = finish(dir, &config, &ctx, &policy, &state)?;
        state.done = true;
        dir.write_json("summary.json", &summary)?;
        dir.write_json("state.json", &state)?;
    }
    plot_run(dir, &config, &state);
    Ok((outcome, state))
}

fn plot_run(dir: &RunDir, config: &RunConfig, state: &RunState) {
    let points: Vec<(f64, f64)> = state.history.iter().map(|r| (r.iteration as f64, r.abstract_loss)).collect();
    let title = format!("{} ({}, seed {}): abstract safety loss", config.benchmark, config.method.name(), config.seed);
    // A plot is a convenience: a failure to draw it (e.g. no font) does not fail the run.
    let _ = plot_losses(&dir.path("plots/loss.png"), &title, &[(config.method.name(), &points)]);
}

/// The end of a run: the verified policy and its certificate (re-checked), the sampling check,
/// `summary.json`.
fn finish(dir: &RunDir, config: &RunConfig, ctx: &Context, policy: &Policy, state: &RunState) -> anyhow::Result<Summary> {
    // The policy exactly as a reader of the JSON file sees it.
    let policy = Policy::from_json_str(&policy.to_json_string(), "policy.json")?;
    let (verification, parts) = match config.method {
        Method::Marvel => {
            let boxes = state.cegis.boxes();
            let e = evaluate(&ctx.benchmark, &policy, &boxes, &ctx.options, false)?;
            let n = boxes.len();
            (summarize(&ctx.benchmark, e.parts.into_iter().map(|p| p.result).collect()), n)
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
        certificate_confirmed = Certificate::load(&dir.path("certificate.json"))?.check().is_ok();
        let check = sampling_check(&ctx.benchmark, &policy, &ctx.options, 100_000, config.seed)?;
        sampled = check.0;
        sample_violations = check.1;
    }
    Ok(Summary {
        benchmark: config.benchmark.clone(),
        method: config.method,
        seed: config.seed,
        dims: ctx.benchmark.state_dim(),
        verified: verification.verified,
        iterations: state.verified_at.unwrap_or(state.iteration),
        k: verification.max_k(),
        parts,
        best_abstract_loss: state.best_abstract_loss,
        final_reward: BenchmarkEnv {
            benchmark: &ctx.benchmark,
            reward: &ctx.spec.reward,
            episode_steps: config.episode_steps,
        }
        .mean_return(&policy, config.reward_episodes, config.seed),
        seconds: state.seconds,
        certificate_confirmed,
        sampled,
        sample_violations,
    })
}

/// The sampling check: `n` initial states drawn uniformly from S0 (sample `i` from
/// `rollout_rng(seed, i)`), each simulated concretely for T steps. A sample violates the
/// property if it leaves φ_safe at a step `1..=T` before meeting φ_reach — when φ_reach is S0
/// (an inductive proof of unbounded safety) every one of the T steps must be safe — or, with a
/// φ_reach other than S0, never meets it within T. Returns `(n, violations)`.
pub fn sampling_check(
    benchmark: &Benchmark,
    policy: &Policy,
    options: &VerifyOptions,
    n: usize,
    seed: u64,
) -> anyhow::Result<(usize, usize)> {
    let cl = closed_loop(benchmark, policy, options)?;
    let inductive = benchmark.reach_is_s0();
    let reach = if inductive { None } else { benchmark.reach.as_ref() };
    let (lo, hi) = &benchmark.s0;
    let violations: usize = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut rng = rollout_rng(seed ^ 0x5A5A_5A5A, i);
            let mut s: Vec<f64> = lo.iter().zip(hi).map(|(&l, &h)| if h > l { rng.gen_range(l..=h) } else { l }).collect();
            let mut next = vec![0.0; s.len()];
            for _ in 0..benchmark.horizon {
                cl.concrete_step(&s, &mut next);
                std::mem::swap(&mut s, &mut next);
                if !benchmark.safe.holds(&s) {
                    return 1;
                }
                if reach.is_some_and(|r| r.holds(&s)) {
                    return 0;
                }
            }
            usize::from(reach.is_some())
        })
        .sum();
    Ok((n, violations))
}
