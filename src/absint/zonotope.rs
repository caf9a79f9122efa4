//! Zonotopes `{ c + G ε + δ : ε ∈ [−1, 1]^m, |δ_i| ≤ rounding_i }`.
//!
//! Column `j` of `G` is noise symbol `ε_j`. Two zonotopes **share symbols by column index**: an
//! action zonotope computed from a state zonotope with `m` columns has at least `m` columns, its
//! first `m` refer to the same `ε`, and transformers append their new symbols as new columns.
//! Operations on zonotopes with different column counts pad the shorter one with zero columns.
//!
//! `rounding` is a per-row interval term (an "interval center", as in ELINA's zonoml): every
//! operation adds to it a bound on its own f64 rounding error, so the zonotope contains the
//! result of the exact computation on every real point of the input. It is carried through affine
//! maps as `|W|·rounding`, is counted in [`Zonotope::concretize`], and has no gradient.

use super::affine_form::AffineForm;
use super::interval::IntervalBox;
use super::nonlinear::{LinearBound, UnaryOp};
use super::rounding::{down, gamma, inflate, up, ETA, UNIT_ROUNDOFF};
use super::AbsintError;
use crate::linalg::{Matrix, Vector};

/// A zonotope with a rounding-error box; see the module docs.
#[derive(Debug, Clone, PartialEq)]
pub struct Zonotope {
    /// `c` (n).
    pub center: Vector,
    /// `G` (n × m); column `j` is noise symbol `ε_j`.
    pub generators: Matrix,
    /// Per-row bound on accumulated f64 rounding error (n, ≥ 0).
    pub rounding: Vector,
}

/// The adjoint of a [`Zonotope`]: `∂L/∂c` (n) and `∂L/∂G` (n × m). The rounding term has none.
#[derive(Debug, Clone, PartialEq)]
pub struct ZonotopeAdjoint {
    pub center: Vector,
    pub generators: Matrix,
}

impl ZonotopeAdjoint {
    /// The zero adjoint of an n × m zonotope.
    pub fn zeros(n: usize, m: usize) -> ZonotopeAdjoint {
        ZonotopeAdjoint {
            center: Vector::zeros(n),
            generators: Matrix::zeros(n, m),
        }
    }

    /// The zero adjoint shaped like `z`.
    pub fn zeros_like(z: &Zonotope) -> ZonotopeAdjoint {
        ZonotopeAdjoint::zeros(z.dims(), z.num_generators())
    }

    /// Grows the generator adjoint to at least `m` columns (new columns 0).
    pub fn ensure_columns(&mut self, m: usize) {
        if self.generators.ncols() < m {
            let g = std::mem::replace(&mut self.generators, Matrix::zeros(0, 0));
            self.generators = g.resize_horizontally(m, 0.0);
        }
    }

    /// Sets everything to zero, keeping the allocation.
    pub fn fill_zero(&mut self) {
        self.center.fill(0.0);
        self.generators.fill(0.0);
    }
}

/// What [`Zonotope::elementwise`]'s backward needs.
#[derive(Debug, Clone, PartialEq)]
pub struct ElementwiseSaved {
    /// One enclosure per row.
    pub bounds: Vec<LinearBound>,
    /// Row `i`'s new symbol is column `first_symbol + i`.
    pub first_symbol: usize,
}

#[inline]
pub(crate) fn sign(x: f64) -> f64 {
    if x > 0.0 {
        1.0
    } else if x < 0.0 {
        -1.0
    } else {
        0.0
    }
}

impl Zonotope {
    /// `c + G ε` with no rounding term.
    pub fn new(center: Vector, generators: Matrix) -> Zonotope {
        debug_assert_eq!(center.len(), generators.nrows());
        let n = center.len();
        Zonotope {
            center,
            generators,
            rounding: Vector::zeros(n),
        }
    }

    /// The single point `x` (no generators).
    pub fn point(x: &Vector) -> Zonotope {
        Zonotope::new(x.clone(), Matrix::zeros(x.len(), 0))
    }

