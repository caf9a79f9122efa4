//! Benchmarks whose dynamics the learner does not know (paper Sec. 4.2, 5.2), as seen by the
//! Marvel loop of Fig. 3 ([`super::marvel_loop`]): an environment it can only *sample*, the
//! properties, and the loop's settings.
//!
//! Two kinds of file are unknown-dynamics benchmarks:
//!
//! - a MuJoCo benchmark file (`[mujoco] task = ...`, e.g. `hopper`): the physics are MuJoCo's;
//! - a known-dynamics benchmark file with a `[tvlg]` table (e.g. `cartpole-unknown`): its
//!   `[dynamics]` only *simulate* the environment. The learner never reads them; it sees the
//!   sampled states, actions and rewards, exactly as it sees MuJoCo's.
//!
//! The `[tvlg]` table (every field optional; the defaults are shown):
//!
//! ```toml
//! [tvlg]
//! rollouts = 50          # rollouts of π_θ per iteration (the paper's 50)
//! coverage = 5.0         # n of the n·σ widening (Sec. 4.2.3)
//! kl_step = 0.01         # δ of Eq. 7: the mean KL the verification step may move the policy
//! npg_step = 0.02        # mjrl's normalized step δ_n (twice the KL) of the off-policy NPG step
//! initial_std = [1.0]    # σ of the initial policy N(0·s + 0, σ²), per action
//! min_log_std = -3.0     # floor of log σ after every step (mjrl's)
//! gamma = 0.995          # GAE discount (mjrl's)
//! gae_lambda = 0.97      # GAE λ (mjrl's)
//! stop_when_safe = true  # end the run at the first policy with zero abstract loss
//! process_noise = []    # native files only: std of a Gaussian disturbance added to each
//!                        # state variable after every step (empty: deterministic)
//! process_noise_low = []   # and the bounds each draw is clipped to, one number <= 0 per
//! process_noise_high = []  # state variable (>= 0 for high); empty: unbounded
//! init = "zero"          # or "lqr": after iteration 0's fit, start from the LQR gain of the
//!                        # FITTED model (learn::marvel_loop::fitted_lqr_policy), both methods;
//!                        # re-solved while the model is shorter than T (at most 5 iterations)
//! # MuJoCo files only: where rollouts start. "task": the task's own (gym's) reset; "s0":
//! # uniformly in the S0 box, as a natively simulated file always starts (for the tasks whose
//! # verification state determines the simulator state: double pendulum, Hopper, Reacher,
//! # Pusher; derived coordinates are read back and a start outside S0 is drawn again; when the
//! # file is read, at least 10 of 10 000 seeded draws must lie in S0, or the error names the
//! # file, `s0`, and the variable that fell outside most often).
//! reset = "task"
//! # The acceptance test of the steps (learn::kl_step::TrustRegion): a step is accepted when
//! # the verified loss of the policy it led to (under the model of that policy's own rollouts)
//! # is not above the best so far. The step scale multiplies kl_step and npg_step.
//! rollback = false       # after a rejected step, step again from the best policy so far
//! step_shrink = 1.0      # the scale's factor after a rejected step, in (0, 1]
//! step_grow = 1.0        # the scale's factor after an accepted step, >= 1
//! step_scale_min = 0.01  # the bounds of the scale (it starts at 1)
//! step_scale_max = 1.0
//! explore_std = []       # the least σ of the SAMPLING policy per action (empty: the policy's
//!                        # own σ); the verified, stepped and stored policy keeps its σ
//! fit_regularization = 1e-6  # GPS's sig_reg, added to the [x, u] block of each step's joint
//!                        # covariance before conditioning (dynamics::tvlg); it is also a floor
//!                        # of about fit_regularization on each coordinate's Σ_t (the
//!                        # conditional variance of a coordinate the inputs predict exactly is
//!                        # var·λ/(var + λ) ≈ λ), whatever the coordinate's units
//! max_parts = 1          # input-space partitioning (learn::unknown_parts): up to this many
//!                        # parts of S0, each with its own policy, rollouts (starting in it)
//!                        # and TVLG model; 1: one model over S0
//! split_patience = 3     # a part whose loss stays positive for this many iterations without
//!                        # a 1 % improvement is bisected (while parts < max_parts)
//! # MuJoCo files only (a known-dynamics file shapes its reward in [training]):
//! safety_weight = 10.0   # reward − safety_weight·L(s', φ_safe)
//! unsafe_penalty = 100.0 # and − unsafe_penalty at the first step that leaves φ_safe
//! ```
//!
//! **Rollouts are sampled to the full horizon** (a rollout that leaves φ_safe keeps running), so
//! the TVLG model covers every step of T and the abstract loss sees the whole horizon. The
//! *reward* of a rollout, for NPG, is the episode up to and including its first unsafe step (gym's
//! termination), with the penalty on that step. A MuJoCo rollout that diverges ends there.
//!
//! **The policy sees the verification state.** The loop's policy is linear-Gaussian over the
//! state the model is fitted on (Sec. 4.2), so that Eq. 5 closes the loop exactly. For Hopper
//! that is gym's observation without its ±10 velocity clip.

use std::sync::{Arc, OnceLock};

use rand::Rng;
use rand_distr::StandardNormal;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::absint::IntervalBox;
use crate::benchmark::layout::{LayoutError, StateLayout};
use crate::benchmark::mujoco::{MujocoBenchmark, MujocoBenchmarkError};
use crate::benchmark::{Benchmark, BenchmarkError};
use crate::dynamics::tvlg::Tvlg;
use crate::env::mujoco::load_task_model;
use crate::env::{Env, EnvError, MujocoEnv, TaskInfo, Transition, TASKS};
use crate::learn::native_env::BenchmarkEnv;
use crate::learn::training::{RewardSpec, TrainingSpec};
use crate::policy::Policy;
use crate::rollout::{rollout_rng, sample, Batch, RolloutConfig};
use crate::sim::Model;
use crate::spec::Property;

/// The `[tvlg]` settings, with defaults filled in.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct LoopSettings {
    pub rollouts: usize,
    pub coverage: f64,
    pub kl_step: f64,
    pub npg_step: f64,
    pub initial_std: Vec<f64>,
    pub min_log_std: f64,
    pub gamma: f64,
    pub gae_lambda: f64,
    pub stop_when_safe: bool,
    pub safety_weight: f64,
    pub unsafe_penalty: f64,
    /// The policy the loop starts from.
    pub init: LoopInit,
    /// Std of the Gaussian disturbance `N(0, diag(σ²))` added to the state after every step of
    /// a natively simulated environment (empty: deterministic). The learner does not know it;
    /// the fitted `Σ_t` must find it.
    #[serde(default)]
    pub process_noise: Vec<f64>,
    /// Bounds each disturbance draw is clipped to, `w_i = clamp(σ_i z, low_i, high_i)` (empty:
    /// unbounded), e.g. a lead car's acceleration limits in ACC. The clip leaves the random
    /// stream as it is: one standard normal per variable and step, bounded or not.
    #[serde(default)]
    pub process_noise_low: Vec<f64>,
    #[serde(default)]
    pub process_noise_high: Vec<f64>,
    /// Where a MuJoCo rollout starts.
    pub reset: ResetFrom,
    /// `FitOptions::regularization` of every fit of the loop (GPS's 1e-6 when the benchmark
    /// names none). The conditional covariance of the fit carries a
    /// floor of about this value on every coordinate's `Σ_t`, which a long horizon
    /// accumulates: at 1e-6, √Σ ≈ 1.5·10⁻³ per step (with the degrees-of-freedom factor), a
    /// ±0.075 box after 100 steps at n = 5 on a coordinate that never moves (Thrower's goal).
    pub fit_regularization: f64,
    /// The acceptance test of the loop's steps (`learn::kl_step::TrustRegion`): on a step whose
    /// policy's verified loss is above the best so far, the next step starts from the best
    /// policy again.
    #[serde(default)]
    pub rollback: bool,
    /// The factor on the step scale (of `kl_step` and `npg_step`) after a rejected step.
    #[serde(default = "one")]
    pub step_shrink: f64,
    /// The factor on the step scale after an accepted step.
    #[serde(default = "one")]
    pub step_grow: f64,
    /// The bounds of the step scale.
    #[serde(default = "default_step_scale_min")]
    pub step_scale_min: f64,
    #[serde(default = "one")]
    pub step_scale_max: f64,
    /// The least σ of the sampling (exploration) policy per action: the rollouts are sampled
    /// with `max(σ, explore_std)`, while the policy that is verified, stepped and stored keeps
    /// its own σ (empty: the rollouts are sampled from the policy itself).
    #[serde(default)]
    pub explore_std: Vec<f64>,
    /// Input-space partitioning of S0 (`learn::unknown_parts`): the cap on the number of parts,
    /// each with its own policy, rollouts and TVLG model. 1 (the default): one model over S0.
    #[serde(default = "one_part", skip_serializing_if = "is_one_part")]
    pub max_parts: usize,
    /// Iterations a part's loss may stay positive without a 1 % improvement of its best before
    /// the part is bisected (while there are fewer than `max_parts` parts).
    #[serde(
        default = "default_split_patience",
        skip_serializing_if = "is_default_split_patience"
    )]
    pub split_patience: usize,
}

