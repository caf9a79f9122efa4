//! Zonotopes `{ c + G ε + δ : ε ∈ [−1, 1]^m, |δ_i| ≤ rounding_i }`.
//!
//! Column `j` of `G` is noise symbol `ε_j`. Two zonotopes **share symbols by column index**: an
//! action zonotope computed from a state zonotope with `m` columns has at least `m` columns, its
//! first `m` refer to the same `ε`, and transformers append their new symbols as new columns.
//! Operations on zonotopes with different column counts pad the shorter one with zero columns.
//!
//! `rounding` is a per-row interval term (an "interval center", as in ELINA's zonoml): every
//! operation adds to it a bound on its own f64 rounding error and on that of the concrete f64
//! operation it abstracts, so the zonotope contains the result of the exact computation on every
//! real point of the input and the f64 result at every float point. It is carried through affine
//! maps as `|W|·rounding`, is counted in [`Zonotope::concretize`], and has no gradient.

use super::affine_form::AffineForm;
use super::interval::IntervalBox;
use super::kernels;
pub(crate) use super::kernels::sign;
use super::rounding::{down, gamma, inflate, up, ETA, UNIT_ROUNDOFF};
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

    /// Makes this the zero adjoint shaped like `z`, reusing the allocation when the shape matches
    /// (backward sweeps reuse one buffer per role instead of allocating every step).
    pub fn reset_like(&mut self, z: &Zonotope) {
        self.reset(z.dims(), z.num_generators());
    }

    /// Makes this the zero adjoint of an n × m zonotope, reusing the allocation (as
    /// [`ZonotopeAdjoint::reset_like`], for a zonotope that is known only by its shape).
    pub fn reset(&mut self, n: usize, m: usize) {
        if self.center.len() == n && self.generators.shape() == (n, m) {
            self.fill_zero();
        } else {
            // Another shape: keep the buffers (a pooled adjoint serves layers of several shapes).
            let center = std::mem::replace(&mut self.center, Vector::zeros(0));
            let mut c: Vec<f64> = center.data.into();
            c.clear();
            c.resize(n, 0.0);
            self.center = Vector::from_vec(c);
            let generators = std::mem::replace(&mut self.generators, Matrix::zeros(0, 0));
            let mut g: Vec<f64> = generators.data.into();
            g.clear();
            g.resize(n * m, 0.0);
            self.generators = Matrix::from_vec(n, m, g);
        }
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
        self.center.as_mut_slice().fill(0.0);
        self.generators.as_mut_slice().fill(0.0);
    }
}

/// Outward bounds `c ± (abs_sum·fac + rounding)` of one row (`fac = 1 + γ_{m+2}` covers the
/// rounding of the f64 row sum `abs_sum` of m terms).
#[inline]
pub(crate) fn row_bounds(c: f64, abs_sum: f64, rounding: f64, fac: f64) -> (f64, f64) {
    let r = up(up(abs_sum * fac) + rounding);
    (down(c - r), up(c + r))
}

/// A zeroed scratch buffer of `n` floats: on the stack for small `n`, else on the heap.
pub(crate) struct Scratch {
    stack: [f64; 16],
    heap: Vec<f64>,
    n: usize,
}

impl Scratch {
    pub(crate) fn new(n: usize) -> Scratch {
        Scratch {
            stack: [0.0; 16],
            heap: if n > 16 { vec![0.0; n] } else { Vec::new() },
            n,
        }
    }

    pub(crate) fn get(&mut self) -> &mut [f64] {
        if self.n <= 16 {
            &mut self.stack[..self.n]
        } else {
            &mut self.heap
        }
    }
}

/// Makes `m` the zero `rows × cols` matrix, keeping its allocation when it is large enough
/// (the hot loops reuse one buffer per role instead of allocating every step).
pub(crate) fn zero_matrix(m: &mut Matrix, rows: usize, cols: usize) {
    if m.shape() == (rows, cols) {
        m.as_mut_slice().fill(0.0);
        return;
    }
    let old = std::mem::replace(m, Matrix::zeros(0, 0));
    let mut buffer: Vec<f64> = old.data.into();
    buffer.clear();
    buffer.resize(rows * cols, 0.0);
    *m = Matrix::from_vec(rows, cols, buffer);
}

