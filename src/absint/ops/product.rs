//! The product `x·y`: its value, its interval transformer (the four corner products) and its
//! affine-form transformer (the bilinear remainder `‖a‖₁‖b‖₁` as one new symbol) with its
//! adjoint.

use crate::absint::affine_form::{AffineForm, FormAdjoint, Symbols};
use crate::absint::kernels::sign;
use crate::absint::rounding::{dot_error, down, inflate, up, ETA, UNIT_ROUNDOFF};
use crate::absint::Interval;

/// `x·y` in f64 (one rounding, which the affine-form transformer covers).
#[inline]
pub fn eval(x: f64, y: f64) -> f64 {
    x * y
}

/// `(∂/∂x, ∂/∂y)` of `x·y`: `(y, x)`.
#[inline]
pub fn derivative(x: f64, y: f64) -> (f64, f64) {
    (y, x)
}

/// What [`AffineForm::mul`]'s backward needs: the symbol of the remainder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProductSaved {
    pub symbol: usize,
}

impl Interval {
    /// Product, outward rounded (min/max of the four corner products).
    pub fn mul(&self, o: &Interval) -> Interval {
        let p = [
            self.lo * o.lo,
            self.lo * o.hi,
            self.hi * o.lo,
            self.hi * o.hi,
        ];
        let lo = p.iter().copied().fold(f64::INFINITY, f64::min);
        let hi = p.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        Interval::new(down(lo), up(hi))
    }
}

impl AffineForm {
    /// Product `x·y = c₁c₂ + (c₁b + c₂a)ᵀε + R` with the remainder `|R| ≤ ‖a‖₁‖b‖₁` as one new
    /// symbol (algorithms.md §2). The rounding terms `δ₁, δ₂` enter the rounding bound as
    /// `|c₁|δ₂ + |c₂|δ₁ + ‖a‖δ₂ + ‖b‖δ₁ + δ₁δ₂`.
    pub fn mul(&self, other: &AffineForm, symbols: &mut Symbols) -> (AffineForm, ProductSaved) {
        let symbol = symbols.fresh();
        let (c1, c2) = (self.center, other.center);
        let mut coeffs = vec![0.0; symbol + 1];
        let mut abs = (c1 * c2).abs();
        for (j, cj) in coeffs.iter_mut().enumerate().take(symbol) {
            let (a, b) = (self.coeff(j), other.coeff(j));
            *cj = c1 * b + c2 * a;
            abs += (c1 * b).abs() + (c2 * a).abs();
        }
        let (ra, rb) = (self.radius(), other.radius());
        let beta = ra * rb;
        coeffs[symbol] = inflate(beta, self.coeffs.len() + other.coeffs.len() + 1);
        let (d1, d2) = (self.rounding, other.rounding);
        let prop = c1.abs() * d2 + c2.abs() * d1 + (ra + d1) * d2 + rb * d1;
        let rounding = inflate(dot_error(2, abs) + inflate(prop, 8), 2);
        (
            AffineForm {
                center: c1 * c2,
                coeffs,
                rounding,
            }
            .with_concrete_error(UNIT_ROUNDOFF, ETA),
            ProductSaved { symbol },
        )
    }

    /// Backward of [`AffineForm::mul`]: accumulates into `x_adj`, `y_adj`.
    pub fn mul_backward(
        x: &AffineForm,
        y: &AffineForm,
        saved: &ProductSaved,
        out_adj: &FormAdjoint,
        x_adj: &mut FormAdjoint,
        y_adj: &mut FormAdjoint,
    ) {
        let (c1, c2) = (x.center, y.center);
        let mut gc1 = out_adj.center * c2;
        let mut gc2 = out_adj.center * c1;
        let n = saved.symbol;
        let beta_adj = out_adj.coeff(n);
        let (ra, rb) = (x.radius(), y.radius());
        x_adj
            .coeffs
            .resize(x_adj.coeffs.len().max(x.coeffs.len()), 0.0);
        y_adj
            .coeffs
            .resize(y_adj.coeffs.len().max(y.coeffs.len()), 0.0);
        for j in 0..n {
            let g = out_adj.coeff(j);
            let (a, b) = (x.coeff(j), y.coeff(j));
            gc1 += g * b;
            gc2 += g * a;
            if j < x.coeffs.len() {
                x_adj.coeffs[j] += g * c2 + beta_adj * rb * sign(a);
            }
            if j < y.coeffs.len() {
                y_adj.coeffs[j] += g * c1 + beta_adj * ra * sign(b);
            }
        }
        x_adj.center += gc1;
        y_adj.center += gc2;
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::*;
    use crate::absint::testutil::{rng, sample_eps};
    use rand::Rng;

    #[test]
    fn product_interval_contains_every_sampled_product() {
        let mut r = rng(71);
        for _ in 0..3000 {
            let a = Interval::new(-2.0, 1.0).scale(r.gen_range(0.1..3.0));
            let b = Interval::new(r.gen_range(-3.0..0.0), r.gen_range(0.0..3.0));
            let p = a.mul(&b);
            for _ in 0..20 {
                let (x, y) = (sample_in(&mut r, &a), sample_in(&mut r, &b));
                assert!(p.contains(eval(x, y)), "{x}·{y} outside {p:?}");
            }
        }
    }

    #[test]
    fn product_form_contains_every_sampled_product() {
        let mut r = rng(72);
        for _ in 0..600 {
            let m = r.gen_range(1..5);
            let (x, y) = (random_form(&mut r, m), random_form(&mut r, m));
            let (prod, _) = x.mul(&y, &mut Symbols::new(m));
            for k in 0..25 {
                let eps = sample_eps(&mut r, m, k);
                let (xd, yd) = (form_dd(&x, m, &eps), form_dd(&y, m, &eps));
                assert_form_contains(&prod, m, &eps, xd.mul(yd), "mul");
            }
        }
    }

    #[test]
    fn product_form_backward_matches_finite_differences() {
        let mut r = rng(73);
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
            let (_, ps) = x.mul(&y, &mut Symbols::new(m));
            let (mut xa, mut ya) = (FormAdjoint::zeros(m), FormAdjoint::zeros(m));
            AffineForm::mul_backward(&x, &y, &ps, &w, &mut xa, &mut ya);
            check_form_gradient_of(
                &x,
                &xa,
                &mut |xx| apply_functional(&w, &xx.mul(&y, &mut Symbols::new(m)).0),
                "mul x",
            );
            check_form_gradient_of(
                &y,
                &ya,
                &mut |yy| apply_functional(&w, &x.mul(yy, &mut Symbols::new(m)).0),
                "mul y",
            );
        }
    }

    #[test]
    fn product_derivative_is_the_other_factor() {
        let h = 1e-6;
        let (x, y) = (0.7, -1.3);
        let (dx, dy) = derivative(x, y);
        assert!(((eval(x + h, y) - eval(x - h, y)) / (2.0 * h) - dx).abs() < 1e-8);
        assert!(((eval(x, y + h) - eval(x, y - h)) / (2.0 * h) - dy).abs() < 1e-8);
    }
}