    /// `c + diag(r) ε`: one symbol per dimension (S0 as center and radii; the radii's signs are
    /// kept, which describes the same set). Its backward is [`Zonotope::from_center_radius_backward`].
    pub fn from_center_radius(center: &Vector, radius: &Vector) -> Zonotope {
        Zonotope::new(center.clone(), Matrix::from_diagonal(radius))
    }

    /// `∂L/∂center = adj.center`, `∂L/∂radius_i = adj.G[i, i]`.
    pub fn from_center_radius_backward(adj: &ZonotopeAdjoint) -> (Vector, Vector) {
        let n = adj.center.len();
        (
            adj.center.clone(),
            Vector::from_fn(n, |i, _| adj.generators[(i, i)]),
        )
    }

    /// The box as a zonotope with one symbol per dimension. The rounded midpoint and radius are
    /// chosen so the zonotope contains the box.
    pub fn from_box(b: &IntervalBox) -> Zonotope {
        let n = b.dims();
        let center = Vector::from_fn(n, |i, _| 0.5 * (b.lower[i] + b.upper[i]));
        let radius = Vector::from_fn(n, |i, _| {
            up(b.upper[i] - center[i]).max(up(center[i] - b.lower[i]))
        });
        Zonotope::new(center, Matrix::from_diagonal(&radius))
    }

    /// Dimension n.
    pub fn dims(&self) -> usize {
        self.center.len()
    }

    /// Number of generators (noise symbols) m.
    pub fn num_generators(&self) -> usize {
        self.generators.ncols()
    }

    /// The point for a given `ε` (ignores the rounding term); `eps.len()` may exceed m.
    pub fn eval(&self, eps: &[f64]) -> Vector {
        let m = self.num_generators();
        let e = Vector::from_column_slice(&eps[..m]);
        &self.center + &self.generators * e
    }

    /// The same zonotope padded with zero columns up to `m` columns (a no-op if it has ≥ m).
    pub fn with_columns(&self, m: usize) -> Zonotope {
        if self.num_generators() >= m {
            return self.clone();
        }
        Zonotope {
            center: self.center.clone(),
            generators: self.generators.clone().resize_horizontally(m, 0.0),
            rounding: self.rounding.clone(),
        }
    }

    /// Per-row `Σ_j |G_ij|` (round to nearest).
    pub fn abs_row_sums(&self) -> Vector {
        let (n, m) = self.generators.shape();
        let mut s = Vector::zeros(n);
        for j in 0..m {
            for i in 0..n {
                s[i] += self.generators[(i, j)].abs();
            }
        }
        s
    }

    /// Interval hull `c ± (Σ_j |G_ij| + rounding_i)`, rounded outward.
    pub fn concretize(&self) -> IntervalBox {
        let n = self.dims();
        let m = self.num_generators();
        let s = self.abs_row_sums();
        let mut lower = Vector::zeros(n);
        let mut upper = Vector::zeros(n);
        for i in 0..n {
            let r = up(inflate(s[i], m) + self.rounding[i]);
            lower[i] = down(self.center[i] - r);
            upper[i] = up(self.center[i] + r);
        }
        IntervalBox { lower, upper }
    }

    /// Backward of [`Zonotope::concretize`]: with `lower = c − Σ|G|`, `upper = c + Σ|G|`,
    /// `∂L/∂c += ∂L/∂lower + ∂L/∂upper` and `∂L/∂G_ij += (∂L/∂upper_i − ∂L/∂lower_i)·sign(G_ij)`.
    pub fn concretize_backward(
        &self,
        lower_adj: &Vector,
        upper_adj: &Vector,
        adj: &mut ZonotopeAdjoint,
    ) {
        let (n, m) = self.generators.shape();
        adj.ensure_columns(m);
        for i in 0..n {
            adj.center[i] += lower_adj[i] + upper_adj[i];
        }
        for j in 0..m {
            for i in 0..n {
                adj.generators[(i, j)] +=
                    (upper_adj[i] - lower_adj[i]) * sign(self.generators[(i, j)]);
            }
        }
    }

    /// Row `i` as an affine form over this zonotope's symbols.
    pub fn row(&self, i: usize) -> AffineForm {
        AffineForm {
            center: self.center[i],
            coeffs: self.generators.row(i).iter().copied().collect(),
            rounding: self.rounding[i],
        }
    }

