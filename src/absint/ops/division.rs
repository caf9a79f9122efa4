//! The reciprocal `1/x` and the quotient `x/y = x·(1/y)`: values, interval transformer, the
//! min-range enclosure of `1/x` (slope `−1/max(|l|,|u|)²`, so the range stays `[1/u, 1/l]`;
//! an error where the range contains 0), and the quotient's affine-form transformer (the
//! reciprocal's enclosure, then the [`product`](super::product)) with its adjoint.

use super::elementwise::UnarySaved;
use super::enclosure::{from_candidates, one_rounding_error, At, LinearBound, ScalarOp};
use super::product::ProductSaved;
use crate::absint::affine_form::{AffineForm, FormAdjoint, Symbols};
use crate::absint::rounding::{down, up};
use crate::absint::{AbsintError, Interval};

/// `1/x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Recip;

impl ScalarOp for Recip {
    fn name(self) -> &'static str {
        "reciprocal"
    }

    /// `1/x` (one rounding).
    #[inline]
    fn eval(self, x: f64) -> f64 {
        1.0 / x
    }

    /// `−1/x²`.
    #[inline]
    fn derivative(self, x: f64) -> f64 {
        -1.0 / (x * x)
    }

    /// One rounding.
    fn concrete_error(self) -> (f64, f64) {
        one_rounding_error()
    }

    /// Slope `−1/max(|l|,|u|)²`; an error if `0 ∈ [l, u]`.
    fn enclosure(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        if l <= 0.0 && 0.0 <= u {
            return Err(AbsintError::DivisionByZeroRange { lo: l, hi: u });
        }
        // −(1/u)², not −1/u²: u² underflows to 0 long before (1/u)² overflows.
        let (lambda, d_lambda) = if l > 0.0 {
            let r = 1.0 / u;
            (-(r * r), [0.0, 2.0 * r * r * r])
        } else {
            let r = 1.0 / l;
            (-(r * r), [2.0 * r * r * r, 0.0])
        };
        let cands = [(l, At::Lower), (u, At::Upper)];
        Ok(from_candidates(self, l, u, lambda, d_lambda, &cands))
    }
}

/// `x/y` in f64 (one rounding, which the transformer covers).
#[inline]
pub fn eval(x: f64, y: f64) -> f64 {
    x / y
}

/// `(∂/∂x, ∂/∂y)` of `x/y`: `(1/y, −x/y²)`.
#[inline]
pub fn derivative(x: f64, y: f64) -> (f64, f64) {
    (1.0 / y, -x / (y * y))
}

impl Interval {
    /// Quotient; an error if the divisor contains zero.
    pub fn div(&self, o: &Interval) -> Result<Interval, AbsintError> {
        if o.contains_zero() {
            return Err(AbsintError::DivisionByZeroRange { lo: o.lo, hi: o.hi });
        }
        let p = [
            self.lo / o.lo,
            self.lo / o.hi,
            self.hi / o.lo,
            self.hi / o.hi,
        ];
        let lo = p.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Ok(Interval::new(down(lo), up(hi)))
    }
}

impl AffineForm {
    /// `self / other = self · (1/other)`; an error if `other`'s range contains 0.
    pub fn div(
        &self,
        other: &AffineForm,
        symbols: &mut Symbols,
    ) -> Result<(AffineForm, DivSaved), AbsintError> {
        let (recip, recip_saved) = other.unary(Recip, symbols)?;
        let (q, product) = self.mul(&recip, symbols);
        Ok((
            q,
            DivSaved {
                recip,
                recip_saved,
                product,
            },
        ))
    }

    /// Backward of [`AffineForm::div`].
    pub fn div_backward(
        x: &AffineForm,
        y: &AffineForm,
        saved: &DivSaved,
        out_adj: &FormAdjoint,
        x_adj: &mut FormAdjoint,
        y_adj: &mut FormAdjoint,
    ) {
        let mut recip_adj = FormAdjoint::zeros(saved.recip.coeffs.len());
        AffineForm::mul_backward(
            x,
            &saved.recip,
            &saved.product,
            out_adj,
            x_adj,
            &mut recip_adj,
        );
        AffineForm::unary_backward(y, &saved.recip_saved, &recip_adj, y_adj);
    }
}

/// What [`AffineForm::div`]'s backward needs.
#[derive(Debug, Clone, PartialEq)]
pub struct DivSaved {
    pub recip: AffineForm,
    pub recip_saved: UnarySaved,
    pub product: ProductSaved,
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::UnaryOp;
    use super::*;
    use crate::absint::testutil::{rng, sample_eps};
    use rand::Rng;

    #[test]
    fn reciprocal_enclosure_contains_the_reciprocal_on_sampled_points_of_its_range() {
        check_enclosure_contains(UnaryOp::Recip, 16);
    }

