//! The backward of DeepPoly: every back-substitution reversed as matrix products
//! (`Λ ← ΛW`: `∂Λ = ∂Λ' Wᵀ`, `∂W += Λᵀ ∂Λ'`), the adjoints of the line coefficients sent to the
//! neuron's `(l, u)` through the formulas of the chosen case (not through the case choice), and
//! `(l, u)` to whichever of back-substitution and IBP was the tighter.

use super::{Chain, DeepPolySaved, Output, ResultSigns};
use crate::absint::kernels;
use crate::absint::network::{Layer, LayerAdjoint};
use crate::absint::zonotope::{
    copy_vector, shape_matrix, sign, zero_matrix, zero_vector, Zonotope, ZonotopeAdjoint,
};
use crate::linalg::{Matrix, Vector};

/// Adjoints of one layer's relaxation coefficients.
#[derive(Debug, Clone)]
struct RelaxAdjoint {
    a_l: Vector,
    b_l: Vector,
    a_u: Vector,
    b_u: Vector,
}

struct Adjoints<'a> {
    relax: &'a mut [Option<RelaxAdjoint>],
    first: &'a mut ZonotopeAdjoint,
    layer: &'a mut [LayerAdjoint],
}

/// The adjoints of a chain's result: upper A, upper bias, lower A, lower bias.
type ChainPairAdjoint = (Matrix, Vector, Matrix, Vector);

/// Buffers of [`DeepPolySaved::backward`], reused from call to call (see [`BACKWARD_SCRATCH`]).
pub(super) struct BackwardScratch {
    /// `∂L/∂(unclipped output)`, when clipping.
    unclipped: ZonotopeAdjoint,
    relax: Vec<Option<RelaxAdjoint>>,
    first: ZonotopeAdjoint,
    /// Adjoints of every layer's concrete (lower, upper) bounds.
    bound_adj: Vec<(Vector, Vector)>,
    /// Adjoints of the chain results of layer k ≥ 1.
    chain_adj: Vec<ChainPairAdjoint>,
    /// Adjoints of the output chains of [`Output::OwnChains`].
    own_adj: ChainPairAdjoint,
    /// The two coefficient adjoints of [`DeepPolySaved::chain_backward`].
    lam: (Matrix, Matrix),
    ibp_c: Vector,
    ibp_r: Vector,
    /// `x₀` with its generators recomputed, after [`DeepPolySaved::release_recomputable`].
    first_x: Zonotope,
    /// The signs of the chains' results, when the saved state still holds the results.
    signs: ResultSigns,
}

impl BackwardScratch {
    pub(super) fn new() -> BackwardScratch {
        let pair = || {
            (
                Matrix::zeros(0, 0),
                Vector::zeros(0),
                Matrix::zeros(0, 0),
                Vector::zeros(0),
            )
        };
        BackwardScratch {
            unclipped: ZonotopeAdjoint::zeros(0, 0),
            relax: Vec::new(),
            first: ZonotopeAdjoint::zeros(0, 0),
            bound_adj: Vec::new(),
            chain_adj: Vec::new(),
            own_adj: pair(),
            lam: (Matrix::zeros(0, 0), Matrix::zeros(0, 0)),
            ibp_c: Vector::zeros(0),
            ibp_r: Vector::zeros(0),
            first_x: Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0)),
            signs: ResultSigns::default(),
        }
    }
}

thread_local! {
    /// The buffers [`DeepPolySaved::backward`] reuses: a closed loop runs it once per step with
    /// the same shapes, and allocating its dozens of small adjoints every time cost more than
    /// its products. Per thread, so rayon workers never share.
    static BACKWARD_SCRATCH: std::cell::RefCell<BackwardScratch> =
        std::cell::RefCell::new(BackwardScratch::new());
}

/// A pair of chain adjoints shaped like `cu.a` (rows × m) in `out`'s buffers, for a caller that
/// overwrites every entry of the two matrices (the bias adjoints, which are accumulated, are
/// zeroed).
fn shape_pair(out: &mut ChainPairAdjoint, rows: usize, m: usize) {
    shape_matrix(&mut out.0, rows, m);
    zero_vector(&mut out.1, rows);
    shape_matrix(&mut out.2, rows, m);
    zero_vector(&mut out.3, rows);
}

