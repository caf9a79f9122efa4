//! The Marvel loop of the paper's Fig. 3 for environments whose dynamics are unknown (Sec. 4.2),
//! and the NPG baseline it is compared with (Sec. 5, "Baseline"), in a run directory.
//!
//! One iteration of `--method marvel`:
//!
//! 1. **sample** `rollouts` rollouts of the linear-Gaussian policy `π_θ = N(K s + k, diag σ²)` in
//!    parallel (seeded by `(seed, iteration)`), to the full horizon ([`super::unknown`]);
//! 2. **fit** the TVLG model `G[·]` to them (GMM prior, `dynamics::tvlg`), on each rollout's
//!    transitions up to and including the first that leaves φ_safe: a linear fit through the
//!    states of a fallen pole would describe neither them nor the upright ones. The model then
//!    covers the steps some rollout stayed safe; a policy counts as safe only when the model
//!    covers the whole horizon T (or the rollout's box is back in φ_reach before it ends), so
//!    the horizon grows with the policy, a curriculum the paper's loop implies;
//! 3. **verify**: the TVLG symbolic rollout of `G[π_θ]` from S0 at coverage n and its abstract
//!    loss `ℓ_D` with the gradient `g = ∇_θ ℓ_D` (`verify::tvlg`). If `ℓ_D = 0` over the whole
//!    horizon (or up to a step inside φ_reach), `π_θ` and `G` go to the run's safe-policy list;
//! 4. **update**: the KL-constrained step of Eq. 7 along `g` (Fisher from the sampled states,
//!    `kl_step`; with a backtracking line search on the model, see `eq7_step`), then the off-policy NPG step on the *same* samples: the gradient of
//!    `E[π_θ(a|s)/π_old(a|s) · Â(s, a)]` at the new θ, with GAE advantages `Â` of the old
//!    samples, normalized to mjrl's step size `δ_n` under the Fisher at the new θ (Sec. 4.2.5).
//!    With the `[tvlg]` trust region ([`TrustRegion`]; off by default) the verified loss of step 3
//!    first judges the step that led to `π_θ`: not above the best so far, it is accepted and the
//!    scale of `kl_step` and `npg_step` grows (`step_grow`); otherwise the scale shrinks
//!    (`step_shrink`) and, with `rollback`, both steps start from the best policy so far, its
//!    loss gradient taken under this iteration's model. With `explore_std`, step 1 samples the
//!    policy with its σ raised to at least that (the model's `model_policy.json`); steps 3 and 4
//!    act on `π_θ` with its own σ, and the NPG step's importance weights are against the
//!    sampling policy.
//!
//! `--method npg` does the same iterations without the Eq. 7 step (so its NPG step is on-policy,
//! every importance weight 1): it still fits a model and computes `ℓ_D`, only to report it
//! (paper Fig. 2b, 5), and a zero loss is recorded, not acted on.
//!
//! **What a safe policy means.** A zero loss says the policy is safe *with respect to the learned
//! TVLG model at coverage n* (states within n standard deviations of their mean in every
//! coordinate), not in the real environment; every report of it says so. `marvel accuracy`
//! measures how often the real environment leaves the model's boxes.
//!
//! **Reward curve.** The reward of iteration i is the mean shaped return of the rollouts
//! sampled at i (the stochastic policy, as mjrl logs it): no extra rollouts are spent on it.
//!
//! **Resume.** Every draw of iteration i is seeded from `(seed, i)` alone, the GMM's too, and the
//! learner's state (θ, the value baseline, the trust region) is written with exact float round trips after every
//! iteration, after the files it refers to: an interrupted and resumed run repeats exactly what
//! an uninterrupted run does.
//!
//! The run directory is the one of every training run ([`super::run_dir`]); what this loop
//! keeps in it beyond the shared files:
//!
//! ```text
//! RUN_DIR/
//!   config.json      dynamics.unknown: the [tvlg] settings and state_layout (checked on resume:
//!                    crate::benchmark::layout)
//!   state.json       learner.unknown: the value baseline, the safe iterations, the GMM prior,
//!                    the trust region (scale, best policy and its loss) when it is on
//!   progress.csv     the model columns: sampling,fitting,verifying,updating,model_horizon,kl,
//!                    unsafe_rollouts
//!   policy.json      the current policy
//!   model.json       the TVLG model of the last iteration, model_policy.json the policy its
//!                    rollouts were sampled from
//!   safe/iter-NNNNN/ policy.json, model.json, report.txt for every policy with zero loss
//!   summary.json     the outcome
//!   plots/loss.png, plots/reward.png
//! ```

use std::sync::atomic::{AtomicBool, Ordering};
use std::time::Instant;

use crate::benchmark::layout::StateLayout;
use crate::dynamics::gmm::Gmm;
use crate::dynamics::tvlg::{FitOptions, Trajectories, Tvlg};
use crate::learn::kl_step::{kl_constrained_step, mean_kl, TrustRegion, Verdict, FISHER_DAMPING};
use crate::learn::native_env::Episode;
use crate::learn::npg::{conjugate_gradient, discounted, gae, whiten, LinearBaseline};
use crate::learn::plot::{plot_losses, plot_values};
use crate::learn::run_dir::{
    DynamicsConfig, LearnerState, Method, ModelProgress, ModelSummary, ProgressRow, RunDir,
    RunDirError, TrainConfig, TrainState, TrainSummary, UnknownConfig, UnknownLearner,
};
use crate::learn::train::{mix, Outcome, TrainSettings};
use crate::learn::unknown::{LoopInit, LoopSettings, Samples, UnknownBenchmark};
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyKind};
use crate::verify::loss::RolloutLoss;
use crate::verify::scope::{verified_line, Actions, Model, Scope, Time};
use crate::verify::tvlg::{rollout_loss_gradient, semantics, LinearGaussianPolicy, PolicyGradient};

/// θ as the linear-Gaussian policy (K row-major, k, log σ).
pub fn policy_of(theta: &[f64], n: usize, m: usize) -> LinearGaussianPolicy {
    LinearGaussianPolicy {
        gain: Matrix::from_fn(m, n, |i, j| theta[i * n + j]),
        bias: Vector::from_fn(m, |i, _| theta[m * n + i]),
        log_std: Vector::from_fn(m, |i, _| theta[m * n + m + i]),
    }
}

pub(crate) fn theta_of(p: &LinearGaussianPolicy) -> Vec<f64> {
    let mut v: Vec<f64> = Vec::with_capacity(p.gain.len() + 2 * p.bias.len());
    for i in 0..p.gain.nrows() {
        for j in 0..p.gain.ncols() {
            v.push(p.gain[(i, j)]);
        }
    }
    v.extend(p.bias.iter());
    v.extend(p.log_std.iter());
    v
}

/// The policy file of a linear-Gaussian policy over the state of `layout`.
pub fn policy_file(p: &LinearGaussianPolicy, layout: &StateLayout) -> Policy {
    let mut policy = Policy::linear(p.gain.clone(), p.bias.clone());
    policy.log_std = Some(p.log_std.clone());
    policy.state_layout = Some(layout.id.clone());
    policy
}

/// The benchmark of a run, rebuilt from its config.
/// Its `settings` are the run's (`dynamics.unknown.tvlg`).
pub fn benchmark_of(config: &TrainConfig, dir: &RunDir) -> anyhow::Result<UnknownBenchmark> {
    let unknown = config.unknown(dir)?;
    let source = format!("{} (benchmark text)", dir.path("config.json").display());
    let mut b = UnknownBenchmark::parse(&config.benchmark_text, &source)?
        .ok_or_else(|| anyhow::anyhow!("{source}: not an unknown-dynamics benchmark"))?;
    b.settings = unknown.tvlg.clone();
    // θ, the models and the policies of the run are over the state the run was started with.
    b.state_layout().check(
        &dir.path("config.json").display().to_string(),
        Some(&unknown.state_layout),
    )?;
    Ok(b)
}

