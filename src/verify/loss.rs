//! The symbolic rollout safety loss of Def. 4.8, computed on the per-step interval boxes.
//!
//! With boxes `S_0 … S_T`, let `T'` be the first step `t ≥ 1` whose box satisfies φ_reach
//! (abstract loss 0), or `T` if none does. The loss is
//!
//! `L = Σ_{t=1..T'} L_D(S_t, φ_safe) + L_D(S_T', φ_reach)`.
//!
//! Without φ_reach the loss is `Σ_{t=1..T} L_D(S_t, φ_safe)` (a pure safety benchmark: every step
//! of the horizon is checked). A rollout satisfies the properties iff `L = 0` (Thm. 4.9).
//! The safe loss is summed up to and including `T'` (marvel's reading of Def. 4.8), so a part
//! is only counted verified if its return step is safe too.

use super::step_boxes::BoxSequence;
use crate::spec::{CompiledProperty, Property};

/// The value of the rollout loss and where it was decided.
#[derive(Debug, Clone, PartialEq)]
pub struct RolloutLoss {
    pub total: f64,
    /// `T'`: the first step whose box satisfies φ_reach, or the horizon.
    pub t_prime: usize,
    /// Whether φ_reach was met at `T'` (always false without φ_reach).
    pub reached: bool,
    /// `Σ_{t=1..T'} L_D(S_t, φ_safe)`.
    pub safe_loss: f64,
    /// `L_D(S_T', φ_reach)` (0 without φ_reach).
    pub reach_loss: f64,
}

/// The first step `t ≥ 1` among `boxes[1..]` whose box satisfies `reach`.
pub fn first_reach<B: BoxSequence + ?Sized>(boxes: &B, reach: &Property) -> Option<usize> {
    first_reach_within(boxes, usize::MAX, reach)
}

/// [`first_reach`] among the first `len` boxes.
fn first_reach_within<B: BoxSequence + ?Sized>(
    boxes: &B,
    len: usize,
    reach: &Property,
) -> Option<usize> {
    let reach = reach.compile();
    (1..boxes.num_boxes().min(len))
        .find(|&t| reach.holds_on_box(boxes.lower_of(t), boxes.upper_of(t)))
}

/// The loss of Def. 4.8 over `boxes = [S_0, …, S_T]` (`boxes` may stop at `T'`).
pub fn rollout_loss<B: BoxSequence + ?Sized>(
    boxes: &B,
    horizon: usize,
    safe: &Property,
    reach: Option<&Property>,
) -> RolloutLoss {
    let last = horizon.min(boxes.num_boxes().saturating_sub(1));
    let reached_at = reach.and_then(|r| first_reach_within(boxes, last + 1, r));
    stopped_rollout_loss(boxes, reached_at, horizon, safe, reach)
}

/// [`rollout_loss`] of a symbolic rollout that was stopped at φ_reach
/// (`ClosedLoop::symbolic_rollout` with `stop_at = reach`): its `reached_at` already is the
/// first step whose box satisfies φ_reach, so φ_reach is not evaluated on every box again.
pub fn stopped_rollout_loss<B: BoxSequence + ?Sized>(
    boxes: &B,
    reached_at: Option<usize>,
    horizon: usize,
    safe: &Property,
    reach: Option<&Property>,
) -> RolloutLoss {
    let reach = reach.map(Property::compile);
    rollout_loss_impl(
        boxes,
        reached_at,
        horizon,
        &safe.compile(),
        reach.as_ref(),
        None,
    )
}

