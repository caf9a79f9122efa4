//! Input-space partitioning (Sec. 4.1.2, algorithms.md §7): when the symbolic rollout from S0 is
//! too coarse, bisect S0 along the dimension that contributes most to the loss and verify the
//! parts separately. The split dimension is `argmax_i |∂L/∂r_i| · r_i` (r the half-widths of the
//! part): the gradient says how much shrinking a dimension would help, the width how much room
//! there is to shrink it.
//!
//! Choices the paper leaves open: the part with the largest loss is split first (the first such
//! part on ties, so the result is deterministic); a part whose loss gradient is zero in every
//! dimension is split along its widest dimension; splitting stops when every part has loss 0 or
//! the cap on the number of parts is reached. The partition's loss is the mean over the parts
//! (the paper's `1/N Σ_i`).

use crate::absint::IntervalBox;

/// One part of S0 with its evaluation.
#[derive(Debug, Clone)]
pub struct Part<R> {
    pub s0: IntervalBox,
    pub loss: f64,
    /// `∂L/∂r_i` for the part's half-widths.
    pub radius_grad: Vec<f64>,
    pub result: R,
}

/// Whether bisecting `part` along `dim` gives two strictly smaller halves. At floating-point
/// resolution the midpoint can equal an end point; such a split would create a zero-width
/// part and a duplicate of the parent, spending the part budget on nothing.
fn bisection_shrinks(part: &IntervalBox, dim: usize) -> bool {
    let (left, _) = part.bisect(dim);
    let mid = left.upper[dim];
    part.lower[dim] < mid && mid < part.upper[dim]
}

/// The dimension to bisect: `argmax_i |g_i| · r_i`, or the widest dimension when that is 0,
/// among the dimensions whose bisection shrinks the part. `None` when there is none.
pub fn split_dimension(part: &IntervalBox, radius_grad: &[f64]) -> Option<usize> {
    let r = part.radius();
    let pick = |score: &dyn Fn(usize) -> f64| {
        let mut best: Option<(usize, f64)> = None;
        for i in 0..r.len() {
            if !bisection_shrinks(part, i) {
                continue;
            }
            let s = score(i);
            if s > 0.0 && best.is_none_or(|(_, b)| s > b) {
                best = Some((i, s));
            }
        }
        best.map(|(i, _)| i)
    };
    pick(&|i| radius_grad.get(i).copied().unwrap_or(0.0).abs() * r[i]).or_else(|| pick(&|i| r[i]))
}

/// Evaluates S0, then keeps bisecting the worst part while some part has a positive loss and
/// fewer than `max_parts` parts exist. `eval` returns `(loss, ∂L/∂r, result)` for a part.
pub fn partition<R, E>(
    s0: &IntervalBox,
    max_parts: usize,
    mut eval: impl FnMut(&IntervalBox) -> Result<(f64, Vec<f64>, R), E>,
) -> Result<Vec<Part<R>>, E> {
    let mut make = |b: IntervalBox| -> Result<Part<R>, E> {
        let (loss, radius_grad, result) = eval(&b)?;
        Ok(Part {
            s0: b,
            loss,
            radius_grad,
            result,
        })
    };
    let mut parts = vec![make(s0.clone())?];
    let mut unsplittable = vec![false];
    while parts.len() < max_parts.max(1) {
        let mut worst: Option<usize> = None;
        for (k, p) in parts.iter().enumerate() {
            if p.loss > 0.0 && !unsplittable[k] && worst.is_none_or(|w| p.loss > parts[w].loss) {
                worst = Some(k);
            }
        }
        let Some(k) = worst else { break };
        let Some(dim) = split_dimension(&parts[k].s0, &parts[k].radius_grad) else {
            unsplittable[k] = true;
            continue;
        };
        let (left, right) = parts[k].s0.bisect(dim);
        let left = make(left)?;
        let right = make(right)?;
        parts[k] = left;
        parts.insert(k + 1, right);
        unsplittable.insert(k + 1, false);
    }
    Ok(parts)
}

