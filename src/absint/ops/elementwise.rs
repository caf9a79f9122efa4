//! The zonotope and affine-form transformer of every scalar operator: row `i` (or the form)
//! becomes `λ x + μ + β ε_new` from the operator's [`LinearBound`] over the row's range, widened
//! by the rounding of the new row and the operator's concrete f64 error; and its backward, the
//! direct path through `λ x` plus the path through the range `(l, u)` into `λ, μ, β`.

use super::enclosure::{LinearBound, ScalarOp};
use crate::absint::affine_form::{AffineForm, FormAdjoint, Symbols};
use crate::absint::kernels::{self, sign};
use crate::absint::rounding::{gamma, inflate, up, UNIT_ROUNDOFF};
use crate::absint::zonotope::{row_bounds, zero_matrix, zero_vector, Scratch};
use crate::absint::{AbsintError, Zonotope, ZonotopeAdjoint};
use crate::linalg::{Matrix, Vector};

/// What [`Zonotope::elementwise`]'s backward needs.
#[derive(Debug, Clone, PartialEq)]
pub struct ElementwiseSaved {
    /// One enclosure per row.
    pub bounds: Vec<LinearBound>,
    /// Row `i`'s new symbol is column `first_symbol + i`.
    pub first_symbol: usize,
}

/// What a unary transformer's backward needs: the enclosure and its new symbol.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct UnarySaved {
    pub bound: LinearBound,
    pub symbol: usize,
}

impl Zonotope {
    /// `f_i(x_i)` for every row `i` through the enclosures of `ops[i]` (min-range / DeepZ, see
    /// [`ops`](super)): row `i` becomes `λ_i x_i + μ_i + β_i ε_{m+i}`, so the
    /// result has `m + n` columns (one new symbol per row, also where `β_i = 0`, so the symbol
    /// count depends only on shapes).
    pub fn elementwise<O: ScalarOp>(
        &self,
        ops: &[O],
    ) -> Result<(Zonotope, ElementwiseSaved), AbsintError> {
        let mut out = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
        let mut saved = ElementwiseSaved {
            bounds: Vec::with_capacity(ops.len()),
            first_symbol: 0,
        };
        self.elementwise_into(ops, &mut out, &mut saved)?;
        Ok((out, saved))
    }

    /// [`Zonotope::elementwise`] into existing buffers (`out` and `saved` keep their
    /// allocations; the result is the same bit for bit). On an error, `out` and `saved` hold
    /// no meaningful value.
    pub fn elementwise_into<O: ScalarOp>(
        &self,
        ops: &[O],
        out: &mut Zonotope,
        saved: &mut ElementwiseSaved,
    ) -> Result<(), AbsintError> {
        let (n, m) = self.generators.shape();
        debug_assert_eq!(ops.len(), n);
        let mut sums = Scratch::new(n);
        let s = sums.get();
        kernels::abs_row_sums_acc(n, self.generators.as_slice(), s);
        let fac = 1.0 + gamma(m + 2);
        let bounds = &mut saved.bounds;
        bounds.clear();
        saved.first_symbol = m;
        for (i, op) in ops.iter().enumerate() {
            let (lo, hi) = row_bounds(self.center[i], s[i], self.rounding[i], fac);
            bounds.push(op.bound(lo, hi)?);
        }
        zero_matrix(&mut out.generators, n, m + n);
        zero_vector(&mut out.center, n);
        zero_vector(&mut out.rounding, n);
        let (center, rounding) = (&mut out.center, &mut out.rounding);
        for (i, b) in bounds.iter().enumerate() {
            center[i] = b.lambda * self.center[i] + b.mu;
            let err = UNIT_ROUNDOFF
                * (2.0 * (b.lambda * self.center[i]).abs() + b.mu.abs() + b.lambda.abs() * s[i])
                + b.lambda.abs() * self.rounding[i];
            rounding[i] = inflate(err, m + 4);
        }
        if n > 0 {
            let gs = out.generators.as_mut_slice();
            let (gs_old, gs_new) = gs.split_at_mut(n * m);
            let mut lam_s = Scratch::new(n);
            let lam = lam_s.get();
            for (l, b) in lam.iter_mut().zip(bounds.iter()) {
                *l = b.lambda;
            }
            let g_in = &self.generators.as_slice()[..n * m];
            macro_rules! columns {
                ($n:expr) => {{
                    for (ocol, icol) in gs_old.chunks_exact_mut($n).zip(g_in.chunks_exact($n)) {
                        for i in 0..$n {
                            ocol[i] = lam[i] * icol[i];
                        }
                    }
                }};
            }
            kernels::unrolled_for!(n, columns);
            for (i, b) in bounds.iter().enumerate() {
                gs_new[i * n + i] = b.beta;
            }
        }
        // The concrete f64 evaluation of each op (libm ulps, one rounding for x·x and 1/x):
        // `rel·max|f| + abs`, with max|f| bounded by the row's own range.
        // Row i is λx + μ + βε with |x| ≤ |c| + s + rounding_in, so |f| ≤ |λ|(|c| + s + r) + |μ| + β
        // (+ the row's own rounding).
        for (i, (op, b)) in ops.iter().zip(bounds.iter()).enumerate() {
            let (rel, abs) = op.concrete_error();
            if rel > 0.0 || abs > 0.0 {
                let x = self.center[i].abs() + s[i] + self.rounding[i];
                let mag = b.lambda.abs() * x + b.mu.abs() + b.beta.abs() + rounding[i];
                let mag = inflate(mag, m + 6);
                rounding[i] = up(rounding[i] + up(rel * mag + abs));
            }
        }
        Ok(())
    }