/// [`stopped_rollout_loss`] and its gradient w.r.t. each box: `grads[t] = (∂L/∂lower_t,
/// ∂L/∂upper_t)`, resized to the boxes' shape (entries beyond `T'` stay 0).
pub fn rollout_loss_grad<B: BoxSequence + ?Sized>(
    boxes: &B,
    reached_at: Option<usize>,
    horizon: usize,
    safe: &Property,
    reach: Option<&Property>,
    grads: &mut Vec<(Vec<f64>, Vec<f64>)>,
) -> RolloutLoss {
    let mut flat = Vec::new();
    let reach = reach.map(Property::compile);
    let loss = rollout_loss_flat_grad(
        boxes,
        reached_at,
        horizon,
        &safe.compile(),
        reach.as_ref(),
        &mut flat,
    );
    grads.clear();
    let mut offset = 0;
    for t in 0..boxes.num_boxes() {
        let n = boxes.lower_of(t).len();
        grads.push((
            flat[offset..offset + n].to_vec(),
            flat[offset + n..offset + 2 * n].to_vec(),
        ));
        offset += 2 * n;
    }
    loss
}

/// [`rollout_loss_grad`] with compiled properties and the gradients in one flat buffer: box
/// `t`'s `(∂L/∂lower_t, ∂L/∂upper_t)` are the `2·n_t` entries after those of the boxes before
/// it (one allocation per rollout instead of two per step; `grads` is reused when it is large
/// enough).
pub fn rollout_loss_flat_grad<B: BoxSequence + ?Sized>(
    boxes: &B,
    reached_at: Option<usize>,
    horizon: usize,
    safe: &CompiledProperty,
    reach: Option<&CompiledProperty>,
    grads: &mut Vec<f64>,
) -> RolloutLoss {
    grads.clear();
    grads.resize(
        (0..boxes.num_boxes())
            .map(|t| 2 * boxes.lower_of(t).len())
            .sum(),
        0.0,
    );
    rollout_loss_impl(boxes, reached_at, horizon, safe, reach, Some(grads))
}

/// `reached_at`: the first step `t ≥ 1` (up to the horizon) whose box satisfies `reach`.
/// `grads`, if given, is the flat buffer of [`rollout_loss_flat_grad`] (zeroed, full length).
fn rollout_loss_impl<B: BoxSequence + ?Sized>(
    boxes: &B,
    reached_at: Option<usize>,
    horizon: usize,
    safe: &CompiledProperty,
    reach: Option<&CompiledProperty>,
    mut grads: Option<&mut Vec<f64>>,
) -> RolloutLoss {
    let last = horizon.min(boxes.num_boxes().saturating_sub(1));
    let reached_at = reached_at.filter(|&t| reach.is_some() && t <= last);
    let t_prime = reached_at.unwrap_or(last);
    let mut safe_loss = 0.0;
    let mut offset = if boxes.num_boxes() > 0 {
        2 * boxes.lower_of(0).len()
    } else {
        0
    };
    let mut reach_offset = offset;
    for t in 1..(t_prime + 1).min(boxes.num_boxes()) {
        let (lo, hi) = (boxes.lower_of(t), boxes.upper_of(t));
        let n = lo.len();
        reach_offset = offset;
        safe_loss += match grads.as_deref_mut() {
            Some(g) => {
                let (dl, du) = g[offset..offset + 2 * n].split_at_mut(n);
                safe.box_loss_grad(lo, hi, 1.0, dl, du)
            }
            None => safe.box_loss(lo, hi),
        };
        offset += 2 * n;
    }
    let mut reach_loss = 0.0;
    if let (Some(r), true) = (reach, t_prime >= 1) {
        let (lo, hi) = (boxes.lower_of(t_prime), boxes.upper_of(t_prime));
        let n = lo.len();
        reach_loss = match grads {
            Some(g) => {
                let (dl, du) = g[reach_offset..reach_offset + 2 * n].split_at_mut(n);
                r.box_loss_grad(lo, hi, 1.0, dl, du)
            }
            None => r.box_loss(lo, hi),
        };
    }
    RolloutLoss {
        total: safe_loss + reach_loss,
        t_prime,
        reached: reached_at.is_some(),
        safe_loss,
        reach_loss,
    }
}