/// The partition loss `1/N Σ_i L_i`.
pub fn mean_loss<R>(parts: &[Part<R>]) -> f64 {
    if parts.is_empty() {
        return 0.0;
    }
    parts.iter().map(|p| p.loss).sum::<f64>() / parts.len() as f64
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::linalg::Vector;

    fn unit_box() -> IntervalBox {
        IntervalBox {
            lower: Vector::from_vec(vec![-1.0, -1.0]),
            upper: Vector::from_vec(vec![1.0, 1.0]),
        }
    }

    #[test]
    fn split_prefers_the_gradient_weighted_width() {
        let b = IntervalBox {
            lower: Vector::from_vec(vec![0.0, 0.0]),
            upper: Vector::from_vec(vec![10.0, 1.0]),
        };
        // r = (5, 0.5): scores |g|·r
        assert_eq!(split_dimension(&b, &[1.0, 5.0]), Some(0)); // 5 > 2.5
        assert_eq!(split_dimension(&b, &[1.0, 11.0]), Some(1)); // 5 < 5.5
        assert_eq!(split_dimension(&b, &[0.0, 0.0]), Some(0));
        let point = IntervalBox {
            lower: Vector::from_vec(vec![1.0]),
            upper: Vector::from_vec(vec![1.0]),
        };
        assert_eq!(split_dimension(&point, &[1.0]), None);
    }

    #[test]
    fn a_dimension_at_floating_point_resolution_is_not_split() {
        // x has width one ulp: its midpoint rounds onto an end point.
        let x = 1.0f64;
        // The next f64 above x (f64::next_up needs Rust 1.86; marvel supports 1.85).
        let x_up = f64::from_bits(x.to_bits() + 1);
        let b = IntervalBox {
            lower: Vector::from_vec(vec![x, 0.0]),
            upper: Vector::from_vec(vec![x_up, 1e-300]),
        };
        assert_eq!(split_dimension(&b, &[1e300, 1.0]), Some(1));
        let tight = IntervalBox {
            lower: Vector::from_vec(vec![x]),
            upper: Vector::from_vec(vec![x_up]),
        };
        assert_eq!(split_dimension(&tight, &[1.0]), None);
        // A loss that never reaches 0 stops at resolution: no duplicate or zero-width parts.
        let parts = partition(&tight, 64, |_| -> Result<_, ()> {
            Ok((1.0, vec![1.0], ()))
        })
        .unwrap();
        assert_eq!(parts.len(), 1);
    }

    #[test]
    fn partition_refines_until_every_part_is_safe() {
        // Loss of a part: positive while it straddles x = 0.5.
        let parts = partition(&unit_box(), 100, |b| -> Result<_, ()> {
            let straddles = b.lower[0] < 0.5 && b.upper[0] > 0.5;
            let loss = if straddles { b.upper[0] - 0.5 } else { 0.0 };
            Ok((loss, vec![1.0, 0.0], ()))
        })
        .unwrap();
        // Parts cover the box exactly, in order along x.
        let total: f64 = parts.iter().map(|p| p.s0.upper[0] - p.s0.lower[0]).sum();
        assert!((total - 2.0).abs() < 1e-12);
        assert!(parts
            .iter()
            .all(|p| p.s0.lower[1] == -1.0 && p.s0.upper[1] == 1.0));
        assert_eq!(mean_loss(&parts), 0.0);
        assert_eq!(parts.len(), 3);
    }

    #[test]
    fn partition_stops_at_the_cap() {
        let parts = partition(&unit_box(), 5, |_| -> Result<_, ()> {
            Ok((1.0, vec![1.0, 1.0], ()))
        })
        .unwrap();
        assert_eq!(parts.len(), 5);
        assert_eq!(mean_loss(&parts), 1.0);
    }
}