fn one_part() -> usize {
    1
}

fn is_one_part(n: &usize) -> bool {
    *n == 1
}

/// `split_patience` when the file names none.
pub const DEFAULT_SPLIT_PATIENCE: usize = 3;

fn default_split_patience() -> usize {
    DEFAULT_SPLIT_PATIENCE
}

fn is_default_split_patience(n: &usize) -> bool {
    *n == DEFAULT_SPLIT_PATIENCE
}

fn one() -> f64 {
    1.0
}

fn default_step_scale_min() -> f64 {
    0.01
}

impl LoopSettings {
    /// The trust-region settings of the loop's steps.
    pub fn trust(&self) -> crate::learn::kl_step::TrustSettings {
        crate::learn::kl_step::TrustSettings {
            rollback: self.rollback,
            shrink: self.step_shrink,
            grow: self.step_grow,
            min_scale: self.step_scale_min,
            max_scale: self.step_scale_max,
        }
    }
}

/// GPS's `sig_reg` (`FitOptions::default().regularization`).
fn default_fit_regularization() -> f64 {
    crate::dynamics::tvlg::FitOptions::default().regularization
}

/// Where the rollouts of a MuJoCo benchmark start.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ResetFrom {
    /// The task's own reset (gym's distribution; S0 must contain its support, or be the hull
    /// of seeded resets).
    #[default]
    Task,
    /// A uniform draw from the S0 box, set as the simulator state (the task's reset runs
    /// first, for the coordinates outside the verification state): the initial distribution
    /// of a natively simulated benchmark. For an S0 smaller than the task's reset, so that
    /// the rollouts, the fit and `marvel accuracy` all start where the verifier does.
    S0,
}

/// The policy a Marvel-loop run starts from.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum LoopInit {
    /// mjrl's: `N(0·s + 0, σ²)` with the configured σ, for every iteration.
    #[default]
    Zero,
    /// Iteration 0 samples the zero policy and fits the model as usual; its policy update is
    /// replaced by the LQR gain of that *fitted* model (the learner never reads the
    /// environment's equations), for both methods alike, so the comparison of Marvel and NPG
    /// starts from the same policy at iteration 1. While the start's own rollouts still fall
    /// before the horizon (the model is shorter than T), the gain is solved again from each
    /// iteration's model, up to `marvel_loop::LQR_START_ITERATIONS` iterations in all.
    Lqr,
}

#[derive(Deserialize, Default)]
#[serde(deny_unknown_fields)]
struct TvlgTable {
    rollouts: Option<usize>,
    coverage: Option<f64>,
    kl_step: Option<f64>,
    npg_step: Option<f64>,
    initial_std: Option<Vec<f64>>,
    min_log_std: Option<f64>,
    gamma: Option<f64>,
    gae_lambda: Option<f64>,
    stop_when_safe: Option<bool>,
    safety_weight: Option<f64>,
    unsafe_penalty: Option<f64>,
    init: Option<String>,
    process_noise: Option<Vec<f64>>,
    process_noise_low: Option<Vec<f64>>,
    process_noise_high: Option<Vec<f64>>,
    reset: Option<String>,
    fit_regularization: Option<f64>,
    rollback: Option<bool>,
    step_shrink: Option<f64>,
    step_grow: Option<f64>,
    step_scale_min: Option<f64>,
    step_scale_max: Option<f64>,
    explore_std: Option<Vec<f64>>,
    max_parts: Option<usize>,
    split_patience: Option<usize>,
}

/// A benchmark as `marvel train` takes it, its file read and parsed once: known dynamics, or
/// unknown dynamics (a MuJoCo task, or a file with a `[tvlg]` table).
#[derive(Debug, Clone)]
pub enum TrainBenchmark {
    Known(Box<Benchmark>),
    Unknown(Box<UnknownBenchmark>),
}

impl TrainBenchmark {
    /// The unknown-dynamics benchmark, if it is one.
    pub fn unknown(self) -> Option<UnknownBenchmark> {
        match self {
            TrainBenchmark::Unknown(b) => Some(*b),
            TrainBenchmark::Known(_) => None,
        }
    }
}

/// An unknown-dynamics benchmark-file error: the file, the field and what was expected.
#[derive(Debug, thiserror::Error)]
pub enum UnknownError {
    #[error(transparent)]
    Benchmark(#[from] BenchmarkError),
    #[error(transparent)]
    Mujoco(#[from] MujocoBenchmarkError),
    #[error("{file}: field `tvlg.{field}`: {message}")]
    Field {
        file: String,
        field: String,
        message: String,
    },
    /// An S0 rollouts are drawn from uniformly that has no finite width in some variable.
    #[error("{file}: field `s0`: {message}")]
    S0 { file: String, message: String },
    #[error(
        "`{0}` is not an unknown-dynamics benchmark (a MuJoCo benchmark, or a benchmark file with a [tvlg] table)"
    )]
    NotUnknown(String),
    #[error(transparent)]
    Env(#[from] EnvError),
}

/// What generates the samples.
#[derive(Debug, Clone)]
pub enum Plant {
    /// A known-dynamics benchmark's equations, used only as a simulator.
    Native {
        benchmark: Box<Benchmark>,
        reward: RewardSpec,
    },
    /// A MuJoCo task (its model loaded once, shared by every worker's `Data`).
    Mujoco {
        benchmark: Box<MujocoBenchmark>,
        model: Arc<Model>,
    },
}

/// An unknown-dynamics benchmark, ready to sample.
#[derive(Debug, Clone)]
pub struct UnknownBenchmark {
    pub name: String,
    /// The file text (a run directory keeps it, so it does not depend on files outside).
    pub source_text: String,
    /// What the file is called in errors (its path, `<embedded NAME>`, or a run's config.json).
    pub source_file: String,
    pub variables: Vec<String>,
    pub state_dim: usize,
    pub action_dim: usize,
    pub horizon: usize,
    pub s0: IntervalBox,
    pub safe: Property,
    pub reach: Option<Property>,
    pub settings: LoopSettings,
    pub plant: Plant,
    /// Task resets (`reset = "task"`) outside S0 are drawn again, so that every rollout starts
    /// in S0: set for a part of S0 ([`UnknownBenchmark::restricted`]), off for S0 itself.
    pub reject_outside_s0: bool,
}

/// A batch of rollouts to the full horizon, with each rollout's reward episode.
#[derive(Debug, Clone)]
pub struct Samples {
    /// States `[n, T+1, state_dim]`, actions and shaped rewards `[n, T]`.
    pub batch: Batch,
    /// Steps of rollout `i`'s reward episode: up to and including its first unsafe step.
    pub episode_len: Vec<usize>,
    /// The reward episode ended by leaving φ_safe (or by divergence), not by the horizon.
    pub episode_terminated: Vec<bool>,
}

impl Samples {
    /// Mean undiscounted shaped return of the reward episodes.
    pub fn mean_return(&self) -> f64 {
        let b = &self.batch;
        let total: f64 = (0..b.n)
            .map(|i| {
                b.rewards[i * b.horizon..i * b.horizon + self.episode_len[i]]
                    .iter()
                    .sum::<f64>()
            })
            .sum();
        total / b.n.max(1) as f64
    }

