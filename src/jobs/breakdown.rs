//! The breakdown job (`marvel breakdown`): where a TVLG abstract safety loss comes from (the diagnostic behind the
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

//! The job takes a [`BreakdownJob`] and returns a [`Breakdown`] (`Serialize`); it prints nothing.
use std::path::PathBuf;

use anyhow::Context;
use rand::{Rng, SeedableRng};
use serde::Serialize;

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

/// What to break down.
#[derive(Debug, Clone)]
pub struct BreakdownJob {
    /// An unknown-dynamics benchmark (a MuJoCo task's file or a file with a `[tvlg]` table).
    pub bench: String,
    /// The linear-Gaussian policy over the verification state (e.g. a run's policy.json).
    pub policy: PathBuf,
    /// The TVLG model (e.g. the run's model.json).
    pub model: PathBuf,
    /// Coverage n (`None`: the benchmark's `tvlg.coverage`).
    pub coverage: Option<f64>,
    /// Real rollouts of the stochastic policy to sample (at least 1).
    pub rollouts: usize,
    /// Uniform points in S0 for the deterministic rollouts from S0's corners; `None`: no such
    /// rollouts.
    pub corners: Option<usize>,
    /// Seed of the sampled rollouts and points.
    pub seed: u64,
}

/// The loss with parts of the widening switched off.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct LossParts {
    /// The loss as the loop computes it (coverage n).
    pub full: f64,
    /// Coverage n = 0: the hull of the means alone.
    pub mean_boxes_only: f64,
    /// The fitted transition noise Σ_t set to 0.
    pub no_sigma_t: f64,
    /// The policy's σ set to 0.
    pub no_policy_noise: f64,
}

/// The loss parts of the atoms of φ_safe that constrain one variable.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VariableLoss {
    pub variable: String,
    pub loss: LossParts,
}

/// One variable's mean box and n·σ widening at one step.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct VariableBox {
    pub variable: String,
    pub lower: f64,
    pub upper: f64,
    pub widening: f64,
}

/// The boxes of the symbolic rollout at step `t`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct StepBoxes {
    pub t: usize,
    pub variables: Vec<VariableBox>,
}

/// Rollouts of the stochastic policy in the real environment, as the loop samples them.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct RealRollouts {
    pub rollouts: usize,
    /// Rollouts that leave φ_safe.
    pub left_safe: usize,
    /// Mean steps before a rollout leaves φ_safe (or the horizon).
    pub mean_safe_length: f64,
    /// Percent of the sampled actions outside the actuator limits.
    pub saturated_percent: f64,
    pub mean_return: f64,
}

/// Deterministic rollouts of the mean policy (actions clipped) from S0's corners and uniform
/// points; a corner that leaves φ_safe is a real counterexample.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct CornerRollouts {
    pub corners: usize,
    pub bad_corners: usize,
    pub points: usize,
    pub bad_points: usize,
}

/// What the breakdown found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Breakdown {
    pub benchmark: String,
    /// The policy's gain K (row-major), bias k and σ.
    pub gain: Vec<f64>,
    pub bias: Vec<f64>,
    pub sigma: Vec<f64>,
    /// Steps the model covers, of the benchmark's horizon.
    pub model_horizon: usize,
    pub horizon: usize,
    /// The coverage n the losses are computed with.
    pub coverage: f64,
    pub loss: LossParts,
    /// Per constrained variable, in the benchmark's order.
    pub per_variable: Vec<VariableLoss>,
    /// The symbolic rollout's boxes at the first steps and every tenth.
    pub boxes: Vec<StepBoxes>,
    pub real: RealRollouts,
    pub corners: Option<CornerRollouts>,
}

