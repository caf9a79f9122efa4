//! Affine forms `x = c + Σ_j a_j ε_j + δ`, `ε_j ∈ [−1, 1]`, `|δ| ≤ rounding`: one coordinate of a
//! zonotope, and the value of every node of the dynamics expression DAG.
//!
//! Symbols are indices into one shared symbol space; a form's `coeffs` may be shorter than the
//! space (missing coefficients are 0). New symbols come from a [`Symbols`] counter, so a whole
//! DAG (or a whole closed-loop step) can run on one symbol space and be turned back into a
//! [`Zonotope`](super::Zonotope) with [`Zonotope::from_rows`](super::Zonotope::from_rows).
//!
//! Rounding: every operation adds a bound on its own f64 rounding error to `rounding` (see
//! [`rounding`](super::rounding)); the forms are sound for the real f64 computation. Gradients
//! ignore `rounding`.
//!
//! The nonlinear operations on forms (products, quotients, the enclosures of scalar functions)
//! are their operators' own, in [`ops`](super::ops).

use super::rounding::{dot_error, down, inflate, up, ETA, UNIT_ROUNDOFF};
use super::Interval;

/// Allocator of fresh noise-symbol indices for one shared symbol space.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Symbols {
    count: usize,
}

impl Symbols {
    /// A space whose symbols `0..count` are already in use (e.g. a state zonotope's columns).
    pub fn new(count: usize) -> Symbols {
        Symbols { count }
    }

    /// A fresh symbol index.
    pub fn fresh(&mut self) -> usize {
        self.count += 1;
        self.count - 1
    }

    /// How many symbols are in use.
    pub fn count(&self) -> usize {
        self.count
    }
}

/// `c + Σ_j a_j ε_j + δ` with `|δ| ≤ rounding`.
#[derive(Debug, Clone, PartialEq)]
pub struct AffineForm {
    pub center: f64,
    /// `coeffs[j]` multiplies `ε_j`; missing trailing coefficients are 0.
    pub coeffs: Vec<f64>,
    /// Bound on the accumulated f64 rounding error (an interval term, no symbol, no gradient).
    pub rounding: f64,
}

/// The adjoint of an [`AffineForm`]: `∂L/∂center` and `∂L/∂coeffs` (same indexing).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FormAdjoint {
    pub center: f64,
    pub coeffs: Vec<f64>,
}

impl FormAdjoint {
    /// The zero adjoint over `n` symbols.
    pub fn zeros(n: usize) -> FormAdjoint {
        FormAdjoint {
            center: 0.0,
            coeffs: vec![0.0; n],
        }
    }

    /// `∂L/∂coeffs[j]` (0 beyond the stored length).
    pub fn coeff(&self, j: usize) -> f64 {
        self.coeffs.get(j).copied().unwrap_or(0.0)
    }

    /// `self.coeffs[j] += v`, growing as needed.
    pub fn add_coeff(&mut self, j: usize, v: f64) {
        if self.coeffs.len() <= j {
            self.coeffs.resize(j + 1, 0.0);
        }
        self.coeffs[j] += v;
    }

    /// `self += s · other`.
    pub fn add_scaled(&mut self, s: f64, other: &FormAdjoint) {
        self.center += s * other.center;
        if self.coeffs.len() < other.coeffs.len() {
            self.coeffs.resize(other.coeffs.len(), 0.0);
        }
        for (a, b) in self.coeffs.iter_mut().zip(&other.coeffs) {
            *a += s * b;
        }
    }
}

impl AffineForm {
    /// `c + Σ a_j ε_j` with no rounding term.
    pub fn new(center: f64, coeffs: Vec<f64>) -> AffineForm {
        AffineForm {
            center,
            coeffs,
            rounding: 0.0,
        }
    }

    /// The constant `c`.
    pub fn constant(c: f64) -> AffineForm {
        AffineForm::new(c, Vec::new())
    }

    /// `ε_j · scale` (a single symbol).
    pub fn symbol(j: usize, scale: f64) -> AffineForm {
        let mut coeffs = vec![0.0; j + 1];
        coeffs[j] = scale;
        AffineForm::new(0.0, coeffs)
    }

