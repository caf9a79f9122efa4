//! `x²`: value, interval range and the min-range enclosure (slope `l + u`, the chord, which is
//! the tangent at the midpoint; `β = (u − l)²/8`).

use super::enclosure::{from_candidates, one_rounding_error, At, LinearBound, ScalarOp};
use crate::absint::rounding::{down, up};
use crate::absint::AbsintError;
use crate::absint::Interval;

/// `x²`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Square;

impl ScalarOp for Square {
    fn name(self) -> &'static str {
        "square"
    }

    /// `x·x`.
    #[inline]
    fn eval(self, x: f64) -> f64 {
        x * x
    }

    /// `2x`.
    #[inline]
    fn derivative(self, x: f64) -> f64 {
        2.0 * x
    }

    /// One rounding.
    fn concrete_error(self) -> (f64, f64) {
        one_rounding_error()
    }

    /// Slope `l + u`; candidates the endpoints and the midpoint.
    fn enclosure(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        let cands = [(l, At::Lower), (u, At::Upper), (0.5 * (l + u), At::Fixed)];
        Ok(from_candidates(self, l, u, l + u, [1.0, 1.0], &cands))
    }
}

impl Interval {
    /// `x²`, outward rounded (tight when the interval straddles zero).
    pub fn square(&self) -> Interval {
        let a = self.abs();
        Interval::new(down(a.lo * a.lo).max(0.0), up(a.hi * a.hi))
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::UnaryOp;
    use super::*;

    #[test]
    fn square_enclosure_contains_the_square_on_sampled_points_of_its_range() {
        check_enclosure_contains(UnaryOp::Square, 12);
    }

    #[test]
    fn square_interval_contains_every_sampled_value() {
        check_interval_contains(|x| x.square(), |x| x * x, 5);
    }

    #[test]
    fn square_form_contains_every_sampled_value() {
        check_form_contains(UnaryOp::Square, 35);
    }

    #[test]
    fn square_enclosure_derivatives_match_central_differences() {
        check_enclosure_derivatives(UnaryOp::Square, &[(-0.3, 1.7), (0.5, 0.9)]);
    }

    #[test]
    fn square_form_backward_matches_finite_differences() {
        check_form_gradient(UnaryOp::Square, 45);
    }

    #[test]
    fn square_enclosure_has_the_hand_computed_radius() {
        // On [−1, 1]: λ = 0, e ranges over [0, 1], so μ = β = ½ (plus the margin).
        let b = UnaryOp::Square.bound(-1.0, 1.0).unwrap();
        assert_eq!(b.lambda, 0.0);
        assert!((b.mu - 0.5).abs() < 1e-15 && (b.beta - 0.5).abs() < 1e-14);
    }
}
