//! Gradients of the symbolic rollout safety loss (Sec. 4.1.3). They live in `verify` because
//! the verifier itself needs them (the partitioning of S0 follows `∂L/∂r`) and because the white
//! box is the closed loop's own tape walked backwards.
//!
//! White box: [`rollout_loss_gradient`] runs the taped symbolic rollout, takes the loss's
//! subgradient w.r.t. every step's box (`spec`), and walks the steps backwards, chaining the
//! per-operator backwards of `absint` (concretization, order reduction, dynamics, clip, policy)
//! into `∂L/∂θ` and `∂L/∂(S0 center, radii)`. Reverse mode: one backward sweep costs a small
//! multiple of the forward, whatever the number of parameters.
//!
//! Black box: [`random_search_gradient`], the two-sided random-search estimate.

pub mod random_search;

pub use random_search::random_search_gradient;

use super::closed_loop::{recycle_tape, ClosedLoop, StepAdjoints};
use super::loss::{rollout_loss_flat_grad, RolloutLoss};
use super::StepBoxes;
use super::VerifyError;
use crate::absint::{IntervalBox, Zonotope, ZonotopeAdjoint};
use crate::spec::Property;

/// The rollout loss of one S0 box with its gradients.
#[derive(Debug, Clone)]
pub struct RolloutGradient {
    pub loss: RolloutLoss,
    /// The boxes `S_0 … S_T'`.
    pub boxes: StepBoxes,
    /// `∂L/∂θ` in the order of `Policy::params`.
    pub theta: Vec<f64>,
    /// `∂L/∂c` of the S0 box center.
    pub s0_center: Vec<f64>,
    /// `∂L/∂r` of the S0 box half-widths.
    pub s0_radius: Vec<f64>,
}

/// Loss (Def. 4.8) and its reverse-mode gradient for the rollout of `closed_loop` from `s0`.
/// A zero loss has a zero gradient, and the backward sweep is skipped.
pub fn rollout_loss_gradient(
    closed_loop: &ClosedLoop<'_>,
    s0: &IntervalBox,
    horizon: usize,
    safe: &Property,
    reach: Option<&Property>,
) -> Result<RolloutGradient, VerifyError> {
    rollout_loss_gradient_with(closed_loop, s0, horizon, safe, reach, true)
}

/// [`rollout_loss_gradient`]; `use_kernel: false` runs the general (reference) path on every
/// step (see `ClosedLoop::symbolic_rollout_with`).
pub(crate) fn rollout_loss_gradient_with(
    closed_loop: &ClosedLoop<'_>,
    s0: &IntervalBox,
    horizon: usize,
    safe: &Property,
    reach: Option<&Property>,
    use_kernel: bool,
) -> Result<RolloutGradient, VerifyError> {
    let rollout = closed_loop.symbolic_rollout_with(s0, horizon, reach, true, use_kernel)?;
    let mut box_grads = Vec::new();
    let reach_c = reach.map(Property::compile);
    let loss = rollout_loss_flat_grad(
        &rollout.boxes,
        rollout.reached_at,
        horizon,
        &safe.compile(),
        reach_c.as_ref(),
        &mut box_grads,
    );
    let n = s0.dims();
    let mut theta = vec![0.0; closed_loop.policy.num_params()];
    if loss.total == 0.0 {
        recycle_tape(rollout.tape);
        return Ok(RolloutGradient {
            loss,
            boxes: rollout.boxes,
            theta,
            s0_center: vec![0.0; n],
            s0_radius: vec![0.0; n],
        });
    }
    // Box t's (∂L/∂lower, ∂L/∂upper) in the flat buffer (every box has n rows).
    let box_grad = |t: usize| box_grads[2 * n * t..2 * n * (t + 1)].split_at(n);
    let k0 = rollout.kernel_steps;
    let steps = rollout.tape.len();
    let mut adj = ZonotopeAdjoint::zeros_like(&rollout.last);
    let (dl, du) = box_grad(k0 + steps);
    rollout.last.concretize_backward(dl, du, &mut adj);
    // Two adjoint buffers (`∂L/∂Z_{t+1}` and `∂L/∂Z_t`), swapped every step.
    let mut state_adj = ZonotopeAdjoint::zeros(0, 0);
    let mut scratch = StepAdjoints::default();
    for t in (0..steps).rev() {
        let entry = &rollout.tape[t];
        state_adj.reset_like(&entry.state);
        closed_loop.abstract_step_backward(
            entry,
            &adj,
            &mut state_adj,
            &mut theta,
            rollout.fused.as_ref(),
            &mut scratch,
        );
        let (dl, du) = box_grad(k0 + t);
        if dl.iter().chain(du.iter()).any(|&g| g != 0.0) {
            entry.state.concretize_backward(dl, du, &mut state_adj);
        }
        std::mem::swap(&mut adj, &mut state_adj);
    }
    // The kernel's steps come first: its sweep takes `∂L/∂Z_k0` to `∂L/∂Z_0`.
    if let Some(kernel) = &rollout.kernel {
        kernel.backward(&rollout.kernel_tape, &mut adj, &box_grads, &mut theta);
    }
    recycle_tape(rollout.tape);
    let (dc, dr) = Zonotope::from_center_radius_backward(&adj);
    Ok(RolloutGradient {
        loss,
        boxes: rollout.boxes,
        theta,
        s0_center: dc.iter().copied().collect(),
        s0_radius: dr.iter().copied().collect(),
    })
}