    /// Backward of [`Zonotope::elementwise`] (`self` is its input): per row, the direct path
    /// through `λ x` plus the path through the row's range `(l, u)` into `λ, μ, β`.
    pub fn elementwise_backward(
        &self,
        saved: &ElementwiseSaved,
        out_adj: &ZonotopeAdjoint,
        in_adj: &mut ZonotopeAdjoint,
    ) {
        let (n, m) = self.generators.shape();
        in_adj.ensure_columns(m);
        if n == 0 {
            return;
        }
        let mut lam_scratch = Scratch::new(n);
        let lam_adj = lam_scratch.get();
        let og = out_adj.generators.as_slice();
        let ig = self.generators.as_slice();
        for (ocol, icol) in og.chunks_exact(n).zip(ig.chunks_exact(n)).take(m) {
            for ((la, &o), &x) in lam_adj.iter_mut().zip(ocol).zip(icol) {
                *la += o * x;
            }
        }
        let mut d_scratch = Scratch::new(n);
        let d = d_scratch.get();
        for (i, b) in saved.bounds.iter().enumerate().take(n) {
            let lam_adj = lam_adj[i] + out_adj.center[i] * self.center[i];
            let mu_adj = out_adj.center[i];
            let beta_adj = og[(saved.first_symbol + i) * n + i];
            let l_adj = lam_adj * b.d_lambda[0] + mu_adj * b.d_mu[0] + beta_adj * b.d_beta[0];
            let u_adj = lam_adj * b.d_lambda[1] + mu_adj * b.d_mu[1] + beta_adj * b.d_beta[1];
            in_adj.center[i] += b.lambda * out_adj.center[i] + l_adj + u_adj;
            d[i] = u_adj - l_adj;
        }
        let mut lam_s = Scratch::new(n);
        let lam = lam_s.get();
        for (l, b) in lam.iter_mut().zip(&saved.bounds) {
            *l = b.lambda;
        }
        let ia = &mut in_adj.generators.as_mut_slice()[..n * m];
        let (og, ig) = (&og[..n * m], &ig[..n * m]);
        // `a += λ·o + d·sign(x)` entrywise, with the row count known to the compiler for the
        // small sizes (the same operations either way).
        macro_rules! columns {
            ($n:expr) => {{
                for ((acol, ocol), icol) in ia
                    .chunks_exact_mut($n)
                    .zip(og.chunks_exact($n))
                    .zip(ig.chunks_exact($n))
                {
                    for i in 0..$n {
                        acol[i] += lam[i] * ocol[i] + d[i] * sign(icol[i]);
                    }
                }
            }};
        }
        kernels::unrolled_for!(n, columns)
    }
}

impl AffineForm {
    /// `f(self)` through the enclosure of `op` over `self`'s range: `λ·self + μ + β·ε_new`.
    /// Errors when `op` cannot be bounded on the range (reciprocal of a range containing 0,
    /// exp overflow).
    pub fn unary(
        &self,
        op: impl ScalarOp,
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
    /// [`ops`](super)).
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
}
