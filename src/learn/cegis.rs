//! Marvel's CEGIS loop for known dynamics (paper Sec. 4.1.3).
//!
//! Each iteration
//! 1. computes the symbolic rollout loss (Def. 4.8) of every part of the current partition of
//!    S0 (in parallel; the results are combined in part order, so the outcome does not depend on
//!    the number of threads), and the partition loss `1/N Σ_i L_i` (Sec. 4.1.2);
//! 2. stops when every part has loss 0: the policy is verified (Thm. 4.9);
//! 3. otherwise takes a gradient step on θ: white box (reverse mode through the abstract
//!    transformers, `verify::gradient::rollout_loss_gradient`) by default, or the two-sided
//!    random-search estimate (`verify::gradient::random_search_gradient`) with
//!    [`Gradient::BlackBox`];
//! 4. refines the partition where the loss stays high: when the partition loss has not improved
//!    by 1 % for `patience` iterations, every part with a positive loss is bisected along
//!    `argmax_i |∂L/∂r_i| r_i` (algorithms.md §7; the widest dimension in black-box mode), up to
//!    `max_parts` parts. A part whose abstraction fails or saturates at its first step is split
//!    at once. Once the partition is at its cap, a stall halves the learning rate instead (down
//!    to 1/64 of it).
//!
//! The training loss of a part saturates where its abstraction fails or explodes ([`SATURATION`]),
//! so that an untrained policy whose boxes diverge still gets a finite loss and a gradient.
//!
//! Choices the paper leaves open: the gradient is taken on the loss of a *tightened*
//! specification (every atom `a·s ≤ b` of φ_safe and φ_reach becomes `a·s ≤ b − δ Σ_i |a_i| w_i`,
//! with `w` the half-widths of S0 and δ = `margin`), while the verdict uses the true one. With
//! the hinge loss of Def. 4.5 a box that just touches the boundary has zero gradient and is pushed
//! back out by the other parts; the margin makes the optimiser leave room, which removes that
//! oscillation at the end of training. The step is Adam (β = 0.9, 0.999) rather than plain
//! `θ − η∇L`, because the rollout loss spans orders of magnitude between the first iterations
//! (boxes far outside φ_safe) and the last (a few boxes just outside), and a fixed η is either
//! too slow at the end or divergent at the start. Optionally every `npg_every`-th iteration is an
//! NPG reward step instead (the alternation of the paper's Fig. 3), so that the verified policy
//! also performs well.
//!
//! Surrogates of the loss for training only, each off by default (`[training]` fields, see
//! [`crate::learn::training`]): the output layer's step scaled (`output_scale`), each atom counted
//! relative to its width ([`normalise_atoms`]), and the mean of `ln(1 + L_i)` over the parts
//! descended ([`log_part_weight`]), and a curriculum over the horizon (`horizon_start`, see
//! [`CegisState::curriculum`]). They change the gradient, never the verdict, which is always
//! read from the boxes against the true specification. A learner that is not verified after
//! `restart_every` gradient steps starts again from a fresh random draw ([`restart`]).

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::absint::{IntervalBox, Zonotope};
use crate::benchmark::Benchmark;
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyKind};
use crate::spec::{Atom, Property};
use crate::verify::gradient::{random_search_gradient, rollout_loss_gradient};
use crate::verify::loss::rollout_loss;
use crate::verify::partition::split_dimension;
use crate::verify::{closed_loop, ClosedLoop, PartResult, StepBoxes, VerifyError, VerifyOptions};

/// How the gradient of the abstract loss is obtained.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub enum Gradient {
    /// Reverse mode through the abstract transformers.
    WhiteBox,
    /// Two-sided random search with `directions` Gaussian directions of scale `nu`.
    BlackBox { directions: usize, nu: f64 },
}

/// CEGIS settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct CegisConfig {
    pub gradient: Gradient,
    pub learning_rate: f64,
    pub max_parts: usize,
    /// Iterations without a 1 % improvement before the partition is refined.
    pub patience: usize,
    /// Every `npg_every`-th iteration is an NPG reward step (`None`: never).
    pub npg_every: Option<usize>,
    /// δ of the tightened training specification (0: train on the true one).
    pub margin: f64,
    /// Factor on Adam's step for the output layer ([`crate::learn::training::TrainingSpec`]'s
    /// `output_scale`; 1: off).
    #[serde(default = "one")]
    pub output_scale: f64,
    /// Train on the atoms divided by their slack ([`normalise_atoms`]).
    #[serde(default)]
    pub normalise_atoms: bool,
    /// Descend `1/N Σ_i ln(1 + L_i)` over the parts instead of `1/N Σ_i L_i`
    /// ([`log_part_weight`]).
    #[serde(default)]
    pub log_loss: bool,
    /// The horizon curriculum's first training horizon ([`CegisState::curriculum`]; `None`:
    /// train on the benchmark's horizon from the start).
    #[serde(default)]
    pub horizon_start: Option<usize>,
    /// Re-draw the policy from the random initialisation after this many gradient steps
    /// without a verified policy ([`restart`]; `None`: never).
    #[serde(default)]
    pub restart_every: Option<usize>,
    /// Adam's `(β₁, β₂)` (the decay of the gradient's first and second moment; default
    /// `(0.9, 0.999)`). A smaller β₁ lets the step follow the current gradient sooner where the
    /// loss surface turns (the abstract loss's worst atom and step change from one iteration to
    /// the next).
    #[serde(default = "default_adam_betas")]
    pub adam_betas: (f64, f64),
}

