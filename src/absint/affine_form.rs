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

use super::nonlinear::{LinearBound, UnaryOp};
use super::rounding::{dot_error, down, inflate, up, ETA, UNIT_ROUNDOFF};
use super::{AbsintError, Interval};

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

/// What [`AffineForm::mul`]'s backward needs: the symbol of the remainder.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ProductSaved {
    pub symbol: usize,
}

/// What a unary transformer's backward needs: the enclosure and its new symbol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnarySaved {
    pub bound: LinearBound,
    pub symbol: usize,
}

fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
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
    fn one_rounding_error(center: f64, coeffs: &[f64]) -> f64 {
        let s: f64 = coeffs.iter().map(|a| a.abs()).sum::<f64>() + center.abs();
        inflate(UNIT_ROUNDOFF * s, coeffs.len() + 1)
    }

    /// Widens the rounding term by `rel·max|value| + abs`, the error of the one f64 operation
    /// that computes this value concretely, so that the form contains the f64 result at every
    /// concrete point and not only the exact one (see `docs/concepts.md`, "Floating-point soundness").
    fn with_concrete_error(mut self, rel: f64, abs: f64) -> AffineForm {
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

    /// `f(self)` through the enclosure of `op` over `self`'s range: `λ·self + μ + β·ε_new`.
    /// Errors when `op` cannot be bounded on the range (reciprocal of a range containing 0,
    /// exp overflow).
    pub fn unary(
        &self,
        op: UnaryOp,
        symbols: &mut Symbols,
    ) -> Result<(AffineForm, UnarySaved), AbsintError> {
        let r = self.range();
        let bound = op.bound(r.lo, r.hi)?;
        let symbol = symbols.fresh();
        let (rel, abs) = op.concrete_error();
        Ok((
            self.apply_bound(&bound, symbol)
                .with_concrete_error(rel, abs),
            UnarySaved { bound, symbol },
        ))
    }

    /// `λ·self + μ + β·ε_symbol` with rounding accounted for.
    pub fn apply_bound(&self, b: &LinearBound, symbol: usize) -> AffineForm {
        let n = self.coeffs.len().max(symbol + 1);
        let mut coeffs = vec![0.0; n];
        let mut abs = 0.0;
        for (j, a) in self.coeffs.iter().enumerate() {
            coeffs[j] = b.lambda * a;
            abs += coeffs[j].abs();
        }
        let center = b.lambda * self.center + b.mu;
        abs += 2.0 * (b.lambda * self.center).abs() + b.mu.abs();
        coeffs[symbol] += b.beta;
        let err = UNIT_ROUNDOFF * abs + b.lambda.abs() * self.rounding;
        AffineForm {
            center,
            coeffs,
            rounding: inflate(err, self.coeffs.len() + 4),
        }
    }

    /// Backward of [`AffineForm::unary`] / [`AffineForm::apply_bound`]: the direct path through
    /// `λ·x` plus the path through `(l, u) = range(x)` into `λ, μ, β` (Danskin, see
    /// [`nonlinear`](super::nonlinear)).
    pub fn unary_backward(
        x: &AffineForm,
        saved: &UnarySaved,
        out_adj: &FormAdjoint,
        x_adj: &mut FormAdjoint,
    ) {
        let b = &saved.bound;
        // λ's adjoint from y = λ x + μ + β ε
        let mut lam_adj = out_adj.center * x.center;
        for (j, a) in x.coeffs.iter().enumerate() {
            lam_adj += out_adj.coeff(j) * a;
        }
        let mu_adj = out_adj.center;
        let beta_adj = out_adj.coeff(saved.symbol);
        let l_adj = lam_adj * b.d_lambda[0] + mu_adj * b.d_mu[0] + beta_adj * b.d_beta[0];
        let u_adj = lam_adj * b.d_lambda[1] + mu_adj * b.d_mu[1] + beta_adj * b.d_beta[1];
        // l = c − Σ|a|, u = c + Σ|a|
        x_adj.center += b.lambda * out_adj.center + l_adj + u_adj;
        if x_adj.coeffs.len() < x.coeffs.len() {
            x_adj.coeffs.resize(x.coeffs.len(), 0.0);
        }
        for (j, a) in x.coeffs.iter().enumerate() {
            x_adj.coeffs[j] += b.lambda * out_adj.coeff(j) + (u_adj - l_adj) * sign(*a);
        }
    }

    /// `self / other = self · (1/other)`; an error if `other`'s range contains 0.
    pub fn div(
        &self,
        other: &AffineForm,
        symbols: &mut Symbols,
    ) -> Result<(AffineForm, DivSaved), AbsintError> {
        let (recip, recip_saved) = other.unary(UnaryOp::Recip, symbols)?;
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
    use super::*;
    use crate::absint::testutil::*;
    use rand::Rng;

    fn random_form(r: &mut rand_chacha::ChaCha8Rng, m: usize) -> AffineForm {
        let z = random_zonotope(r, 1, m);
        z.row(0)
    }

    /// `|y − (center + Σ_{j<m} a_j ε_j)| ≤ Σ_{j≥m} |a_j| + rounding`.
    fn assert_form_contains(out: &AffineForm, m: usize, eps: &[f64], y: Dd, what: &str) {
        let mut s = Dd::new(out.center);
        for (j, e) in eps.iter().enumerate().take(m) {
            s = s.add(Dd::new(out.coeff(j)).mul_f(*e));
        }
        let dev = y.sub(s).to_f64().abs();
        let y = y.to_f64();
        let new_r: f64 = out.coeffs.iter().skip(m).map(|a| a.abs()).sum::<f64>() + out.rounding;
        assert!(
            dev <= new_r * (1.0 + 1e-12),
            "{what}: deviation {dev:e} > {new_r:e}"
        );
        assert!(out.range().contains(y), "{what}: {y} outside range");
    }

    #[test]
    fn form_arithmetic_contains_every_sampled_concrete_result() {
        let mut r = rng(31);
        let ops = [
            UnaryOp::Sin,
            UnaryOp::Cos,
            UnaryOp::Tanh,
            UnaryOp::Exp,
            UnaryOp::Square,
            UnaryOp::Recip,
            UnaryOp::Relu,
            UnaryOp::Clip { lo: -1.0, hi: 0.5 },
        ];
        let mut divisions_refused = 0;
        for t in 0..600 {
            let m = r.gen_range(1..5);
            let x = random_form(&mut r, m);
            let y = random_form(&mut r, m);
            let mut sym = Symbols::new(m);
            let sum = x.add(&y);
            let diff = x.sub(&y);
            let sc = x.scale(-1.7).add_const(0.3);
            let (prod, _) = x.mul(&y, &mut sym);
            let op = ops[t % ops.len()];
            let un = x.unary(op, &mut sym);
            let quot = x.div(&y, &mut sym);
            let dd = |f: &AffineForm, eps: &[f64]| {
                let z = crate::absint::Zonotope::from_rows(std::slice::from_ref(f), m);
                dd_eval(&z, eps)[0]
            };
            for k in 0..25 {
                let eps = sample_eps(&mut r, m, k);
                let (xd, yd) = (dd(&x, &eps), dd(&y, &eps));
                assert_form_contains(&sum, m, &eps, xd.add(yd), "add");
                assert_form_contains(&diff, m, &eps, xd.sub(yd), "sub");
                assert_form_contains(&sc, m, &eps, xd.mul_f(-1.7).add_f(0.3), "scale");
                assert_form_contains(&prod, m, &eps, xd.mul(yd), "mul");
                let fx = xd.apply(|v| op.eval(v), |v| op.derivative(v));
                match &un {
                    Ok((f, _)) => assert_form_contains(f, m, &eps, fx, op.name()),
                    Err(_) => assert!(x.range().contains_zero()),
                }
                match &quot {
                    Ok((q, _)) => {
                        let qd = xd.mul(yd.apply(|v| 1.0 / v, |v| -1.0 / (v * v)));
                        assert_form_contains(q, m, &eps, qd, "div")
                    }
                    Err(e) => {
                        assert!(matches!(e, AbsintError::DivisionByZeroRange { .. }));
                        assert!(y.range().contains_zero());
                        divisions_refused += 1;
                    }
                }
            }
        }
        assert!(divisions_refused > 0);
    }

    fn check_form_gradient(
        x: &AffineForm,
        adj: &FormAdjoint,
        f: &mut dyn FnMut(&AffineForm) -> f64,
        what: &str,
    ) {
        let h = 1e-6;
        let mut g = |v: f64| {
            let mut xx = x.clone();
            xx.center = v;
            f(&xx)
        };
        assert_close(
            central_diff(&mut g, x.center, h),
            adj.center,
            &format!("{what} center"),
        );
        for j in 0..x.coeffs.len() {
            let mut g = |v: f64| {
                let mut xx = x.clone();
                xx.coeffs[j] = v;
                f(&xx)
            };
            assert_close(
                central_diff(&mut g, x.coeffs[j], h),
                adj.coeff(j),
                &format!("{what} a{j}"),
            );
        }
    }

    fn functional(r: &mut rand_chacha::ChaCha8Rng, n: usize) -> FormAdjoint {
        FormAdjoint {
            center: r.gen_range(-1.0..1.0),
            coeffs: (0..n).map(|_| r.gen_range(-1.0..1.0)).collect(),
        }
    }

    fn apply(w: &FormAdjoint, f: &AffineForm) -> f64 {
        w.center * f.center
            + f.coeffs
                .iter()
                .enumerate()
                .map(|(j, a)| a * w.coeff(j))
                .sum::<f64>()
    }

    #[test]
    fn product_unary_and_division_backward_match_finite_differences() {
        let mut r = rng(32);
        let ops = [
            UnaryOp::Sin,
            UnaryOp::Cos,
            UnaryOp::Tanh,
            UnaryOp::Exp,
            UnaryOp::Square,
        ];
        for t in 0..30 {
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
            // product
            let (p, ps) = x.mul(&y, &mut Symbols::new(m));
            let (mut xa, mut ya) = (FormAdjoint::zeros(m), FormAdjoint::zeros(m));
            AffineForm::mul_backward(&x, &y, &ps, &w, &mut xa, &mut ya);
            let _ = p;
            check_form_gradient(
                &x,
                &xa,
                &mut |xx| apply(&w, &xx.mul(&y, &mut Symbols::new(m)).0),
                "mul x",
            );
            check_form_gradient(
                &y,
                &ya,
                &mut |yy| apply(&w, &x.mul(yy, &mut Symbols::new(m)).0),
                "mul y",
            );
            // unary
            let op = ops[t % ops.len()];
            let (_, us) = x.unary(op, &mut Symbols::new(m)).unwrap();
            let mut xa = FormAdjoint::zeros(m);
            AffineForm::unary_backward(&x, &us, &w, &mut xa);
            check_form_gradient(
                &x,
                &xa,
                &mut |xx| apply(&w, &xx.unary(op, &mut Symbols::new(m)).unwrap().0),
                op.name(),
            );
            // division
            let (_, ds) = x.div(&y, &mut Symbols::new(m)).unwrap();
            let (mut xa, mut ya) = (FormAdjoint::zeros(m), FormAdjoint::zeros(m));
            AffineForm::div_backward(&x, &y, &ds, &w, &mut xa, &mut ya);
            check_form_gradient(
                &x,
                &xa,
                &mut |xx| apply(&w, &xx.div(&y, &mut Symbols::new(m)).unwrap().0),
                "div x",
            );
            check_form_gradient(
                &y,
                &ya,
                &mut |yy| apply(&w, &x.div(yy, &mut Symbols::new(m)).unwrap().0),
                "div y",
            );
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
            check_form_gradient(&x, &xa, &mut |xx| apply(&w, &xx.lin2(a, &y, b)), "lin2 x");
            check_form_gradient(&y, &ya, &mut |yy| apply(&w, &x.lin2(a, yy, b)), "lin2 y");
            let mut xa = FormAdjoint::zeros(m);
            AffineForm::scale_backward(a, &w, &mut xa);
            check_form_gradient(
                &x,
                &xa,
                &mut |xx| apply(&w, &xx.scale(a).add_const(b)),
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