/// Starts a new run in `out`: writes `config.json`, the initial `state.json` and `policy.json`.
pub fn start(
    benchmark: &UnknownBenchmark,
    settings: &TrainSettings,
    out: &std::path::Path,
) -> anyhow::Result<RunDir> {
    let Some(route) = settings.unknown_part() else {
        anyhow::bail!(
            "benchmark `{}` has unknown dynamics (TVLG models), and the settings are for the \
             known-dynamics learner",
            benchmark.name
        );
    };
    anyhow::ensure!(settings.iters >= 1, "--iters must be at least 1");
    let mut loop_settings = benchmark.settings.clone();
    if let Some(c) = route.coverage {
        anyhow::ensure!(
            c.is_finite() && c >= 0.0,
            "--coverage must be a finite number >= 0, got {c}"
        );
        loop_settings.coverage = c;
    }
    if let Some(r) = route.rollouts {
        anyhow::ensure!(r >= 2, "--rollouts must be at least 2, got {r}");
        loop_settings.rollouts = r;
    }
    if let Some(s) = route.stop_when_safe {
        loop_settings.stop_when_safe = s;
    }
    let (n, m) = (benchmark.state_dim, benchmark.action_dim);
    // mjrl's initial linear policy: (almost) zero mean, the configured σ.
    let mut initial = LinearGaussianPolicy {
        gain: Matrix::zeros(m, n),
        bias: Vector::zeros(m),
        log_std: Vector::from_iterator(m, loop_settings.initial_std.iter().map(|s| s.ln())),
    };
    let from_file = match &settings.policy {
        Some(path) => {
            let (file, record) = crate::learn::start_policy::read(path)?;
            let (gain, bias, log_std) = crate::learn::start_policy::unknown_start(
                &file,
                &path.display().to_string(),
                benchmark,
            )?;
            initial.gain = gain;
            initial.bias = bias;
            initial.log_std = log_std.unwrap_or(initial.log_std);
            Some(record)
        }
        None => None,
    };
    let trust_region = (settings.method == Method::Marvel && loop_settings.trust().active())
        .then(|| TrustRegion::new(theta_of(&initial)));
    let dir = RunDir::create(out)?;
    let mut config = TrainConfig::new(
        &benchmark.name,
        &benchmark.source_text,
        settings.method,
        settings.seed,
        settings.iters,
        DynamicsConfig::Unknown(UnknownConfig {
            tvlg: loop_settings,
            state_layout: benchmark.state_layout().id,
        }),
    );
    config.start_policy = from_file;
    let state = TrainState {
        iteration: 0,
        theta: theta_of(&initial),
        best_abstract_loss: f64::MAX,
        seconds: 0.0,
        done: false,
        history: Vec::new(),
        learner: LearnerState::Unknown(UnknownLearner {
            baseline: LinearBaseline::default(),
            safe_iterations: Vec::new(),
            prior_gmm: None,
            first_safe_scope: None,
            trust_region,
            parts: Vec::new(),
        }),
    };
    dir.write_json("config.json", &config)?;
    let policy = policy_file(&initial, &benchmark.state_layout());
    if config.start_policy.is_some() {
        policy.save(&dir.path(crate::learn::train::START_POLICY_FILE))?;
    }
    policy.save(&dir.path("policy.json"))?;
    dir.write_progress(&[])?;
    dir.write_json("state.json", &state)?;
    Ok(dir)
}

/// Reads an unknown-dynamics run's configuration and state (of the one format, or converted
/// from the per-route one), with clear errors for a corrupt or known-dynamics directory.
pub fn load(dir: &RunDir) -> Result<(TrainConfig, TrainState), RunDirError> {
    let (config, state) = dir.load()?;
    config.unknown(dir)?;
    Ok((config, state))
}

/// The states of the reward episodes the policy acted in (steps `t < episode_len`), one per row:
/// the sample of `d^π_old` for the Fisher of Eq. 7 and of the NPG step. The states after a
/// rollout left φ_safe are left out, as gym's episode ends there: a fallen pole's large angles
/// would otherwise dominate `E[φφᵀ]` and all but freeze the gains.
fn acted_states(samples: &Samples) -> Matrix {
    let b = &samples.batch;
    let rows: usize = samples.episode_len.iter().sum();
    let mut m = Matrix::zeros(rows.max(1), b.state_dim);
    let mut r = 0;
    for i in 0..b.n {
        for t in 0..samples.episode_len[i] {
            for (j, x) in b.state(i, t).iter().enumerate() {
                m[(r, j)] = *x;
            }
            r += 1;
        }
    }
    m
}

/// Each rollout's reward episode.
fn episodes(samples: &Samples) -> Vec<Episode> {
    let b = &samples.batch;
    (0..b.n)
        .map(|i| {
            let len = samples.episode_len[i];
            Episode {
                states: (0..=len).map(|t| b.state(i, t).to_vec()).collect(),
                actions: (0..len).map(|t| b.action(i, t).to_vec()).collect(),
                rewards: b.rewards[i * b.horizon..i * b.horizon + len].to_vec(),
                terminated: samples.episode_terminated[i],
            }
        })
        .collect()
}

/// `log π(a|s)` of a linear-Gaussian policy, without the constant `−½ m log 2π`.
fn log_prob(p: &LinearGaussianPolicy, s: &[f64], a: &[f64]) -> f64 {
    let mean = &p.gain * Vector::from_column_slice(s) + &p.bias;
    mean.iter()
        .zip(a)
        .zip(p.log_std.iter())
        .map(|((mu, a), l)| {
            let z = (a - mu) / l.exp();
            -0.5 * z * z - l
        })
        .sum()
}

/// The off-policy NPG step of Sec. 4.2.5 from `current` on samples of `old`: the gradient of
/// the importance-weighted surrogate `mean(π/π_old · Â)` at `current`, with `Â` the whitened GAE
/// advantages under `baseline`, and mjrl's natural-gradient step on it: `(F + 10⁻⁴ I) x = g`
/// solved by 10 conjugate-gradient iterations warm-started at `g`, `θ += sqrt(δ_n / gᵀx) x`,
/// with `F` the Fisher at `current` on the sampled states (`E[φφᵀ]/σ_j²` per action, 2 for
/// `log σ_j`). The truncated solve is mjrl's, and what makes NPG learn here: an exact solve
/// spends the step on the directions the few samples hardly excite. Returns the new policy and
/// the largest importance weight.
fn off_policy_npg_step(
    old: &LinearGaussianPolicy,
    current: &LinearGaussianPolicy,
    episodes: &[Episode],
    baseline: &LinearBaseline,
    settings: &LoopSettings,
    fisher_states: &Matrix,
) -> (LinearGaussianPolicy, f64) {
    let (m, n) = current.gain.shape();
    let mut advantages: Vec<Vec<f64>> = episodes
        .iter()
        .map(|e| gae(e, baseline, settings.gamma, settings.gae_lambda))
        .collect();
    let count: usize = advantages.iter().map(Vec::len).sum();
    if count == 0 {
        return (current.clone(), 1.0);
    }
    whiten(&mut advantages);
    // g = mean of w · Â · ∇ log π(a|s) at θ = current; mean parameters of action j at
    // j(n+1) .. j(n+1)+n (K_j·, then k_j), log σ after them.
    let p = m * (n + 1);
    let mut g = Vector::zeros(p + m);
    let mut max_weight = 0.0f64;
    for (e, adv) in episodes.iter().zip(&advantages) {
        for (t, &a_hat) in adv.iter().enumerate() {
            let (s, a) = (&e.states[t], &e.actions[t]);
            let w = (log_prob(current, s, a) - log_prob(old, s, a)).exp();
            if !w.is_finite() {
                continue;
            }
            max_weight = max_weight.max(w);
            for j in 0..m {
                let mean: f64 =
                    current.bias[j] + (0..n).map(|l| current.gain[(j, l)] * s[l]).sum::<f64>();
                let inv_var = (-2.0 * current.log_std[j]).exp();
                let z = (a[j] - mean) * inv_var;
                let c = w * a_hat / count as f64;
                for l in 0..n {
                    g[j * (n + 1) + l] += c * z * s[l];
                }
                g[j * (n + 1) + n] += c * z;
                g[p + j] += c * ((a[j] - mean) * z - 1.0);
            }
        }
    }
    let rows = fisher_states.nrows().max(1) as f64;
    let mut phi = Matrix::from_element(fisher_states.nrows(), n + 1, 1.0);
    phi.columns_mut(0, n).copy_from(fisher_states);
    let moment = phi.tr_mul(&phi) / rows;
    let mut fisher = Matrix::zeros(p, p);
    for j in 0..m {
        let inv_var = (-2.0 * current.log_std[j]).exp();
        fisher
            .view_mut((j * (n + 1), j * (n + 1)), (n + 1, n + 1))
            .copy_from(&(&moment * inv_var));
    }
    for i in 0..p {
        fisher[(i, i)] += FISHER_DAMPING;
    }
    let x = conjugate_gradient(&fisher, &g.rows(0, p).into_owned(), 10, 1e-10);
    let mut direction = Vector::zeros(p + m);
    direction.rows_mut(0, p).copy_from(&x);
    for j in 0..m {
        direction[p + j] = g[p + j] / (2.0 + FISHER_DAMPING);
    }
    let quad = g.dot(&direction);
    if !(quad.is_finite() && quad > 0.0) {
        return (current.clone(), max_weight);
    }
    let alpha = (settings.npg_step / quad).sqrt();
    let mut next = current.clone();
    for j in 0..m {
        for l in 0..n {
            next.gain[(j, l)] += alpha * direction[j * (n + 1) + l];
        }
        next.bias[j] += alpha * direction[j * (n + 1) + n];
        next.log_std[j] += alpha * direction[p + j];
    }
    (next, max_weight)
}