/// Makes `v` the zero vector of length `n`, keeping its allocation when it is large enough.
pub(crate) fn zero_vector(v: &mut Vector, n: usize) {
    if v.len() == n {
        v.as_mut_slice().fill(0.0);
        return;
    }
    let old = std::mem::replace(v, Vector::zeros(0));
    let mut buffer: Vec<f64> = old.data.into();
    buffer.clear();
    buffer.resize(n, 0.0);
    *v = Vector::from_vec(buffer);
}

/// Makes `m` a `rows × cols` matrix of unspecified contents (for a caller that overwrites
/// every entry), keeping its allocation when it is large enough: [`zero_matrix`] without the
/// pass that zeroes a buffer of the right shape.
pub(crate) fn shape_matrix(m: &mut Matrix, rows: usize, cols: usize) {
    if m.shape() != (rows, cols) {
        // Another shape: keep the old entries (the caller overwrites them), zero only a
        // grown tail (a buffer recycled across steps whose generator counts differ).
        let old = std::mem::replace(m, Matrix::zeros(0, 0));
        let mut buffer: Vec<f64> = old.data.into();
        buffer.resize(rows * cols, 0.0);
        *m = Matrix::from_vec(rows, cols, buffer);
    }
}

/// Makes `dst` a copy of `src`, keeping `dst`'s allocation when it is large enough.
pub(crate) fn copy_matrix(dst: &mut Matrix, src: &Matrix) {
    let (r, c) = src.shape();
    if dst.shape() != (r, c) {
        zero_matrix(dst, r, c);
    }
    dst.as_mut_slice().copy_from_slice(src.as_slice());
}

/// Makes `dst` a copy of `src`, keeping `dst`'s allocation when it is large enough.
pub(crate) fn copy_vector(dst: &mut Vector, src: &[f64]) {
    if dst.len() != src.len() {
        zero_vector(dst, src.len());
    }
    dst.as_mut_slice().copy_from_slice(src);
}