    /// Rollouts whose reward episode ended by leaving φ_safe (or by divergence).
    pub fn unsafe_rollouts(&self) -> usize {
        self.episode_terminated.iter().filter(|&&t| t).count()
    }
}

fn read_settings(
    tvlg: Option<&toml::Value>,
    file: &str,
    (state_dim, action_dim): (usize, usize),
    required: bool,
) -> Result<Option<LoopSettings>, UnknownError> {
    let mujoco = !required;
    let field = |field: &str, message: String| UnknownError::Field {
        file: file.to_string(),
        field: field.to_string(),
        message,
    };
    let table: TvlgTable = match tvlg {
        None if required => return Ok(None),
        None => TvlgTable::default(),
        Some(v) => v
            .clone()
            .try_into()
            .map_err(|e: toml::de::Error| field("*", e.message().to_string()))?,
    };
    let positive = |v: Option<f64>, default: f64, name: &str| match v {
        None => Ok(default),
        Some(x) => crate::numbers::positive(x).map_err(|m| field(name, m)),
    };
    let nonneg = |v: Option<f64>, default: f64, name: &str| match v {
        None => Ok(default),
        Some(x) => crate::numbers::non_negative(x).map_err(|m| field(name, m)),
    };
    let unit = |v: Option<f64>, default: f64, name: &str| match v {
        None => Ok(default),
        Some(x) => crate::numbers::unit_interval(x).map_err(|m| field(name, m)),
    };
    let rollouts = match table.rollouts {
        None => 50,
        Some(n) => crate::numbers::at_least(n, 2).map_err(|m| field("rollouts", m))?,
    };
    let initial_std = match table.initial_std {
        None => vec![1.0; action_dim],
        Some(v) if v.len() != action_dim => {
            return Err(field(
                "initial_std",
                format!(
                    "expected {action_dim} numbers (one per action), found {}",
                    v.len()
                ),
            ))
        }
        Some(v) if v.iter().any(|x| !(x.is_finite() && *x > 0.0)) => {
            return Err(field("initial_std", "expected numbers > 0".into()))
        }
        Some(v) => v,
    };
    let min_log_std = match table.min_log_std {
        None => -3.0,
        Some(x) if x.is_finite() => x,
        Some(x) => {
            return Err(field(
                "min_log_std",
                format!("expected a finite number, found {x}"),
            ))
        }
    };
    let init = match table.init.as_deref() {
        None | Some("zero") => LoopInit::Zero,
        Some("lqr") => LoopInit::Lqr,
        Some(other) => {
            return Err(field(
                "init",
                format!("expected \"zero\" or \"lqr\", found \"{other}\""),
            ))
        }
    };
    let process_noise = match table.process_noise {
        None => Vec::new(),
        Some(_) if mujoco => {
            return Err(field(
                "process_noise",
                "only a natively simulated benchmark takes a process noise (MuJoCo's physics are its own)".into(),
            ))
        }
        Some(v) if v.len() != state_dim => {
            return Err(field(
                "process_noise",
                format!(
                    "expected {state_dim} numbers (one per state variable), found {}",
                    v.len()
                ),
            ))
        }
        Some(v) if v.iter().any(|x| !(x.is_finite() && *x >= 0.0)) => {
            return Err(field("process_noise", "expected numbers >= 0".into()))
        }
        Some(v) => v,
    };
    let bound = |v: Option<Vec<f64>>, name: &str, sign: f64| match v {
        None => Ok(Vec::new()),
        Some(_) if process_noise.is_empty() => Err(field(
            name,
            "a bound of the process noise needs `tvlg.process_noise`".into(),
        )),
        Some(v) if v.len() != state_dim => Err(field(
            name,
            format!(
                "expected {state_dim} numbers (one per state variable), found {}",
                v.len()
            ),
        )),
        Some(v) if v.iter().any(|x| x.is_nan() || sign * x < 0.0) => Err(field(
            name,
            format!(
                "expected numbers {} 0 (the noise is centred at 0)",
                if sign > 0.0 { ">=" } else { "<=" }
            ),
        )),
        Some(v) => Ok(v),
    };
    let process_noise_low = bound(table.process_noise_low, "process_noise_low", -1.0)?;
    let process_noise_high = bound(table.process_noise_high, "process_noise_high", 1.0)?;
    let reset = match table.reset.as_deref() {
        None => ResetFrom::Task,
        Some(_) if !mujoco => {
            return Err(field(
                "reset",
                "only a MuJoCo benchmark takes a reset (a natively simulated one always starts uniformly in S0)".into(),
            ))
        }
        Some("task") => ResetFrom::Task,
        Some("s0") => ResetFrom::S0,
        Some(other) => {
            return Err(field(
                "reset",
                format!("expected \"task\" or \"s0\", found \"{other}\""),
            ))
        }
    };
    let step_shrink = match table.step_shrink {
        None => 1.0,
        Some(x) if x > 0.0 && x <= 1.0 => x,
        Some(x) => {
            return Err(field(
                "step_shrink",
                format!("expected a number in (0, 1], found {x}"),
            ))
        }
    };
    let step_grow = match table.step_grow {
        None => 1.0,
        Some(x) if x.is_finite() && x >= 1.0 => x,
        Some(x) => {
            return Err(field(
                "step_grow",
                format!("expected a finite number >= 1, found {x}"),
            ))
        }
    };
    let step_scale_min = positive(table.step_scale_min, 0.01, "step_scale_min")?;
    let step_scale_max = positive(table.step_scale_max, 1.0, "step_scale_max")?;
    if !(step_scale_min <= 1.0 && 1.0 <= step_scale_max) {
        return Err(field(
            "step_scale_min",
            format!(
                "expected step_scale_min <= 1 <= step_scale_max (the scale starts at 1), found \
                 {step_scale_min} and {step_scale_max}"
            ),
        ));
    }
    let explore_std = match table.explore_std {
        None => Vec::new(),
        Some(v) if v.len() != action_dim => {
            return Err(field(
                "explore_std",
                format!(
                    "expected {action_dim} numbers (one per action), found {}",
                    v.len()
                ),
            ))
        }
        Some(v) if v.iter().any(|x| !(x.is_finite() && *x > 0.0)) => {
            return Err(field("explore_std", "expected numbers > 0".into()))
        }
        Some(v) => v,
    };
    let max_parts = match table.max_parts {
        None => 1,
        Some(n) => crate::numbers::at_least(n, 1).map_err(|m| field("max_parts", m))?,
    };
    let trust_region = table.rollback == Some(true)
        || table.step_shrink.is_some_and(|x| x != 1.0)
        || table.step_grow.is_some_and(|x| x != 1.0);
    if max_parts > 1 && trust_region {
        return Err(field(
            "max_parts",
            "a partition of S0 cannot be combined with the trust region (`rollback`, \
             `step_shrink`, `step_grow`): each part takes its own steps without an acceptance test"
                .into(),
        ));
    }
    Ok(Some(LoopSettings {
        rollback: table.rollback.unwrap_or(false),
        step_shrink,
        step_grow,
        step_scale_min,
        step_scale_max,
        explore_std,
        max_parts,
        split_patience: table.split_patience.unwrap_or(DEFAULT_SPLIT_PATIENCE),
        reset,
        fit_regularization: positive(
            table.fit_regularization,
            default_fit_regularization(),
            "fit_regularization",
        )?,
        process_noise,
        process_noise_low,
        process_noise_high,
        init,
        rollouts,
        coverage: nonneg(
            table.coverage,
            crate::verify::tvlg::DEFAULT_COVERAGE,
            "coverage",
        )?,
        kl_step: positive(table.kl_step, 0.01, "kl_step")?,
        npg_step: positive(table.npg_step, 0.02, "npg_step")?,
        initial_std,
        min_log_std,
        gamma: unit(table.gamma, 0.995, "gamma")?,
        gae_lambda: unit(table.gae_lambda, 0.97, "gae_lambda")?,
        stop_when_safe: table.stop_when_safe.unwrap_or(true),
        safety_weight: nonneg(table.safety_weight, 10.0, "safety_weight")?,
        unsafe_penalty: nonneg(table.unsafe_penalty, 100.0, "unsafe_penalty")?,
    }))
}

impl UnknownBenchmark {
    /// The actuator limits `(low, high)` the environment clips every action to, if any.
    pub fn action_limits(&self) -> Option<(Vec<f64>, Vec<f64>)> {
        match &self.plant {
            Plant::Native { benchmark, .. } => benchmark.action_bounds.clone(),
            Plant::Mujoco { model, .. } => {
                let r = model.ctrl_range();
                if r.iter()
                    .all(|(l, h)| l.is_finite() && h.is_finite() && l < h)
                {
                    Some((
                        r.iter().map(|x| x.0).collect(),
                        r.iter().map(|x| x.1).collect(),
                    ))
                } else {
                    None
                }
            }
        }
    }

    /// The actions of `batch` as the environment applied them (clipped to the actuator limits):
    /// what the model's `B_t` must describe. The batch keeps the sampled actions, which the
    /// policy's likelihood ratios need.
    pub fn applied_actions(&self, batch: &Batch) -> Vec<f64> {
        let mut out = batch.actions.clone();
        if let Some((lo, hi)) = self.action_limits() {
            let m = batch.act_dim;
            for (k, a) in out.iter_mut().enumerate() {
                *a = a.clamp(lo[k % m], hi[k % m]);
            }
        }
        out
    }

    /// The layout of the state the loop's models, runs and policies are over
    /// ([`crate::benchmark::layout`]): the MuJoCo task's versioned verification state, or a
    /// natively simulated file's variables.
    pub fn state_layout(&self) -> StateLayout {
        match &self.plant {
            Plant::Mujoco { benchmark, .. } => StateLayout::of_task(benchmark.task),
            Plant::Native { .. } => StateLayout::of_variables(&self.variables),
        }
    }

    /// Checks that a policy file fed this benchmark's state (a loop policy) was written for its
    /// layout: a policy over the verification state records it (`state_layout`).
    pub fn check_policy_layout(&self, policy: &Policy, file: &str) -> Result<(), LayoutError> {
        self.state_layout()
            .check(file, policy.state_layout.as_deref())
    }