/// The start of `[tvlg] init = "lqr"` ([`LoopInit::Lqr`]): the infinite-horizon LQR policy of
/// the *fitted* model, so the learner uses only what it sampled (GPS plans with LQR on its
/// fitted dynamics the same way). The choices, where the paper is silent:
///
/// - **which dynamics:** the mean `(Ā, B̄, c̄)` of the model's leading steps that every rollout
///   contributed to (before the first rollout left φ_safe): there the model is fitted around
///   S0, where the policy must keep the system; later steps describe the falling rollouts;
/// - **which cost:** Bryson's rule, `Q = diag(1/h_i²)` with `h` the half-widths of φ_reach
///   (S0 without a box-shaped φ_reach) and `R = diag(1/ū_j²)` with `ū` the half-ranges of the
///   actuator limits (1 without limits): a state at the edge of the set the policy must return
///   to costs as much as a saturated action;
/// - **which set point:** the center `s*` of that set, with the action `u*` that holds `Ā s* +
///   B̄ u* + c̄` closest to `s*` (least squares); the policy is `u = u* − K (s − s*)`.
///
/// `log σ` is kept: the loss gradient of Eq. 7 shrinks it. An error when no step has every
/// rollout or the LQR recursion does not converge on the fitted pair.
pub fn fitted_lqr_policy(
    bench: &UnknownBenchmark,
    model: &Tvlg,
    rollouts: usize,
    log_std: &Vector,
) -> Result<LinearGaussianPolicy, String> {
    let (n, m) = (model.state_dim, model.action_dim);
    let lead = model
        .steps
        .iter()
        .take_while(|s| s.samples >= rollouts)
        .count();
    if lead == 0 {
        return Err("the fitted model has no step that every rollout contributed to".into());
    }
    let mut a = Matrix::zeros(n, n);
    let mut b = Matrix::zeros(n, m);
    let mut c = Vector::zeros(n);
    for step in &model.steps[..lead] {
        a += &step.a;
        b += &step.b;
        c += &step.c;
    }
    let w = 1.0 / lead as f64;
    let (a, b, c) = (a * w, b * w, c * w);
    let (lo, hi) = match bench.reach.as_ref().and_then(|r| r.as_box(n)) {
        Some(r) => r,
        None => (
            bench.s0.lower.iter().copied().collect(),
            bench.s0.upper.iter().copied().collect(),
        ),
    };
    let target = Vector::from_fn(n, |i, _| 0.5 * (lo[i] + hi[i]));
    let q = Matrix::from_fn(n, n, |i, j| {
        let h = 0.5 * (hi[i] - lo[i]);
        if i == j && h > 0.0 {
            1.0 / (h * h)
        } else {
            0.0
        }
    });
    let limits = bench.action_limits();
    let r = Matrix::from_fn(m, m, |i, j| match (&limits, i == j) {
        (_, false) => 0.0,
        (Some((l, h)), true) if h[i] > l[i] => 4.0 / ((h[i] - l[i]) * (h[i] - l[i])),
        _ => 1.0,
    });
    let k = crate::learn::policy_init::lqr_gain(&a, &b, &q, &r)?;
    let hold = &target - &a * &target - &c;
    let u_star = b
        .clone()
        .svd(true, true)
        .solve(&hold, 1e-12)
        .map_err(|e| format!("the set-point action: {e}"))?;
    let policy = LinearGaussianPolicy {
        gain: -&k,
        bias: &u_star + &k * &target,
        log_std: log_std.clone(),
    };
    if theta_of(&policy).iter().all(|x| x.is_finite()) {
        Ok(policy)
    } else {
        Err("the LQR policy of the fitted model is not finite".into())
    }
}

/// `init = "lqr"`: the iterations (0 included) whose update may be the LQR gain of their own
/// fitted model. After iteration 0 (the zero policy's rollouts, which fall within a few steps,
/// so its model covers only those), the start is solved again from each iteration's model as
/// long as that model is shorter than the horizon, i.e. the previous LQR start's rollouts still
/// fell: each refit sees longer rollouts near the set point. Both methods run the same
/// iterations from the same seeds until then, so they still share the start. The count is our
/// choice (measured on the double pendulum, `results/unknown/README.md`).
pub const LQR_START_ITERATIONS: usize = 5;

/// What one iteration produced.
pub(crate) struct IterationResult {
    pub(crate) row: ProgressRow,
    pub(crate) policy: LinearGaussianPolicy,
    pub(crate) baseline: LinearBaseline,
    pub(crate) safe: Option<(Tvlg, RolloutLoss)>,
    pub(crate) model: Option<Tvlg>,
    /// The fit's GMM, the warm start of the next fit.
    pub(crate) prior_gmm: Option<Gmm>,
    /// The policy the rollouts were sampled from (the policy itself, or with its σ raised to
    /// `explore_std`).
    pub(crate) sampled: LinearGaussianPolicy,
    /// The trust region after this iteration's acceptance test.
    pub(crate) trust_region: Option<TrustRegion>,
    /// The sampled rollouts' initial states (where a part of S0 may be split).
    pub(crate) starts: Vec<Vec<f64>>,
}

/// The sampling policy of `policy`: its σ raised to `explore_std` where that is larger.
pub fn sampling_policy(policy: &LinearGaussianPolicy, explore_std: &[f64]) -> LinearGaussianPolicy {
    let mut p = policy.clone();
    for (l, e) in p.log_std.iter_mut().zip(explore_std) {
        *l = l.max(e.ln());
    }
    p
}

