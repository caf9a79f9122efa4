//! Verification of a deterministic closed loop (paper Sec. 4.1.1–4.1.2): symbolic rollouts
//! (Def. 4.3), the rollout safety loss (Def. 4.8), the inductive check for `φ_reach = S0`,
//! input-space partitioning, and certificates that can be re-checked on their own.
//!
//! **What "verified" means.** Every part `S0^i` of the partition of S0 has rollout loss 0, and
//! S0 itself lies inside φ_safe. Then (Thm. 4.9) every concrete rollout from S0 is safe at every
//! step `1..T'_i` of its part and meets φ_reach at `T'_i`. When φ_reach is S0 itself, each part's
//! `K_i = T'_i` is the return time into S0, and safety holds for unbounded time: the rollout
//! returns into S0 within `max K_i` steps, safely, and starts over (an inductive invariant,
//! Sec. 2.1). Without φ_reach, safety is proved for the `T` steps of the horizon. The boxes
//! are sound for the real f64 computation (outward rounding, rounding-error terms in `absint`).
//! An abstraction that cannot be computed (a division by a range containing 0, a NaN) makes its
//! part unverified; it is never read as safe.

pub mod certificate;
pub mod closed_loop;
pub mod gradient;
pub mod linear_loop;
pub mod loss;
pub mod partition;
pub mod sampling;
pub mod scope;
pub mod step;
pub mod step_boxes;
pub mod tvlg;
pub mod workload;

use crate::absint::{AbsintError, IntervalBox};
use crate::benchmark::Benchmark;
use crate::dynamics::DynamicsError;
use crate::linalg::Vector;
use crate::policy::{Policy, PolicyDomain};
use gradient::rollout_loss_gradient;

pub use closed_loop::{ClosedLoop, SymbolicRollout, DEFAULT_ORDER};
pub use loss::{rollout_loss, RolloutLoss};
pub use scope::Scope;
pub use step_boxes::{BoxSequence, StepBoxes};

/// Why a verification could not be carried out.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum VerifyError {
    #[error("abstract interpretation failed: {0}")]
    Absint(#[from] AbsintError),
    #[error("dynamics equations, {0}")]
    Dynamics(#[from] DynamicsError),
    #[error("policy does not fit the benchmark: {0}")]
    Policy(String),
    #[error("the abstraction diverged (a NaN bound) at step {step}")]
    Diverged { step: usize },
}

/// Settings of a verification run.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct VerifyOptions {
    pub domain: PolicyDomain,
    /// Girard order ρ (at most `n·ρ` generators per step).
    pub order: usize,
    /// Cap on the number of parts of S0.
    pub max_parts: usize,
}

impl Default for VerifyOptions {
    fn default() -> VerifyOptions {
        VerifyOptions {
            domain: PolicyDomain::DeepPoly,
            order: DEFAULT_ORDER,
            max_parts: 64,
        }
    }
}

/// The result for one part of S0.
#[derive(Debug, Clone)]
pub struct PartResult {
    pub s0: IntervalBox,
    /// The rollout loss; `None` when the abstraction failed (see `failure`).
    pub loss: Option<RolloutLoss>,
    /// The boxes `S_0 … S_T'` of the part (empty on failure).
    pub boxes: Vec<IntervalBox>,
    pub failure: Option<String>,
}

impl PartResult {
    /// Loss 0 and no failure.
    pub fn verified(&self) -> bool {
        self.failure.is_none() && self.loss.as_ref().is_some_and(|l| l.total == 0.0)
    }

    /// The loss used to rank parts: +∞ on failure.
    pub fn loss_value(&self) -> f64 {
        self.loss.as_ref().map_or(f64::INFINITY, |l| l.total)
    }
}

/// The outcome of verifying a policy on a benchmark.
#[derive(Debug, Clone)]
pub struct Verification {
    pub parts: Vec<PartResult>,
    /// Mean loss over the parts (Sec. 4.1.2).
    pub loss: f64,
    /// Whether S0 lies inside φ_safe.
    pub s0_safe: bool,
    /// Whether φ_reach is S0 (then a verified result holds for unbounded time).
    pub inductive: bool,
    pub verified: bool,
}