/// Runs the breakdown.
pub fn run(job: &BreakdownJob) -> anyhow::Result<Breakdown> {
    let bench = UnknownBenchmark::resolve(&job.bench)?.ok_or_else(|| {
        anyhow::anyhow!(
            "{}: not an unknown-dynamics benchmark (a MuJoCo task or a file with a [tvlg] table)",
            job.bench
        )
    })?;
    anyhow::ensure!(job.rollouts >= 1, "--rollouts must be at least 1");
    let n = job.coverage.unwrap_or(bench.settings.coverage);
    anyhow::ensure!(
        n.is_finite() && n >= 0.0,
        "--coverage must be a finite number >= 0, got {n}"
    );
    let policy = load_loop_policy(&job.policy, &bench)?;
    let lg = linear_policy(&policy, &job.policy.display().to_string(), &bench)?;
    let model = load_model(&job.model, &bench)?;
    let horizon = bench.horizon;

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
    let parts = |prop: &Property| LossParts {
        full: loss(&model, &lg, n, prop).0,
        mean_boxes_only: loss(&model, &lg, 0.0, prop).0,
        no_sigma_t: loss(&no_sigma, &lg, n, prop).0,
        no_policy_noise: loss(&model, &deterministic, n, prop).0,
    };
    let total = parts(&bench.safe);
    // Per variable: the atoms of φ_safe that constrain it.
    let mut atoms = Vec::new();
    conjuncts(&bench.safe, &mut atoms);
    let mut per_variable = Vec::new();
    for (i, v) in bench.variables.iter().enumerate() {
        let mine: Vec<Property> = atoms
            .iter()
            .filter(
                |a| matches!(a, Property::Atom(at) if at.coeffs.get(i).is_some_and(|c| *c != 0.0)),
            )
            .cloned()
            .collect();
        if !mine.is_empty() {
            per_variable.push(VariableLoss {
                variable: v.clone(),
                loss: parts(&Property::And(mine)),
            });
        }
    }
    let boxes = step_boxes(&bench, &loss(&model, &lg, n, &bench.safe).1, n);
    let real = real(&bench, &policy, job.rollouts, job.seed)?;
    let corners = match job.corners {
        Some(points) => Some(corners(&bench, &lg, points, job.seed)?),
        None => None,
    };
    Ok(Breakdown {
        benchmark: bench.name.clone(),
        gain: lg.gain.as_slice().to_vec(),
        bias: lg.bias.as_slice().to_vec(),
        sigma: lg.log_std.map(f64::exp).as_slice().to_vec(),
        model_horizon: model.horizon(),
        horizon,
        coverage: n,
        loss: total,
        per_variable,
        boxes,
        real,
        corners,
    })
}

/// The mean box and the n·σ widening per variable, at the first steps and every tenth.
fn step_boxes(bench: &UnknownBenchmark, ro: &TvlgRollout, n: f64) -> Vec<StepBoxes> {
    let steps = ro.boxes.len();
    (0..steps.min(8))
        .chain((10..steps).step_by(10))
        .map(|t| {
            let b = &ro.mean_boxes[t];
            StepBoxes {
                t,
                variables: bench
                    .variables
                    .iter()
                    .enumerate()
                    .map(|(i, v)| VariableBox {
                        variable: v.clone(),
                        lower: b.lower[i],
                        upper: b.upper[i],
                        widening: n * ro.std[t][i],
                    })
                    .collect(),
            }
        })
        .collect()
}

/// The conjuncts of a property (an atom or disjunction is one conjunct).
fn conjuncts(p: &Property, out: &mut Vec<Property>) {
    match p {
        Property::And(v) => v.iter().for_each(|q| conjuncts(q, out)),
        q => out.push(q.clone()),
    }
}

/// `count` rollouts as the loop samples them.
fn real(
    bench: &UnknownBenchmark,
    policy: &Policy,
    count: usize,
    seed: u64,
) -> anyhow::Result<RealRollouts> {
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
    Ok(RealRollouts {
        rollouts: count,
        left_safe: left,
        mean_safe_length: mean_len,
        saturated_percent: saturated,
        mean_return: s.mean_return(),
    })
}

/// Deterministic rollouts of the mean policy from S0's corners and uniform points.
fn corners(
    bench: &UnknownBenchmark,
    p: &LinearGaussianPolicy,
    points: usize,
    seed: u64,
) -> anyhow::Result<CornerRollouts> {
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
    Ok(CornerRollouts {
        corners: corner_count,
        bad_corners,
        points,
        bad_points,
    })
}
