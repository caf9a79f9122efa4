//! Marvel's CEGIS loop for known dynamics (paper Sec. 4.1.3).
//!
//! Each iteration
//! 1. computes the symbolic rollout loss (Def. 4.8) of every part of the current partition of
//!    S0 (in parallel; the results are combined in part order, so the outcome does not depend on
//!    the number of threads), and the partition loss `1/N Σ_i L_i` (Sec. 4.1.2);
//! 2. stops when every part has loss 0: the policy is verified (Thm. 4.9);
//! 3. otherwise takes a gradient step on θ: white box (reverse mode through the abstract
//!    transformers, `grad::rollout_loss_gradient`) by default, or the two-sided random-search
//!    estimate (`grad::random_search_gradient`) with [`Gradient::BlackBox`];
//! 4. refines the partition where the loss stays high: when the partition loss has not improved
//!    by 1 % for `patience` iterations, every part with a positive loss is bisected along
//!    `argmax_i |∂L/∂r_i| r_i` (algorithms.md §7; the widest dimension in black-box mode), up to
//!    `max_parts` parts. A part whose abstraction fails (e.g. an unboundable division) is split
//!    at once.
//!
//! Choices the paper leaves open: the step is Adam (β = 0.9, 0.999) rather than plain
//! `θ − η∇L`, because the rollout loss spans orders of magnitude between the first iterations
//! (boxes far outside φ_safe) and the last (a few boxes just outside), and a fixed η is either
//! too slow at the end or divergent at the start. Optionally every `npg_every`-th iteration is an
//! NPG reward step instead (the alternation of the paper's Fig. 3), so that the verified policy
//! also performs well.

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::absint::IntervalBox;
use crate::benchmark::Benchmark;
use crate::grad::{random_search_gradient, rollout_loss_gradient};
use crate::linalg::Vector;
use crate::policy::Policy;
use crate::verify::loss::rollout_loss;
use crate::verify::partition::split_dimension;
use crate::verify::{closed_loop, PartResult, VerifyError, VerifyOptions};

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
}

