//! Back-substitution: a chain of coefficient matrices from a layer's expression down to the
//! state's noise symbols `ε` (upper line where the running coefficient is ≥ 0, lower line where
//! it is < 0, and the other way round for a lower bound), with a per-row slack for the f64 error
//! of every step.

use super::{reclaim, Chain, Relaxation};
use crate::absint::kernels;
use crate::absint::network::Layer;
use crate::absint::rounding::{down, gamma, inflate, up, ETA, UNIT_ROUNDOFF};
use crate::absint::zonotope::{
    copy_matrix, copy_vector, shape_matrix, zero_vector, Scratch, Zonotope,
};
use crate::linalg::{Matrix, Vector};

impl Chain {
    /// A chain with no steps yet (the buffers for [`Net::chain_into`]).
    pub(super) fn empty() -> Chain {
        Chain {
            upper: true,
            start: 0,
            lam_act: Vec::new(),
            lam_aff: Vec::new(),
            a: Matrix::zeros(0, 0),
            bias: Vector::zeros(0),
            slack: Vector::zeros(0),
        }
    }

    /// Row `i`'s sound bias: `bias ± slack`.
    pub(super) fn sound_bias(&self, i: usize) -> f64 {
        if self.upper {
            up(self.bias[i] + self.slack[i])
        } else {
            down(self.bias[i] - self.slack[i])
        }
    }

    /// The concrete bound `max/min over ε` of each row, rounded outward, into `out`.
    pub(super) fn concrete_into(&self, out: &mut Vec<f64>) {
        let (rows, m) = self.a.shape();
        out.clear();
        out.resize(rows, 0.0);
        kernels::abs_row_sums_acc(rows, self.a.as_slice(), out);
        for (i, o) in out.iter_mut().enumerate() {
            let b = self.sound_bias(i);
            let s = inflate(*o, m);
            *o = if self.upper { up(b + s) } else { down(b - s) };
        }
    }
}

/// The result `A = Λx G₀` of a chain's final step (over `x₀ = c₀ + G₀ε + δ₀`), into `out`
/// (overwritten: [`kernels::gemm_set`], the values of zeroing and accumulating).
fn chain_result_into(lam_x: &Matrix, first: &Zonotope, out: &mut Matrix) {
    let (rows, p) = lam_x.shape();
    let m = first.num_generators();
    shape_matrix(out, rows, m);
    kernels::gemm_set(
        rows,
        p,
        lam_x.as_slice(),
        first.generators.as_slice(),
        out.as_mut_slice(),
    );
}

pub(super) struct Net<'a> {
    pub(super) layers: &'a [Layer],
    pub(super) first: &'a Zonotope,
    pub(super) first_abs_rows: &'a Vector,
    pub(super) relax: &'a [Option<Relaxation>],
    /// Magnitude bounds of every pre-activation and post-activation.
    pub(super) pre_mag: &'a [Vector],
    pub(super) post_mag: &'a [Vector],
}