    /// The zonotope whose row `i` is `rows[i]`, over `num_symbols` symbols (at least every
    /// row's coefficient count).
    pub fn from_rows(rows: &[AffineForm], num_symbols: usize) -> Zonotope {
        let n = rows.len();
        let m = rows
            .iter()
            .map(|r| r.coeffs.len())
            .max()
            .unwrap_or(0)
            .max(num_symbols);
        let mut g = Matrix::zeros(n, m);
        for (i, r) in rows.iter().enumerate() {
            for (j, a) in r.coeffs.iter().enumerate() {
                g[(i, j)] = *a;
            }
        }
        Zonotope {
            center: Vector::from_iterator(n, rows.iter().map(|r| r.center)),
            generators: g,
            rounding: Vector::from_iterator(n, rows.iter().map(|r| r.rounding)),
        }
    }

    /// `W z + b` (exact up to the rounding term): center `W c + b`, generators `W G`, rounding
    /// `|W|·rounding + ` the f64 error bound of both products.
    pub fn affine_map(&self, w: &Matrix, b: Option<&Vector>) -> Zonotope {
        let mut out = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
        Zonotope::affine_sum_into(&[(w, self)], b, &mut out);
        out
    }

    /// `Σ_t W_t z_t + b` over zonotopes sharing symbols (each padded to the widest), written into
    /// `out` (its buffers are reused when the shapes match). One rounding bound for the whole sum.
    ///
    /// Its backward is [`Zonotope::affine_map_backward`] called once per term with the same output
    /// adjoint, plus `∂L/∂b += out_adj.center`.
    pub fn affine_sum_into(terms: &[(&Matrix, &Zonotope)], b: Option<&Vector>, out: &mut Zonotope) {
        let p = terms
            .first()
            .map_or_else(|| b.map_or(0, |b| b.len()), |t| t.0.nrows());
        let m = terms
            .iter()
            .map(|t| t.1.num_generators())
            .max()
            .unwrap_or(0);
        if out.generators.shape() != (p, m) {
            out.generators = Matrix::zeros(p, m);
        } else {
            out.generators.fill(0.0);
        }
        if out.center.len() != p {
            out.center = Vector::zeros(p);
            out.rounding = Vector::zeros(p);
        }
        match b {
            Some(b) => out.center.copy_from(b),
            None => out.center.fill(0.0),
        }
        // Error bookkeeping: for row i, abs_c = Σ|W||c| + |b|, abs_g = Σ_k |W_ik| S_k, prop = |W| e.
        let mut abs_c = Vector::zeros(p);
        let mut abs_g = Vector::zeros(p);
        let mut prop = Vector::zeros(p);
        let mut n_total = 1usize;
        if let Some(b) = b {
            abs_c
                .iter_mut()
                .zip(b.iter())
                .for_each(|(a, b)| *a = b.abs());
        }
        for (w, z) in terms {
            debug_assert_eq!(w.nrows(), p);
            debug_assert_eq!(w.ncols(), z.dims());
            let mz = z.num_generators();
            n_total += z.dims();
            out.center.gemv(1.0, w, &z.center, 1.0);
            if mz > 0 {
                let mut view = out.generators.columns_mut(0, mz);
                view.gemm(1.0, w, &z.generators, 1.0);
            }
            let s = z.abs_row_sums();
            for k in 0..z.dims() {
                let (ck, sk, ek) = (z.center[k].abs(), s[k], z.rounding[k]);
                for i in 0..p {
                    let wik = w[(i, k)].abs();
                    abs_c[i] += wik * ck;
                    abs_g[i] += wik * sk;
                    prop[i] += wik * ek;
                }
            }
        }
        let g = gamma(n_total + 2);
        let tiny = (n_total * (m + 1)) as f64 * ETA;
        for i in 0..p {
            let err = g * (abs_c[i] + abs_g[i]) + prop[i] + tiny;
            out.rounding[i] = inflate(err, n_total + 4);
        }
    }