/// `∂/∂A` of the concrete bounds of one layer: `±adj·sign(A)` on the rows back-substitution
/// chose, added into the chain results' adjoints `a_hi`, `a_lo` (rows × m, column-major), or,
/// when `fresh`, written as `0 ± x` (what adding to a zeroed buffer gives, bit for bit, signed
/// zeros included; the other rows 0). Every entry is updated once, so the order changes nothing.
#[allow(clippy::too_many_arguments)]
#[inline(always)]
fn bound_rows_adj(
    rows: usize,
    fresh: bool,
    ch_hi: &[bool],
    ch_lo: &[bool],
    hi_s: &[f64],
    lo_s: &[f64],
    sua: &[i8],
    sla: &[i8],
    a_hi: &mut [f64],
    a_lo: &mut [f64],
    m: usize,
) {
    if rows == 0 {
        return;
    }
    let (ch_hi, ch_lo) = (&ch_hi[..rows], &ch_lo[..rows]);
    let (hi_s, lo_s) = (&hi_s[..rows], &lo_s[..rows]);
    let cols = a_hi[..rows * m]
        .chunks_exact_mut(rows)
        .zip(a_lo[..rows * m].chunks_exact_mut(rows))
        .zip(sua[..rows * m].chunks_exact(rows))
        .zip(sla[..rows * m].chunks_exact(rows));
    if fresh {
        for (((h, l), su), sl) in cols {
            for i in 0..rows {
                h[i] = if ch_hi[i] {
                    0.0 + hi_s[i] * f64::from(su[i])
                } else {
                    0.0
                };
                l[i] = if ch_lo[i] {
                    0.0 - lo_s[i] * f64::from(sl[i])
                } else {
                    0.0
                };
            }
        }
    } else {
        for (((h, l), su), sl) in cols {
            for i in 0..rows {
                if ch_hi[i] {
                    h[i] += hi_s[i] * f64::from(su[i]);
                }
                if ch_lo[i] {
                    l[i] -= lo_s[i] * f64::from(sl[i]);
                }
            }
        }
    }
}

/// An empty pair (taken out of a buffer slot without allocating).
fn empty_pair() -> ChainPairAdjoint {
    (
        Matrix::zeros(0, 0),
        Vector::zeros(0),
        Matrix::zeros(0, 0),
        Vector::zeros(0),
    )
}

