//! The per-step interval boxes `S_0 … S_T` of a symbolic rollout, stored flat.
//!
//! A rollout of T = 200 steps would otherwise hold 200 [`IntervalBox`]es, two heap vectors
//! each: at the sizes of the benchmarks (n = 4) those allocations cost more than the abstract
//! step that computes the box. [`StepBoxes`] keeps every box's lower and upper bounds in two
//! contiguous buffers, `lower[t·n .. (t+1)·n]` being box `t`'s lower bounds.

use crate::absint::IntervalBox;
use crate::linalg::Vector;

/// The boxes `S_0 … S_len−1` of one rollout, all of dimension `dims` (see the module docs).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StepBoxes {
    dims: usize,
    /// Number of boxes, kept apart from the buffers: with `dims = 0` they stay empty, yet a
    /// rollout still has `T + 1` (empty) boxes whose properties the loss must evaluate.
    len: usize,
    lower: Vec<f64>,
    upper: Vec<f64>,
}

impl StepBoxes {
    /// No boxes yet, room for `steps` boxes of dimension `dims`.
    pub fn with_capacity(dims: usize, steps: usize) -> StepBoxes {
        StepBoxes {
            dims,
            len: 0,
            lower: Vec::with_capacity(dims * steps),
            upper: Vec::with_capacity(dims * steps),
        }
    }

    /// The given boxes (all of the first box's dimension; a box of another dimension is a
    /// programming error).
    pub fn from_boxes(boxes: &[IntervalBox]) -> StepBoxes {
        let dims = boxes.first().map_or(0, IntervalBox::dims);
        let mut out = StepBoxes::with_capacity(dims, boxes.len());
        for b in boxes {
            out.push_box(b);
        }
        out
    }

    /// Number of boxes.
    pub fn len(&self) -> usize {
        self.len
    }

    /// Whether there is no box.
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Dimension of every box.
    pub fn dims(&self) -> usize {
        self.dims
    }

    /// Box `t`'s lower bounds.
    pub fn lower(&self, t: usize) -> &[f64] {
        &self.lower[t * self.dims..(t + 1) * self.dims]
    }

    /// Box `t`'s upper bounds.
    pub fn upper(&self, t: usize) -> &[f64] {
        &self.upper[t * self.dims..(t + 1) * self.dims]
    }

    /// Box `t` as an [`IntervalBox`] (a copy).
    pub fn get(&self, t: usize) -> IntervalBox {
        IntervalBox {
            lower: Vector::from_column_slice(self.lower(t)),
            upper: Vector::from_column_slice(self.upper(t)),
        }
    }

    /// Whether `point` lies in box `t` (false on a dimension mismatch), as
    /// [`IntervalBox::contains`].
    pub fn contains(&self, t: usize, point: &[f64]) -> bool {
        point.len() == self.dims
            && self
                .lower(t)
                .iter()
                .zip(self.upper(t))
                .zip(point)
                .all(|((&lo, &hi), &x)| lo <= x && x <= hi)
    }

    /// Appends a box given by its bounds (each of length `dims`).
    pub fn push(&mut self, lower: &[f64], upper: &[f64]) {
        assert!(
            lower.len() == self.dims && upper.len() == self.dims,
            "step box of the wrong dimension"
        );
        self.lower.extend_from_slice(lower);
        self.upper.extend_from_slice(upper);
        self.len += 1;
    }

    /// Appends a box.
    pub fn push_box(&mut self, b: &IntervalBox) {
        self.push(b.lower.as_slice(), b.upper.as_slice());
    }

    /// Keeps the first `len` boxes.
    pub fn truncate(&mut self, len: usize) {
        self.len = self.len.min(len);
        self.lower.truncate(len * self.dims);
        self.upper.truncate(len * self.dims);
    }

    /// The boxes as [`IntervalBox`]es (for certificates and reports).
    pub fn to_vec(&self) -> Vec<IntervalBox> {
        (0..self.len()).map(|t| self.get(t)).collect()
    }

    /// Whether some bound of box `t` is NaN.
    pub fn has_nan(&self, t: usize) -> bool {
        self.lower(t)
            .iter()
            .chain(self.upper(t))
            .any(|v| v.is_nan())
    }
}

/// A sequence of step boxes as the loss reads it: [`StepBoxes`], or a slice of
/// [`IntervalBox`]es (the TVLG rollouts keep those).
pub trait BoxSequence {
    /// Number of boxes.
    fn num_boxes(&self) -> usize;
    /// Box `t`'s lower bounds.
    fn lower_of(&self, t: usize) -> &[f64];
    /// Box `t`'s upper bounds.
    fn upper_of(&self, t: usize) -> &[f64];
}

impl BoxSequence for StepBoxes {
    fn num_boxes(&self) -> usize {
        self.len()
    }
    fn lower_of(&self, t: usize) -> &[f64] {
        self.lower(t)
    }
    fn upper_of(&self, t: usize) -> &[f64] {
        self.upper(t)
    }
}

impl BoxSequence for [IntervalBox] {
    fn num_boxes(&self) -> usize {
        self.len()
    }
    fn lower_of(&self, t: usize) -> &[f64] {
        self[t].lower.as_slice()
    }
    fn upper_of(&self, t: usize) -> &[f64] {
        self[t].upper.as_slice()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn step_boxes_round_trip_interval_boxes_and_answer_containment_per_step() {
        let b0 = IntervalBox {
            lower: Vector::from_vec(vec![-1.0, 0.0]),
            upper: Vector::from_vec(vec![1.0, 2.0]),
        };
        let b1 = IntervalBox {
            lower: Vector::from_vec(vec![-3.0, 1.0]),
            upper: Vector::from_vec(vec![-2.0, 1.5]),
        };
        let mut s = StepBoxes::from_boxes(&[b0.clone(), b1.clone()]);
        assert_eq!((s.len(), s.dims()), (2, 2));
        assert_eq!(s.to_vec(), vec![b0.clone(), b1.clone()]);
        assert!(s.contains(0, &[0.5, 2.0]) && !s.contains(1, &[0.5, 2.0]));
        assert!(!s.contains(0, &[0.5]), "dimension mismatch");
        s.truncate(1);
        assert_eq!(s.to_vec(), vec![b0]);
        assert!(!s.has_nan(0));
        assert!(StepBoxes::default().is_empty());
    }

    /// A zero-dimensional rollout still has its `T + 1` (empty) boxes, so a property that no
    /// state satisfies (`0 ≤ −1`) keeps a positive loss instead of reading as verified.
    #[test]
    fn zero_dimensional_step_boxes_still_count_and_carry_their_loss() {
        let empty = IntervalBox {
            lower: Vector::zeros(0),
            upper: Vector::zeros(0),
        };
        let boxes = vec![empty; 6];
        let flat = StepBoxes::from_boxes(&boxes);
        assert_eq!((flat.len(), flat.is_empty()), (6, false));
        let unsat = crate::spec::Property::Atom(crate::spec::Atom {
            coeffs: vec![],
            bound: -1.0,
        });
        let from_flat = crate::verify::rollout_loss(&flat, 5, &unsat, None);
        let from_vec = crate::verify::rollout_loss(boxes.as_slice(), 5, &unsat, None);
        assert_eq!(from_flat.total, from_vec.total);
        assert!(from_flat.total > 0.0, "{from_flat:?}");
        let mut cut = flat.clone();
        cut.truncate(2);
        assert_eq!(cut.len(), 2);
    }
}