    /// `coeffs[j]`, 0 beyond the stored length.
    pub fn coeff(&self, j: usize) -> f64 {
        self.coeffs.get(j).copied().unwrap_or(0.0)
    }

    /// `Σ_j |a_j|` (round to nearest; the symbolic radius, without rounding).
    pub fn radius(&self) -> f64 {
        self.coeffs.iter().map(|a| a.abs()).sum()
    }

    /// The concretization `[c − Σ|a_j| − δ, c + Σ|a_j| + δ]`, rounded outward.
    pub fn range(&self) -> Interval {
        let r = inflate(self.radius(), self.coeffs.len()) + self.rounding;
        let r = up(r);
        Interval::new(down(self.center - r), up(self.center + r))
    }

    /// The value at a point of the symbol space (ignores the rounding term).
    pub fn eval(&self, eps: &[f64]) -> f64 {
        self.center + self.coeffs.iter().zip(eps).map(|(a, e)| a * e).sum::<f64>()
    }

    /// Rounding bound of a freshly computed form whose every entry carried one rounding.
    pub(crate) fn one_rounding_error(center: f64, coeffs: &[f64]) -> f64 {
        let s: f64 = coeffs.iter().map(|a| a.abs()).sum::<f64>() + center.abs();
        inflate(UNIT_ROUNDOFF * s, coeffs.len() + 1)
    }

    /// Widens the rounding term by `rel·max|value| + abs`, the error of the one f64 operation
    /// that computes this value concretely, so that the form contains the f64 result at every
    /// concrete point and not only the exact one (see `docs/concepts.md`, "Floating-point soundness").
    pub(crate) fn with_concrete_error(mut self, rel: f64, abs: f64) -> AffineForm {
        if rel > 0.0 || abs > 0.0 {
            let mag = self.center.abs() + self.coeffs.iter().map(|a| a.abs()).sum::<f64>();
            let mag = inflate(mag + self.rounding, self.coeffs.len() + 1);
            self.rounding = up(self.rounding + up(rel * mag + abs));
        }
        self
    }

    /// `self + other` (covers the f64 sum: one rounding).
    pub fn add(&self, other: &AffineForm) -> AffineForm {
        self.lin2(1.0, other, 1.0)
            .with_concrete_error(UNIT_ROUNDOFF, 0.0)
    }

    /// `self − other` (covers the f64 difference: one rounding).
    pub fn sub(&self, other: &AffineForm) -> AffineForm {
        self.lin2(1.0, other, -1.0)
            .with_concrete_error(UNIT_ROUNDOFF, 0.0)
    }

    /// `a·self + b·other` (one pass, one rounding bound).
    pub fn lin2(&self, a: f64, other: &AffineForm, b: f64) -> AffineForm {
        let n = self.coeffs.len().max(other.coeffs.len());
        let coeffs: Vec<f64> = (0..n)
            .map(|j| a * self.coeff(j) + b * other.coeff(j))
            .collect();
        let center = a * self.center + b * other.center;
        let mut abs = a.abs() * self.center.abs() + b.abs() * other.center.abs();
        for j in 0..n {
            abs += (a * self.coeff(j)).abs() + (b * other.coeff(j)).abs();
        }
        let err = dot_error(2, abs) + up(a.abs() * self.rounding + b.abs() * other.rounding);
        AffineForm {
            center,
            coeffs,
            rounding: inflate(err, 3),
        }
    }

    /// Backward of [`AffineForm::lin2`] (`add` is `a = b = 1`, `sub` is `a = 1, b = −1`):
    /// `∂x += a·∂out`, `∂y += b·∂out`.
    pub fn lin2_backward(
        a: f64,
        b: f64,
        out_adj: &FormAdjoint,
        x_adj: &mut FormAdjoint,
        y_adj: &mut FormAdjoint,
    ) {
        x_adj.add_scaled(a, out_adj);
        y_adj.add_scaled(b, out_adj);
    }