impl Verification {
    /// `max_i K_i` over the parts (the return time into S0) when verified inductively.
    pub fn max_k(&self) -> Option<usize> {
        if !(self.verified && self.inductive) {
            return None;
        }
        self.parts
            .iter()
            .filter_map(|p| p.loss.as_ref().map(|l| l.t_prime))
            .max()
    }

    /// What the verdict covers, when verified: the time of [`scope::Time::of`] over the parts'
    /// `T'`, the benchmark's own dynamics, and the policy's mean action if it is Gaussian.
    pub fn scope(&self, benchmark: &Benchmark, policy: &Policy) -> Option<Scope> {
        self.verified.then(|| {
            Scope::known(
                benchmark,
                policy,
                self.parts
                    .iter()
                    .filter_map(|p| p.loss.as_ref().map(|l| l.t_prime)),
            )
        })
    }

    /// The first failure message of a part, if any (e.g. an unboundable division).
    pub fn first_failure(&self) -> Option<&str> {
        self.parts.iter().find_map(|p| p.failure.as_deref())
    }
}

/// The S0 box of a benchmark.
pub fn s0_box(benchmark: &Benchmark) -> IntervalBox {
    IntervalBox {
        lower: Vector::from_vec(benchmark.s0.0.clone()),
        upper: Vector::from_vec(benchmark.s0.1.clone()),
    }
}

/// The closed loop of `policy` on `benchmark`'s dynamics and actuator limits.
pub fn closed_loop<'a>(
    benchmark: &'a Benchmark,
    policy: &'a Policy,
    options: &VerifyOptions,
) -> Result<ClosedLoop<'a>, VerifyError> {
    let cl = ClosedLoop {
        dynamics: &benchmark.dynamics,
        policy,
        action_bounds: benchmark
            .action_bounds
            .as_ref()
            .map(|(l, h)| (Vector::from_vec(l.clone()), Vector::from_vec(h.clone()))),
        domain: options.domain,
        order: options.order,
    };
    cl.check()?;
    Ok(cl)
}

/// Evaluates one part: the rollout loss and `∂L/∂r` for the partitioning.
pub fn evaluate_part(
    cl: &ClosedLoop<'_>,
    benchmark: &Benchmark,
    part: &IntervalBox,
) -> (f64, Vec<f64>, PartResult) {
    match rollout_loss_gradient(
        cl,
        part,
        benchmark.horizon,
        &benchmark.safe,
        benchmark.reach.as_ref(),
    ) {
        Ok(g) => (
            g.loss.total,
            g.s0_radius,
            PartResult {
                s0: part.clone(),
                loss: Some(g.loss),
                boxes: g.boxes.to_vec(),
                failure: None,
            },
        ),
        Err(e) => (
            f64::INFINITY,
            vec![0.0; part.dims()],
            PartResult {
                s0: part.clone(),
                loss: None,
                boxes: Vec::new(),
                failure: Some(e.to_string()),
            },
        ),
    }
}

/// Verifies `policy` on `benchmark`: the symbolic rollout from S0, refined by partitioning S0
/// while some part has a positive loss (up to `options.max_parts` parts).
pub fn verify(
    benchmark: &Benchmark,
    policy: &Policy,
    options: &VerifyOptions,
) -> Result<Verification, VerifyError> {
    let cl = closed_loop(benchmark, policy, options)?;
    let s0 = s0_box(benchmark);
    let parts = partition::partition(&s0, options.max_parts, |b| {
        Ok::<_, VerifyError>(evaluate_part(&cl, benchmark, b))
    })?;
    let parts: Vec<PartResult> = parts.into_iter().map(|p| p.result).collect();
    Ok(summarize(benchmark, parts))
}

/// The verdict over evaluated parts.
pub fn summarize(benchmark: &Benchmark, parts: Vec<PartResult>) -> Verification {
    let s0_safe = benchmark.safe.box_loss(&benchmark.s0.0, &benchmark.s0.1) == 0.0;
    let loss = if parts.is_empty() {
        f64::INFINITY
    } else {
        parts.iter().map(PartResult::loss_value).sum::<f64>() / parts.len() as f64
    };
    let verified = s0_safe && !parts.is_empty() && parts.iter().all(PartResult::verified);
    Verification {
        parts,
        loss,
        s0_safe,
        inductive: benchmark.reach_is_s0(),
        verified,
    }
}

#[cfg(test)]
mod tests;
