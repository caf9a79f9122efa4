//! Girard order reduction (CORA `reduceGirard`, algorithms.md §2).
//!
//! A zonotope with n rows and m > n·ρ generators keeps the `n(ρ − 1)` generators that are
//! farthest from axis-aligned (largest `h_j = ‖g_j‖₁ − ‖g_j‖∞`) and boxes the rest into
//! `diag(Σ_{boxed} |g_j|)`, which becomes n **fresh** symbols: the result has exactly `n·ρ`
//! columns, `[G_kept (in their original order), diag(d)]`. The [`Reduction`] records the column
//! map, so other objects over the same symbols (an adjoint, a stacked action) can be aligned.
//! Ties in `h` are broken by column index, so the choice is deterministic.
//!
//! Gradient: the choice of columns is piecewise constant and is held fixed; kept columns pass
//! their adjoint through, and a boxed entry `G_rj` gets `adj(d_r)·sign(G_rj)`.

use super::rounding::inflate;
use super::zonotope::{sign, Zonotope, ZonotopeAdjoint};
use crate::linalg::Matrix;

/// The column map of one reduction.
#[derive(Debug, Clone, PartialEq)]
pub struct Reduction {
    /// Output column `i < kept.len()` is input column `kept[i]` (ascending).
    pub kept: Vec<usize>,
    /// Input columns folded into the diagonal box (empty: the reduction was the identity).
    pub boxed: Vec<usize>,
    /// Columns of the input.
    pub input_columns: usize,
}

impl Reduction {
    /// Whether the reduction left the zonotope unchanged.
    pub fn is_identity(&self) -> bool {
        self.boxed.is_empty()
    }

    /// Number of output columns.
    pub fn output_columns(&self, dims: usize) -> usize {
        if self.is_identity() {
            self.input_columns
        } else {
            self.kept.len() + dims
        }
    }

    /// Backward: accumulates the input adjoint from the output adjoint (`input` is the
    /// zonotope that was reduced).
    pub fn backward(
        &self,
        input: &Zonotope,
        out_adj: &ZonotopeAdjoint,
        in_adj: &mut ZonotopeAdjoint,
    ) {
        let n = input.dims();
        in_adj.ensure_columns(self.input_columns);
        in_adj.center += &out_adj.center;
        for (i, &j) in self.kept.iter().enumerate() {
            for r in 0..n {
                in_adj.generators[(r, j)] += out_adj.generators[(r, i)];
            }
        }
        let k = self.kept.len();
        for &j in &self.boxed {
            for r in 0..n {
                in_adj.generators[(r, j)] +=
                    out_adj.generators[(r, k + r)] * sign(input.generators[(r, j)]);
            }
        }
    }
}

impl Zonotope {
    /// Girard reduction to at most `n·order` generators (`order ≥ 1`); the identity when the
    /// zonotope already has that few.
    pub fn reduce_girard(&self, order: usize) -> (Zonotope, Reduction) {
        let (n, m) = self.generators.shape();
        let order = order.max(1);
        if m <= n * order {
            return (
                self.clone(),
                Reduction {
                    kept: (0..m).collect(),
                    boxed: Vec::new(),
                    input_columns: m,
                },
            );
        }
        let keep_count = n * (order - 1);
        let mut h: Vec<(f64, usize)> = (0..m)
            .map(|j| {
                let col = self.generators.column(j);
                let l1: f64 = col.iter().map(|x| x.abs()).sum();
                let linf = col.iter().fold(0.0f64, |a, x| a.max(x.abs()));
                (l1 - linf, j)
            })
            .collect();
        // Largest h first; ties by column index.
        h.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
        let mut kept: Vec<usize> = h[..keep_count].iter().map(|x| x.1).collect();
        let mut boxed: Vec<usize> = h[keep_count..].iter().map(|x| x.1).collect();
        kept.sort_unstable();
        boxed.sort_unstable();
        let mut g = Matrix::zeros(n, keep_count + n);
        for (i, &j) in kept.iter().enumerate() {
            g.set_column(i, &self.generators.column(j));
        }
        for r in 0..n {
            let d: f64 = boxed.iter().map(|&j| self.generators[(r, j)].abs()).sum();
            g[(r, keep_count + r)] = inflate(d, boxed.len());
        }
        (
            Zonotope {
                center: self.center.clone(),
                generators: g,
                rounding: self.rounding.clone(),
            },
            Reduction {
                kept,
                boxed,
                input_columns: m,
            },
        )
    }
}