    /// Backward of [`AffineForm::scale`] (`s`), [`AffineForm::neg`] (`−1`) and
    /// [`AffineForm::add_const`] (`1`): `∂x += s·∂out`.
    pub fn scale_backward(s: f64, out_adj: &FormAdjoint, x_adj: &mut FormAdjoint) {
        x_adj.add_scaled(s, out_adj);
    }

    /// `−self` (exact).
    pub fn neg(&self) -> AffineForm {
        AffineForm {
            center: -self.center,
            coeffs: self.coeffs.iter().map(|a| -a).collect(),
            rounding: self.rounding,
        }
    }

    /// `s · self` (covers the f64 product: one rounding, or `η` when it underflows).
    pub fn scale(&self, s: f64) -> AffineForm {
        let coeffs: Vec<f64> = self.coeffs.iter().map(|a| s * a).collect();
        let center = s * self.center;
        let err = Self::one_rounding_error(center, &coeffs);
        AffineForm {
            rounding: inflate(err + s.abs() * self.rounding, 2),
            center,
            coeffs,
        }
        .with_concrete_error(UNIT_ROUNDOFF, ETA)
    }

    /// `self + k`.
    pub fn add_const(&self, k: f64) -> AffineForm {
        let center = self.center + k;
        AffineForm {
            rounding: inflate(self.rounding + UNIT_ROUNDOFF * center.abs(), 2),
            center,
            coeffs: self.coeffs.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::absint::ops::testing::*;
    use crate::absint::testutil::*;
    use crate::absint::UnaryOp;
    use rand::Rng;

    #[test]
    fn linear_form_arithmetic_contains_every_sampled_concrete_result() {
        let mut r = rng(31);
        for _ in 0..600 {
            let m = r.gen_range(1..5);
            let x = random_form(&mut r, m);
            let y = random_form(&mut r, m);
            let sum = x.add(&y);
            let diff = x.sub(&y);
            let sc = x.scale(-1.7).add_const(0.3);
            for k in 0..25 {
                let eps = sample_eps(&mut r, m, k);
                let (xd, yd) = (form_dd(&x, m, &eps), form_dd(&y, m, &eps));
                assert_form_contains(&sum, m, &eps, xd.add(yd), "add");
                assert_form_contains(&diff, m, &eps, xd.sub(yd), "sub");
                assert_form_contains(&sc, m, &eps, xd.mul_f(-1.7).add_f(0.3), "scale");
            }
        }
    }

    #[test]
    fn linear_form_ops_backward_match_finite_differences() {
        let mut r = rng(33);
        for _ in 0..10 {
            let m = 3;
            let x = random_form(&mut r, m);
            let y = random_form(&mut r, m);
            let w = functional(&mut r, m);
            let (a, b) = (r.gen_range(-2.0..2.0), r.gen_range(-2.0..2.0));
            let (mut xa, mut ya) = (FormAdjoint::zeros(m), FormAdjoint::zeros(m));
            AffineForm::lin2_backward(a, b, &w, &mut xa, &mut ya);
            check_form_gradient_of(
                &x,
                &xa,
                &mut |xx| apply_functional(&w, &xx.lin2(a, &y, b)),
                "lin2 x",
            );
            check_form_gradient_of(
                &y,
                &ya,
                &mut |yy| apply_functional(&w, &x.lin2(a, yy, b)),
                "lin2 y",
            );
            let mut xa = FormAdjoint::zeros(m);
            AffineForm::scale_backward(a, &w, &mut xa);
            check_form_gradient_of(
                &x,
                &xa,
                &mut |xx| apply_functional(&w, &xx.scale(a).add_const(b)),
                "scale",
            );
        }
    }

    #[test]
    fn symbols_are_allocated_in_order_and_shared() {
        let mut sym = Symbols::new(2);
        let x = AffineForm::new(1.0, vec![0.5, 0.0]);
        let (a, sa) = x.unary(UnaryOp::Tanh, &mut sym).unwrap();
        let (b, sb) = a.mul(&x, &mut sym);
        assert_eq!((sa.symbol, sb.symbol, sym.count()), (2, 3, 4));
        assert_eq!(b.coeffs.len(), 4);
        assert!(a.coeff(0) > 0.0 && a.coeff(2) > 0.0);
    }
}