    /// Checks that a TVLG model was fitted over this benchmark's state layout.
    pub fn check_model_layout(&self, model: &Tvlg, file: &str) -> Result<(), LayoutError> {
        self.state_layout()
            .check(file, model.state_layout.as_deref())
    }

    /// `spec` (a file path, or an embedded name) as an unknown-dynamics benchmark, or
    /// `Ok(None)` when it names a known-dynamics benchmark without a `[tvlg]` table.
    pub fn resolve(spec: &str) -> Result<Option<UnknownBenchmark>, UnknownError> {
        Ok(UnknownBenchmark::resolve_any(spec)?.unknown())
    }

    /// `spec` (a file path, or an embedded name) read and parsed once, as the benchmark of
    /// whichever dynamics it has.
    pub fn resolve_any(spec: &str) -> Result<TrainBenchmark, UnknownError> {
        let path = std::path::Path::new(spec);
        let embedded_mujoco = crate::benchmark::mujoco::EMBEDDED_MUJOCO
            .iter()
            .find(|(n, _)| *n == spec);
        let (text, file) = if path.is_file() {
            let text = crate::io::input::read_text(path, crate::io::input::BENCHMARK_FILE)
                .map_err(|e| BenchmarkError::Read(spec.to_string(), e))?;
            (text, spec.to_string())
        } else if let Some((name, text)) = embedded_mujoco {
            (text.to_string(), format!("<embedded {name}>"))
        } else {
            match crate::benchmark::EMBEDDED.iter().find(|(n, _)| *n == spec) {
                Some((name, text)) => (text.to_string(), format!("<embedded {name}>")),
                None => return Err(BenchmarkError::Unknown(spec.to_string()).into()),
            }
        };
        UnknownBenchmark::parse_any(&text, &file)
    }

    /// Parses a file's text (`file` names it in errors); `Ok(None)` for a known-dynamics file
    /// without a `[tvlg]` table.
    pub fn parse(text: &str, file: &str) -> Result<Option<UnknownBenchmark>, UnknownError> {
        Ok(UnknownBenchmark::parse_any(text, file)?.unknown())
    }

    /// Parses a file's text (`file` names it in errors) as the benchmark of whichever dynamics
    /// it has.
    pub fn parse_any(text: &str, file: &str) -> Result<TrainBenchmark, UnknownError> {
        // The text is read as TOML once here; the `[tvlg]` table is taken from this reading. A
        // file TOML cannot read (e.g. `1e400`) still goes to the parser of its kind, so that
        // the error is TOML's, with its line, and not the other parser's "unknown field".
        let table = toml::from_str::<toml::Table>(text).ok();
        let tvlg = table.as_ref().and_then(|t| t.get("tvlg"));
        let is_mujoco = table.as_ref().map_or_else(
            || text.lines().any(|l| l.trim_start().starts_with("[mujoco]")),
            |t| t.contains_key("mujoco"),
        );
        if is_mujoco {
            let b = MujocoBenchmark::parse(text, file)?;
            let (info, model) = load_task_model(b.task.name, None)?;
            let Some(settings) = read_settings(tvlg, file, (info.verif_dim, info.act_dim), false)?
            else {
                return Err(UnknownError::NotUnknown(file.to_string()));
            };
            let mut env = MujocoEnv::new(info, model.clone())?;
            let s0 = b.s0_box(&mut env)?;
            if settings.reset == ResetFrom::S0 {
                let center: Vec<f64> = (0..info.verif_dim)
                    .map(|i| 0.5 * (s0.lower[i] + s0.upper[i]))
                    .collect();
                if env.set_verification_state(&center).is_none() {
                    return Err(UnknownError::Field {
                        file: file.to_string(),
                        field: "reset".into(),
                        message: format!(
                            "\"s0\" needs a task whose verification state determines the simulator state (double-pendulum, hopper, reacher, pusher); {}'s holds derived coordinates",
                            info.name
                        ),
                    });
                }
                check_uniform_width(&s0, &b.variables, file)?;
                // Before anything is written: an S0 whose derived coordinates the draws (almost)
                // never meet is an error in the file, not in a rollout of iteration 0.
                check_s0_starts(&mut env, &s0, file, &b.variables)?;
            }
            return Ok(TrainBenchmark::Unknown(Box::new(UnknownBenchmark {
                name: b.name.clone(),
                source_text: text.to_string(),
                source_file: file.to_string(),
                variables: b.variables.clone(),
                state_dim: info.verif_dim,
                action_dim: info.act_dim,
                horizon: b.horizon,
                s0,
                safe: b.safe.clone(),
                reach: b.reach.clone(),
                settings,
                plant: Plant::Mujoco {
                    benchmark: Box::new(b),
                    model,
                },
                reject_outside_s0: false,
            })));
        }
        let b = Benchmark::parse(text, file)?;
        let Some(settings) = read_settings(tvlg, file, (b.state_dim(), b.action_dim()), true)?
        else {
            return Ok(TrainBenchmark::Known(Box::new(b)));
        };
        let spec = TrainingSpec::of(&b).map_err(|e| UnknownError::Field {
            file: file.to_string(),
            field: "*".into(),
            message: e.to_string(),
        })?;
        // Every rollout of a native file starts uniformly in S0.
        let s0 = crate::verify::s0_box(&b);
        check_uniform_width(&s0, &b.variables, file)?;
        Ok(TrainBenchmark::Unknown(Box::new(UnknownBenchmark {
            name: b.name.clone(),
            source_text: text.to_string(),
            source_file: file.to_string(),
            variables: b.variables.clone(),
            state_dim: b.state_dim(),
            action_dim: b.action_dim(),
            horizon: b.horizon,
            s0,
            safe: b.safe.clone(),
            reach: b.reach.clone(),
            settings,
            plant: Plant::Native {
                reward: spec.reward,
                benchmark: Box::new(b),
            },
            reject_outside_s0: false,
        })))
    }

    /// The benchmark with S0 replaced by `part` (a box inside S0), whose rollouts all start in
    /// `part`: a natively simulated file and `reset = "s0"` draw uniformly from it, and
    /// `reset = "task"` draws the task's reset again until its verification state lies in it.
    pub fn restricted(&self, part: &IntervalBox) -> UnknownBenchmark {
        let mut b = self.clone();
        b.s0 = part.clone();
        b.reject_outside_s0 = true;
        if let Plant::Native { benchmark, .. } = &mut b.plant {
            benchmark.s0 = (
                part.lower.iter().copied().collect(),
                part.upper.iter().copied().collect(),
            );
        }
        b
    }

    /// `n` rollouts of `policy` (over the verification state) to the full horizon, rollout `i`
    /// seeded by `rollout_rng(seed, i)`: bit-identical whatever the number of threads.
    pub fn sample(&self, policy: &Policy, n: usize, seed: u64) -> Result<Samples, UnknownError> {
        let mut batch = match &self.plant {
            Plant::Native { benchmark, reward } => sample_native(
                benchmark,
                reward,
                policy,
                n,
                self.horizon,
                seed,
                &ProcessNoise::of(&self.settings),
            ),
            Plant::Mujoco { benchmark, model } => {
                let info = benchmark.task;
                let view = state_feedback_info(info);
                let start_box = StartBox {
                    s0: &self.s0,
                    file: &self.source_file,
                    variables: &self.variables,
                };
                let start = (self.settings.reset == ResetFrom::S0).then_some(start_box);
                let within = (self.settings.reset == ResetFrom::Task && self.reject_outside_s0)
                    .then_some(start_box);
                sample(
                    || {
                        Ok(StateFeedback {
                            env: MujocoEnv::new(info, model.clone())?,
                            info: view,
                            start,
                            within,
                        })
                    },
                    policy,
                    RolloutConfig {
                        n,
                        horizon: self.horizon,
                        seed,
                        threads: rayon::current_num_threads(),
                        ignore_termination: true,
                    },
                    &|| {},
                )?
            }
        };
        let mut episode_len = vec![0; n];
        let mut episode_terminated = vec![false; n];
        for i in 0..n {
            let len = batch.lengths[i];
            let first_unsafe = (1..=len).find(|&t| !self.safe.holds(batch.state(i, t)));
            episode_len[i] = first_unsafe.unwrap_or(len);
            episode_terminated[i] = first_unsafe.is_some() || batch.diverged[i];
            if let Plant::Mujoco { .. } = &self.plant {
                // gym's reward, shaped with the safety penalty on the step that leaves φ_safe.
                let s = &self.settings;
                for t in 0..episode_len[i] {
                    let next = batch.state(i, t + 1);
                    let violation = self.safe.loss(next);
                    let mut r = batch.rewards[i * batch.horizon + t];
                    if !violation.is_finite() || violation > 0.0 {
                        r -= s.unsafe_penalty + s.safety_weight * violation.min(1e6);
                    }
                    batch.rewards[i * batch.horizon + t] = if r.is_finite() { r } else { -1e9 };
                }
            }
        }
        Ok(Samples {
            batch,
            episode_len,
            episode_terminated,
        })
    }
}

/// The disturbance of a natively simulated environment: `w_i = clamp(σ_i z_i, low_i, high_i)`,
/// `z_i` standard normal.
struct ProcessNoise<'a> {
    std: &'a [f64],
    low: &'a [f64],
    high: &'a [f64],
}