/// Adam's usual `(β₁, β₂)`.
pub const DEFAULT_ADAM_BETAS: (f64, f64) = (0.9, 0.999);

fn default_adam_betas() -> (f64, f64) {
    DEFAULT_ADAM_BETAS
}

/// The weight of a part's gradient when training descends `1/N Σ_i ln(1 + L_i)`:
/// `∂ ln(1 + L_i) = ∂L_i / (1 + L_i)`. A surrogate for training only (it is 0 iff every `L_i` is):
/// from a random start the parts' losses span orders of magnitude, and in the plain mean the
/// worst part's gradient is all there is, while a part close to 0 (whose last violations decide
/// the verdict) gets no say. The verdict never uses it.
pub fn log_part_weight(train_loss: f64) -> f64 {
    1.0 / (1.0 + train_loss.max(0.0))
}

fn one() -> f64 {
    1.0
}

/// `property` with every atom `a·s ≤ b` divided by its slack at `center`, `d = b − a·center`
/// (left alone where `d ≤ 0` or is not finite): the same set, but its box loss is the violation
/// in units of the distance from the center to the constraint. A surrogate for training only: with
/// atoms of very different widths (4CarPlatoon's 0.35 to 2) the worst atom of the raw loss is
/// the widest constraint's, whose gradient says least about the narrow ones. The verdict never
/// uses it.
pub fn normalise_atoms(property: &Property, center: &[f64]) -> Property {
    match property {
        Property::True => Property::True,
        Property::Atom(a) => {
            let at_center: f64 = a.coeffs.iter().zip(center).map(|(c, x)| c * x).sum();
            let slack = a.bound - at_center;
            if slack > 0.0 && slack.is_finite() {
                Property::Atom(Atom {
                    coeffs: a.coeffs.iter().map(|c| c / slack).collect(),
                    bound: a.bound / slack,
                })
            } else {
                property.clone()
            }
        }
        Property::And(ps) => Property::And(ps.iter().map(|p| normalise_atoms(p, center)).collect()),
        Property::Or(ps) => Property::Or(ps.iter().map(|p| normalise_atoms(p, center)).collect()),
    }
}

/// The benchmark a run with `config` takes its gradient on: [`training_benchmark`] with its
/// margin, then with [`normalise_atoms`] if asked.
pub fn training_benchmark_of(benchmark: &Benchmark, config: &CegisConfig) -> Benchmark {
    let mut b = training_benchmark(benchmark, config.margin);
    if config.normalise_atoms {
        let center: Vec<f64> = benchmark
            .s0
            .0
            .iter()
            .zip(&benchmark.s0.1)
            .map(|(l, h)| 0.5 * (l + h))
            .collect();
        b.safe = normalise_atoms(&b.safe, &center);
        b.reach = b.reach.as_ref().map(|r| normalise_atoms(r, &center));
    }
    b
}

/// `property` with every atom `a·s ≤ b` tightened to `a·s ≤ b − δ Σ_i |a_i| w_i`.
pub fn tighten(property: &Property, delta: f64, widths: &[f64]) -> Property {
    match property {
        Property::True => Property::True,
        Property::Atom(a) => {
            let scale: f64 = a.coeffs.iter().zip(widths).map(|(c, w)| c.abs() * w).sum();
            Property::Atom(Atom {
                coeffs: a.coeffs.clone(),
                bound: a.bound - delta * scale,
            })
        }
        Property::And(ps) => Property::And(ps.iter().map(|p| tighten(p, delta, widths)).collect()),
        Property::Or(ps) => Property::Or(ps.iter().map(|p| tighten(p, delta, widths)).collect()),
    }
}

/// The benchmark the gradient is taken on: φ_safe and φ_reach tightened by `delta` (see the
/// module docs).
pub fn training_benchmark(benchmark: &Benchmark, delta: f64) -> Benchmark {
    if delta <= 0.0 {
        return benchmark.clone();
    }
    let widths: Vec<f64> = benchmark
        .s0
        .0
        .iter()
        .zip(&benchmark.s0.1)
        .map(|(l, h)| 0.5 * (h - l))
        .collect();
    let mut b = benchmark.clone();
    b.safe = tighten(&benchmark.safe, delta, &widths);
    b.reach = benchmark.reach.as_ref().map(|r| tighten(r, delta, &widths));
    b
}

/// The learner's state between iterations (what `--resume` restores; θ lives in the policy).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CegisState {
    pub adam_m: Vec<f64>,
    pub adam_v: Vec<f64>,
    pub adam_t: u64,
    /// The partition of S0 (boxes from repeated midpoint bisection).
    pub parts: Vec<(Vec<f64>, Vec<f64>)>,
    pub best_loss: f64,
    pub stall: usize,
    /// Factor on the learning rate: halved when the loss stalls and the partition is at its cap.
    pub lr_scale: f64,
    /// The horizon curriculum's current training horizon (`None`: the benchmark's). While it is
    /// shorter than the benchmark's horizon the gradient is taken on the safety loss of its
    /// steps only (φ_reach left out), and the horizon doubles each time that loss is 0 over
    /// every part, up to the benchmark's. Why: from a random start an unstable system
    /// (CartPole's pole) leaves φ_safe early and its boxes saturate, and beyond the saturation
    /// the loss is flat in θ; over a short horizon the boxes stay bounded and the whole loss has
    /// a gradient. A part is decided within a shorter horizon only when its boxes return into
    /// φ_reach in it (the verdict is then the benchmark's), and is undecided otherwise.
    #[serde(default)]
    pub curriculum: Option<usize>,
    /// Whether the curriculum has been set up from the configuration (at the first iteration
    /// and at every restart).
    #[serde(default)]
    pub curriculum_begun: bool,
    /// How many times the policy was re-drawn ([`restart`]).
    #[serde(default)]
    pub restarts: u64,
}