/// One iteration of Fig. 3 (or of the baseline) from `policy`, with the run's settings
/// (`bench.settings`).
pub(crate) fn iteration(
    bench: &UnknownBenchmark,
    config: &TrainConfig,
    policy: &LinearGaussianPolicy,
    baseline: &LinearBaseline,
    warm: Option<&Gmm>,
    trust: Option<&TrustRegion>,
    i: usize,
) -> anyhow::Result<IterationResult> {
    let s = &bench.settings;
    let seed = mix(config.seed, i as u64);
    let clock = Instant::now();
    let layout = bench.state_layout();
    let sampled = sampling_policy(policy, &s.explore_std);
    let samples = bench.sample(&policy_file(&sampled, &layout), s.rollouts, seed)?;
    let starts: Vec<Vec<f64>> = (0..samples.batch.n)
        .map(|r| samples.batch.state(r, 0).to_vec())
        .collect();
    let sampling = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    let applied = bench.applied_actions(&samples.batch);
    let mut data = Trajectories::from_batch(&samples.batch);
    data.actions = &applied;
    // The model describes the dynamics where the policy must keep the system: the transitions
    // of each rollout up to and including the one that leaves φ_safe.
    for (l, e) in data.lengths.iter_mut().zip(&samples.episode_len) {
        *l = (*l).min(*e);
    }
    let (model, prior_gmm) = match Tvlg::fit_warm(
        &data,
        &FitOptions {
            seed,
            regularization: s.fit_regularization,
            ..FitOptions::default()
        },
        warm,
    ) {
        Ok((model, gmm)) => (Some(layout.stamp(model)), gmm),
        Err(_) => (None, warm.cloned()),
    };
    let fitting = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    let verdict = model.as_ref().map(|model| {
        let (_, loss, grad) = rollout_loss_gradient(
            model,
            policy,
            &bench.s0,
            s.coverage,
            bench.horizon,
            &bench.safe,
            bench.reach.as_ref(),
        );
        // A model shorter than T (every rollout diverged early) proves nothing past its end.
        let complete = loss.reached || model.horizon() >= bench.horizon;
        (loss, grad, complete)
    });
    let verifying = clock.elapsed().as_secs_f64();

    let clock = Instant::now();
    let states = acted_states(&samples);
    let eps = episodes(&samples);
    // The acceptance test of the step that led to `policy`.
    let mut trust = trust.cloned();
    let verdict_of_step = trust
        .as_mut()
        .map(|t| t.judge(&theta_of(policy), abstract_loss_of(&verdict), i, &s.trust()));
    // The LQR start: at iteration 0, and again while the start's own rollouts still fall
    // before T (its model is shorter than T), for at most LQR_START_ITERATIONS iterations.
    let refit = i > 0
        && i < LQR_START_ITERATIONS
        && matches!((&verdict, &model), (Some((_, _, false)), Some(_)));
    if s.init == LoopInit::Lqr && (i == 0 || refit) {
        let model = model
            .as_ref()
            .ok_or_else(|| anyhow::anyhow!("init = \"lqr\": the TVLG fit of iteration 0 failed"))?;
        let lqr = fitted_lqr_policy(bench, model, s.rollouts, &policy.log_std)
            .map_err(|e| anyhow::anyhow!("init = \"lqr\": {e}"))?;
        let kl = mean_kl(policy, &lqr, &states);
        return Ok(IterationResult {
            row: ProgressRow {
                iteration: i,
                abstract_loss: abstract_loss_of(&verdict),
                reward: finite_reward(samples.mean_return()),
                parts: 1,
                seconds: 0.0,
                model: Some(ModelProgress {
                    sampling,
                    fitting,
                    verifying,
                    updating: clock.elapsed().as_secs_f64(),
                    model_horizon: model.horizon(),
                    kl,
                    unsafe_rollouts: samples.unsafe_rollouts(),
                }),
            },
            policy: lqr,
            baseline: fitted_baseline(baseline, &eps, s.gamma),
            safe: match verdict {
                Some((loss, _, true)) if loss.total == 0.0 => Some((model.clone(), loss)),
                _ => None,
            },
            model: Some(model.clone()),
            prior_gmm,
            sampled,
            trust_region: trust,
            starts,
        });
    }
    // The settings of this step: `kl_step` and `npg_step` times the trust region's scale.
    let mut scaled = s.clone();
    if let Some(t) = &trust {
        scaled.kl_step *= t.scale;
        scaled.npg_step *= t.scale;
    }
    // The policy the step starts from: this iteration's, or after a rejected step with
    // `rollback` the best so far, whose loss and gradient are then taken under this model.
    let best = match (&trust, verdict_of_step) {
        (Some(t), Some(Verdict::Rejected)) if s.rollback => {
            Some(policy_of(&t.best_theta, bench.state_dim, bench.action_dim))
        }
        _ => None,
    };
    let base = best.as_ref().unwrap_or(policy);
    let mut current = base.clone();
    if config.method == Method::Marvel {
        if let (Some((loss, grad, _)), Some(model)) = (&verdict, &model) {
            let rebased = best.as_ref().map(|b| {
                let (_, loss, grad) = rollout_loss_gradient(
                    model,
                    b,
                    &bench.s0,
                    s.coverage,
                    bench.horizon,
                    &bench.safe,
                    bench.reach.as_ref(),
                );
                (loss, grad)
            });
            let (loss, grad) = match &rebased {
                Some((loss, grad)) => (loss, grad),
                None => (loss, grad),
            };
            current = eq7_step(
                bench,
                model,
                base,
                grad,
                &states,
                &scaled,
                covered_loss(loss),
            );
        }
    }
    let (mut next, _) = off_policy_npg_step(&sampled, &current, &eps, baseline, &scaled, &states);
    clamp_log_std(&mut next, s.min_log_std);
    if !theta_of(&next).iter().all(|x| x.is_finite()) {
        next = current;
    }
    let kl = mean_kl(base, &next, &states);
    let baseline = fitted_baseline(baseline, &eps, s.gamma);
    let updating = clock.elapsed().as_secs_f64();

    let abstract_loss = abstract_loss_of(&verdict);
    let reward = samples.mean_return();
    let safe = match (verdict, &model) {
        (Some((loss, _, true)), Some(model)) if loss.total == 0.0 => Some((model.clone(), loss)),
        _ => None,
    };
    Ok(IterationResult {
        row: ProgressRow {
            iteration: i,
            abstract_loss,
            reward: finite_reward(reward),
            parts: 1,
            seconds: 0.0,
            model: Some(ModelProgress {
                sampling,
                fitting,
                verifying,
                updating,
                model_horizon: model.as_ref().map_or(0, Tvlg::horizon),
                kl,
                unsafe_rollouts: samples.unsafe_rollouts(),
            }),
        },
        policy: next,
        baseline,
        safe,
        model,
        prior_gmm,
        sampled,
        trust_region: trust,
        starts,
    })
}

/// mjrl refits the value baseline after the policy step, on the same samples.
fn fitted_baseline(baseline: &LinearBaseline, eps: &[Episode], gamma: f64) -> LinearBaseline {
    let mut baseline = baseline.clone();
    let returns: Vec<Vec<f64>> = eps.iter().map(|e| discounted(&e.rewards, gamma)).collect();
    baseline.fit(eps, &returns);
    baseline
}

/// The reported `ℓ_D`: f64::MAX when there is no model or the loss is not finite.
fn abstract_loss_of(verdict: &Option<(RolloutLoss, PolicyGradient, bool)>) -> f64 {
    match verdict {
        Some((loss, _, _)) if loss.total.is_finite() => loss.total,
        _ => f64::MAX,
    }
}

fn finite_reward(reward: f64) -> f64 {
    if reward.is_finite() {
        reward
    } else {
        f64::MIN
    }
}

/// The loss of the steps the model covers (the total is +∞ while the model is shorter than
/// the horizon; the line search compares what the gradient improves).
fn covered_loss(loss: &RolloutLoss) -> f64 {
    loss.safe_loss + loss.reach_loss
}

/// Backtracking factors of the Eq. 7 step.
const LINE_SEARCH: [f64; 5] = [1.0, 0.5, 0.25, 0.125, 0.0625];