impl DeepPolySaved {
    /// Back-propagates a chain: `a_adj`, `bias_adj` are the adjoints of its result; `f` is
    /// `x₀` (with its generators). Returns the adjoint of the chain's starting coefficients,
    /// which lives in `lam.0`.
    #[allow(clippy::too_many_arguments)]
    fn chain_backward<'b>(
        &self,
        layers: &[Layer],
        f: &Zonotope,
        chain: &Chain,
        a_adj: &Matrix,
        bias_adj: &Vector,
        adj: &mut Adjoints,
        lam: &'b mut (Matrix, Matrix),
    ) -> &'b Matrix {
        // The row count as a literal for the common sizes (as in [`Net::chain_into`]).
        macro_rules! rows {
            ($rows:expr) => {
                self.chain_rows_backward($rows, layers, f, chain, a_adj, bias_adj, adj, lam)
            };
        }
        kernels::unrolled_for!(bias_adj.len(), rows)
    }

    /// [`DeepPolySaved::chain_backward`] for `rows = bias_adj.len()`.
    #[allow(clippy::too_many_arguments)]
    #[inline(always)]
    fn chain_rows_backward<'b>(
        &self,
        rows: usize,
        layers: &[Layer],
        f: &Zonotope,
        chain: &Chain,
        a_adj: &Matrix,
        bias_adj: &Vector,
        adj: &mut Adjoints,
        lam: &'b mut (Matrix, Matrix),
    ) -> &'b Matrix {
        let n0 = f.dims();
        let ba = bias_adj.as_slice();
        // `lam.0` holds the current coefficient adjoint, `lam.1` is where the next is built.
        let (cur, spare) = (&mut lam.0, &mut lam.1);
        // Final step: A = Λx G₀, bias += Λx c₀.
        let lx = &chain.lam_aff[0];
        zero_matrix(cur, rows, n0);
        let lxa = cur.as_mut_slice();
        kernels::gemm_nt_acc(rows, n0, a_adj.as_slice(), f.generators.as_slice(), lxa);
        kernels::gemm_nt_acc(rows, n0, ba, f.center.as_slice(), lxa);
        adj.first.ensure_columns(a_adj.ncols());
        kernels::gemm_tn_acc(
            rows,
            n0,
            lx.as_slice(),
            a_adj.as_slice(),
            &mut adj.first.generators.as_mut_slice()[..n0 * a_adj.ncols()],
        );
        kernels::gemm_tn_acc(rows, n0, lx.as_slice(), ba, adj.first.center.as_mut_slice());
        let mut j = 0;
        loop {
            // Activation step j (backward): Λx = Λ⁺ a_pos + Λ⁻ a_neg; bias += Λ⁺ b_pos + Λ⁻ b_neg.
            if let (Some(lam), Some(r), Some(ra)) =
                (&chain.lam_act[j], &self.relax[j], &mut adj.relax[j])
            {
                let lam_x_adj = &*cur;
                let p = lam.ncols();
                debug_assert_eq!(lam.nrows(), rows);
                // Every entry is written below (`la[e] = …`), so no zeroing pass.
                shape_matrix(spare, rows, p);
                let la = spare.as_mut_slice();
                let (ls, lxa) = (lam.as_slice(), lam_x_adj.as_slice());
                let ba = &ba[..rows];
                for c in 0..p {
                    // Column c's coefficients, and its four adjoint sums in locals (each sum
                    // adds the same terms in the same order as accumulating in place).
                    let (r_au, r_bu, r_al, r_bl) = (
                        r.a_u.as_slice()[c],
                        r.b_u.as_slice()[c],
                        r.a_l.as_slice()[c],
                        r.b_l.as_slice()[c],
                    );
                    let (mut s_au, mut s_bu, mut s_al, mut s_bl) = (
                        ra.a_u.as_slice()[c],
                        ra.b_u.as_slice()[c],
                        ra.a_l.as_slice()[c],
                        ra.b_l.as_slice()[c],
                    );
                    let col = c * rows..(c + 1) * rows;
                    let (lcol, xcol, ocol) = (&ls[col.clone()], &lxa[col.clone()], &mut la[col]);
                    for i in 0..rows {
                        let v = lcol[i];
                        let pos = v >= 0.0;
                        let use_upper = pos == chain.upper;
                        let (a, b) = if use_upper {
                            (r_au, r_bu)
                        } else {
                            (r_al, r_bl)
                        };
                        ocol[i] = xcol[i] * a + ba[i] * b;
                        if use_upper {
                            s_au += xcol[i] * v;
                            s_bu += ba[i] * v;
                        } else {
                            s_al += xcol[i] * v;
                            s_bl += ba[i] * v;
                        }
                    }
                    ra.a_u.as_mut_slice()[c] = s_au;
                    ra.b_u.as_mut_slice()[c] = s_bu;
                    ra.a_l.as_mut_slice()[c] = s_al;
                    ra.b_l.as_mut_slice()[c] = s_bl;
                }
                std::mem::swap(cur, spare);
            }
            // `cur` is now the adjoint of the coefficients over y_j.
            if j == chain.start {
                return &lam.0;
            }
            // Affine step j + 1: Λ_{j} = Λx_{j+1} W_{j+1}, bias += Λx_{j+1} b_{j+1}.
            let lx = chain.lam_aff[j + 1].as_slice();
            let w = &layers[j + 1].weight;
            let pj1 = w.nrows();
            let la = &mut adj.layer[j + 1];
            let lam_adj = cur.as_slice();
            kernels::gemm_tn_acc(rows, pj1, lx, lam_adj, la.weight.as_mut_slice());
            kernels::gemm_tn_acc(rows, pj1, lx, ba, la.bias.as_mut_slice());
            zero_matrix(spare, rows, pj1);
            let lxa = spare.as_mut_slice();
            kernels::gemm_nt_acc(rows, pj1, lam_adj, w.as_slice(), lxa);
            kernels::gemm_nt_acc(rows, pj1, ba, layers[j + 1].bias.as_slice(), lxa);
            std::mem::swap(cur, spare);
            j += 1;
        }
    }

    /// Backward of [`deeppoly`](super::deeppoly): accumulates `∂L/∂(input center, generators)` into `in_adj` (if
    /// given) and `∂L/∂(W_k, b_k)` into `layer_adj[k]`. Its intermediate adjoints live in
    /// buffers reused from call to call (per thread).
    pub fn backward(
        &self,
        layers: &[Layer],
        input: &Zonotope,
        out_adj: &ZonotopeAdjoint,
        in_adj: Option<&mut ZonotopeAdjoint>,
        layer_adj: &mut [LayerAdjoint],
    ) {
        BACKWARD_SCRATCH.with(|cell| match cell.try_borrow_mut() {
            Ok(mut scratch) => {
                self.backward_with(layers, input, out_adj, in_adj, layer_adj, &mut scratch)
            }
            // Only a re-entrant call (none today) would find the buffers taken.
            Err(_) => self.backward_with(
                layers,
                input,
                out_adj,
                in_adj,
                layer_adj,
                &mut BackwardScratch::new(),
            ),
        });
    }

    pub(super) fn backward_with(
        &self,
        layers: &[Layer],
        input: &Zonotope,
        out_adj: &ZonotopeAdjoint,
        in_adj: Option<&mut ZonotopeAdjoint>,
        layer_adj: &mut [LayerAdjoint],
        sc: &mut BackwardScratch,
    ) {
        let nl = layers.len();
        // `x₀` and the chains' results: saved, or recomputed after `release_recomputable`.
        let mut first_x = std::mem::replace(
            &mut sc.first_x,
            Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0)),
        );
        let mut own_signs = std::mem::take(&mut sc.signs);
        if self.released {
            self.recompute_first(layers, input, &mut first_x);
        } else {
            own_signs.fill(self);
        }
        let (first, signs) = if self.released {
            (&first_x, &self.signs)
        } else {
            (&self.first, &own_signs)
        };
        let m = first.num_generators();
        let out_adj = match &self.clip {
            Some((unclipped, s)) => {
                sc.unclipped.reset_like(unclipped);
                unclipped.elementwise_backward(s, out_adj, &mut sc.unclipped);
                &sc.unclipped
            }
            None => out_adj,
        };
        sc.relax.resize_with(nl, || None);
        for (ra, r) in sc.relax.iter_mut().zip(&self.relax) {
            match r {
                Some(r) => {
                    let n = r.a_l.len();
                    let ra = ra.get_or_insert_with(|| RelaxAdjoint {
                        a_l: Vector::zeros(0),
                        b_l: Vector::zeros(0),
                        a_u: Vector::zeros(0),
                        b_u: Vector::zeros(0),
                    });
                    zero_vector(&mut ra.a_l, n);
                    zero_vector(&mut ra.b_l, n);
                    zero_vector(&mut ra.a_u, n);
                    zero_vector(&mut ra.b_u, n);
                }
                None => *ra = None,
            }
        }
        sc.first.reset_like(first);
        let mut adj = Adjoints {
            relax: &mut sc.relax,
            first: &mut sc.first,
            layer: layer_adj,
        };
        // Adjoints of every layer's concrete (lower, upper) bounds.
        let bound_adj = &mut sc.bound_adj;
        bound_adj.resize_with(nl, || (Vector::zeros(0), Vector::zeros(0)));
        for (ba, b) in bound_adj.iter_mut().zip(&self.bounds) {
            zero_vector(&mut ba.0, b.dims());
            zero_vector(&mut ba.1, b.dims());
        }
        // Adjoints of the chain results of layer k ≥ 1 (upper A, upper bias, lower A, lower bias).
        let chain_adj = &mut sc.chain_adj;
        chain_adj.resize_with(self.chains.len(), empty_pair);
        // Their matrices are overwritten: by the output's adjoint (the output chains of
        // `Output::LayerChains`, whose bound step then accumulates onto it), else by the bound
        // step of their layer (`fresh` below).
        for (ca, (cu, _)) in chain_adj.iter_mut().zip(&self.chains) {
            shape_pair(ca, cu.bias.len(), m);
        }
        // Output: center = ½(b_U + b_L), mid = ½(A_U + A_L), r = ½(Σ|A_U − A_L| + b_U − b_L).
        // Assigns every entry of `out`.
        let output_chain_adj = |p: usize, out: &mut ChainPairAdjoint| {
            shape_pair(out, p, m);
            let (au, bu, al, bl) = out;
            let og = out_adj.generators.as_slice();
            let diff_sign = signs.output.as_slice();
            let (aus, als) = (au.as_mut_slice(), al.as_mut_slice());
            // The radius adjoints `og[(m + i)·p + i]` (on the stack for a few rows).
            let mut r_stack = [0.0f64; 16];
            let mut r_heap = Vec::new();
            let r_adj: &mut [f64] = if p <= r_stack.len() {
                &mut r_stack[..p]
            } else {
                r_heap.resize(p, 0.0);
                &mut r_heap
            };
            for i in 0..p {
                r_adj[i] = og[(m + i) * p + i];
                bu[i] = 0.5 * (out_adj.center[i] + r_adj[i]);
                bl[i] = 0.5 * (out_adj.center[i] - r_adj[i]);
            }
            // Column-major p × m, column by column (each entry is computed on its own, so the
            // order of the entries changes no value).
            if p > 0 {
                let cols = og[..p * m]
                    .chunks_exact(p)
                    .zip(diff_sign[..p * m].chunks_exact(p))
                    .zip(aus[..p * m].chunks_exact_mut(p))
                    .zip(als[..p * m].chunks_exact_mut(p));
                for (((oc, sc), uc), lc) in cols {
                    for i in 0..p {
                        let g = 0.5 * oc[i];
                        let s = 0.5 * r_adj[i] * f64::from(sc[i]);
                        uc[i] = g + s;
                        lc[i] = g - s;
                    }
                }
            }
        };
        match &self.output {
            Output::Exact => {
                Zonotope::add_backward(out_adj, adj.first);
            }
            Output::LayerChains => {
                output_chain_adj(self.chains[nl - 2].0.bias.len(), &mut chain_adj[nl - 2]);
            }
            Output::OwnChains => {
                let (cu, cl) = &*self.own;
                let oa = &mut sc.own_adj;
                output_chain_adj(cu.bias.len(), oa);
                self.chain_backward(layers, first, cu, &oa.0, &oa.1, &mut adj, &mut sc.lam);
                self.chain_backward(layers, first, cl, &oa.2, &oa.3, &mut adj, &mut sc.lam);
            }
        }
        for k in (0..nl).rev() {
            // Relaxation k → its bounds (l, u).
            if let (Some(r), Some(ra)) = (&self.relax[k], &adj.relax[k]) {
                for (i, (lo_line, hi_line)) in r.lines.iter().enumerate() {
                    let e = &r.ends[i];
                    let dl = lo_line.intercept_d(e);
                    let du = hi_line.intercept_d(e);
                    for q in 0..2 {
                        let v = ra.a_l[i] * lo_line.ds[q]
                            + ra.b_l[i] * dl[q]
                            + ra.a_u[i] * hi_line.ds[q]
                            + ra.b_u[i] * du[q];
                        if q == 0 {
                            bound_adj[k].0[i] += v;
                        } else {
                            bound_adj[k].1[i] += v;
                        }
                    }
                }
            }
            let (lo_adj, hi_adj) =
                std::mem::replace(&mut bound_adj[k], (Vector::zeros(0), Vector::zeros(0)));
            if k == 0 {
                first.concretize_backward(lo_adj.as_slice(), hi_adj.as_slice(), adj.first);
                bound_adj[k] = (lo_adj, hi_adj);
                break;
            }
            // Bounds of layer k: back-substitution or IBP, whichever was chosen.
            let (ch_lo, ch_hi) = &self.chosen[k];
            let (cu, cl) = &self.chains[k - 1];
            let ca = &mut chain_adj[k - 1];
            let rows = lo_adj.len();
            zero_vector(&mut sc.ibp_c, rows);
            zero_vector(&mut sc.ibp_r, rows);
            let (ibp_c, ibp_r) = (&mut sc.ibp_c, &mut sc.ibp_r);
            for i in 0..rows {
                if ch_hi[i] {
                    ca.1[i] += hi_adj[i];
                } else {
                    ibp_c[i] += hi_adj[i];
                    ibp_r[i] += hi_adj[i];
                }
                if ch_lo[i] {
                    ca.3[i] += lo_adj[i];
                } else {
                    ibp_c[i] += lo_adj[i];
                    ibp_r[i] -= lo_adj[i];
                }
            }
            // `∂/∂A` of the concrete bounds, `±adj·sign(A)` on the rows back-substitution chose
            // (column by column; every entry is updated once, so the order changes nothing).
            let (sua, sla) = (&signs.chains[k - 1].0, &signs.chains[k - 1].1);
            let (a_hi, a_lo) = (ca.0.as_mut_slice(), ca.2.as_mut_slice());
            let (hi_s, lo_s) = (hi_adj.as_slice(), lo_adj.as_slice());
            let fresh = !(matches!(self.output, Output::LayerChains) && k == nl - 1);
            // `rows` as a literal for the common sizes: the helper is inlined into each arm, so
            // its inner loop is unrolled for that row count (the same operations).
            macro_rules! update {
                ($rows:expr) => {
                    bound_rows_adj(
                        $rows, fresh, ch_hi, ch_lo, hi_s, lo_s, sua, sla, a_hi, a_lo, m,
                    )
                };
            }
            kernels::unrolled_for!(rows, update);
            bound_adj[k] = (lo_adj, hi_adj);
            if let Some(ib) = &self.ibp[k] {
                if ibp_c.iter().chain(ibp_r.iter()).any(|v| *v != 0.0) {
                    let w = &layers[k].weight;
                    let la = &mut adj.layer[k];
                    la.bias += &*ibp_c;
                    la.weight.ger(1.0, ibp_c, &ib.mid, 1.0);
                    for i in 0..w.nrows() {
                        for j in 0..w.ncols() {
                            la.weight[(i, j)] += ibp_r[i] * sign(w[(i, j)]) * ib.rad[j];
                        }
                    }
                    let mid_adj = w.transpose() * &*ibp_c;
                    let rad_adj = w.abs().transpose() * &*ibp_r;
                    let prev = self.relax[k - 1].as_ref();
                    for j in 0..w.ncols() {
                        let ylo_adj = 0.5 * (mid_adj[j] - rad_adj[j]);
                        let yhi_adj = 0.5 * (mid_adj[j] + rad_adj[j]);
                        let (dl, du) =
                            prev.map_or((1.0, 1.0), |r| (r.ends[j].d[0], r.ends[j].d[1]));
                        bound_adj[k - 1].0[j] += ylo_adj * dl;
                        bound_adj[k - 1].1[j] += yhi_adj * du;
                    }
                }
            }
            let (au, bu, al, bl) = std::mem::replace(&mut chain_adj[k - 1], empty_pair());
            // The chain started from Λ = W_k, bias = b_k. (The lower chain's backward reaches
            // layers below k only, so adding the upper one's part first changes no sum.)
            let lam_u = self.chain_backward(layers, first, cu, &au, &bu, &mut adj, &mut sc.lam);
            adj.layer[k].weight += lam_u;
            let lam_l = self.chain_backward(layers, first, cl, &al, &bl, &mut adj, &mut sc.lam);
            let la = &mut adj.layer[k];
            la.weight += lam_l;
            la.bias += &bu;
            la.bias += &bl;
            chain_adj[k - 1] = (au, bu, al, bl);
        }
        input.affine_map_backward(
            &layers[0].weight,
            adj.first,
            in_adj,
            Some(&mut adj.layer[0].weight),
            Some(&mut adj.layer[0].bias),
        );
        sc.first_x = first_x;
        sc.signs = own_signs;
    }

    /// Recomputes `x₀` after [`DeepPolySaved::release_recomputable`] into `first_x`: its
    /// center and rounding term are kept; its generators are `W₁ G`, the product of
    /// [`Zonotope::affine_sum_into`] (zeroed, then `gemm_acc`; here [`kernels::gemm_set`],
    /// which gives the same values), so the same values bit for bit as the forward's.
    fn recompute_first(&self, layers: &[Layer], input: &Zonotope, first_x: &mut Zonotope) {
        let w = &layers[0].weight;
        let (p, n) = w.shape();
        let m = input.num_generators();
        copy_vector(&mut first_x.center, self.first.center.as_slice());
        copy_vector(&mut first_x.rounding, self.first.rounding.as_slice());
        shape_matrix(&mut first_x.generators, p, m);
        if p > 0 {
            // Overwrites every entry (0 when n = 0): the zeroed buffer plus `gemm_acc` of
            // `affine_sum_into`, bit for bit.
            kernels::gemm_set(
                p,
                n,
                w.as_slice(),
                input.generators.as_slice(),
                first_x.generators.as_mut_slice(),
            );
        }
    }
}
