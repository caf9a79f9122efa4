//! `relu(x) = max(x, 0)`, a policy activation: value, interval range, the chord enclosure
//! (DeepZ's ReLU in the mixed case) and the DeepPoly lines.
//!
//! DeepPoly lines, on a range wider than the degenerate one:
//!
//! | case | lower | upper |
//! |---|---|---|
//! | `0 ≤ l` / `u ≤ 0` | identity / zero | identity / zero |
//! | mixed | `y ≥ x` if `u > −l`, else `y ≥ 0` | chord `u(x − l)/(u − l)` |

use super::clip::kinked_chord;
use super::enclosure::{LinearBound, ScalarOp};
use super::lines::{deeppoly_neuron, Anchor, Endpoints, Line};
use crate::absint::{AbsintError, Interval};

/// `max(x, 0)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Relu;

impl ScalarOp for Relu {
    fn name(self) -> &'static str {
        "relu"
    }

    /// `max(x, 0)` (exact).
    #[inline]
    fn eval(self, x: f64) -> f64 {
        x.max(0.0)
    }

    /// 1 for `x > 0`, else 0.
    #[inline]
    fn derivative(self, x: f64) -> f64 {
        f64::from(x > 0.0)
    }

    /// Exact.
    fn concrete_error(self) -> (f64, f64) {
        (0.0, 0.0)
    }

    /// The chord, with the kink at 0.
    fn enclosure(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        Ok(kinked_chord(self, l, u, [0.0, f64::INFINITY]))
    }
}

impl Interval {
    /// `max(x, 0)` (monotone and exact).
    pub fn relu(&self) -> Interval {
        Interval::new(self.lo.max(0.0), self.hi.max(0.0))
    }
}

/// `(g, g', g'')` at `x`.
#[inline]
pub(crate) fn deeppoly_point(x: f64) -> (f64, f64, f64) {
    (x.max(0.0), f64::from(x > 0.0), 0.0)
}

/// The lower and upper DeepPoly lines (the table of the module docs).
#[inline]
pub(crate) fn deeppoly_lines(e: &Endpoints) -> (Line, Line) {
    let [l, u] = e.x;
    if l >= 0.0 {
        Line::identity()
    } else if u <= 0.0 {
        Line::flat()
    } else {
        let lower = if u > -l {
            Line::new(1.0, Anchor::Upper, [0.0; 2])
        } else {
            Line::new(0.0, Anchor::Lower, [0.0; 2])
        };
        (lower, Line::chord(e, Anchor::Upper))
    }
}

/// The DeepPoly neuron `y = max(x, 0)` over `[l, u]`.
#[inline]
pub(crate) fn deeppoly_relaxation(l: f64, u: f64) -> (Endpoints, Line, Line) {
    deeppoly_neuron(deeppoly_point, deeppoly_lines, l, u)
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::UnaryOp;
    use super::*;

    #[test]
    fn relu_enclosure_contains_relu_on_sampled_points_of_its_range() {
        check_enclosure_contains(UnaryOp::Relu, 15);
    }

    #[test]
    fn relu_interval_contains_every_sampled_value() {
        check_interval_contains(|x| x.relu(), |x| x.max(0.0), 7);
    }

    #[test]
    fn relu_form_contains_every_sampled_value() {
        check_form_contains(UnaryOp::Relu, 37);
    }

    #[test]
    fn relu_deeppoly_lines_bound_relu_on_sampled_points() {
        check_deeppoly_lines_contain(deeppoly_relaxation, |x| x.max(0.0), 52);
    }

    #[test]
    fn relu_enclosure_derivatives_match_central_differences() {
        check_enclosure_derivatives(UnaryOp::Relu, &[(-0.5, 1.2), (-2.0, 0.4), (0.3, 0.9)]);
    }

    #[test]
    fn relu_form_backward_matches_finite_differences() {
        check_form_gradient(UnaryOp::Relu, 47);
    }

    #[test]
    fn relu_deeppoly_line_derivatives_match_central_differences() {
        // Mixed with either lower line, positive, negative.
        check_deeppoly_line_derivatives(
            deeppoly_relaxation,
            &[(-0.5, 1.2), (-2.0, 0.4), (0.3, 0.9), (-0.9, -0.2)],
        );
    }
}