/// The KL-constrained step of Eq. 7 with a backtracking line search on the model: of the steps
/// `α·Δθ`, `α ∈ LINE_SEARCH`, `Δθ` the full Eq. 7 step, the one with the lowest abstract loss
/// under this iteration's model (the largest among equals; no step if none lowers the loss).
/// The paper is silent here; a full step of fixed KL overshoots once the loss is nearly zero,
/// and a shorter step keeps the KL bound (its KL is `α²δ`). Costs one symbolic rollout per `α`.
fn eq7_step(
    bench: &UnknownBenchmark,
    model: &Tvlg,
    policy: &LinearGaussianPolicy,
    grad: &crate::verify::tvlg::PolicyGradient,
    states: &Matrix,
    s: &LoopSettings,
    loss_before: f64,
) -> LinearGaussianPolicy {
    let full = kl_constrained_step(policy, grad, states, s.kl_step).policy;
    let mut best = (loss_before, policy.clone());
    for alpha in LINE_SEARCH {
        let mut p = LinearGaussianPolicy {
            gain: &policy.gain + (&full.gain - &policy.gain) * alpha,
            bias: &policy.bias + (&full.bias - &policy.bias) * alpha,
            log_std: &policy.log_std + (&full.log_std - &policy.log_std) * alpha,
        };
        clamp_log_std(&mut p, s.min_log_std);
        let ro = crate::verify::tvlg::symbolic_rollout(
            model,
            crate::verify::tvlg::Controller::Policy(&p),
            &bench.s0,
            s.coverage,
            bench.horizon,
        );
        let l = covered_loss(&crate::verify::tvlg::tvlg_rollout_loss(
            &ro,
            bench.horizon,
            &bench.safe,
            bench.reach.as_ref(),
        ));
        if l < best.0 {
            best = (l, p);
        }
    }
    best.1
}

fn clamp_log_std(p: &mut LinearGaussianPolicy, floor: f64) {
    p.log_std.iter_mut().for_each(|l| *l = l.max(floor));
}

/// The scope of a zero TVLG loss: under the learned model at the run's coverage, with the
/// policy's Gaussian noise inside the model's state distribution (Eq. 4), for all time when the
/// boxes returned into φ_reach = S0, reach-avoid by `T'` for another φ_reach, else for the `T'`
/// steps checked.
pub fn learned_scope(bench: &UnknownBenchmark, coverage: f64, loss: &RolloutLoss) -> Scope {
    let time = if loss.reached && bench.s0_is_reach() {
        Time::Inductive { k: loss.t_prime }
    } else if loss.reached && bench.reach.is_some() {
        Time::ReachAvoid { k: loss.t_prime }
    } else {
        Time::Steps {
            steps: loss.t_prime,
        }
    };
    Scope {
        time,
        model: Model::Learned { coverage },
        actions: Actions::NoiseInModel,
    }
}

/// The report of a safe policy: what was shown and with respect to what.
pub(crate) fn safe_report(
    bench: &UnknownBenchmark,
    config: &TrainConfig,
    i: usize,
    model: &Tvlg,
    loss: &RolloutLoss,
) -> String {
    let reach = if loss.reached {
        format!(
            "; its box at step T' = {} lies inside φ_reach{}",
            loss.t_prime,
            if bench.reach.is_some() && bench.s0_is_reach() {
                " = S0, so φ_safe holds for unbounded time (an inductive invariant)"
            } else {
                ""
            }
        )
    } else {
        String::new()
    };
    format!(
        "benchmark {} ({} method, seed {}), iteration {i}\n\
         The abstract safety loss of the policy policy.json under the TVLG model model.json \
         ({} steps, fitted from {} rollouts of this policy{}) is 0: every state of the symbolic \
         rollout from S0 satisfies φ_safe at steps 1..{}{reach}.\n\
         {}.\n\
         It is not a proof about the real environment; measure how well the model covers it with\n\
           marvel accuracy {} --policy policy.json --model model.json --controller policy\n",
        config.benchmark,
        config.method.name(),
        config.seed,
        model.horizon(),
        bench.settings.rollouts,
        if bench.settings.explore_std.is_empty() {
            String::new()
        } else {
            format!(
                " with its σ raised to at least explore_std = {:?} (model_policy.json of the \
                 iteration)",
                bench.settings.explore_std
            )
        },
        loss.t_prime,
        verified_line(&learned_scope(bench, bench.settings.coverage, loss)),
        config.benchmark,
    )
}

impl UnknownBenchmark {
    /// Whether φ_reach is S0 itself (the inductive reading of Sec. 2.1).
    pub fn s0_is_reach(&self) -> bool {
        let n = self.state_dim;
        let s0 = (
            self.s0.lower.iter().copied().collect::<Vec<_>>(),
            self.s0.upper.iter().copied().collect::<Vec<_>>(),
        );
        self.reach.as_ref().and_then(|r| r.as_box(n)) == Some(s0)
    }
}

/// Continues the run in `dir` until its budget (`iters`, or the configured one) is used up, a
/// safe policy is found (when `stop_when_safe`), or `stop` is set. `on_iteration` sees each row.
pub fn run(
    dir: &RunDir,
    iters: Option<usize>,
    stop: &AtomicBool,
    on_iteration: &mut dyn FnMut(&ProgressRow),
) -> anyhow::Result<(Outcome, TrainState)> {
    let (mut config, mut state) = load(dir)?;
    // Before anything is rewritten: a run of another state layout is refused as it is.
    let bench = benchmark_of(&config, dir)?;
    let layout = bench.state_layout();
    // A run that stopped at its safe policy is complete whatever the budget: nothing continues,
    // nothing is rewritten. Any other run continues up to a new budget above the iterations it
    // has done.
    let stop_when_safe = bench.settings.stop_when_safe;
    let safe_found = |s: &TrainState| {
        stop_when_safe
            && s.learner
                .unknown()
                .is_some_and(|l| !l.safe_iterations.is_empty())
    };
    let stopped_safe = safe_found(&state);
    if let Some(n) = iters.filter(|_| !stopped_safe) {
        config.iters = n;
        dir.write_json("config.json", &config)?;
    }
    // A larger budget reopens a run that ended by its budget (also when a run was stopped
    // after the new budget was written, before its first new iteration).
    if state.done && !stopped_safe && state.iteration < config.iters {
        state.done = false;
    }
    let (n, m) = (bench.state_dim, bench.action_dim);
    anyhow::ensure!(
        state.theta.len() == m * n + 2 * m,
        "{}: field `theta`: expected {} parameters, found {}",
        dir.path("state.json").display(),
        m * n + 2 * m,
        state.theta.len()
    );
    if bench.settings.max_parts > 1 {
        return super::unknown_parts::run(dir, &config, state, &bench, stop, on_iteration);
    }
    while !state.done && !safe_found(&state) && state.iteration < config.iters {
        let started = Instant::now();
        let i = state.iteration;
        let policy = policy_of(&state.theta, n, m);
        let Some(learner) = state.learner.unknown_mut() else {
            return Err(dir.wrong_route("state.json", "unknown").into());
        };
        let it = iteration(
            &bench,
            &config,
            &policy,
            &learner.baseline,
            learner.prior_gmm.as_ref(),
            learner.trust_region.as_ref(),
            i,
        )?;
        if !crate::numbers::all_finite(&theta_of(&it.policy)) {
            // Nothing of this iteration is written: the directory keeps the state after the
            // last good iteration, which `--resume` continues from.
            anyhow::bail!(
                "{}: iteration {i}: the policy's parameters are no longer finite (the step diverged); \
                 the run directory keeps the state after {i} iteration(s)",
                dir.root.display()
            );
        }
        if let Some((model, loss)) = &it.safe {
            let sub = format!("safe/iter-{i:05}");
            std::fs::create_dir_all(dir.path(&sub)).map_err(|source| RunDirError::Write {
                path: dir.path(&sub).display().to_string(),
                source,
            })?;
            policy_file(&policy, &layout).save(&dir.path(&format!("{sub}/policy.json")))?;
            model.save(&dir.path(&format!("{sub}/model.json")))?;
            dir.write_text(
                &format!("{sub}/report.txt"),
                &safe_report(&bench, &config, i, model, loss),
            )?;
            if learner.first_safe_scope.is_none() {
                learner.first_safe_scope =
                    Some(learned_scope(&bench, bench.settings.coverage, loss));
            }
            learner.safe_iterations.push(i);
        }
        if let Some(model) = &it.model {
            // The model with the policy whose rollouts it was fitted from (for `marvel plot`).
            policy_file(&it.sampled, &layout).save(&dir.path("model_policy.json"))?;
            model.save(&dir.path("model.json"))?;
        }
        state.seconds += started.elapsed().as_secs_f64();
        let mut row = it.row;
        row.seconds = state.seconds;
        state.best_abstract_loss = state.best_abstract_loss.min(row.abstract_loss);
        state.history.push(row.clone());
        state.iteration += 1;
        learner.prior_gmm = it.prior_gmm;
        learner.trust_region = it.trust_region;
        // A safe policy is kept as the run's policy: the step after it is not taken.
        let keep = stop_when_safe && !learner.safe_iterations.is_empty();
        if !keep {
            learner.baseline = it.baseline;
            state.theta = theta_of(&it.policy);
        }
        policy_file(&policy_of(&state.theta, n, m), &layout).save(&dir.path("policy.json"))?;
        dir.write_progress(&state.history)?;
        dir.write_json("state.json", &state)?;
        on_iteration(&row);
        if stop.load(Ordering::SeqCst) && !safe_found(&state) && state.iteration < config.iters {
            plot_run(dir, &config, &bench, &state);
            return Ok((Outcome::Interrupted, state));
        }
    }
    if !state.done {
        state.done = true;
        dir.write_json("summary.json", &summary(&config, &bench, &state))?;
        dir.write_json("state.json", &state)?;
    }
    plot_run(dir, &config, &bench, &state);
    let outcome = if state
        .learner
        .unknown()
        .is_none_or(|l| l.safe_iterations.is_empty())
    {
        Outcome::BudgetUsed
    } else {
        Outcome::Verified
    };
    Ok((outcome, state))
}