impl<'a> ProcessNoise<'a> {
    fn of(settings: &'a LoopSettings) -> Self {
        ProcessNoise {
            std: &settings.process_noise,
            low: &settings.process_noise_low,
            high: &settings.process_noise_high,
        }
    }

    /// One draw (`None` for a deterministic environment).
    fn draw(&self, rng: &mut impl Rng) -> Option<Vec<f64>> {
        (!self.std.is_empty()).then(|| {
            self.std
                .iter()
                .enumerate()
                .map(|(i, sd)| {
                    let w = sd * rng.sample::<f64, _>(StandardNormal);
                    let lo = self.low.get(i).copied().unwrap_or(f64::NEG_INFINITY);
                    let hi = self.high.get(i).copied().unwrap_or(f64::INFINITY);
                    // max/min, not clamp: no panic on a hand-edited config.json's bounds.
                    w.max(lo).min(hi)
                })
                .collect()
        })
    }
}

/// One natively simulated rollout's rows (padded to the horizon).
struct NativeRollout {
    states: Vec<f64>,
    actions: Vec<f64>,
    rewards: Vec<f64>,
    len: usize,
    diverged: bool,
}

/// Rollouts of a known-dynamics benchmark used as a simulator, to the full horizon.
fn sample_native(
    benchmark: &Benchmark,
    reward: &RewardSpec,
    policy: &Policy,
    n: usize,
    horizon: usize,
    seed: u64,
    process_noise: &ProcessNoise,
) -> Batch {
    let env = BenchmarkEnv {
        benchmark,
        reward,
        episode_steps: horizon,
    };
    let (sd, ad) = (benchmark.state_dim(), benchmark.action_dim());
    let rollouts: Vec<NativeRollout> = (0..n)
        .into_par_iter()
        .map(|i| {
            let mut rng = rollout_rng(seed, i);
            let mut s = env.reset(&mut rng);
            let mut states = Vec::with_capacity((horizon + 1) * sd);
            let mut actions = Vec::with_capacity(horizon * ad);
            let mut rewards = Vec::with_capacity(horizon);
            states.extend_from_slice(&s);
            let mut a = vec![0.0; ad];
            let mut len = 0;
            let mut diverged = false;
            for _ in 0..horizon {
                policy.sample_action(&s, &mut rng, &mut a);
                let disturbance = process_noise.draw(&mut rng);
                let (next, r, _) = env.step_disturbed(&s, &a, disturbance.as_deref());
                actions.extend_from_slice(&a);
                rewards.push(r);
                len += 1;
                if next.iter().any(|x| !x.is_finite()) {
                    // Like a diverged MuJoCo step: the state is not meaningful; the rollout ends.
                    states.extend(next.iter().map(|_| 0.0));
                    diverged = true;
                    break;
                }
                states.extend_from_slice(&next);
                s = next;
            }
            states.resize((horizon + 1) * sd, 0.0);
            actions.resize(horizon * ad, 0.0);
            rewards.resize(horizon, 0.0);
            NativeRollout {
                states,
                actions,
                rewards,
                len,
                diverged,
            }
        })
        .collect();
    let mut batch = Batch {
        task: benchmark.name.clone(),
        n,
        horizon,
        seed,
        state_dim: sd,
        obs_dim: sd,
        act_dim: ad,
        states: Vec::with_capacity(n * (horizon + 1) * sd),
        observations: Vec::new(),
        actions: Vec::with_capacity(n * horizon * ad),
        rewards: Vec::with_capacity(n * horizon),
        lengths: Vec::with_capacity(n),
        terminated: Vec::with_capacity(n),
        diverged: Vec::with_capacity(n),
    };
    for r in rollouts {
        batch.states.extend(r.states);
        batch.actions.extend(r.actions);
        batch.rewards.extend(r.rewards);
        batch.lengths.push(r.len);
        batch.terminated.push(false);
        batch.diverged.push(r.diverged);
    }
    batch.observations = batch.states.clone();
    batch
}

/// Refuses an S0 box that rollouts cannot be drawn from uniformly: a variable whose width
/// `upper − lower` is not a finite number (e.g. `-1e308 <= q0 <= 1e308`, whose width overflows
/// to infinity; uniform sampling needs a finite one). Checked when the file is read, before any
/// output exists (also for a known-dynamics file by `marvel train`, whose reward episodes and
/// sampling check start there too).
pub fn check_uniform_width(
    s0: &IntervalBox,
    variables: &[String],
    file: &str,
) -> Result<(), UnknownError> {
    for (i, (&l, &h)) in s0.lower.iter().zip(s0.upper.iter()).enumerate() {
        if !(h - l).is_finite() {
            return Err(UnknownError::S0 {
                file: file.to_string(),
                message: format!(
                    "variable `{}` ranges over [{l:e}, {h:e}], whose width is not a finite number; rollouts start uniformly in S0, which needs a finite width in every variable",
                    variables.get(i).map_or("?", |v| v.as_str())
                ),
            });
        }
    }
    Ok(())
}

/// Uniform draws from S0 before a `reset = "s0"` start gives up (see `StateFeedback::reset`).
const START_TRIES: usize = 10_000;

/// Of [`START_TRIES`] seeded draws at parse time, how many must give a start inside S0
/// (`check_s0_starts`): an estimated acceptance rate of at least 10⁻³.
const START_MIN_ACCEPTED: usize = 10;

/// The seed of those draws.
const START_CHECK_SEED: u64 = 0x5_0c4e;

/// How far (relative to the bound, at least absolute) a read-back start may lie outside S0 and
/// still be accepted (see `StateFeedback::reset`): a few ulps of MuJoCo's own recomputation.
const START_SLACK: f64 = 1e-12;

/// A MuJoCo task whose observation is its verification state: the loop's policy is linear in
/// the state the TVLG model describes.
struct StateFeedback<'a> {
    env: MujocoEnv,
    info: &'static TaskInfo,
    /// `reset = "s0"`: the box every rollout starts in, uniformly, with the benchmark's file and
    /// variable names for the error when no draw lands in it.
    start: Option<StartBox<'a>>,
    /// `reset = "task"` restricted to a box (a part of S0): the task's reset is drawn again
    /// until its verification state lies in the box.
    within: Option<StartBox<'a>>,
}

/// The S0 box of a `reset = "s0"` start and what an error about it names.
#[derive(Clone, Copy)]
struct StartBox<'a> {
    s0: &'a IntervalBox,
    file: &'a str,
    variables: &'a [String],
}

/// What a run of uniform draws from S0 found (see [`draw_starts`]).
struct StartDraws {
    draws: usize,
    accepted: usize,
    /// Per coordinate: in how many draws it read back outside S0, and the range it read back.
    outside: Vec<usize>,
    /// Per coordinate: whether it ever read back other than drawn (beyond `START_SLACK`), i.e.
    /// the simulator derives it from the other coordinates (Reacher's fingertip − target).
    derived: Vec<bool>,
    read_low: Vec<f64>,
    read_high: Vec<f64>,
}

/// Draws uniformly from `s0`, sets each draw as the simulator state and reads the verification
/// state back, until `accept` draws lie in `s0` (up to `START_SLACK`) or `tries` draws are used.
/// The environment is left at the last draw (an accepted one if `accepted == accept`).
fn draw_starts(
    env: &mut MujocoEnv,
    s0: &IntervalBox,
    rng: &mut dyn rand::RngCore,
    accept: usize,
    tries: usize,
) -> Result<StartDraws, EnvError> {
    let d = s0.lower.len();
    let mut out = StartDraws {
        draws: 0,
        accepted: 0,
        outside: vec![0; d],
        derived: vec![false; d],
        read_low: vec![f64::INFINITY; d],
        read_high: vec![f64::NEG_INFINITY; d],
    };
    let mut got = vec![0.0; d];
    while out.draws < tries && out.accepted < accept {
        let state: Vec<f64> = s0
            .lower
            .iter()
            .zip(s0.upper.iter())
            .map(|(&l, &h)| if h > l { rng.gen_range(l..=h) } else { l })
            .collect();
        // Checked when the benchmark was parsed: this task has the inverse map.
        env.set_verification_state(&state).unwrap_or(Ok(()))?;
        env.verification_state(&mut got);
        out.draws += 1;
        let mut inside = true;
        for (i, &x) in got.iter().enumerate() {
            let slack = START_SLACK * s0.lower[i].abs().max(s0.upper[i].abs()).max(1.0);
            if !(s0.lower[i] - slack <= x && x <= s0.upper[i] + slack) {
                out.outside[i] += 1;
                inside = false;
            }
            if (x - state[i]).abs() > slack {
                out.derived[i] = true;
            }
            out.read_low[i] = out.read_low[i].min(x);
            out.read_high[i] = out.read_high[i].max(x);
        }
        if inside {
            out.accepted += 1;
        }
    }
    Ok(out)
}