impl CegisState {
    pub fn new(benchmark: &Benchmark, num_params: usize) -> CegisState {
        CegisState {
            adam_m: vec![0.0; num_params],
            adam_v: vec![0.0; num_params],
            adam_t: 0,
            parts: vec![benchmark.s0.clone()],
            best_loss: f64::MAX,
            stall: 0,
            lr_scale: 1.0,
            curriculum: None,
            curriculum_begun: false,
            restarts: 0,
        }
    }

    pub fn boxes(&self) -> Vec<IntervalBox> {
        self.parts
            .iter()
            .map(|(l, u)| IntervalBox {
                lower: Vector::from_vec(l.clone()),
                upper: Vector::from_vec(u.clone()),
            })
            .collect()
    }
}

/// One part's evaluation.
#[derive(Debug, Clone)]
pub struct PartEval {
    /// The part's evaluation against the true specification.
    pub result: PartResult,
    /// The loss against the training specification (+∞ on failure).
    pub train_loss: f64,
    /// `∂L/∂θ` (zero in black-box mode and on failure).
    pub theta_grad: Vec<f64>,
    pub radius_grad: Vec<f64>,
    /// The step from which the training loss saturated ([`SATURATION`]), if it did.
    pub saturated_at: Option<usize>,
}

/// The evaluation of the whole partition.
#[derive(Debug, Clone)]
pub struct Evaluation {
    pub parts: Vec<PartEval>,
    /// `1/N Σ_i L_i` against the true specification (+∞ if a part failed).
    pub loss: f64,
    /// The same against the training specification.
    pub train_loss: f64,
    /// Every part has loss 0 and S0 ⊆ φ_safe.
    pub verified: bool,
}

/// Evaluates `policy` on every part: the symbolic rollout runs against `train` (the same
/// dynamics, the training specification), and the true loss of `benchmark` is read from the same
/// boxes (φ_reach of `train` implies that of `benchmark`, so the true `T'` is among them). With
/// `with_gradient` also `∂L/∂θ` and `∂L/∂r` of the training loss.
pub fn evaluate(
    benchmark: &Benchmark,
    train: &Benchmark,
    policy: &Policy,
    parts: &[IntervalBox],
    options: &VerifyOptions,
    with_gradient: bool,
) -> Result<Evaluation, VerifyError> {
    evaluate_within(
        benchmark,
        train,
        policy,
        parts,
        options,
        with_gradient,
        None,
    )
}

/// [`evaluate`] with the training loss over the curriculum's `horizon` (`None`: `train`'s; see
/// [`CegisState::curriculum`]). Below the benchmark's horizon a part whose boxes do not return
/// into φ_reach within `horizon` is undecided (true loss +∞, not verified): only a return
/// within the steps computed decides a part as the full horizon would.
pub fn evaluate_within(
    benchmark: &Benchmark,
    train: &Benchmark,
    policy: &Policy,
    parts: &[IntervalBox],
    options: &VerifyOptions,
    with_gradient: bool,
    horizon: Option<usize>,
) -> Result<Evaluation, VerifyError> {
    let cl = closed_loop(benchmark, policy, options)?;
    let horizon = horizon.filter(|&h| h < train.horizon);
    let evals: Vec<PartEval> = parts
        .par_iter()
        .map(|part| evaluate_part(benchmark, train, &cl, part, with_gradient, horizon))
        .collect();
    let loss = if evals.is_empty() {
        f64::INFINITY
    } else {
        evals.iter().map(|e| e.result.loss_value()).sum::<f64>() / evals.len() as f64
    };
    let train_loss = if evals.is_empty() {
        f64::INFINITY
    } else {
        evals.iter().map(|e| e.train_loss).sum::<f64>() / evals.len() as f64
    };
    let s0_safe = benchmark.safe.box_loss(&benchmark.s0.0, &benchmark.s0.1) == 0.0;
    let verified = s0_safe && !evals.is_empty() && evals.iter().all(|e| e.result.verified());
    Ok(Evaluation {
        parts: evals,
        loss,
        train_loss,
        verified,
    })
}

/// One part's evaluation (see [`evaluate_within`]); the training loss is saturated as
/// [`SATURATION`] describes.
fn evaluate_part(
    benchmark: &Benchmark,
    train: &Benchmark,
    cl: &ClosedLoop<'_>,
    part: &IntervalBox,
    with_gradient: bool,
    curriculum: Option<usize>,
) -> PartEval {
    let mut e = evaluate_part_over(benchmark, train, cl, part, with_gradient, curriculum);
    if let Some(h) = curriculum {
        let returned = e.result.loss.as_ref().is_some_and(|l| l.reached);
        if !returned && e.result.failure.is_none() {
            e.result.loss = None;
            e.result.failure = Some(format!(
                "not decided within the training horizon of {h} steps"
            ));
        }
    }
    e
}