/// The outcome of a run from its state (`bench` with the run's settings, [`benchmark_of`]).
pub fn summary(config: &TrainConfig, bench: &UnknownBenchmark, state: &TrainState) -> TrainSummary {
    let h = &state.history;
    let sum = |f: fn(&ModelProgress) -> f64| {
        h.iter()
            .filter_map(|r| r.model.as_ref())
            .map(f)
            .sum::<f64>()
    };
    let (safe_iterations, first_safe_scope) =
        state.learner.unknown().map_or((Vec::new(), None), |l| {
            (l.safe_iterations.clone(), l.first_safe_scope)
        });
    let first_safe = safe_iterations.first().copied();
    let coverage = bench.settings.coverage;
    TrainSummary {
        benchmark: config.benchmark.clone(),
        method: config.method,
        seed: config.seed,
        dims: bench.state_dim,
        verified: first_safe.is_some(),
        iterations: state.iteration,
        k: None,
        parts: 1,
        best_abstract_loss: state.best_abstract_loss,
        final_reward: h.last().map_or(f64::MIN, |r| r.reward),
        seconds: state.seconds,
        certificate_confirmed: false,
        sampled: 0,
        sample_violations: 0,
        scope: first_safe_scope,
        benchmark_label: None,
        model: Some(ModelSummary {
            first_safe,
            safe_iterations,
            final_abstract_loss: h.last().map_or(f64::MAX, |r| r.abstract_loss),
            best_reward: h.iter().map(|r| r.reward).fold(f64::MIN, f64::max),
            seconds_sampling: sum(|m| m.sampling),
            seconds_fitting: sum(|m| m.fitting),
            seconds_verifying: sum(|m| m.verifying),
            seconds_updating: sum(|m| m.updating),
            coverage,
            semantics: semantics(coverage),
        }),
    }
}

/// Points `(iteration, value)` of a plotted curve.
pub type Curve = Vec<(f64, f64)>;

/// `(iteration, abstract loss)` and `(iteration, reward)` of a history.
pub fn curves(history: &[ProgressRow]) -> (Curve, Curve) {
    let loss = history
        .iter()
        .map(|r| {
            let l = if r.abstract_loss == f64::MAX {
                f64::INFINITY
            } else {
                r.abstract_loss
            };
            (r.iteration as f64, l)
        })
        .collect();
    let reward = history
        .iter()
        .map(|r| (r.iteration as f64, r.reward))
        .collect();
    (loss, reward)
}

pub(crate) fn plot_run(
    dir: &RunDir,
    config: &TrainConfig,
    bench: &UnknownBenchmark,
    state: &TrainState,
) {
    let (loss, reward) = curves(&state.history);
    let name = config.method.name();
    let what = format!("{} ({name}, seed {})", config.benchmark, config.seed);
    // A plot is a convenience: a failure to draw it (e.g. no font) does not fail the run.
    let _ = plot_losses(
        &dir.path("plots/loss.png"),
        &format!(
            "{what}: TVLG abstract safety loss (n = {})",
            bench.settings.coverage
        ),
        &[(name, &loss)],
    );
    let _ = plot_values(
        &dir.path("plots/reward.png"),
        &format!("{what}: mean shaped return"),
        "mean return of the sampled rollouts",
        &[(name, &reward)],
    );
}