impl StartDraws {
    /// The error of too few accepted draws: which benchmark variable fell outside most often,
    /// the task coordinate it is, the range it read back and S0's range for it.
    fn error(
        &self,
        s0: &IntervalBox,
        file: &str,
        info: &TaskInfo,
        variables: &[String],
    ) -> EnvError {
        let worst = (0..self.outside.len())
            .max_by_key(|&i| self.outside[i])
            .unwrap_or(0);
        let what = if self.accepted == 0 {
            format!("no start inside S0 in {} uniform draws", self.draws)
        } else {
            format!(
                "only {} of {} uniform draws gave a start inside S0 (`reset = \"s0\"` needs at least {})",
                self.accepted, self.draws, START_MIN_ACCEPTED
            )
        };
        EnvError::StartOutsideS0 {
            file: file.to_string(),
            detail: format!(
                "{what}: variable `{}` ({}'s coordinate {worst}, {}) {} and read back outside its range in {} of them, within [{:.4}, {:.4}] against S0's [{}, {}]",
                variables.get(worst).map_or("?", |v| v.as_str()),
                info.name,
                info.verif_coords.get(worst).copied().unwrap_or("?"),
                if self.derived[worst] {
                    "derives from the others"
                } else {
                    "is set from the draw"
                },
                self.outside[worst],
                self.read_low[worst],
                self.read_high[worst],
                s0.lower[worst],
                s0.upper[worst]
            ),
        }
    }
}

/// At parse time, for `reset = "s0"`: at least [`START_MIN_ACCEPTED`] of [`START_TRIES`] seeded
/// draws from S0 must read back inside S0: an estimated acceptance rate of at least 10⁻³, at
/// which a rollout's own [`START_TRIES`] draws miss with a probability of about
/// `(1 − 10⁻³)^10⁴ ≈ 5·10⁻⁵` (an estimate from these draws, not a bound; and the error, naming the
/// file, the field and the variable, comes before any run directory or output exists). A box
/// where every draw is accepted (no derived coordinates) costs [`START_MIN_ACCEPTED`] draws.
fn check_s0_starts(
    env: &mut MujocoEnv,
    s0: &IntervalBox,
    file: &str,
    variables: &[String],
) -> Result<(), EnvError> {
    let mut rng = rollout_rng(START_CHECK_SEED, 0);
    let draws = draw_starts(env, s0, &mut rng, START_MIN_ACCEPTED, START_TRIES)?;
    if draws.accepted < START_MIN_ACCEPTED {
        return Err(draws.error(s0, file, env.info(), variables));
    }
    Ok(())
}

/// Rejection sampling of the task's own reset against a box (a part of S0): up to
/// [`START_TRIES`] resets (the first is already done), the first whose verification state lies
/// in the box (closed, no slack: the part's claim covers the box) is kept. An error naming the
/// file and the box when none does.
fn reset_within(
    env: &mut MujocoEnv,
    within: StartBox<'_>,
    rng: &mut dyn rand::RngCore,
) -> Result<(), EnvError> {
    let b = within.s0;
    let mut got = vec![0.0; b.lower.len()];
    for draw in 0..START_TRIES {
        if draw > 0 {
            env.reset(rng)?;
        }
        env.verification_state(&mut got);
        if got
            .iter()
            .enumerate()
            .all(|(i, &x)| b.lower[i] <= x && x <= b.upper[i])
        {
            return Ok(());
        }
    }
    Err(EnvError::StartOutsideS0 {
        file: within.file.to_string(),
        detail: format!(
            "none of {START_TRIES} task resets has its verification state in the part {}",
            describe_box(b, within.variables)
        ),
    })
}

/// `lo <= name <= hi` for the variables of a box that are not a single value.
pub fn describe_box(b: &IntervalBox, variables: &[String]) -> String {
    let atoms: Vec<String> = (0..b.lower.len())
        .filter(|&i| b.lower[i] < b.upper[i])
        .map(|i| {
            format!(
                "{} <= {} <= {}",
                b.lower[i],
                variables.get(i).map_or("?", |v| v.as_str()),
                b.upper[i]
            )
        })
        .collect();
    atoms.join(" && ")
}