/// [`evaluate_part`] before an undecided part is marked: over `curriculum` steps (`None`:
/// `train`'s horizon) and, with a curriculum, on the safety loss alone.
fn evaluate_part_over(
    benchmark: &Benchmark,
    train: &Benchmark,
    cl: &ClosedLoop<'_>,
    part: &IntervalBox,
    with_gradient: bool,
    curriculum: Option<usize>,
) -> PartEval {
    let p = cl.policy.num_params();
    let horizon = curriculum.unwrap_or(train.horizon);
    let safe = &train.safe;
    let reach = if curriculum.is_some() {
        None
    } else {
        train.reach.as_ref()
    };
    let full = if with_gradient {
        rollout_loss_gradient(cl, part, horizon, safe, reach)
            .map(|g| (g.boxes, g.loss.total, g.theta, g.s0_radius))
    } else {
        cl.symbolic_rollout(part, horizon, reach, false).map(|r| {
            let loss = rollout_loss(&r.boxes, horizon, safe, reach).total;
            (r.boxes, loss, vec![0.0; p], vec![0.0; part.dims()])
        })
    };
    let (result, cut) = match full {
        Ok((boxes, loss, theta_grad, radius_grad)) => match saturation_step(&boxes, safe, reach) {
            None => {
                return PartEval {
                    result: true_result(benchmark, part, boxes),
                    train_loss: loss,
                    theta_grad,
                    radius_grad,
                    saturated_at: None,
                }
            }
            Some(t) => (true_result(benchmark, part, boxes), t - 1),
        },
        Err(e) => (
            PartResult {
                s0: part.clone(),
                loss: None,
                boxes: Vec::new(),
                failure: Some(e.to_string()),
            },
            sound_prefix(cl, part, horizon, safe, reach),
        ),
    };
    let penalty = (horizon - cut) as f64 * SATURATION;
    let prefix = if cut == 0 {
        None
    } else if with_gradient {
        rollout_loss_gradient(cl, part, cut, safe, reach)
            .ok()
            .map(|g| (g.loss.total, g.theta, g.s0_radius))
    } else {
        cl.symbolic_rollout(part, cut, reach, false).ok().map(|r| {
            let loss = rollout_loss(&r.boxes, cut, safe, reach).total;
            (loss, vec![0.0; p], vec![0.0; part.dims()])
        })
    };
    let (loss, theta_grad, radius_grad) =
        prefix.unwrap_or_else(|| (0.0, vec![0.0; p], vec![0.0; part.dims()]));
    PartEval {
        result,
        train_loss: loss + penalty,
        theta_grad,
        radius_grad,
        saturated_at: Some(cut + 1),
    }
}

/// Where a part's training loss saturates: from the first step whose box lies more than
/// `SATURATION` outside φ_safe or φ_reach (`L_D(S_t, φ_safe) + L_D(S_t, φ_reach) >
/// SATURATION`), or whose abstraction fails (an unboundable division, a NaN), every remaining
/// step of the horizon counts `SATURATION`, and the loss of the steps before is the Def. 4.8
/// loss of the rollout cut there. The gradient flows through the steps before the cut.
///
/// Why: an untrained policy often makes the abstraction explode (CartPole's falling pole:
/// boxes of 1e15 and then NaN within 100 steps). Without saturation such a part has no loss
/// at all (+∞, no gradient: training never starts) or a loss dominated by astronomically
/// large late boxes (whose gradient swamps every other part's). With it the loss is finite,
/// smaller when the rollout stays bounded for longer, and its gradient pushes the policy to
/// keep the early boxes small, which is what stabilises the system. φ_reach counts because it
/// may bound variables φ_safe leaves free (CartPole's velocities). The verdict never uses it:
/// a failed part stays unverified with true loss +∞.
pub const SATURATION: f64 = 1e6;

/// Whether a box lies more than [`SATURATION`] outside `safe` or `reach` (or has a NaN loss).
fn saturated(b: &IntervalBox, safe: &Property, reach: Option<&Property>) -> bool {
    saturated_bounds(b.lower.as_slice(), b.upper.as_slice(), safe, reach)
}

/// [`saturated`] of the box `[lo, hi]`.
fn saturated_bounds(lo: &[f64], hi: &[f64], safe: &Property, reach: Option<&Property>) -> bool {
    let loss = safe.box_loss(lo, hi) + reach.map_or(0.0, |r| r.box_loss(lo, hi));
    loss.is_nan() || loss > SATURATION
}

/// The first step `t ≥ 1` of `boxes` that is [`saturated`].
fn saturation_step(boxes: &StepBoxes, safe: &Property, reach: Option<&Property>) -> Option<usize> {
    (1..boxes.len()).find(|&t| saturated_bounds(boxes.lower(t), boxes.upper(t), safe, reach))
}

/// The last step before the abstraction from `part` fails or saturates ([`SATURATION`]): the
/// steps whose boxes the training loss of a failed part is computed on (0: none).
fn sound_prefix(
    cl: &ClosedLoop<'_>,
    part: &IntervalBox,
    horizon: usize,
    safe: &Property,
    reach: Option<&Property>,
) -> usize {
    let fused = cl.fused_linear();
    let mut action = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
    let mut z = Zonotope::from_box(part);
    for t in 1..=horizon {
        match cl.abstract_step(z, fused.as_ref(), &mut action, false) {
            Ok((next, _)) if !saturated(&next.concretize(), safe, reach) => z = next,
            _ => return t - 1,
        }
    }
    horizon
}

/// A part's result against the true specification, from boxes that may run past its `T'`.
fn true_result(benchmark: &Benchmark, part: &IntervalBox, mut boxes: StepBoxes) -> PartResult {
    let loss = rollout_loss(
        &boxes,
        benchmark.horizon,
        &benchmark.safe,
        benchmark.reach.as_ref(),
    );
    boxes.truncate(loss.t_prime + 1);
    PartResult {
        s0: part.clone(),
        loss: Some(loss),
        boxes: boxes.to_vec(),
        failure: None,
    }
}

