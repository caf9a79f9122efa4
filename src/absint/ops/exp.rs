//! `exp`: value, interval range and the min-range enclosure (slope `exp(l)`, so the range stays
//! `[e^l, e^u]`); an error where `exp` overflows.

use super::enclosure::{from_candidates, libm_error, At, LinearBound, ScalarOp};
use crate::absint::rounding::{down_n, up_n, LIBM_ULPS};
use crate::absint::{AbsintError, Interval};

/// `exp x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Exp;

impl ScalarOp for Exp {
    fn name(self) -> &'static str {
        "exp"
    }

    /// libm's `exp`.
    #[inline]
    fn eval(self, x: f64) -> f64 {
        x.exp()
    }

    /// `exp x`.
    #[inline]
    fn derivative(self, x: f64) -> f64 {
        x.exp()
    }

    /// libm's error.
    fn concrete_error(self) -> (f64, f64) {
        libm_error()
    }

    /// Slope `exp(l)`; an error if `exp(u)` overflows.
    fn enclosure(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        if !u.exp().is_finite() {
            return Err(AbsintError::Overflow {
                what: "exp",
                lo: l,
                hi: u,
            });
        }
        let el = l.exp();
        let cands = [(l, At::Lower), (u, At::Upper)];
        Ok(from_candidates(self, l, u, el, [el, 0.0], &cands))
    }
}

impl Interval {
    /// `exp(x)`, widened by the libm error.
    pub fn exp(&self) -> Interval {
        Interval::new(
            down_n(self.lo.exp(), LIBM_ULPS).max(0.0),
            up_n(self.hi.exp(), LIBM_ULPS),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::UnaryOp;
    use super::*;

    #[test]
    fn exp_enclosure_contains_exp_on_sampled_points_of_its_range() {
        check_enclosure_contains(UnaryOp::Exp, 10);
    }

    #[test]
    fn exp_interval_contains_every_sampled_value() {
        check_interval_contains(|x| x.exp(), |x| Exp.eval(x), 4);
    }

    #[test]
    fn exp_form_contains_every_sampled_value() {
        check_form_contains(UnaryOp::Exp, 34);
    }

    #[test]
    fn exp_enclosure_derivatives_match_central_differences() {
        check_enclosure_derivatives(UnaryOp::Exp, &[(-0.5, 0.8), (1.0, 3.0)]);
    }

    #[test]
    fn exp_form_backward_matches_finite_differences() {
        check_form_gradient(UnaryOp::Exp, 44);
    }

    #[test]
    fn exp_keeps_the_exact_range_and_refuses_an_overflowing_one() {
        let (l, u) = (-1.0, 2.0);
        let b = UnaryOp::Exp.bound(l, u).unwrap();
        let lo = b.lambda * l + b.mu - b.beta;
        let hi = b.lambda * u + b.mu + b.beta;
        assert!((lo - l.exp()).abs() < 1e-12 && (hi - u.exp()).abs() < 1e-12);
        assert!(matches!(
            UnaryOp::Exp.bound(0.0, 800.0),
            Err(AbsintError::Overflow { .. })
        ));
    }
}