/// Resizes `m` to `cols` columns in place: new columns are zero, surplus columns are dropped
/// (column-major: both happen at the end of the buffer, and growing uses its spare capacity).
/// The same matrix as `resize_horizontally(cols, 0.0)`, without a new allocation.
pub(crate) fn set_columns(m: &mut Matrix, cols: usize) {
    let rows = m.nrows();
    if cols == m.ncols() {
        return;
    }
    let old = std::mem::replace(m, Matrix::zeros(0, 0));
    let mut buffer: Vec<f64> = old.data.into();
    buffer.resize(rows * cols, 0.0);
    *m = Matrix::from_vec(rows, cols, buffer);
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
        let n = self.dims();
        let mut s = Vector::zeros(n);
        for col in self.generators.as_slice().chunks_exact(n.max(1)) {
            for i in 0..n {
                s[i] += col[i].abs();
            }
        }
        s
    }

    /// Per-row `Σ_j |G_ij|` (round to nearest, summed in column order: the same values as
    /// [`Zonotope::abs_row_sums`]) into `out` (length n), without allocating.
    pub(crate) fn abs_row_sums_into(&self, out: &mut [f64]) {
        let n = self.dims();
        out[..n].fill(0.0);
        kernels::abs_row_sums_acc(n, self.generators.as_slice(), &mut out[..n]);
    }

    /// Interval hull `c ± (Σ_j |G_ij| + rounding_i)`, rounded outward.
    pub fn concretize(&self) -> IntervalBox {
        let mut b = IntervalBox {
            lower: Vector::zeros(self.dims()),
            upper: Vector::zeros(self.dims()),
        };
        self.concretize_into(&mut b);
        b
    }

    /// [`Zonotope::concretize`] into an existing box (reused when the dimension matches).
    pub fn concretize_into(&self, out: &mut IntervalBox) {
        let n = self.dims();
        let m = self.num_generators();
        if out.lower.len() != n {
            out.lower = Vector::zeros(n);
            out.upper = Vector::zeros(n);
        }
        // Σ|G_ij| accumulated in `upper`, then turned into the bounds.
        let acc = &mut out.upper.as_mut_slice()[..n];
        acc.fill(0.0);
        kernels::abs_row_sums_acc(n, self.generators.as_slice(), acc);
        let fac = 1.0 + gamma(m + 2);
        let lower = &mut out.lower.as_mut_slice()[..n];
        let (c, e) = (&self.center.as_slice()[..n], &self.rounding.as_slice()[..n]);
        for i in 0..n {
            let (lo, hi) = row_bounds(c[i], acc[i], e[i], fac);
            lower[i] = lo;
            acc[i] = hi;
        }
    }

    /// Backward of [`Zonotope::concretize`]: with `lower = c − Σ|G|`, `upper = c + Σ|G|`,
    /// `∂L/∂c += ∂L/∂lower + ∂L/∂upper` and `∂L/∂G_ij += (∂L/∂upper_i − ∂L/∂lower_i)·sign(G_ij)`.
    pub fn concretize_backward(
        &self,
        lower_adj: &[f64],
        upper_adj: &[f64],
        adj: &mut ZonotopeAdjoint,
    ) {
        let n = self.dims();
        adj.ensure_columns(self.num_generators());
        let mut d_stack = [0.0f64; 16];
        let mut d_heap = Vec::new();
        let d: &mut [f64] = if n <= d_stack.len() {
            &mut d_stack[..n]
        } else {
            d_heap.resize(n, 0.0);
            &mut d_heap
        };
        for i in 0..n {
            adj.center[i] += lower_adj[i] + upper_adj[i];
            d[i] = upper_adj[i] - lower_adj[i];
        }
        kernels::sign_scale_acc(
            n,
            self.generators.as_slice(),
            d,
            adj.generators.as_mut_slice(),
        );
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
    /// `out` (its buffers are reused when the shapes match, so a closed loop allocates nothing).
    ///
    /// Rounding: every output entry is an f64 dot product of `N = Σ_t n_t + 1` terms, so its error
    /// is at most `γ_N·Σ|terms|`. Summed over a row's center and generators that is at most
    /// `γ_N·(|b_i| + Σ_t Σ_k |W_t,ik|·(|c_t,k| + Σ_j |G_t,kj|))`, which is added to the row's
    /// rounding term together with the propagated `Σ_t |W_t| rounding_t`.
    ///
    /// Its backward is [`Zonotope::affine_map_backward`] called once per term with the same output
    /// adjoint, plus `∂L/∂b += out_adj.center`.
    pub fn affine_sum_into(terms: &[(&Matrix, &Zonotope)], b: Option<&Vector>, out: &mut Zonotope) {
        Zonotope::affine_sum_impl(terms, None, b, None, true, out);
    }

    /// [`Zonotope::affine_sum_into`] with optional entrywise error bounds of the first term's
    /// matrix and of the offset. With `concrete`, the rounding term also covers the f64
    /// evaluation of the same sum at any concrete point of the inputs (see
    /// [`Zonotope::affine_sum_into`]).
    fn affine_sum_impl(
        terms: &[(&Matrix, &Zonotope)],
        w0_err: Option<&Matrix>,
        b: Option<&Vector>,
        b_err: Option<&Vector>,
        concrete: bool,
        out: &mut Zonotope,
    ) {
        let p = terms
            .first()
            .map_or_else(|| b.map_or(0, |b| b.len()), |t| t.0.nrows());
        let m = terms
            .iter()
            .map(|t| t.1.num_generators())
            .max()
            .unwrap_or(0);
        // The first term's product overwrites its columns of the output (`gemm_set`: the
        // values of zeroing and accumulating) and the columns it lacks are zeroed after it, so
        // the whole output is written without a zeroing pass first. `first_cols`: its column
        // count, when it has rows and columns to multiply.
        let first_cols = match terms.first() {
            Some((_, z)) if p > 0 && z.dims() > 0 => Some(z.num_generators()),
            _ => None,
        };
        if out.generators.shape() != (p, m) {
            // Reuse the old buffer when it is large enough: a recycled zonotope of a rollout
            // often has the other of two generator counts (before / after the rounding terms
            // became symbols), and reallocating then would cost more than the step's product.
            // Its old entries are kept only when every one is overwritten below.
            let old = std::mem::replace(&mut out.generators, Matrix::zeros(0, 0));
            let mut buffer: Vec<f64> = old.data.into();
            if first_cols.is_none() {
                buffer.clear();
            }
            buffer.resize(p * m, 0.0);
            out.generators = Matrix::from_vec(p, m, buffer);
        } else if first_cols.is_none() {
            out.generators.as_mut_slice().fill(0.0);
        }
        if out.center.len() != p {
            out.center = Vector::zeros(p);
        }
        if out.rounding.len() != p {
            out.rounding = Vector::zeros(p);
        }
        let mut scratch = Scratch::new(p);
        let prop = scratch.get();
        // `abs` (kept in out.rounding until the end) accumulates the Σ|terms| bound per row.
        let abs = out.rounding.as_mut_slice();
        let c_out = out.center.as_mut_slice();
        match b {
            Some(b) => {
                c_out.copy_from_slice(b.as_slice());
                for (a, bi) in abs.iter_mut().zip(b.as_slice()) {
                    *a = bi.abs();
                }
            }
            None => {
                c_out.fill(0.0);
                abs.fill(0.0);
            }
        }
        if let Some(be) = b_err {
            for (e, x) in prop.iter_mut().zip(be.as_slice()) {
                *e += x.abs();
            }
        }
        let g_out = out.generators.as_mut_slice();
        let mut n_total = 1usize;
        for (t, (w, z)) in terms.iter().enumerate() {
            // A shape mismatch is a programming error; failing loudly beats a silently
            // truncated (unsound) product.
            assert_eq!(
                w.shape(),
                (p, z.dims()),
                "affine map: matrix vs zonotope shape"
            );
            let n = z.dims();
            n_total += n;
            if p == 0 || n == 0 {
                continue;
            }
            let ws = w.as_slice();
            let zg = z.generators.as_slice();
            if let (0, Some(m0)) = (t, first_cols) {
                let (set, rest) = g_out.split_at_mut(p * m0);
                kernels::gemm_set(p, n, ws, zg, set);
                rest.fill(0.0);
            } else {
                kernels::gemm_acc(p, n, ws, zg, &mut g_out[..p * z.num_generators()]);
            }
            // Center and error bookkeeping, with S_k = Σ_j |G_kj|.
            let mut s_scratch = Scratch::new(n);
            let sk = s_scratch.get();
            kernels::abs_row_sums_acc(n, zg, sk);
            let w_err = if t == 0 {
                w0_err.map(|e| e.as_slice())
            } else {
                None
            };
            kernels::center_acc(
                p,
                n,
                ws,
                w_err,
                z.center.as_slice(),
                z.rounding.as_slice(),
                sk,
                c_out,
                abs,
                prop,
            );
        }
        // abs and prop are sums of ≤ n_total·(m + 2) non-negative rounded terms (relative error
        // ≤ γ of that count); `fac` covers that and the roundings of the final expression.
        let g = gamma(n_total);
        let fac = 1.0 + 2.0 * gamma(n_total * (m + 2) + 4);
        let tiny = (n_total * (m + 1) + 1) as f64 * ETA;
        if concrete {
            // The concrete f64 sum at a point `x` of the inputs is off from the exact one by at
            // most γ_N(|b| + Σ|W||x|), and |x| ≤ |c| + Σ|G| + rounding: the same `abs` again,
            // plus γ_N times the propagated rounding `prop`, plus the underflow term.
            for (a, e) in abs.iter_mut().zip(prop.iter()) {
                *a = up(((2.0 * g) * *a + (1.0 + g) * *e) * fac + (tiny + n_total as f64 * ETA));
            }
        } else {
            for (a, e) in abs.iter_mut().zip(prop.iter()) {
                *a = up((g * *a + *e) * fac + tiny);
            }
        }
    }

    /// `W' z + b'` for every matrix `W'` with `|W' − w| ≤ w_err` and offset `|b' − b| ≤ b_err`
    /// (entrywise): the map of [`Zonotope::affine_map`] by `w`, plus
    /// `w_err·(|c| + Σ_j|G_·j| + rounding) + b_err` in the rounding term.
    ///
    /// This lets a linear closed loop `x' = A x + B(Kx + k) + c` run as one map per step by the
    /// fused `M = A + BK` (see [`Zonotope::fused_matrix`]) while staying sound for the exact
    /// `A + BK`. Its backward is [`Zonotope::affine_map_backward`] with `w`.
    pub fn affine_map_uncertain_into(
        &self,
        w: &Matrix,
        w_err: &Matrix,
        b: Option<&Vector>,
        b_err: Option<&Vector>,
        out: &mut Zonotope,
    ) {
        assert_eq!(
            w.shape(),
            w_err.shape(),
            "uncertain affine map: error matrix shape"
        );
        Zonotope::affine_sum_impl(&[(w, self)], Some(w_err), b, b_err, false, out);
    }

    /// `M = A + B·K` computed in f64, with an entrywise bound `E ≥ |M − (A + BK)|` on its
    /// rounding error (`γ_{q+1}(|A| + |B||K|)`, q the inner dimension), for
    /// [`Zonotope::affine_map_uncertain_into`].
    pub fn fused_matrix(a: &Matrix, b: &Matrix, k: &Matrix) -> (Matrix, Matrix) {
        let m = a + b * k;
        let abs_bk = b.abs() * k.abs();
        let g = gamma(b.ncols() + 2);
        let e = Matrix::from_fn(a.nrows(), a.ncols(), |i, j| {
            inflate(g * (a[(i, j)].abs() + abs_bk[(i, j)]), b.ncols() + 2) + ETA
        });
        (m, e)
    }

    /// Backward of `W z (+ b)` for one term: `∂L/∂c_z += Wᵀ ∂L/∂c`, `∂L/∂G_z += Wᵀ ∂L/∂G`
    /// (first m_z columns of the output adjoint), `∂L/∂W += ∂L/∂c c_zᵀ + ∂L/∂G G_zᵀ`, and,
    /// if asked, `∂L/∂b += ∂L/∂c`. Dense small-matrix loops, no scalar tape, no allocation.
    pub fn affine_map_backward(
        &self,
        w: &Matrix,
        out_adj: &ZonotopeAdjoint,
        in_adj: Option<&mut ZonotopeAdjoint>,
        w_adj: Option<&mut Matrix>,
        b_adj: Option<&mut Vector>,
    ) {
        let (p, n) = w.shape();
        assert_eq!(
            n,
            self.dims(),
            "affine map backward: matrix vs zonotope shape"
        );
        assert_eq!(
            p,
            out_adj.center.len(),
            "affine map backward: matrix vs adjoint shape"
        );
        let mz = self.num_generators().min(out_adj.generators.ncols());
        let ws = w.as_slice();
        let oc = out_adj.center.as_slice();
        let og = &out_adj.generators.as_slice()[..p * mz];
        if let Some(in_adj) = in_adj {
            in_adj.ensure_columns(self.num_generators());
            kernels::gemm_tn_acc(p, n, ws, oc, in_adj.center.as_mut_slice());
            let ig = &mut in_adj.generators.as_mut_slice()[..n * mz];
            kernels::gemm_tn_acc(p, n, ws, og, ig);
        }
        if let Some(w_adj) = w_adj {
            let wa = w_adj.as_mut_slice();
            kernels::gemm_nt_acc(p, n, oc, self.center.as_slice(), wa);
            kernels::gemm_nt_acc(p, n, og, &self.generators.as_slice()[..n * mz], wa);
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
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::absint::testutil::*;
    use crate::absint::{AbsintError, ScalarOp, UnaryOp};
    use rand::Rng;

    #[test]
    fn affine_sum_contains_the_exact_image_of_every_sampled_point() {
        let mut r = rng(11);
        let mut checked = 0;
        for _ in 0..300 {
            let n = r.gen_range(1..5);
            let p = r.gen_range(1..5);
            let (m1, m2) = (r.gen_range(0..6), r.gen_range(0..6));
            let x = random_zonotope(&mut r, n, m1);
            let u = random_zonotope(&mut r, 2, m2);
            let a = random_matrix(&mut r, p, n, 3.0);
            let bm = random_matrix(&mut r, p, 2, 3.0);
            let c = random_vector(&mut r, p, 1.0);
            let mut out = Zonotope::point(&Vector::zeros(0));
            Zonotope::affine_sum_into(&[(&a, &x), (&bm, &u)], Some(&c), &mut out);
            assert_eq!(out.num_generators(), m1.max(m2));
            let m = out.num_generators();
            for k in 0..30 {
                let eps = sample_eps(&mut r, m, k);
                // Exact (double-double) image A x + B u + c, with x, u at the same ε.
                let xv = dd_eval(&x, &eps);
                let uv = dd_eval(&u, &eps);
                let ax = dd_affine(&a, &xv, Some(&c));
                let bu = dd_affine(&bm, &uv, None);
                let exact: Vec<Dd> = ax.iter().zip(&bu).map(|(p, q)| p.add(*q)).collect();
                let ours = dd_eval(&out, &eps);
                for i in 0..p {
                    let dev = exact[i].sub(ours[i]).to_f64().abs();
                    assert!(
                        dev <= out.rounding[i],
                        "row {i}: {dev:e} > {:e}",
                        out.rounding[i]
                    );
                }
                let b = out.concretize();
                let y: Vec<f64> = exact.iter().map(|d| d.to_f64()).collect();
                assert!(b.contains(&y));
                checked += 1;
            }
        }
        assert!(checked >= 9000);
    }

    /// The real-arithmetic enclosure of `W x + b` adds the worst-case error of computing
    /// `W c + b`, `W G` in f64 (`γ_N·Σ|terms|`); the concrete f64 sum at a point `x` of the set
    /// can be off from the exact `W x + b` by as much again (`γ_N(|b| + |W||x|)`). Only both
    /// together make the box a proof for the f64 evaluation, so the rounding term holds both.
    #[test]
    fn affine_sum_covers_the_worst_case_error_of_the_concrete_f64_sum() {
        let z = Zonotope::new(
            Vector::from_vec(vec![0.5, 0.25]),
            Matrix::from_column_slice(2, 1, &[0.125, 0.5]),
        );
        let w = Matrix::from_row_slice(1, 2, &[3.0, -7.0]);
        let b = Vector::from_vec(vec![0.1]);
        let new = z.affine_map(&w, Some(&b));
        let mut exact_real = Zonotope::point(&Vector::zeros(0));
        z.affine_map_uncertain_into(&w, &Matrix::zeros(1, 2), Some(&b), None, &mut exact_real);
        // Σ|terms| of the sum, over the whole set (|x| ≤ |c| + Σ|G|).
        let abs = 0.1 + 3.0 * (0.5 + 0.125) + 7.0 * (0.25 + 0.5);
        let (own, concrete) = (gamma(3) * abs, gamma(3) * abs);
        assert!(
            exact_real.rounding[0] < own + concrete,
            "the real-arithmetic term {:e} alone would cover both",
            exact_real.rounding[0]
        );
        assert!(new.rounding[0] >= own + concrete);
        // And the concrete f64 sums at the corners of the set are inside the new box.
        let bx = new.concretize();
        for s in [1.0, -1.0] {
            let x = [0.5 + 0.125 * s, 0.25 + 0.5 * s];
            let y = 0.1 + 3.0 * x[0] + -7.0 * x[1];
            assert!(bx.lower[0] <= y && y <= bx.upper[0]);
        }
    }

    #[test]
    fn fused_closed_loop_map_contains_the_exact_two_step_image() {
        let mut r = rng(16);
        for _ in 0..200 {
            let x = random_zonotope(&mut r, 4, 4);
            let a = random_matrix(&mut r, 4, 4, 1.5);
            let b = random_matrix(&mut r, 4, 1, 1.0);
            let k = random_matrix(&mut r, 1, 4, 2.0);
            let (m, e) = Zonotope::fused_matrix(&a, &b, &k);
            let mut out = Zonotope::point(&Vector::zeros(0));
            x.affine_map_uncertain_into(&m, &e, None, None, &mut out);
            for t in 0..30 {
                let eps = sample_eps(&mut r, 4, t);
                // exact A x + B (K x), in double-double
                let xv = dd_eval(&x, &eps);
                let u = dd_affine(&k, &xv, None);
                let ax = dd_affine(&a, &xv, None);
                let bu = dd_affine(&b, &u, None);
                let ours = dd_eval(&out, &eps);
                for i in 0..4 {
                    let dev = ax[i].add(bu[i]).sub(ours[i]).to_f64().abs();
                    assert!(
                        dev <= out.rounding[i],
                        "row {i}: {dev:e} > {:e}",
                        out.rounding[i]
                    );
                }
            }
        }
    }

    #[test]
    fn rotation_of_a_box_is_exact() {
        // Rotating [−1, 1] × [−2, 2] by θ: the true bounding box has half-widths
        // |cos θ|·1 + |sin θ|·2 and |sin θ|·1 + |cos θ|·2, and every corner maps inside.
        for &theta in &[0.3f64, 1.0, 2.5, -0.7] {
            let bx = IntervalBox::new(
                Vector::from_vec(vec![-1.0, -2.0]),
                Vector::from_vec(vec![1.0, 2.0]),
            )
            .unwrap();
            let z = Zonotope::from_box(&bx);
            let (s, c) = theta.sin_cos();
            let rot = Matrix::from_row_slice(2, 2, &[c, -s, s, c]);
            let out = z.affine_map(&rot, None).concretize();
            let hw = [c.abs() + 2.0 * s.abs(), s.abs() + 2.0 * c.abs()];
            for i in 0..2 {
                assert!(out.upper[i] >= hw[i] && out.upper[i] - hw[i] < 1e-14);
                assert!(out.lower[i] <= -hw[i] && -hw[i] - out.lower[i] < 1e-14);
            }
            // The extreme points are attained by corners: the hull is not loose.
            let corner = rot.clone() * Vector::from_vec(vec![c.signum(), -2.0 * s.signum()]);
            assert!((corner[0] - hw[0]).abs() < 1e-14);
        }
    }

    #[test]
    fn naive_concretization_misses_an_ulp_that_the_rounding_term_keeps() {
        // x = (1, 2^-60); y = x₁ + x₂ chained three times through W = [[1, 1], [0, 1]].
        // Exactly y₁ = 1 + 3·2^-60 > 1, but f64 computes exactly 1.0 at every step.
        let tiny = 2f64.powi(-60);
        let x = Zonotope::point(&Vector::from_vec(vec![1.0, tiny]));
        let w = Matrix::from_row_slice(2, 2, &[1.0, 1.0, 0.0, 1.0]);
        let mut z = x;
        let mut naive = Vector::from_vec(vec![1.0, tiny]);
        for _ in 0..3 {
            z = z.affine_map(&w, None);
            naive = &w * naive;
        }
        let exact = Dd::new(1.0).add_f(3.0 * tiny); // 1 + 3·2^-60, exact in double-double
        assert_eq!(naive[0], 1.0, "f64 rounds the tiny part away");
        assert!(
            Dd::new(naive[0]).sub(exact).to_f64() < 0.0,
            "naive box is unsound"
        );
        let b = z.concretize();
        assert!(
            Dd::new(b.upper[0]).sub(exact).to_f64() >= 0.0,
            "ours contains the exact value"
        );
        assert!(Dd::new(b.lower[0]).sub(exact).to_f64() <= 0.0);
        assert!(b.upper[0] - 1.0 < 1e-14, "and stays tight");
    }

    #[test]
    fn elementwise_transformers_keep_the_shared_symbols_sound() {
        let mut r = rng(12);
        let ops = [
            UnaryOp::Sin,
            UnaryOp::Cos,
            UnaryOp::Tanh,
            UnaryOp::Exp,
            UnaryOp::Square,
            UnaryOp::Relu,
            UnaryOp::Clip { lo: -0.3, hi: 0.4 },
        ];
        for _ in 0..400 {
            let n = r.gen_range(1..4);
            let m = r.gen_range(1..5);
            let mut z = random_zonotope(&mut r, n, m);
            if r.gen_bool(0.3) {
                z.center[0] = std::f64::consts::FRAC_PI_2; // straddle π/2
            }
            let row_ops: Vec<UnaryOp> = (0..n).map(|_| ops[r.gen_range(0..ops.len())]).collect();
            let (out, saved) = z.elementwise(&row_ops).unwrap();
            assert_eq!(out.num_generators(), m + n);
            assert_eq!(saved.first_symbol, m);
            for k in 0..30 {
                let eps = sample_eps(&mut r, m, k);
                let x = dd_eval(&z, &eps);
                let y: Vec<Dd> = (0..n)
                    .map(|i| x[i].apply(|v| row_ops[i].eval(v), |v| row_ops[i].derivative(v)))
                    .collect();
                assert_shared_containment_dd(&out, m, &eps, &y, "elementwise");
            }
        }
    }

    #[test]
    fn recip_of_a_zonotope_straddling_zero_is_an_error() {
        let z = Zonotope::new(Vector::from_vec(vec![0.1]), Matrix::from_element(1, 1, 0.5));
        assert!(matches!(
            z.elementwise(&[UnaryOp::Recip]),
            Err(AbsintError::DivisionByZeroRange { .. })
        ));
    }

    /// FD check of a backward: `f(z)` is a scalar loss of the input, `adj` its analytic gradient.
    fn check_input_gradient(
        z: &Zonotope,
        adj: &ZonotopeAdjoint,
        f: &mut dyn FnMut(&Zonotope) -> f64,
        what: &str,
    ) {
        let h = 1e-6;
        for i in 0..z.dims() {
            let mut g = |v: f64| {
                let mut zz = z.clone();
                zz.center[i] = v;
                f(&zz)
            };
            let fd = central_diff(&mut g, z.center[i], h);
            assert_close(fd, adj.center[i], &format!("{what} center {i}"));
            for j in 0..z.num_generators() {
                let mut g = |v: f64| {
                    let mut zz = z.clone();
                    zz.generators[(i, j)] = v;
                    f(&zz)
                };
                let fd = central_diff(&mut g, z.generators[(i, j)], h);
                assert_close(fd, adj.generators[(i, j)], &format!("{what} G[{i},{j}]"));
            }
        }
    }

    #[test]
    fn affine_map_backward_matches_finite_differences() {
        let mut r = rng(13);
        for _ in 0..20 {
            let (n, p, m) = (3, 2, 4);
            let z = random_zonotope(&mut r, n, m);
            let w = random_matrix(&mut r, p, n, 2.0);
            let b = random_vector(&mut r, p, 1.0);
            let fun = Functional::random(&mut r, p, m);
            let mut in_adj = ZonotopeAdjoint::zeros_like(&z);
            let mut w_adj = Matrix::zeros(p, n);
            let mut b_adj = Vector::zeros(p);
            z.affine_map_backward(
                &w,
                &fun.adj,
                Some(&mut in_adj),
                Some(&mut w_adj),
                Some(&mut b_adj),
            );
            check_input_gradient(
                &z,
                &in_adj,
                &mut |zz| fun.value(&zz.affine_map(&w, Some(&b))),
                "affine",
            );
            for i in 0..p {
                for k in 0..n {
                    let mut g = |v: f64| {
                        let mut ww = w.clone();
                        ww[(i, k)] = v;
                        fun.value(&z.affine_map(&ww, Some(&b)))
                    };
                    assert_close(central_diff(&mut g, w[(i, k)], 1e-6), w_adj[(i, k)], "W");
                }
                assert!((b_adj[i] - fun.adj.center[i]).abs() < 1e-15);
            }
        }
    }

    #[test]
    fn concretize_and_elementwise_backward_match_finite_differences() {
        let mut r = rng(14);
        let ops = [
            UnaryOp::Sin,
            UnaryOp::Cos,
            UnaryOp::Tanh,
            UnaryOp::Exp,
            UnaryOp::Square,
        ];
        for t in 0..40 {
            let (n, m) = (3, 3);
            let z = Zonotope::new(
                random_vector(&mut r, n, 1.0),
                random_matrix(&mut r, n, m, 0.4),
            );
            // concretize: L = ⟨a, lower⟩ + ⟨b, upper⟩
            let (wl, wu) = (random_vector(&mut r, n, 1.0), random_vector(&mut r, n, 1.0));
            let mut adj = ZonotopeAdjoint::zeros_like(&z);
            z.concretize_backward(wl.as_slice(), wu.as_slice(), &mut adj);
            check_input_gradient(
                &z,
                &adj,
                &mut |zz| {
                    let b = zz.concretize();
                    wl.dot(&b.lower) + wu.dot(&b.upper)
                },
                "concretize",
            );
            let row_ops: Vec<UnaryOp> = (0..n).map(|i| ops[(t + i) % ops.len()]).collect();
            let (out, saved) = z.elementwise(&row_ops).unwrap();
            let fun = Functional::random(&mut r, n, out.num_generators());
            let mut adj = ZonotopeAdjoint::zeros_like(&z);
            z.elementwise_backward(&saved, &fun.adj, &mut adj);
            check_input_gradient(
                &z,
                &adj,
                &mut |zz| fun.value(&zz.elementwise(&row_ops).unwrap().0),
                "elementwise",
            );
        }
    }

    #[test]
    fn stack_add_and_rows_round_trip() {
        let mut r = rng(15);
        let a = random_zonotope(&mut r, 2, 3);
        let b = random_zonotope(&mut r, 1, 5);
        let s = a.stack(&b);
        assert_eq!((s.dims(), s.num_generators()), (3, 5));
        assert_eq!(s.rows(0, 2).generators.columns(0, 3), a.generators);
        let rows: Vec<AffineForm> = (0..3).map(|i| s.row(i)).collect();
        assert_eq!(Zonotope::from_rows(&rows, 5), s);
        let sum = a.add(&b.stack(&b));
        assert_eq!(sum.num_generators(), 5);
        assert_eq!(
            sum.center,
            &a.center + Vector::from_vec(vec![b.center[0]; 2])
        );
        let mut out_adj = ZonotopeAdjoint::zeros(3, 5);
        out_adj.center[2] = 1.0;
        out_adj.generators[(0, 4)] = 2.0;
        let (mut ta, mut tb) = (
            ZonotopeAdjoint::zeros_like(&a),
            ZonotopeAdjoint::zeros_like(&b),
        );
        Zonotope::stack_backward(&out_adj, &mut ta, &mut tb);
        assert_eq!(tb.center[0], 1.0);
        assert_eq!(
            ta.generators.sum(),
            0.0,
            "column 4 is not one of a's symbols"
        );
    }
}