/// The mean training loss of `policy` over `parts` (the black-box objective; with `log` the mean
/// of `ln(1 + L_i)`, see [`log_part_weight`]); +∞ when a part fails.
fn partition_loss(
    benchmark: &Benchmark,
    train: &Benchmark,
    policy: &Policy,
    parts: &[IntervalBox],
    options: &VerifyOptions,
    log: bool,
    curriculum: Option<usize>,
) -> f64 {
    let e = evaluate_within(benchmark, train, policy, parts, options, false, curriculum);
    e.map_or(f64::INFINITY, |e| {
        if log {
            e.parts
                .iter()
                .map(|p| p.train_loss.max(0.0).ln_1p())
                .sum::<f64>()
                / e.parts.len().max(1) as f64
        } else {
            e.train_loss
        }
    })
}

/// What one CEGIS iteration found (before its step).
#[derive(Debug, Clone)]
pub struct CegisIteration {
    pub evaluation: Evaluation,
    pub parts: usize,
    /// The partition was refined after this iteration.
    pub refined: bool,
}

/// One CEGIS iteration: evaluate; if not verified, step θ and maybe refine the partition.
/// `rng_seed` seeds the black-box directions of this iteration.
pub fn cegis_step(
    benchmark: &Benchmark,
    train: &Benchmark,
    policy: &mut Policy,
    state: &mut CegisState,
    config: &CegisConfig,
    options: &VerifyOptions,
    rng_seed: u64,
) -> Result<CegisIteration, VerifyError> {
    if config
        .restart_every
        .is_some_and(|n| state.adam_t >= n.max(1) as u64)
    {
        restart(benchmark, policy, state, rng_seed);
    }
    if !state.curriculum_begun {
        state.curriculum = config.horizon_start.filter(|&h| h < train.horizon);
        state.curriculum_begun = true;
    }
    let curriculum = state.curriculum;
    let boxes = state.boxes();
    let white = matches!(config.gradient, Gradient::WhiteBox);
    let evaluation = evaluate_within(benchmark, train, policy, &boxes, options, white, curriculum)?;
    let parts = boxes.len();
    if evaluation.verified {
        return Ok(CegisIteration {
            evaluation,
            parts,
            refined: false,
        });
    }
    if let Some(h) = curriculum {
        if evaluation.train_loss == 0.0 {
            // Safe over h steps on every part: the next stage of the curriculum (this
            // iteration's gradient is 0).
            state.curriculum = Some(2 * h).filter(|&h2| h2 < train.horizon);
            state.best_loss = f64::MAX;
            state.stall = 0;
            return Ok(CegisIteration {
                evaluation,
                parts,
                refined: false,
            });
        }
    }
    let theta = policy.params();
    let p = theta.len();
    let grad: Vec<f64> = match config.gradient {
        Gradient::WhiteBox => {
            let mut g = vec![0.0; p];
            for e in &evaluation.parts {
                if config.log_loss {
                    let w = log_part_weight(e.train_loss);
                    for (gi, ei) in g.iter_mut().zip(&e.theta_grad) {
                        *gi += w * ei;
                    }
                } else {
                    for (gi, ei) in g.iter_mut().zip(&e.theta_grad) {
                        *gi += ei;
                    }
                }
            }
            g.iter().map(|x| x / parts as f64).collect()
        }
        Gradient::BlackBox { directions, nu } => {
            let mut rng = ChaCha8Rng::seed_from_u64(rng_seed);
            let mut probe = policy.clone();
            random_search_gradient(theta.as_slice(), nu, directions, &mut rng, |t| {
                probe.set_params(t);
                let l = partition_loss(
                    benchmark,
                    train,
                    &probe,
                    &boxes,
                    options,
                    config.log_loss,
                    curriculum,
                );
                // A perturbation whose abstraction fails counts as a very large loss.
                Ok::<f64, VerifyError>(if l.is_finite() { l } else { 1e12 })
            })?
        }
    };
    let lr = config.learning_rate * state.lr_scale;
    let step_scale = output_step_scale(policy, config.output_scale);
    adam_step(
        policy,
        state,
        &grad,
        lr,
        step_scale.as_deref(),
        config.adam_betas,
    );
    // Refinement where the loss stays high.
    // A part whose very first step fails or saturates has no gradient: only splitting helps.
    let mut refine = evaluation.parts.iter().any(|e| e.saturated_at == Some(1));
    // While some part's abstraction explodes, the policy (not the partition) is what must
    // change: finer parts would explode the same way, at a multiple of the cost.
    let exploding = evaluation.parts.iter().any(|e| e.saturated_at.is_some());
    if evaluation.train_loss < state.best_loss * 0.99 {
        state.best_loss = evaluation.train_loss;
        state.stall = 0;
    } else if !exploding {
        state.stall += 1;
        if state.stall >= config.patience {
            refine = true;
        }
    }
    let mut refined = false;
    if refine && parts >= config.max_parts && state.stall >= config.patience {
        // The partition is as fine as allowed: take smaller steps instead.
        state.lr_scale = (state.lr_scale * 0.5).max(MIN_LR_SCALE);
        state.stall = 0;
        state.best_loss = evaluation.train_loss;
    }
    if refine && parts < config.max_parts {
        let mut next: Vec<(Vec<f64>, Vec<f64>)> = Vec::with_capacity(parts * 2);
        let mut budget = config.max_parts - parts;
        for e in &evaluation.parts {
            let b = &e.result.s0;
            let positive = e.train_loss > 0.0;
            let dim = if positive && budget > 0 {
                split_dimension(b, &e.radius_grad)
            } else {
                None
            };
            match dim {
                Some(d) => {
                    let (l, r) = b.bisect(d);
                    next.push((
                        l.lower.iter().copied().collect(),
                        l.upper.iter().copied().collect(),
                    ));
                    next.push((
                        r.lower.iter().copied().collect(),
                        r.upper.iter().copied().collect(),
                    ));
                    budget -= 1;
                    refined = true;
                }
                None => next.push((
                    b.lower.iter().copied().collect(),
                    b.upper.iter().copied().collect(),
                )),
            }
        }
        state.parts = next;
        state.stall = 0;
        // The loss of a finer partition is not comparable with the coarser one's.
        state.best_loss = f64::MAX;
    }
    Ok(CegisIteration {
        evaluation,
        parts,
        refined,
    })
}