    /// Backward of `W z (+ b)` for one term: `∂L/∂c_z += Wᵀ ∂L/∂c`, `∂L/∂G_z += Wᵀ ∂L/∂G`
    /// (first m_z columns of the output adjoint), `∂L/∂W += ∂L/∂c c_zᵀ + ∂L/∂G G_zᵀ`, and,
    /// if asked, `∂L/∂b += ∂L/∂c`. All matrix products, no scalar tape.
    pub fn affine_map_backward(
        &self,
        w: &Matrix,
        out_adj: &ZonotopeAdjoint,
        in_adj: Option<&mut ZonotopeAdjoint>,
        w_adj: Option<&mut Matrix>,
        b_adj: Option<&mut Vector>,
    ) {
        let mz = self.num_generators();
        let og = out_adj
            .generators
            .columns(0, mz.min(out_adj.generators.ncols()));
        if let Some(in_adj) = in_adj {
            in_adj.ensure_columns(mz);
            in_adj.center.gemv_tr(1.0, w, &out_adj.center, 1.0);
            let cols = og.ncols();
            let mut view = in_adj.generators.columns_mut(0, cols);
            view.gemm_tr(1.0, w, &og, 1.0);
        }
        if let Some(w_adj) = w_adj {
            w_adj.ger(1.0, &out_adj.center, &self.center, 1.0);
            let cols = og.ncols();
            w_adj.gemm(1.0, &og, &self.generators.columns(0, cols).transpose(), 1.0);
        }
        if let Some(b_adj) = b_adj {
            *b_adj += &out_adj.center;
        }
    }

    /// `self + other` over shared symbols (the narrower one padded with zero columns).
    /// Backward: both inputs receive the output adjoint (their first m columns).
    pub fn add(&self, other: &Zonotope) -> Zonotope {
        let n = self.dims();
        debug_assert_eq!(n, other.dims());
        let m = self.num_generators().max(other.num_generators());
        let mut g = Matrix::zeros(n, m);
        g.columns_mut(0, self.num_generators())
            .copy_from(&self.generators);
        let mut v = g.columns_mut(0, other.num_generators());
        v += &other.generators;
        let center = &self.center + &other.center;
        let mut rounding = Vector::zeros(n);
        for i in 0..n {
            let mut abs = center[i].abs();
            for j in 0..m {
                abs += g[(i, j)].abs();
            }
            rounding[i] = inflate(
                UNIT_ROUNDOFF * abs + self.rounding[i] + other.rounding[i],
                m + 3,
            );
        }
        Zonotope {
            center,
            generators: g,
            rounding,
        }
    }

    /// Backward of [`Zonotope::add`] for one operand: accumulates the output adjoint's first
    /// `m_operand` columns into `operand_adj`.
    pub fn add_backward(out_adj: &ZonotopeAdjoint, operand_adj: &mut ZonotopeAdjoint) {
        operand_adj.center += &out_adj.center;
        let cols = operand_adj
            .generators
            .ncols()
            .min(out_adj.generators.ncols());
        let mut v = operand_adj.generators.columns_mut(0, cols);
        v += out_adj.generators.columns(0, cols);
    }

    /// Rows of `self` followed by rows of `other` (e.g. state ++ action), over shared symbols.
    pub fn stack(&self, other: &Zonotope) -> Zonotope {
        let (n1, n2) = (self.dims(), other.dims());
        let m = self.num_generators().max(other.num_generators());
        let mut g = Matrix::zeros(n1 + n2, m);
        g.view_mut((0, 0), (n1, self.num_generators()))
            .copy_from(&self.generators);
        g.view_mut((n1, 0), (n2, other.num_generators()))
            .copy_from(&other.generators);
        let mut center = Vector::zeros(n1 + n2);
        center.rows_mut(0, n1).copy_from(&self.center);
        center.rows_mut(n1, n2).copy_from(&other.center);
        let mut rounding = Vector::zeros(n1 + n2);
        rounding.rows_mut(0, n1).copy_from(&self.rounding);
        rounding.rows_mut(n1, n2).copy_from(&other.rounding);
        Zonotope {
            center,
            generators: g,
            rounding,
        }
    }