impl CegisState {
    pub fn new(benchmark: &Benchmark, num_params: usize) -> CegisState {
        CegisState {
            adam_m: vec![0.0; num_params],
            adam_v: vec![0.0; num_params],
            adam_t: 0,
            parts: vec![benchmark.s0.clone()],
            best_loss: f64::INFINITY,
            stall: 0,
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
    pub result: PartResult,
    /// `∂L/∂θ` (zero in black-box mode and on failure).
    pub theta_grad: Vec<f64>,
    pub radius_grad: Vec<f64>,
}

/// The evaluation of the whole partition.
#[derive(Debug, Clone)]
pub struct Evaluation {
    pub parts: Vec<PartEval>,
    /// `1/N Σ_i L_i` (+∞ if a part failed).
    pub loss: f64,
    /// Every part has loss 0 and S0 ⊆ φ_safe.
    pub verified: bool,
}

/// Evaluates `policy` on every part; with `with_gradient` also `∂L/∂θ` and `∂L/∂r`.
pub fn evaluate(
    benchmark: &Benchmark,
    policy: &Policy,
    parts: &[IntervalBox],
    options: &VerifyOptions,
    with_gradient: bool,
) -> Result<Evaluation, VerifyError> {
    let cl = closed_loop(benchmark, policy, options)?;
    let p = policy.num_params();
    let evals: Vec<PartEval> = parts
        .par_iter()
        .map(|part| {
            let failed = |e: VerifyError| PartEval {
                result: PartResult {
                    s0: part.clone(),
                    loss: None,
                    boxes: Vec::new(),
                    failure: Some(e.to_string()),
                },
                theta_grad: vec![0.0; p],
                radius_grad: vec![0.0; part.dims()],
            };
            if with_gradient {
                match rollout_loss_gradient(&cl, part, benchmark.horizon, &benchmark.safe, benchmark.reach.as_ref()) {
                    Ok(g) => PartEval {
                        result: PartResult {
                            s0: part.clone(),
                            loss: Some(g.loss),
                            boxes: g.boxes,
                            failure: None,
                        },
                        theta_grad: g.theta,
                        radius_grad: g.s0_radius,
                    },
                    Err(e) => failed(e),
                }
            } else {
                match cl.symbolic_rollout(part, benchmark.horizon, benchmark.reach.as_ref(), false) {
                    Ok(r) => {
                        let loss = rollout_loss(&r.boxes, benchmark.horizon, &benchmark.safe, benchmark.reach.as_ref());
                        PartEval {
                            result: PartResult {
                                s0: part.clone(),
                                loss: Some(loss),
                                boxes: r.boxes,
                                failure: None,
                            },
                            theta_grad: vec![0.0; p],
                            radius_grad: vec![0.0; part.dims()],
                        }
                    }
                    Err(e) => failed(e),
                }
            }
        })
        .collect();
    let loss = if evals.is_empty() {
        f64::INFINITY
    } else {
        evals.iter().map(|e| e.result.loss_value()).sum::<f64>() / evals.len() as f64
    };
    let s0_safe = benchmark.safe.box_loss(&benchmark.s0.0, &benchmark.s0.1) == 0.0;
    let verified = s0_safe && !evals.is_empty() && evals.iter().all(|e| e.result.verified());
    Ok(Evaluation {
        parts: evals,
        loss,
        verified,
    })
}

/// The mean partition loss of `policy` (the black-box objective); +∞ when a part fails.
fn partition_loss(benchmark: &Benchmark, policy: &Policy, parts: &[IntervalBox], options: &VerifyOptions) -> f64 {
    evaluate(benchmark, policy, parts, options, false).map_or(f64::INFINITY, |e| e.loss)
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
    policy: &mut Policy,
    state: &mut CegisState,
    config: &CegisConfig,
    options: &VerifyOptions,
    rng_seed: u64,
) -> Result<CegisIteration, VerifyError> {
    let boxes = state.boxes();
    let white = matches!(config.gradient, Gradient::WhiteBox);
    let evaluation = evaluate(benchmark, policy, &boxes, options, white)?;
    let parts = boxes.len();
    if evaluation.verified {
        return Ok(CegisIteration {
            evaluation,
            parts,
            refined: false,
        });
    }
    let theta = policy.params();
    let p = theta.len();
    let grad: Vec<f64> = match config.gradient {
        Gradient::WhiteBox => {
            let mut g = vec![0.0; p];
            for e in &evaluation.parts {
                for (gi, ei) in g.iter_mut().zip(&e.theta_grad) {
                    *gi += ei;
                }
            }
            g.iter().map(|x| x / parts as f64).collect()
        }
        Gradient::BlackBox { directions, nu } => {
            let mut rng = ChaCha8Rng::seed_from_u64(rng_seed);
            let mut probe = policy.clone();
            random_search_gradient(theta.as_slice(), nu, directions, &mut rng, |t| {
                probe.set_params(t);
                let l = partition_loss(benchmark, &probe, &boxes, options);
                // A perturbation whose abstraction fails counts as a very large loss.
                Ok::<f64, VerifyError>(if l.is_finite() { l } else { 1e12 })
            })?
        }
    };
    adam_step(policy, state, &grad, config.learning_rate);
    // Refinement where the loss stays high.
    let mut refine = evaluation.parts.iter().any(|e| e.result.failure.is_some());
    if evaluation.loss < state.best_loss * 0.99 {
        state.best_loss = evaluation.loss;
        state.stall = 0;
    } else {
        state.stall += 1;
        if state.stall >= config.patience {
            refine = true;
        }
    }
    let mut refined = false;
    if refine && parts < config.max_parts {
        let mut next: Vec<(Vec<f64>, Vec<f64>)> = Vec::with_capacity(parts * 2);
        let mut budget = config.max_parts - parts;
        for e in &evaluation.parts {
            let b = &e.result.s0;
            let positive = e.result.loss_value() > 0.0;
            let dim = if positive && budget > 0 { split_dimension(b, &e.radius_grad) } else { None };
            match dim {
                Some(d) => {
                    let (l, r) = b.bisect(d);
                    next.push((l.lower.iter().copied().collect(), l.upper.iter().copied().collect()));
                    next.push((r.lower.iter().copied().collect(), r.upper.iter().copied().collect()));
                    budget -= 1;
                    refined = true;
                }
                None => next.push((b.lower.iter().copied().collect(), b.upper.iter().copied().collect())),
            }
        }
        state.parts = next;
        state.stall = 0;
        // The loss of a finer partition is not comparable with the coarser one's.
        state.best_loss = f64::INFINITY;
    }
    Ok(CegisIteration {
        evaluation,
        parts,
        refined,
    })
}

/// `θ ← θ − η · m̂ / (sqrt(v̂) + 1e-8)`; a non-finite gradient leaves θ unchanged.
fn adam_step(policy: &mut Policy, state: &mut CegisState, grad: &[f64], lr: f64) {
    if grad.iter().any(|g| !g.is_finite()) {
        return;
    }
    let (b1, b2) = (0.9f64, 0.999f64);
    state.adam_t += 1;
    let t = state.adam_t as i32;
    let mut theta = policy.params();
    for i in 0..grad.len() {
        state.adam_m[i] = b1 * state.adam_m[i] + (1.0 - b1) * grad[i];
        state.adam_v[i] = b2 * state.adam_v[i] + (1.0 - b2) * grad[i] * grad[i];
        let m_hat = state.adam_m[i] / (1.0 - b1.powi(t));
        let v_hat = state.adam_v[i] / (1.0 - b2.powi(t));
        theta[i] -= lr * m_hat / (v_hat.sqrt() + 1e-8);
    }
    policy.set_params(theta.as_slice());
}