    #[test]
    fn reciprocal_form_contains_every_sampled_value() {
        check_form_contains(UnaryOp::Recip, 38);
    }

    #[test]
    fn reciprocal_enclosure_derivatives_match_central_differences() {
        check_enclosure_derivatives(UnaryOp::Recip, &[(0.5, 2.0), (-3.0, -0.7)]);
    }

    #[test]
    fn quotient_interval_contains_every_sampled_quotient() {
        let mut r = rng(81);
        for _ in 0..3000 {
            let a = Interval::new(r.gen_range(-3.0..0.0), r.gen_range(0.0..3.0));
            let lo = r.gen_range(-3.0..3.0);
            let b = Interval::new(lo, lo + r.gen_range(0.0..2.0));
            match a.div(&b) {
                Ok(q) => {
                    for _ in 0..20 {
                        let (x, y) = (sample_in(&mut r, &a), sample_in(&mut r, &b));
                        assert!(q.contains(eval(x, y)), "{x}/{y} outside {q:?}");
                    }
                }
                Err(e) => {
                    assert!(matches!(e, AbsintError::DivisionByZeroRange { .. }));
                    assert!(b.contains_zero());
                }
            }
        }
    }

    #[test]
    fn quotient_form_contains_every_sampled_quotient_or_refuses_a_divisor_range_over_zero() {
        let mut r = rng(82);
        let mut refused = 0;
        for _ in 0..600 {
            let m = r.gen_range(1..5);
            let (x, y) = (random_form(&mut r, m), random_form(&mut r, m));
            match x.div(&y, &mut Symbols::new(m)) {
                Ok((q, _)) => {
                    for k in 0..25 {
                        let eps = sample_eps(&mut r, m, k);
                        let (xd, yd) = (form_dd(&x, m, &eps), form_dd(&y, m, &eps));
                        let qd = xd.mul(yd.apply(|v| 1.0 / v, |v| -1.0 / (v * v)));
                        assert_form_contains(&q, m, &eps, qd, "div");
                    }
                }
                Err(e) => {
                    assert!(matches!(e, AbsintError::DivisionByZeroRange { .. }));
                    assert!(y.range().contains_zero());
                    refused += 1;
                }
            }
        }
        assert!(refused > 0);
    }

    #[test]
    fn quotient_form_backward_matches_finite_differences() {
        let mut r = rng(83);
        for _ in 0..30 {
            let m = 3;
            let x = AffineForm::new(
                r.gen_range(-1.0..1.0),
                (0..m).map(|_| r.gen_range(-0.3..0.3)).collect(),
            );
            let y = AffineForm::new(
                r.gen_range(1.5..2.5),
                (0..m).map(|_| r.gen_range(-0.3..0.3)).collect(),
            );
            let w = functional(&mut r, m + 2);
            let (_, ds) = x.div(&y, &mut Symbols::new(m)).unwrap();
            let (mut xa, mut ya) = (FormAdjoint::zeros(m), FormAdjoint::zeros(m));
            AffineForm::div_backward(&x, &y, &ds, &w, &mut xa, &mut ya);
            check_form_gradient_of(
                &x,
                &xa,
                &mut |xx| apply_functional(&w, &xx.div(&y, &mut Symbols::new(m)).unwrap().0),
                "div x",
            );
            check_form_gradient_of(
                &y,
                &ya,
                &mut |yy| apply_functional(&w, &x.div(yy, &mut Symbols::new(m)).unwrap().0),
                "div y",
            );
        }
    }

    #[test]
    fn reciprocal_of_a_range_containing_zero_is_an_error() {
        assert!(matches!(
            UnaryOp::Recip.bound(-0.1, 0.2),
            Err(AbsintError::DivisionByZeroRange { .. })
        ));
        assert!(Interval::new(1.0, 2.0)
            .div(&Interval::new(-1.0, 1.0))
            .is_err());
    }

    #[test]
    fn reciprocal_whose_slope_or_its_derivative_overflows_is_an_error_not_a_nan_radius() {
        // 1/x on [1e-160, 2e-160] is [5e159, 1e160]: its slope −1/l² overflows.
        assert!(UnaryOp::Recip.bound(1e-160, 2e-160).is_err());
        // Here λ = −1/u² is finite but its derivative 2/u³ overflows.
        assert!(UnaryOp::Recip.bound(1e-110, 2e-110).is_err());
        assert!(UnaryOp::Recip.bound(1e-90, 2e-90).is_ok());
    }

    #[test]
    fn quotient_derivative_matches_central_differences() {
        let h = 1e-6;
        let (x, y) = (0.7, -1.3);
        let (dx, dy) = derivative(x, y);
        assert!(((eval(x + h, y) - eval(x - h, y)) / (2.0 * h) - dx).abs() < 1e-8);
        assert!(((eval(x, y + h) - eval(x, y - h)) / (2.0 * h) - dy).abs() < 1e-8);
    }
}