    /// Backward of [`Zonotope::stack`]: splits the adjoint's rows (`top` gets the first `n1`).
    pub fn stack_backward(
        out_adj: &ZonotopeAdjoint,
        top_adj: &mut ZonotopeAdjoint,
        bottom_adj: &mut ZonotopeAdjoint,
    ) {
        let n1 = top_adj.center.len();
        let n2 = bottom_adj.center.len();
        top_adj.center += out_adj.center.rows(0, n1);
        bottom_adj.center += out_adj.center.rows(n1, n2);
        let c1 = top_adj.generators.ncols().min(out_adj.generators.ncols());
        let c2 = bottom_adj
            .generators
            .ncols()
            .min(out_adj.generators.ncols());
        let mut t = top_adj.generators.columns_mut(0, c1);
        t += out_adj.generators.view((0, 0), (n1, c1));
        let mut b = bottom_adj.generators.columns_mut(0, c2);
        b += out_adj.generators.view((n1, 0), (n2, c2));
    }

    /// Rows `start..start+len` as a zonotope over the same symbols.
    pub fn rows(&self, start: usize, len: usize) -> Zonotope {
        Zonotope {
            center: self.center.rows(start, len).into_owned(),
            generators: self.generators.rows(start, len).into_owned(),
            rounding: self.rounding.rows(start, len).into_owned(),
        }
    }

    /// `f_i(x_i)` for every row `i` through the enclosures of `ops[i]` (min-range / DeepZ, see
    /// [`nonlinear`](super::nonlinear)): row `i` becomes `λ_i x_i + μ_i + β_i ε_{m+i}`, so the
    /// result has `m + n` columns (one new symbol per row, also where `β_i = 0`, so the symbol
    /// count depends only on shapes).
    pub fn elementwise(
        &self,
        ops: &[UnaryOp],
    ) -> Result<(Zonotope, ElementwiseSaved), AbsintError> {
        let (n, m) = self.generators.shape();
        debug_assert_eq!(ops.len(), n);
        let bx = self.concretize();
        let mut bounds = Vec::with_capacity(n);
        for (i, op) in ops.iter().enumerate() {
            bounds.push(op.bound(bx.lower[i], bx.upper[i])?);
        }
        let s = self.abs_row_sums();
        let mut g = Matrix::zeros(n, m + n);
        let mut center = Vector::zeros(n);
        let mut rounding = Vector::zeros(n);
        for (i, b) in bounds.iter().enumerate() {
            center[i] = b.lambda * self.center[i] + b.mu;
            g[(i, m + i)] = b.beta;
            let err = UNIT_ROUNDOFF
                * (2.0 * (b.lambda * self.center[i]).abs() + b.mu.abs() + b.lambda.abs() * s[i])
                + b.lambda.abs() * self.rounding[i];
            rounding[i] = inflate(err, m + 4);
        }
        for j in 0..m {
            for (i, b) in bounds.iter().enumerate() {
                g[(i, j)] = b.lambda * self.generators[(i, j)];
            }
        }
        Ok((
            Zonotope {
                center,
                generators: g,
                rounding,
            },
            ElementwiseSaved {
                bounds,
                first_symbol: m,
            },
        ))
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
        for (i, b) in saved.bounds.iter().enumerate().take(n) {
            let mut lam_adj = out_adj.center[i] * self.center[i];
            for j in 0..m {
                lam_adj += out_adj.generators[(i, j)] * self.generators[(i, j)];
            }
            let mu_adj = out_adj.center[i];
            let beta_adj = out_adj.generators[(i, saved.first_symbol + i)];
            let l_adj = lam_adj * b.d_lambda[0] + mu_adj * b.d_mu[0] + beta_adj * b.d_beta[0];
            let u_adj = lam_adj * b.d_lambda[1] + mu_adj * b.d_mu[1] + beta_adj * b.d_beta[1];
            in_adj.center[i] += b.lambda * out_adj.center[i] + l_adj + u_adj;
            let d = u_adj - l_adj;
            for j in 0..m {
                in_adj.generators[(i, j)] +=
                    b.lambda * out_adj.generators[(i, j)] + d * sign(self.generators[(i, j)]);
            }
        }
    }
}