/// Starts the learner again from a fresh draw of the random initialisation
/// ([`crate::learn::policy_init::redraw`], seeded by `rng_seed`): Adam's moments, the partition
/// (back to S0 as one part), the step-size control and the curriculum are reset. Why: from
/// mjrl's start some seeds descend into "do nothing" (MagneticPtr: the MLP's output shrinks
/// towards the zero controller, since with a loose abstraction a larger action widens the
/// boxes), a local minimum of the abstract loss that neither the step-size control nor the
/// partition leaves; another draw of the same class usually does not.
pub fn restart(benchmark: &Benchmark, policy: &mut Policy, state: &mut CegisState, rng_seed: u64) {
    let mut rng = ChaCha8Rng::seed_from_u64(rng_seed ^ RESTART_SALT);
    crate::learn::policy_init::redraw(policy, &mut rng);
    let restarts = state.restarts + 1;
    *state = CegisState::new(benchmark, policy.num_params());
    state.restarts = restarts;
}

/// Separates the seed of a restart's draw from the iteration's black-box directions.
const RESTART_SALT: u64 = 0x0005_EED0_F2E5_7A27;

/// The smallest factor the step-size control takes the learning rate down to.
pub const MIN_LR_SCALE: f64 = 1.0 / 64.0;

/// The per-parameter factor on Adam's step for an output scale `c` (`None` when `c = 1`): `c` on
/// the output layer's weights and biases (every parameter of a linear policy), 1 elsewhere.
fn output_step_scale(policy: &Policy, c: f64) -> Option<Vec<f64>> {
    if c == 1.0 {
        return None;
    }
    let p = policy.num_params();
    let out = match &policy.kind {
        PolicyKind::Mlp { layers } => layers.last().map_or(0, |l| l.weight.len() + l.bias.len()),
        _ => p,
    };
    let mut s = vec![1.0; p];
    s[p - out..].iter_mut().for_each(|x| *x = c);
    Some(s)
}