/// Reads the policy of a run as a policy file (for `marvel plot` and `marvel accuracy`).
pub fn current_policy(dir: &RunDir) -> anyhow::Result<Policy> {
    let policy = Policy::load(&dir.path("policy.json"))?;
    anyhow::ensure!(
        matches!(policy.kind, PolicyKind::Linear { .. }),
        "{}: expected the linear-Gaussian policy of a Marvel-loop run",
        dir.path("policy.json").display()
    );
    Ok(policy)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// An unstable linear system (eigenvalues 1.1) the learner only samples: with the initial
    /// zero-gain policy its boxes leave φ_safe within the horizon; a stabilizing gain keeps them
    /// inside.
    const UNSTABLE: &str = r#"
name = "unstable-unknown"
variables = ["x", "v"]
actions = ["u"]
action_low = [-5.0]
action_high = [5.0]
horizon = 20
s0 = "-0.1 <= x <= 0.1 && -0.1 <= v <= 0.1"
safe = "-0.6 <= x <= 0.6 && -0.6 <= v <= 0.6"
[dynamics]
A = [[1.1, 0.1], [0.0, 1.1]]
B = [[0.0], [0.1]]
[training]
policy = "linear"
alive = 1.0
[tvlg]
rollouts = 10
initial_std = [0.3]
kl_step = 0.05
npg_step = 0.05
"#;

    fn bench() -> UnknownBenchmark {
        UnknownBenchmark::parse(UNSTABLE, "unstable.toml")
            .unwrap()
            .unwrap()
    }

    fn never() -> AtomicBool {
        AtomicBool::new(false)
    }

    #[test]
    fn marvel_reaches_zero_tvlg_loss_on_an_unstable_system_and_dumps_the_safe_policy() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = start(
            &bench(),
            &TrainSettings::unknown(Method::Marvel, 1, 40),
            &tmp.path().join("run"),
        )
        .unwrap();
        let (outcome, state) = run(&dir, None, &never(), &mut |_| {}).unwrap();
        assert_eq!(outcome, Outcome::Verified, "{:?}", state.history);
        let first = state.learner.unknown().unwrap().safe_iterations[0];
        assert!(state.history[0].abstract_loss > 0.0);
        assert_eq!(state.history[first].abstract_loss, 0.0);
        assert_eq!(state.iteration, first + 1, "stops at the first safe policy");
        let sub = format!("safe/iter-{first:05}");
        let report = std::fs::read_to_string(dir.path(&format!("{sub}/report.txt"))).unwrap();
        assert!(
            report.contains("with respect to the learned TVLG model at coverage n = 5"),
            "{report}"
        );
        // The dumped pair really has zero loss: recompute it from the files alone.
        let policy = Policy::load(&dir.path(&format!("{sub}/policy.json"))).unwrap();
        let model = Tvlg::load(&dir.path(&format!("{sub}/model.json"))).unwrap();
        // Both record the state they are over (the variables of a native file).
        assert_eq!(policy.state_layout.as_deref(), Some("variables/x,v"));
        assert_eq!(model.state_layout.as_deref(), Some("variables/x,v"));
        let lg = LinearGaussianPolicy::from_policy(&policy).unwrap();
        let b = bench();
        let (_, loss, _) = rollout_loss_gradient(&model, &lg, &b.s0, 5.0, b.horizon, &b.safe, None);
        assert_eq!(loss.total, 0.0);
        let summary = dir.read_summary().unwrap();
        assert_eq!(summary.model.unwrap().first_safe, Some(first));
        assert!(summary.verified);
        assert!(dir.path("plots/loss.png").is_file() && dir.path("plots/reward.png").is_file());
        let csv = std::fs::read_to_string(dir.path("progress.csv")).unwrap();
        assert!(csv.starts_with(
            "iteration,abstract_loss,reward,parts,seconds,sampling,fitting,verifying,updating"
        ));
        assert_eq!(csv.lines().count(), first + 2);
    }

    /// `config.json` of `dir` edited by `edit`; returns the text written.
    fn edit_config(dir: &RunDir, edit: impl FnOnce(&mut UnknownConfig)) -> String {
        let (mut config, _) = load(dir).unwrap();
        match &mut config.dynamics {
            DynamicsConfig::Unknown(u) => edit(u),
            DynamicsConfig::Known(_) => panic!("{config:?}"),
        }
        dir.write_json("config.json", &config).unwrap();
        std::fs::read_to_string(dir.path("config.json")).unwrap()
    }

    #[test]
    fn a_resumed_run_of_another_state_layout_or_without_one_is_refused_before_anything_is_rewritten(
    ) {
        let tmp = tempfile::tempdir().unwrap();
        let dir = start(
            &bench(),
            &TrainSettings::unknown(Method::Marvel, 0, 1),
            &tmp.path().join("native"),
        )
        .unwrap();
        let layout = |c: &TrainConfig| c.unknown(&dir).unwrap().state_layout.clone();
        assert_eq!(layout(&load(&dir).unwrap().0), "variables/x,v");
        let other = edit_config(&dir, |c| c.state_layout = "variables/v,x".into());
        let e = run(&dir, Some(3), &never(), &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("config.json: field `state_layout` is \"variables/v,x\", expected \"variables/x,v\""),
            "{e}"
        );
        // Refused as it was: the new budget was not written, no iteration ran.
        assert_eq!(
            std::fs::read_to_string(dir.path("config.json")).unwrap(),
            other
        );
        assert_eq!(load(&dir).unwrap().1.iteration, 0);
        // A config.json without the field is refused, naming the file and the field.
        let mut v: serde_json::Value = serde_json::from_str(&other).unwrap();
        v["dynamics"]["unknown"]
            .as_object_mut()
            .unwrap()
            .remove("state_layout");
        let without = serde_json::to_string_pretty(&v).unwrap();
        std::fs::write(dir.path("config.json"), &without).unwrap();
        let e = run(&dir, Some(3), &never(), &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("config.json") && e.contains("missing field `state_layout`"),
            "{e}"
        );
        assert_eq!(
            std::fs::read_to_string(dir.path("config.json")).unwrap(),
            without
        );
        // Thrower runs record the task's current layout.
        let thrower = UnknownBenchmark::resolve("thrower").unwrap().unwrap();
        let dir = start(
            &thrower,
            &TrainSettings::unknown(Method::Marvel, 0, 1),
            &tmp.path().join("thrower"),
        )
        .unwrap();
        let (config, _) = load(&dir).unwrap();
        assert_eq!(config.unknown(&dir).unwrap().state_layout, "thrower/2");
        assert!(benchmark_of(&config, &dir).is_ok());
    }

    #[test]
    fn the_eq7_step_lowers_the_loss_on_average_where_the_npg_baseline_alone_does_not() {
        // Same seed, same budget: Marvel's mean loss over the iterations after the first few is
        // below the baseline's, which keeps its unsafe early behaviour longer.
        let tmp = tempfile::tempdir().unwrap();
        let mut means = Vec::new();
        for method in [Method::Marvel, Method::Npg] {
            let mut s = TrainSettings::unknown(method, 2, 12);
            s.unknown_part_mut().unwrap().stop_when_safe = Some(false);
            let dir = start(&bench(), &s, &tmp.path().join(method.name())).unwrap();
            let (_, state) = run(&dir, None, &never(), &mut |_| {}).unwrap();
            let tail: Vec<f64> = state.history[4..].iter().map(|r| r.abstract_loss).collect();
            means.push(tail.iter().sum::<f64>() / tail.len() as f64);
        }
        assert!(
            means[0] < means[1],
            "marvel {} vs npg {}",
            means[0],
            means[1]
        );
    }

    #[test]
    fn the_lqr_start_stabilizes_the_fitted_model_and_both_methods_start_from_it() {
        let mut b = bench();
        b.settings.init = LoopInit::Lqr;
        let tmp = tempfile::tempdir().unwrap();
        let mut theta1 = Vec::new();
        for method in [Method::Marvel, Method::Npg] {
            let mut s = TrainSettings::unknown(method, 4, 2);
            s.unknown_part_mut().unwrap().stop_when_safe = Some(false);
            let dir = start(&b, &s, &tmp.path().join(method.name())).unwrap();
            let (_, state) = run(&dir, None, &never(), &mut |_| {}).unwrap();
            let (zero, lqr) = (
                state.history[0].abstract_loss,
                state.history[1].abstract_loss,
            );
            assert!(
                zero > 1.0 && lqr < 0.1 * zero,
                "{method:?}: {:?}",
                state.history
            );
            let (_, first) = {
                let dir = start(
                    &b,
                    &TrainSettings::unknown(method, 4, 1),
                    &tmp.path().join("one"),
                )
                .unwrap();
                let out = run(&dir, None, &never(), &mut |_| {}).unwrap();
                std::fs::remove_dir_all(tmp.path().join("one")).unwrap();
                out
            };
            theta1.push(first.theta);
        }
        assert_eq!(theta1[0], theta1[1], "the same start for Marvel and NPG");
        // The start's gain stabilizes the true system (eigenvalues 1.1 open loop).
        let p = policy_of(&theta1[0], 2, 1);
        let a = Matrix::from_row_slice(2, 2, &[1.1, 0.1, 0.0, 1.1]);
        let bm = Matrix::from_row_slice(2, 1, &[0.0, 0.1]);
        let closed = &a + &bm * &p.gain;
        let radius = closed
            .complex_eigenvalues()
            .iter()
            .map(|z| z.norm())
            .fold(0.0, f64::max);
        assert!(radius < 1.0, "{closed} has spectral radius {radius}");
        assert_eq!(p.log_std[0], 0.3f64.ln(), "σ is kept");
    }

    #[test]
    fn the_lqr_start_is_solved_again_from_a_model_shorter_than_the_horizon() {
        // The double pendulum: the first LQR start's rollouts still fall before T = 100, so
        // iteration 1's update is the LQR gain of iteration 1's own fitted model, for both
        // methods alike.
        let b = UnknownBenchmark::resolve("double-pendulum")
            .unwrap()
            .unwrap();
        assert_eq!(b.settings.init, LoopInit::Lqr);
        let tmp = tempfile::tempdir().unwrap();
        let mut thetas = Vec::new();
        for method in [Method::Marvel, Method::Npg] {
            let dir = start(
                &b,
                &TrainSettings::unknown(method, 0, 2),
                &tmp.path().join(method.name()),
            )
            .unwrap();
            let (_, state) = run(&dir, None, &never(), &mut |_| {}).unwrap();
            assert!(
                state.history[1].model.unwrap().model_horizon < b.horizon,
                "{:?}",
                state.history
            );
            let model = Tvlg::load(&dir.path("model.json")).unwrap();
            let sampled = LinearGaussianPolicy::from_policy(
                &Policy::load(&dir.path("model_policy.json")).unwrap(),
            )
            .unwrap();
            let lqr = fitted_lqr_policy(&b, &model, b.settings.rollouts, &sampled.log_std).unwrap();
            assert_eq!(state.theta, theta_of(&lqr), "{method:?}");
            thetas.push(state.theta);
        }
        assert_eq!(thetas[0], thetas[1], "the same start for Marvel and NPG");
    }

    #[test]
    fn an_unknown_init_is_a_field_error() {
        let text = UNSTABLE.replace("[tvlg]\n", "[tvlg]\ninit = \"random\"\n");
        let e = UnknownBenchmark::parse(&text, "unstable.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("unstable.toml: field `tvlg.init`: expected \"zero\" or \"lqr\""),
            "{e}"
        );
    }

    #[test]
    fn the_loop_fits_with_the_files_regularization_and_refuses_one_not_above_zero() {
        assert_eq!(
            bench().settings.fit_regularization,
            FitOptions::default().regularization,
            "GPS's sig_reg when the file names none"
        );
        let text = UNSTABLE.replace("[tvlg]\n", "[tvlg]\nfit_regularization = 1e-9\n");
        let b = UnknownBenchmark::parse(&text, "unstable.toml")
            .unwrap()
            .unwrap();
        assert_eq!(b.settings.fit_regularization, 1e-9);
        let tmp = tempfile::tempdir().unwrap();
        let dir = start(
            &b,
            &TrainSettings::unknown(Method::Marvel, 0, 1),
            &tmp.path().join("run"),
        )
        .unwrap();
        run(&dir, None, &never(), &mut |_| {}).unwrap();
        let model = Tvlg::load(&dir.path("model.json")).unwrap();
        assert_eq!(model.fit.regularization, 1e-9);
        for bad in ["0.0", "-1e-6"] {
            let text =
                UNSTABLE.replace("[tvlg]\n", &format!("[tvlg]\nfit_regularization = {bad}\n"));
            let e = UnknownBenchmark::parse(&text, "unstable.toml")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("unstable.toml: field `tvlg.fit_regularization`: expected a number > 0"),
                "{e}"
            );
        }
    }

    fn bits(state: &TrainState) -> Vec<u64> {
        state.theta.iter().map(|x| x.to_bits()).collect()
    }

    #[test]
    fn an_interrupted_and_resumed_loop_ends_like_an_uninterrupted_one() {
        let tmp = tempfile::tempdir().unwrap();
        for method in [Method::Marvel, Method::Npg] {
            let mut settings = TrainSettings::unknown(method, 3, 8);
            settings.unknown_part_mut().unwrap().stop_when_safe = Some(false);
            let a = start(
                &bench(),
                &settings,
                &tmp.path().join(format!("a-{}", method.name())),
            )
            .unwrap();
            let (_, whole) = run(&a, None, &never(), &mut |_| {}).unwrap();
            let b = start(
                &bench(),
                &settings,
                &tmp.path().join(format!("b-{}", method.name())),
            )
            .unwrap();
            let stop = AtomicBool::new(false);
            let (outcome, part) = run(&b, None, &stop, &mut |row| {
                if row.iteration == 2 {
                    stop.store(true, Ordering::SeqCst);
                }
            })
            .unwrap();
            assert_eq!(outcome, Outcome::Interrupted);
            assert_eq!(part.iteration, 3);
            let (_, resumed) =
                run(&RunDir::open(&b.root).unwrap(), None, &never(), &mut |_| {}).unwrap();
            assert_eq!(bits(&whole), bits(&resumed), "{}", method.name());
            let losses = |s: &TrainState| {
                s.history
                    .iter()
                    .map(|r| (r.abstract_loss.to_bits(), r.reward.to_bits()))
                    .collect::<Vec<_>>()
            };
            assert_eq!(losses(&whole), losses(&resumed));
            assert_eq!(whole.learner, resumed.learner);
        }
    }

    /// The unstable system with the acceptance test, the adaptive scale and the exploration σ.
    fn trusted_bench() -> UnknownBenchmark {
        let text = UNSTABLE.replace(
            "[tvlg]\n",
            "[tvlg]\nrollback = true\nstep_shrink = 0.5\nstep_grow = 2.0\nstep_scale_max = 4.0\n\
             explore_std = [0.5]\n",
        );
        UnknownBenchmark::parse(&text, "unstable.toml")
            .unwrap()
            .unwrap()
    }

    #[test]
    fn a_resumed_run_with_the_trust_region_ends_like_an_uninterrupted_one() {
        let tmp = tempfile::tempdir().unwrap();
        let mut settings = TrainSettings::unknown(Method::Marvel, 3, 10);
        settings.unknown_part_mut().unwrap().stop_when_safe = Some(false);
        let a = start(&trusted_bench(), &settings, &tmp.path().join("a")).unwrap();
        let (_, whole) = run(&a, None, &never(), &mut |_| {}).unwrap();
        let b = start(&trusted_bench(), &settings, &tmp.path().join("b")).unwrap();
        let stop = AtomicBool::new(false);
        let (outcome, _) = run(&b, None, &stop, &mut |row| {
            if row.iteration == 4 {
                stop.store(true, Ordering::SeqCst);
            }
        })
        .unwrap();
        assert_eq!(outcome, Outcome::Interrupted);
        let (_, resumed) =
            run(&RunDir::open(&b.root).unwrap(), None, &never(), &mut |_| {}).unwrap();
        assert_eq!(bits(&whole), bits(&resumed));
        assert_eq!(whole.learner, resumed.learner);
        let tr = whole
            .learner
            .unknown()
            .unwrap()
            .trust_region
            .clone()
            .unwrap();
        // The best is the lowest verified loss of the run, at the iteration it was sampled.
        let lowest = whole
            .history
            .iter()
            .map(|r| r.abstract_loss)
            .fold(f64::MAX, f64::min);
        assert_eq!(tr.best_loss, lowest);
        assert_eq!(whole.history[tr.best_iteration].abstract_loss, lowest);
        assert!(tr.scale >= 0.01 && tr.scale <= 4.0, "{tr:?}");
    }

    #[test]
    fn the_rollouts_are_sampled_with_the_exploration_sigma_and_the_policy_keeps_its_own() {
        let tmp = tempfile::tempdir().unwrap();
        let mut b = trusted_bench();
        b.settings.initial_std = vec![0.1];
        let dir = start(
            &b,
            &TrainSettings::unknown(Method::Marvel, 0, 1),
            &tmp.path().join("run"),
        )
        .unwrap();
        run(&dir, None, &never(), &mut |_| {}).unwrap();
        let sampled = Policy::load(&dir.path("model_policy.json")).unwrap();
        assert_eq!(sampled.log_std.unwrap()[0], 0.5f64.ln());
        let policy = Policy::load(&dir.path("policy.json")).unwrap();
        assert!(policy.log_std.unwrap()[0] < 0.5f64.ln());
        // Without explore_std the rollouts are the policy's own.
        assert_eq!(
            sampling_policy(&policy_of(&[1.0, 2.0, 0.0, -1.0], 2, 1), &[]),
            policy_of(&[1.0, 2.0, 0.0, -1.0], 2, 1)
        );
        assert_eq!(
            sampling_policy(&policy_of(&[1.0, 2.0, 0.0, 0.0], 2, 1), &[0.5]).log_std[0],
            0.0,
            "a larger σ is kept"
        );
    }

    #[test]
    fn the_loop_directory_is_told_apart_from_a_known_dynamics_run() {
        let tmp = tempfile::tempdir().unwrap();
        let dir = start(
            &bench(),
            &TrainSettings::unknown(Method::Npg, 0, 1),
            &tmp.path().join("r"),
        )
        .unwrap();
        assert!(dir.read_config().unwrap().is_unknown());
        std::fs::write(dir.path("state.json"), "{\"iteration\": 1,").unwrap();
        let e = run(&dir, None, &never(), &mut |_| {})
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("state.json: line 1, column") && e.contains("corrupt run file"),
            "{e}"
        );
    }
}