impl Net<'_> {
    /// Back-substitutes `lam·y_start + bias` down to `ε` (upper bound if `upper`).
    ///
    /// Slack per step (the f64 error of the step, as a bound on the error of the inequality it
    /// asserts): an activation step's coefficients are single products, off by `u·|Λx|` times the
    /// magnitude of the variable; an affine step `Λx W` is off by `γ_p (|Λx||W|)` times the
    /// magnitudes of the previous layer's outputs; the bias sums by `γ` of their absolute terms.
    pub(super) fn chain_into(
        &self,
        start: usize,
        lam0: &Matrix,
        bias0: &[f64],
        upper: bool,
        c: &mut Chain,
    ) {
        // The row count as a literal for the common sizes: the body is inlined into each arm,
        // so its loops over the rows are unrolled for that count (the same operations).
        macro_rules! rows {
            ($rows:expr) => {
                self.chain_rows_into($rows, start, lam0, bias0, upper, c)
            };
        }
        kernels::unrolled_for!(lam0.nrows(), rows)
    }

    /// [`Net::chain_into`] for `rows = lam0.nrows()`.
    #[inline(always)]
    fn chain_rows_into(
        &self,
        rows: usize,
        start: usize,
        lam0: &Matrix,
        bias0: &[f64],
        upper: bool,
        c: &mut Chain,
    ) {
        c.upper = upper;
        c.start = start;
        c.lam_act.resize_with(start + 1, || None);
        c.lam_aff.resize_with(start + 1, || Matrix::zeros(0, 0));
        copy_vector(&mut c.bias, bias0);
        zero_vector(&mut c.slack, rows);
        // `Λ` over `y_j` lives in `lam_act[j]` for a nonlinear layer j, else directly in
        // `lam_aff[j]` (the activation step is then the identity).
        {
            let slot = if self.relax[start].is_some() {
                c.lam_act[start].get_or_insert_with(|| Matrix::zeros(0, 0))
            } else {
                c.lam_act[start] = None;
                &mut c.lam_aff[start]
            };
            copy_matrix(slot, lam0);
        }
        for j in (0..=start).rev() {
            // Activation step over y_j → x_j.
            if let Some(r) = &self.relax[j] {
                let lam = c.lam_act[j]
                    .as_ref()
                    .expect("a nonlinear layer's coefficients are in lam_act");
                let p = lam.ncols();
                let lx = &mut c.lam_aff[j];
                // Every entry is written below (`ocol[i] = x`), so no zeroing pass.
                shape_matrix(lx, rows, p);
                let (bs, ss) = (c.bias.as_mut_slice(), c.slack.as_mut_slice());
                let ls = lam.as_slice();
                let lxs = lx.as_mut_slice();
                for col_index in 0..p {
                    let (a_pos, b_pos, a_neg, b_neg) = if upper {
                        (
                            r.a_u[col_index],
                            r.b_u[col_index],
                            r.a_l[col_index],
                            r.b_l[col_index],
                        )
                    } else {
                        (
                            r.a_l[col_index],
                            r.b_l[col_index],
                            r.a_u[col_index],
                            r.b_u[col_index],
                        )
                    };
                    let mag = self.pre_mag[j][col_index];
                    let col = &ls[col_index * rows..(col_index + 1) * rows];
                    let ocol = &mut lxs[col_index * rows..(col_index + 1) * rows];
                    for i in 0..rows {
                        let v = col[i];
                        let (a, b) = if v >= 0.0 {
                            (a_pos, b_pos)
                        } else {
                            (a_neg, b_neg)
                        };
                        let x = v * a;
                        ocol[i] = x;
                        let prod = v * b;
                        bs[i] += prod;
                        ss[i] += UNIT_ROUNDOFF * (x.abs() * mag + 2.0 * prod.abs() + bs[i].abs());
                    }
                }
            }
            let (lower_aff, upper_aff) = c.lam_aff.split_at_mut(j);
            let lam_x = &upper_aff[0];
            let p = lam_x.ncols();
            let lxs = lam_x.as_slice();
            if j == 0 {
                // Final step over x₀ = c₀ + G₀ε + δ₀.
                let f = self.first;
                let m = f.num_generators();
                reclaim(&mut c.a);
                chain_result_into(lam_x, f, &mut c.a);
                let g = gamma(p + 2);
                let tiny = (p * (m + 2)) as f64 * ETA;
                let (bs, ss) = (c.bias.as_mut_slice(), c.slack.as_mut_slice());
                let mut abs_s = Scratch::new(rows);
                let mut prop_s = Scratch::new(rows);
                let (abs, prop) = (abs_s.get(), prop_s.get());
                for k in 0..p {
                    let col = &lxs[k * rows..(k + 1) * rows];
                    let (ck, mk, ek) = (
                        f.center[k],
                        self.first_abs_rows[k] + f.center[k].abs(),
                        f.rounding[k],
                    );
                    for i in 0..rows {
                        let w = col[i];
                        bs[i] += w * ck;
                        abs[i] += w.abs() * mk;
                        prop[i] += w.abs() * ek;
                    }
                }
                for i in 0..rows {
                    ss[i] += g * (abs[i] + bs[i].abs()) + prop[i] + tiny;
                }
                for v in ss.iter_mut() {
                    *v = inflate(*v, 8 * (start + 2) + m);
                }
                return;
            }
            // Affine step over x_j = W_j y_{j−1} + b_j.
            let layer = &self.layers[j];
            let nj = layer.weight.ncols();
            let next = if self.relax[j - 1].is_some() {
                c.lam_act[j - 1].get_or_insert_with(|| Matrix::zeros(0, 0))
            } else {
                c.lam_act[j - 1] = None;
                &mut lower_aff[j - 1]
            };
            // `gemm_set`: the values of zeroing `next` and accumulating (`gemm_acc`), bit for bit.
            shape_matrix(next, rows, nj);
            kernels::gemm_set(rows, p, lxs, layer.weight.as_slice(), next.as_mut_slice());
            let mag = &self.post_mag[j - 1].as_slice()[..nj];
            let ws = layer.weight.as_slice();
            // `g`: the step's own products; `gc`: the concrete f64 pre-activation
            // `x_j = fl(W_j y + b_j)` (a dot product of nj + 1 terms) is off from the exact one
            // by γ_{nj+1}(Σ_l |W_kl|·mag_l + |b_k|), which its coefficient carries into the bound.
            let g = gamma(p + 2) + gamma(nj + 1);
            let tiny = (p * (2 * nj + 3)) as f64 * ETA;
            let (bs, ss) = (c.bias.as_mut_slice(), c.slack.as_mut_slice());
            for k in 0..p {
                // Σ_l |W_kl|·mag_l and |b_k|, shared by every row.
                let wm: f64 = (0..nj).map(|l| ws[l * p + k].abs() * mag[l]).sum::<f64>()
                    + layer.bias[k].abs();
                let bk = layer.bias[k];
                let col = &lxs[k * rows..(k + 1) * rows];
                for i in 0..rows {
                    bs[i] += col[i] * bk;
                    ss[i] += g * col[i].abs() * wm;
                }
            }
            for i in 0..rows {
                ss[i] += g * bs[i].abs() + tiny;
            }
        }
    }
}