/// `θ ← θ − η · s ⊙ m̂ / (sqrt(v̂) + 1e-8)` with the moments' decays `(β₁, β₂)` (`s`:
/// per-parameter factors, 1 without); a
/// non-finite gradient leaves θ unchanged.
fn adam_step(
    policy: &mut Policy,
    state: &mut CegisState,
    grad: &[f64],
    lr: f64,
    scale: Option<&[f64]>,
    (b1, b2): (f64, f64),
) {
    if grad.iter().any(|g| !g.is_finite()) {
        return;
    }
    state.adam_t += 1;
    let t = state.adam_t as i32;
    let mut theta = policy.params();
    for i in 0..grad.len() {
        state.adam_m[i] = b1 * state.adam_m[i] + (1.0 - b1) * grad[i];
        state.adam_v[i] = b2 * state.adam_v[i] + (1.0 - b2) * grad[i] * grad[i];
        let m_hat = state.adam_m[i] / (1.0 - b1.powi(t));
        let v_hat = state.adam_v[i] / (1.0 - b2.powi(t));
        let step = lr * m_hat / (v_hat.sqrt() + 1e-8);
        theta[i] -= match scale {
            Some(s) => s[i] * step,
            None => step,
        };
    }
    policy.set_params(theta.as_slice());
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::verify::s0_box;

    #[test]
    fn a_part_whose_abstraction_explodes_still_has_a_finite_loss_and_a_gradient() {
        // Without control CartPole's pole falls and the boxes blow up (then turn NaN) within
        // about 110 of the 200 steps.
        let b = Benchmark::resolve("cartpole").unwrap();
        let train = training_benchmark(&b, 0.02);
        let policy = Policy::linear(
            crate::linalg::Matrix::zeros(1, 4),
            crate::linalg::Vector::zeros(1),
        );
        let opts = VerifyOptions::default();
        let e = evaluate(&b, &train, &policy, &[s0_box(&b)], &opts, true).unwrap();
        let part = &e.parts[0];
        let cut = part.saturated_at.expect("the untrained rollout saturates");
        assert!(cut > 1 && cut < b.horizon, "{cut}");
        // The verdict is untouched: not verified, true loss +∞ or huge.
        assert!(!e.verified && !part.result.verified());
        // The training loss: the cut rollout's loss plus SATURATION per remaining step.
        let remaining = (b.horizon - (cut - 1)) as f64 * SATURATION;
        assert!(part.train_loss.is_finite() && part.train_loss >= remaining);
        assert!(
            part.train_loss < remaining + (cut as f64 + 1.0) * SATURATION,
            "{} {cut}",
            part.train_loss
        );
        assert!(part.theta_grad.iter().all(|g| g.is_finite()));
        assert!(part.theta_grad.iter().any(|g| *g != 0.0));
    }

    #[test]
    fn normalised_atoms_keep_the_set_and_divide_each_violation_by_its_slack() {
        // 4CarPlatoon: atoms of widths 0.35 to 2 around S0's center 0.
        let b = Benchmark::resolve("car-platoon-4").unwrap();
        let center = vec![0.0; b.state_dim()];
        let n = normalise_atoms(&b.safe, &center);
        let inside = (vec![-0.3; 7], vec![0.3; 7]);
        assert_eq!(n.box_loss(&inside.0, &inside.1), 0.0);
        assert_eq!(b.safe.box_loss(&inside.0, &inside.1), 0.0);
        // x3 in [-0.4, 0.4] leaves -0.35 <= x3 <= 0.35 by 0.05: 0.05 / 0.35 normalised.
        let mut out = inside.clone();
        out.0[2] = -0.4;
        out.1[2] = 0.4;
        assert!((b.safe.box_loss(&out.0, &out.1) - 0.05).abs() < 1e-12);
        assert!((n.box_loss(&out.0, &out.1) - 0.05 / 0.35).abs() < 1e-12);
        // x1 in [-2.2, 2.2] leaves -2 <= x1 <= 2 by 0.2 (raw: the worst atom): 0.1 normalised,
        // so the narrow x3 constraint is now the worst atom.
        out.0[0] = -2.2;
        out.1[0] = 2.2;
        assert!((b.safe.box_loss(&out.0, &out.1) - 0.2).abs() < 1e-12);
        assert!((n.box_loss(&out.0, &out.1) - 0.05 / 0.35).abs() < 1e-12);
    }

    #[test]
    fn the_training_surrogates_leave_the_verdict_to_the_true_specification() {
        // A policy that verifies on the true specification but not on the tightened and
        // normalised one (or the other way round) must be judged on the true one: the verdict of
        // `evaluate` is the same whatever the training benchmark.
        let b = Benchmark::resolve("car-platoon-4").unwrap();
        let config = CegisConfig {
            gradient: Gradient::WhiteBox,
            learning_rate: 0.1,
            max_parts: 4,
            patience: 10,
            npg_every: None,
            margin: 0.5,
            output_scale: 10.0,
            normalise_atoms: true,
            log_loss: true,
            horizon_start: None,
            restart_every: None,
            adam_betas: DEFAULT_ADAM_BETAS,
        };
        let train = training_benchmark_of(&b, &config);
        assert_ne!(train.safe, b.safe);
        let policy = Policy::linear(
            crate::linalg::Matrix::zeros(4, 7),
            crate::linalg::Vector::zeros(4),
        );
        let opts = VerifyOptions::default();
        let parts = [s0_box(&b)];
        let surrogate = evaluate(&b, &train, &policy, &parts, &opts, false).unwrap();
        let plain = evaluate(&b, &b, &policy, &parts, &opts, false).unwrap();
        assert_eq!(surrogate.verified, plain.verified);
        assert_eq!(surrogate.loss, plain.loss);
    }

    #[test]
    fn the_output_scale_multiplies_only_the_output_layers_step() {
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let shape = crate::learn::training::PolicyShape::Mlp { hidden: vec![4, 4] };
        let policy = crate::learn::policy_init::initial_policy(&shape, 3, 1, &mut rng);
        assert_eq!(output_step_scale(&policy, 1.0), None);
        let s = output_step_scale(&policy, 15.0).unwrap();
        // 3x4+4 and 4x4+4 hidden parameters, then 4+1 output parameters.
        assert_eq!(s.len(), 41);
        assert!(s[..36].iter().all(|&x| x == 1.0));
        assert!(s[36..].iter().all(|&x| x == 15.0));
    }

    use crate::verify::workload::verified_cartpole_policy;

    #[test]
    fn below_the_full_horizon_only_a_part_that_returns_into_phi_reach_is_decided() {
        // A verified CartPole policy returns every box into S0 within the horizon, at step K.
        let b = Benchmark::resolve("cartpole").unwrap();
        let policy = verified_cartpole_policy();
        let opts = VerifyOptions::default();
        let parts = [s0_box(&b)];
        let full = evaluate(&b, &b, &policy, &parts, &opts, false).unwrap();
        assert!(full.verified);
        let k = full.parts[0].result.loss.as_ref().unwrap().t_prime;
        assert!(k > 1 && k < b.horizon, "{k}");
        // Within K steps: the same verdict and loss as over the whole horizon.
        let within = evaluate_within(&b, &b, &policy, &parts, &opts, false, Some(k)).unwrap();
        assert!(within.verified);
        assert_eq!(within.loss, full.loss);
        // Below K the part is undecided: not verified, true loss +∞, although it is safe there.
        let short = evaluate_within(&b, &b, &policy, &parts, &opts, false, Some(k - 1)).unwrap();
        assert!(!short.verified && short.loss.is_infinite());
        assert_eq!(short.train_loss, 0.0);
        let why = short.parts[0].result.failure.as_deref().unwrap();
        assert!(why.contains("training horizon"), "{why}");
    }

    #[test]
    fn a_pure_safety_property_is_never_verified_below_its_horizon() {
        // ACC (no φ_reach, safety for 50 steps): the zero controller is safe over 5 steps but
        // that says nothing about the 50.
        let b = Benchmark::resolve("acc").unwrap();
        assert!(b.reach.is_none());
        let policy = Policy::linear(
            crate::linalg::Matrix::zeros(b.action_dim(), b.state_dim()),
            crate::linalg::Vector::zeros(b.action_dim()),
        );
        let opts = VerifyOptions::default();
        let parts = [s0_box(&b)];
        let short = evaluate_within(&b, &b, &policy, &parts, &opts, false, Some(5)).unwrap();
        assert!(!short.verified);
        assert!(short.parts.iter().all(|p| !p.result.verified()));
    }

    #[test]
    fn the_curriculum_doubles_the_training_horizon_once_its_safety_loss_is_zero() {
        // A verified CartPole policy is safe over any prefix and returns into S0 at step K:
        // each iteration below K is one stage of the curriculum, and the run is verified once
        // the training horizon reaches K.
        let b = Benchmark::resolve("cartpole").unwrap();
        let mut policy = verified_cartpole_policy();
        let opts = VerifyOptions::default();
        let full = evaluate(&b, &b, &policy, &[s0_box(&b)], &opts, false).unwrap();
        let k = full.parts[0].result.loss.as_ref().unwrap().t_prime;
        let h0 = (k / 5).max(1);
        let config = CegisConfig {
            gradient: Gradient::WhiteBox,
            learning_rate: 0.1,
            max_parts: 4,
            patience: 10,
            npg_every: None,
            margin: 0.0,
            output_scale: 1.0,
            normalise_atoms: false,
            log_loss: false,
            horizon_start: Some(h0),
            restart_every: None,
            adam_betas: DEFAULT_ADAM_BETAS,
        };
        let mut state = CegisState::new(&b, policy.num_params());
        let before = policy.params();
        let mut h = h0;
        for i in 0..10 {
            let it = cegis_step(&b, &b, &mut policy, &mut state, &config, &opts, i).unwrap();
            if h >= k {
                assert!(it.evaluation.verified, "{h} {k}");
                break;
            }
            assert!(!it.evaluation.verified);
            h *= 2;
            assert_eq!(state.curriculum, Some(h).filter(|&h| h < b.horizon));
        }
        assert!(h >= k);
        // A stage change takes no step.
        assert_eq!(policy.params(), before);
    }

    #[test]
    fn a_restart_redraws_the_policy_and_resets_the_learner_after_restart_every_steps() {
        let b = Benchmark::resolve("magnetic-ptr").unwrap();
        let shape = crate::learn::training::PolicyShape::Mlp { hidden: vec![4, 4] };
        let mut rng = ChaCha8Rng::seed_from_u64(0);
        let mut policy = crate::learn::policy_init::initial_policy(
            &shape,
            b.state_dim(),
            b.action_dim(),
            &mut rng,
        );
        let config = CegisConfig {
            gradient: Gradient::WhiteBox,
            learning_rate: 0.03,
            max_parts: 64,
            patience: 1,
            npg_every: None,
            margin: 0.02,
            output_scale: 1.0,
            normalise_atoms: false,
            log_loss: false,
            horizon_start: None,
            restart_every: Some(3),
            adam_betas: DEFAULT_ADAM_BETAS,
        };
        let opts = VerifyOptions::default();
        let mut state = CegisState::new(&b, policy.num_params());
        for i in 0..3 {
            cegis_step(&b, &b, &mut policy, &mut state, &config, &opts, i).unwrap();
        }
        assert_eq!((state.adam_t, state.restarts), (3, 0));
        let trained = policy.params();
        // The fourth iteration starts from a fresh draw: one step on it, one part, one restart.
        cegis_step(&b, &b, &mut policy, &mut state, &config, &opts, 3).unwrap();
        assert_eq!((state.adam_t, state.restarts), (1, 1));
        assert!(state.parts.len() <= 2);
        let redrawn = policy.params();
        assert_ne!(redrawn, trained);
        // The draw is mjrl's initialisation (output weights about 1e-2) plus one step of 0.03.
        let out = &redrawn.as_slice()[redrawn.len() - 5..redrawn.len() - 1];
        assert!(out.iter().all(|w| w.abs() < 0.1), "{out:?}");
    }

    #[test]
    fn the_log_loss_weighs_a_part_by_one_over_one_plus_its_loss() {
        assert_eq!(log_part_weight(0.0), 1.0);
        assert_eq!(log_part_weight(3.0), 0.25);
        // d/dL ln(1 + L) by central differences.
        let (l, h) = (2.5f64, 1e-6);
        let fd = ((l + h).ln_1p() - (l - h).ln_1p()) / (2.0 * h);
        assert!((fd - log_part_weight(l)).abs() < 1e-8);
    }

    #[test]
    fn with_beta1_zero_adams_step_follows_the_current_gradient_only() {
        // Two steps, the second gradient opposite to the first: with the usual β₁ = 0.9 the
        // momentum of the first nearly cancels the second step (about a twentieth of the
        // first's length); with β₁ = 0 the second step is a full step against the new gradient.
        let run = |betas: (f64, f64)| {
            let mut policy = Policy::linear(
                crate::linalg::Matrix::zeros(1, 1),
                crate::linalg::Vector::zeros(1),
            );
            let b = Benchmark::resolve("acc").unwrap();
            let mut state = CegisState::new(&b, policy.num_params());
            adam_step(&mut policy, &mut state, &[1.0, 1.0], 0.1, None, betas);
            let first = policy.params()[0];
            adam_step(&mut policy, &mut state, &[-1.0, -1.0], 0.1, None, betas);
            (first, policy.params()[0] - first)
        };
        let (first, second) = run(DEFAULT_ADAM_BETAS);
        assert!((first + 0.1).abs() < 1e-6, "{first}");
        assert!(second > 0.0 && second < 0.01, "{second}");
        let (first, second) = run((0.0, 0.999));
        assert!((first + 0.1).abs() < 1e-6, "{first}");
        assert!((second - 0.1).abs() < 1e-6, "{second}");
    }
}