/// The task's description with `obs_dim = verif_dim` (one per task, made once).
fn state_feedback_info(info: &'static TaskInfo) -> &'static TaskInfo {
    static VIEWS: OnceLock<Vec<TaskInfo>> = OnceLock::new();
    let views = VIEWS.get_or_init(|| {
        TASKS
            .iter()
            .map(|t| TaskInfo {
                obs_dim: t.verif_dim,
                ..t.clone()
            })
            .collect()
    });
    views.iter().find(|t| t.name == info.name).unwrap_or(info)
}

impl Env for StateFeedback<'_> {
    fn info(&self) -> &'static TaskInfo {
        self.info
    }
    fn reset(&mut self, rng: &mut dyn rand::RngCore) -> Result<(), EnvError> {
        self.env.reset(rng)?;
        if let Some(within) = self.within {
            return reset_within(&mut self.env, within, rng);
        }
        let Some(start) = self.start else {
            return Ok(());
        };
        // Rejection sampling: where the verification state holds coordinates derived from the
        // others (Reacher's fingertip − target), the state read back after setting a uniform
        // draw must itself lie in S0, or the verifier's S0 would not contain the start. Where
        // every coordinate is set (double pendulum, Hopper) the first draw is accepted. The
        // check allows `START_SLACK` (relative, at least absolute): a coordinate set directly can
        // read back a few ulps off, because MuJoCo recomputes it (Pusher's object x-y is the
        // slide's base plus the slide, and -0.22 reads back as -0.21999999999999997 whatever
        // the slide), and an S0 pinned to one value would otherwise reject every draw. The
        // starts only feed the model fit, so a start 1e-12 outside S0 changes nothing the
        // verifier relies on. The benchmark's parse already checked that draws are accepted
        // often enough (`check_s0_starts`); this error is the backstop.
        let draws = draw_starts(&mut self.env, start.s0, rng, 1, START_TRIES)?;
        if draws.accepted == 0 {
            return Err(draws.error(start.s0, start.file, self.env.info(), start.variables));
        }
        Ok(())
    }
    fn observation(&self, out: &mut [f64]) {
        self.env.verification_state(out)
    }
    fn verification_state(&self, out: &mut [f64]) {
        self.env.verification_state(out)
    }
    fn step(&mut self, action: &[f64]) -> Result<Transition, EnvError> {
        self.env.step(action)
    }
    fn steps(&self) -> usize {
        self.env.steps()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_embedded_cartpole_unknown_and_hopper_are_unknown_dynamics_benchmarks() {
        let c = UnknownBenchmark::resolve("cartpole-unknown")
            .unwrap()
            .unwrap();
        assert_eq!((c.state_dim, c.action_dim, c.horizon), (4, 1, 200));
        assert!(c.s0_is_reach());
        assert_eq!(c.settings.rollouts, 50);
        assert!(matches!(c.plant, Plant::Native { .. }));
        let h = UnknownBenchmark::resolve("hopper").unwrap().unwrap();
        assert_eq!((h.state_dim, h.action_dim, h.horizon), (11, 3, 500));
        assert!(matches!(h.plant, Plant::Mujoco { .. }));
        // A known-dynamics benchmark without [tvlg] is not one.
        assert!(UnknownBenchmark::resolve("cartpole").unwrap().is_none());
    }

    #[test]
    fn bad_tvlg_fields_are_named_with_the_file() {
        let base = crate::benchmark::EMBEDDED
            .iter()
            .find(|(n, _)| *n == "cartpole-unknown")
            .unwrap()
            .1;
        let text = base.replace("rollouts = 50", "rollouts = 1");
        let e = UnknownBenchmark::parse(&text, "c.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.toml: field `tvlg.rollouts`: expected at least 2"),
            "{e}"
        );
        let text = base.replace("initial_std = [3.0]", "initial_std = [1.0, 2.0]");
        let e = UnknownBenchmark::parse(&text, "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("`tvlg.initial_std`: expected 1 numbers"), "{e}");
        let text = base.replace("kl_step = 0.1", "kl_stepp = 0.1");
        let e = UnknownBenchmark::parse(&text, "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("tvlg") && e.contains("kl_stepp"), "{e}");
    }

    #[test]
    fn process_noise_disturbs_the_native_plant_by_its_clipped_std_and_is_checked() {
        let acc = UnknownBenchmark::resolve("acc-unknown").unwrap().unwrap();
        assert_eq!(acc.settings.process_noise, vec![0.0, 0.01]);
        assert_eq!(acc.settings.process_noise_low, vec![0.0, -0.02]);
        assert_eq!(acc.settings.process_noise_high, vec![0.0, 0.03]);
        let zero = Policy::linear(
            crate::linalg::Matrix::zeros(1, 2),
            crate::linalg::Vector::zeros(1),
        );
        let mut quiet = acc.clone();
        quiet.settings.process_noise.clear();
        let mut unclipped = acc.clone();
        unclipped.settings.process_noise_low.clear();
        unclipped.settings.process_noise_high.clear();
        let n = 2000;
        let (noisy, calm, wide) = (
            acc.sample(&zero, n, 3).unwrap(),
            quiet.sample(&zero, n, 3).unwrap(),
            unclipped.sample(&zero, n, 3).unwrap(),
        );
        assert_eq!(noisy.batch, acc.sample(&zero, n, 3).unwrap().batch);
        // Zero action: v' = v + w. The first step's change in v is the draw; x is not
        // disturbed; without the noise v does not move.
        let dv = |s: &Samples| -> Vec<f64> {
            (0..n)
                .map(|i| s.batch.state(i, 1)[1] - s.batch.state(i, 0)[1])
                .collect()
        };
        let (clipped, free) = (dv(&noisy), dv(&wide));
        let sd = (free.iter().map(|d| d * d).sum::<f64>() / n as f64).sqrt();
        assert!((sd - 0.01).abs() < 0.001, "{sd}");
        // The same normal draws (the clip leaves the stream alone), clipped to [-0.02, 0.03]
        // (the lead car's acceleration in [-3, 2] times dt): N(0, 1) leaves [-2, 3] in 2.4 %.
        let mut at_bound = 0;
        for (c, f) in clipped.iter().zip(&free) {
            let expected = f.clamp(-0.02, 0.03);
            assert!((c - expected).abs() < 1e-15, "{c} {f}");
            at_bound += usize::from(*f < -0.02 || *f > 0.03);
        }
        assert!((20..=80).contains(&at_bound), "{at_bound} of {n} clipped");
        assert!(clipped
            .iter()
            .all(|d| (-0.02 - 1e-15..=0.03 + 1e-15).contains(d)));
        for i in 0..n {
            let (s0, s1) = (noisy.batch.state(i, 0), noisy.batch.state(i, 1));
            assert!((s1[0] - (s0[0] + 0.01 * s0[1])).abs() < 1e-15);
            assert_eq!(calm.batch.state(i, 1)[1], calm.batch.state(i, 0)[1]);
        }
        let base = crate::benchmark::EMBEDDED
            .iter()
            .find(|(n, _)| *n == "acc-unknown")
            .unwrap()
            .1;
        for (bad, message) in [
            (
                "process_noise = [0.01]",
                "expected 2 numbers (one per state variable)",
            ),
            ("process_noise = [0.0, -1.0]", "expected numbers >= 0"),
        ] {
            let text = base.replace("process_noise = [0.0, 0.01]", bad);
            let e = UnknownBenchmark::parse(&text, "a.toml")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains("a.toml: field `tvlg.process_noise`: ") && e.contains(message),
                "{e}"
            );
        }
        for (from, to, field, message) in [
            (
                "process_noise_low = [0.0, -0.02]",
                "process_noise_low = [-0.02]",
                "process_noise_low",
                "expected 2 numbers (one per state variable)",
            ),
            (
                "process_noise_low = [0.0, -0.02]",
                "process_noise_low = [0.0, 0.02]",
                "process_noise_low",
                "expected numbers <= 0",
            ),
            (
                "process_noise_high = [0.0, 0.03]",
                "process_noise_high = [0.0, -0.03]",
                "process_noise_high",
                "expected numbers >= 0",
            ),
            (
                "process_noise = [0.0, 0.01]",
                "",
                "process_noise_low",
                "needs `tvlg.process_noise`",
            ),
        ] {
            let text = base.replace(from, to);
            let e = UnknownBenchmark::parse(&text, "a.toml")
                .unwrap_err()
                .to_string();
            assert!(
                e.contains(&format!("a.toml: field `tvlg.{field}`: ")) && e.contains(message),
                "{e}"
            );
        }
        let hopper = crate::benchmark::mujoco::EMBEDDED_MUJOCO[0].1;
        let text = hopper.replace("[tvlg]\n", "[tvlg]\nprocess_noise = [0.0]\n");
        let e = UnknownBenchmark::parse(&text, "h.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("only a natively simulated benchmark"), "{e}");
    }

    #[test]
    fn reset_s0_starts_every_mujoco_rollout_uniformly_inside_s0() {
        let dp = UnknownBenchmark::resolve("double-pendulum")
            .unwrap()
            .unwrap();
        assert_eq!(dp.settings.reset, ResetFrom::S0);
        let zero = Policy::linear(
            crate::linalg::Matrix::zeros(1, 6),
            crate::linalg::Vector::zeros(1),
        );
        let n = 200;
        let a = dp.sample(&zero, n, 9).unwrap();
        assert_eq!(a.batch, dp.sample(&zero, n, 9).unwrap().batch, "seeded");
        let starts: Vec<&[f64]> = (0..n).map(|i| a.batch.state(i, 0)).collect();
        for s in &starts {
            for (j, x) in s.iter().enumerate() {
                assert!(dp.s0.lower[j] <= *x && *x <= dp.s0.upper[j], "{s:?}");
            }
        }
        // Uniform over the box: every coordinate comes near both faces (gym's reset would put
        // velocities far outside this S0, up to about +-0.3).
        for j in 0..6 {
            let lo = starts.iter().map(|s| s[j]).fold(f64::INFINITY, f64::min);
            let hi = starts
                .iter()
                .map(|s| s[j])
                .fold(f64::NEG_INFINITY, f64::max);
            assert!(lo < -0.045 && hi > 0.045, "coordinate {j}: [{lo}, {hi}]");
        }
        // The task's own reset for comparison leaves this S0.
        let mut gym = dp.clone();
        gym.settings.reset = ResetFrom::Task;
        let b = gym.sample(&zero, n, 9).unwrap();
        assert!((0..n).any(|i| b.batch.state(i, 0)[4].abs() > 0.05));
    }

    /// The embedded MuJoCo benchmark `name` with its `s0` line replaced by `s0_line` and
    /// `reset = "s0"` first in its `[tvlg]` table (a new table if it has none).
    fn embedded_with_s0_start(name: &str, s0_line: &str) -> UnknownBenchmark {
        UnknownBenchmark::parse(&embedded_s0_text(name, s0_line), &format!("{name}.toml"))
            .unwrap()
            .unwrap()
    }

    /// The text of [`embedded_with_s0_start`]'s file.
    pub(crate) fn embedded_s0_text(name: &str, s0_line: &str) -> String {
        let text = crate::benchmark::mujoco::EMBEDDED_MUJOCO
            .iter()
            .find(|(n, _)| *n == name)
            .unwrap()
            .1
            .lines()
            .map(|l| if l.starts_with("s0 =") { s0_line } else { l })
            .collect::<Vec<_>>()
            .join("\n");
        if text.contains("[tvlg]") {
            text.replace("[tvlg]\n", "[tvlg]\nreset = \"s0\"\n")
        } else {
            format!("{text}\n[tvlg]\nreset = \"s0\"\n")
        }
    }

    #[test]
    fn a_mujoco_file_toml_cannot_read_gets_tomls_error_with_its_line() {
        let thrower = crate::benchmark::mujoco::EMBEDDED_MUJOCO
            .iter()
            .find(|(n, _)| *n == "thrower")
            .unwrap()
            .1;
        let text = thrower.replace("[tvlg]\n", "[tvlg]\nfit_regularization = 1e400\n");
        assert_ne!(text, thrower, "the embedded file has a [tvlg] table");
        let e = match UnknownBenchmark::parse(&text, "t.toml") {
            Err(e) => e.to_string(),
            Ok(_) => panic!("an overflowing number must be an error"),
        };
        // Before: the known-dynamics parser's "unknown field `mujoco`".
        assert!(
            e.contains("t.toml") && e.contains("line") && !e.contains("unknown field"),
            "{e}"
        );
    }

    #[test]
    fn a_pusher_s0_pinned_where_mujoco_reads_back_an_ulp_off_still_starts() {
        // MuJoCo recomputes the object's x-y as the slide's base plus the slide, and no slide
        // gives -0.22 back exactly (it reads -0.21999999999999997 or -0.22000000000000003):
        // an exact read-back check rejected every draw of this S0.
        let b = embedded_with_s0_start("pusher", "s0 = \"0 <= q0 <= 0 && 0 <= q1 <= 0 && 0 <= q2 <= 0 && 0 <= q3 <= 0 && 0 <= q4 <= 0 && 0 <= q5 <= 0 && 0 <= q6 <= 0 && 0 <= v0 <= 0 && 0 <= v1 <= 0 && 0 <= v2 <= 0 && 0 <= v3 <= 0 && 0 <= v4 <= 0 && 0 <= v5 <= 0 && 0 <= v6 <= 0 && 0.80 <= tip_x <= 0.84 && -0.62 <= tip_y <= -0.58 && -0.02 <= tip_z <= 0.02 && 0.55 <= obj_x <= 0.55 && -0.22 <= obj_y <= -0.22 && -0.276 <= obj_z <= -0.274\"");
        let zero = Policy::linear(
            crate::linalg::Matrix::zeros(7, 20),
            crate::linalg::Vector::zeros(7),
        );
        let a = b.sample(&zero, 3, 1).unwrap();
        for i in 0..3 {
            let s = a.batch.state(i, 0);
            assert!(
                (s[17] - 0.55).abs() <= 1e-12 && (s[18] + 0.22).abs() <= 1e-12,
                "{s:?}"
            );
        }
    }

    #[test]
    fn an_s0_without_a_finite_width_is_refused_when_read_not_a_panic_in_a_rollout() {
        // Both bounds finite, their difference not: uniform sampling would panic.
        let front = crate::benchmark::mujoco::EMBEDDED_MUJOCO
            .iter()
            .find(|(n, _)| *n == "reacher-front")
            .unwrap()
            .1;
        let huge = front.replace("-0.1 <= q0 <= 0.1", "-1e308 <= q0 <= 1e308");
        assert_ne!(huge, front);
        let e = UnknownBenchmark::parse(&huge, "front.toml")
            .unwrap_err()
            .to_string();
        assert_eq!(
            e,
            "front.toml: field `s0`: variable `q0` ranges over [-1e308, 1e308], whose width is not a finite number; rollouts start uniformly in S0, which needs a finite width in every variable"
        );
        let native = crate::benchmark::EMBEDDED
            .iter()
            .find(|(n, _)| *n == "cartpole-unknown")
            .unwrap()
            .1
            .replace("-0.05 <= theta <= 0.05", "-1e308 <= theta <= 1e308");
        let e = UnknownBenchmark::parse(&native, "cp.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("cp.toml: field `s0`: variable `theta` ranges over [-1e308, 1e308]"),
            "{e}"
        );
    }

    #[test]
    fn reacher_s0_starts_are_drawn_until_the_derived_offset_lies_in_s0_and_an_unmet_s0_is_an_error_when_read(
    ) {
        let line = |dx: &str| {
            format!(
            "s0 = \"-0.1 <= q0 <= 0.1 && -0.1 <= q1 <= 0.1 && 0.1 <= target_x <= 0.18 && -0.08 <= target_y <= 0.08 && -0.005 <= v0 <= 0.005 && -0.005 <= v1 <= 0.005 && {dx} && -0.113 <= dy <= 0.113 && -0.001 <= dz <= 0.001\""
        )
        };
        let with_s0 = |dx: &str| embedded_with_s0_start("reacher", &line(dx));
        let with_s0_text = |dx: &str| {
            UnknownBenchmark::parse(&embedded_s0_text("reacher", &line(dx)), "reacher.toml")
        };
        let zero = Policy::linear(
            crate::linalg::Matrix::zeros(2, 9),
            crate::linalg::Vector::zeros(2),
        );
        // dx spans [0.026, 0.111] over this box of angles and targets: a narrower S0 range for
        // it rejects some draws, and every accepted start lies in S0, derived coordinates too.
        let b = with_s0("0.05 <= dx <= 0.111");
        let n = 100;
        let a = b.sample(&zero, n, 3).unwrap();
        for i in 0..n {
            let s = a.batch.state(i, 0);
            for (j, x) in s.iter().enumerate() {
                assert!(b.s0.lower[j] <= *x && *x <= b.s0.upper[j], "{s:?}");
            }
        }
        let tx: Vec<f64> = (0..n).map(|i| a.batch.state(i, 0)[2]).collect();
        // dx >= 0.05 needs target_x <= 0.21 - 0.05: the draws beyond were rejected.
        assert!(tx.iter().any(|&x| x < 0.12) && tx.iter().any(|&x| x > 0.14));
        assert!(tx.iter().all(|&x| x <= 0.16 + 1e-12), "{tx:?}");
        // A dx range no draw can meet is a clear error, not an endless loop or a start
        // outside S0: when the file is read, naming the file, the field, the variable and the
        // range the draws read back (before: only the task's coordinate, at the first rollout).
        let e = with_s0_text("0.5 <= dx <= 0.6").unwrap_err().to_string();
        for part in [
            "reacher.toml: field `s0`: no start inside S0 in 10000 uniform draws",
            "variable `dx` (reacher's coordinate 6, fingertip - target x) derives from the others",
            "in 10000 of them",
            "against S0's [0.5, 0.6]",
        ] {
            assert!(e.contains(part), "{part}: {e}");
        }
        // A range met by a few draws in 10^4 is refused too: a rollout's own draws would miss.
        let e = with_s0_text("0.1098 <= dx <= 0.111")
            .unwrap_err()
            .to_string();
        assert!(e.contains("reacher.toml: field `s0`: only "), "{e}");
        // The rollout's own check is the backstop, with the same naming.
        let mut impossible = b.clone();
        impossible.s0.lower[6] = 0.5;
        impossible.s0.upper[6] = 0.6;
        let e = format!(
            "{:#}",
            anyhow::Error::from(impossible.sample(&zero, 4, 3).unwrap_err())
        );
        assert!(
            e.contains("reacher.toml: field `s0`: no start inside S0")
                && e.contains("variable `dx`"),
            "{e}"
        );
        // The error says "derives from the others" only of a coordinate that read back other
        // than drawn.
        let set = StartDraws {
            draws: 4,
            accepted: 0,
            outside: vec![0, 4, 0, 0, 0, 0, 0, 0, 0],
            derived: vec![false; 9],
            read_low: vec![0.0; 9],
            read_high: vec![0.0; 9],
        };
        let e = set
            .error(
                &b.s0,
                "r.toml",
                crate::env::find_task("reacher").unwrap(),
                &b.variables,
            )
            .to_string();
        assert!(
            e.contains("variable `q1` (reacher's coordinate 1, qpos joint1) is set from the draw and read back outside its range in 4 of them"),
            "{e}"
        );
    }

    #[test]
    fn a_reset_the_benchmark_cannot_take_is_a_field_error() {
        let dp = crate::benchmark::mujoco::EMBEDDED_MUJOCO
            .iter()
            .find(|(n, _)| *n == "double-pendulum")
            .unwrap()
            .1;
        let e = UnknownBenchmark::parse(&dp.replace("reset = \"s0\"", "reset = \"gym\""), "d.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("d.toml: field `tvlg.reset`: expected \"task\" or \"s0\", found \"gym\""),
            "{e}"
        );
        let thrower = crate::benchmark::mujoco::EMBEDDED_MUJOCO
            .iter()
            .find(|(n, _)| *n == "thrower")
            .unwrap()
            .1;
        let text = if thrower.contains("[tvlg]\n") {
            thrower.replace("[tvlg]\n", "[tvlg]\nreset = \"s0\"\n")
        } else {
            format!("{thrower}\n[tvlg]\nreset = \"s0\"\n")
        };
        let e = UnknownBenchmark::parse(&text, "t.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("t.toml: field `tvlg.reset`")
                && e.contains("thrower's holds derived coordinates"),
            "{e}"
        );
        let cartpole = crate::benchmark::EMBEDDED
            .iter()
            .find(|(n, _)| *n == "cartpole-unknown")
            .unwrap()
            .1;
        let text = cartpole.replace("[tvlg]\n", "[tvlg]\nreset = \"s0\"\n");
        let e = UnknownBenchmark::parse(&text, "c.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("c.toml: field `tvlg.reset`: only a MuJoCo benchmark"),
            "{e}"
        );
    }

    #[test]
    fn native_samples_run_to_the_horizon_and_end_the_reward_episode_at_the_first_unsafe_step() {
        let c = UnknownBenchmark::resolve("cartpole-unknown")
            .unwrap()
            .unwrap();
        let zero = Policy::linear(
            crate::linalg::Matrix::zeros(1, 4),
            crate::linalg::Vector::zeros(1),
        );
        let a = c.sample(&zero, 6, 5).unwrap();
        let b = c.sample(&zero, 6, 5).unwrap();
        assert_eq!(a.batch, b.batch);
        for i in 0..6 {
            assert_eq!(a.batch.lengths[i], 200);
            // The unactuated pole falls: the reward episode ends where φ_safe first fails.
            let len = a.episode_len[i];
            assert!(a.episode_terminated[i] && len < 200);
            assert!(!c.safe.holds(a.batch.state(i, len)));
            assert!((1..len).all(|t| c.safe.holds(a.batch.state(i, t))));
        }
        assert_eq!(a.unsafe_rollouts(), 6);
    }
}
