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

use super::kernels;
use super::rounding::inflate;
use super::zonotope::{
    copy_matrix, copy_vector, shape_matrix, sign, Scratch, Zonotope, ZonotopeAdjoint,
};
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
        // Column-major n-row matrices: entry (r, j) at j·n + r.
        let (ig, og) = (
            in_adj.generators.as_mut_slice(),
            out_adj.generators.as_slice(),
        );
        let g = input.generators.as_slice();
        for (i, &j) in self.kept.iter().enumerate() {
            for r in 0..n {
                ig[j * n + r] += og[i * n + r];
            }
        }
        let k = self.kept.len();
        for &j in &self.boxed {
            for r in 0..n {
                ig[j * n + r] += og[(k + r) * n + r] * sign(g[j * n + r]);
            }
        }
    }

    /// `sign(G_rj)` of every boxed column `j` of `input` (n per column, in the order of
    /// [`Reduction::boxed`]) into `out`, one byte each (`f64::from` of a byte is exactly
    /// `sign`): all that [`Reduction::backward`] reads of the input, so a tape can keep these
    /// few bytes instead of the whole unreduced zonotope.
    pub fn boxed_signs_into(&self, input: &Zonotope, out: &mut Vec<i8>) {
        let n = input.dims();
        let g = input.generators.as_slice();
        out.clear();
        out.resize(self.boxed.len() * n, 0);
        for (&j, signs) in self.boxed.iter().zip(out.chunks_exact_mut(n.max(1))) {
            kernels::sign_bytes(&g[j * n..(j + 1) * n], signs);
        }
    }

    /// Sets `in_adj` to the adjoint of a reduced zonotope (n rows, `input_columns` columns)
    /// from the output adjoint, the reduction's `boxed` columns and their signs
    /// ([`Reduction::boxed_signs_into`]): the values of [`Reduction::backward`] into a zero
    /// adjoint, bit for bit (every input column is kept or boxed, so each entry is written once,
    /// as `0 + x` like an addition to a zeroed entry), without zeroing `in_adj` first. The kept
    /// columns are not passed: they are the other columns in ascending order, so a tape keeps
    /// only the few boxed ones.
    pub fn backward_from_boxed(
        n: usize,
        input_columns: usize,
        boxed: &[usize],
        boxed_signs: &[i8],
        out_adj: &ZonotopeAdjoint,
        in_adj: &mut ZonotopeAdjoint,
    ) {
        debug_assert!(boxed.windows(2).all(|w| w[0] < w[1]));
        // An index past the input would be read as a kept column, silently wrong.
        debug_assert!(boxed.last().is_none_or(|&b| b < input_columns));
        debug_assert_eq!(boxed_signs.len(), boxed.len() * n);
        if in_adj.center.len() != n {
            in_adj.center = crate::linalg::Vector::zeros(n);
        }
        for (c, &o) in in_adj.center.iter_mut().zip(out_adj.center.iter()) {
            *c = 0.0 + o;
        }
        shape_matrix(&mut in_adj.generators, n, input_columns);
        let (ig, og) = (
            in_adj.generators.as_mut_slice(),
            out_adj.generators.as_slice(),
        );
        let k = input_columns - boxed.len();
        // Column slices of length n (one bounds check per column, not per entry). `kept`
        // counts the kept columns so far (the output column of the next kept one), `b` the
        // boxed ones.
        let (mut kept, mut b) = (0, 0);
        for (j, dst) in ig
            .chunks_exact_mut(n.max(1))
            .take(input_columns)
            .enumerate()
        {
            if b < boxed.len() && boxed[b] == j {
                let signs = &boxed_signs[b * n..(b + 1) * n];
                for (r, (d, &s)) in dst.iter_mut().zip(signs).enumerate() {
                    *d = 0.0 + og[(k + r) * n + r] * f64::from(s);
                }
                b += 1;
            } else {
                for (d, &o) in dst.iter_mut().zip(&og[kept * n..(kept + 1) * n]) {
                    *d = 0.0 + o;
                }
                kept += 1;
            }
        }
    }
}

/// Up to this many boxed columns, [`Zonotope::reduce_girard_into`] finds them with a small
/// sorted buffer instead of a selection over all columns.
const FEW_BOXED: usize = 16;

/// Girard's order of `(h, column)` pairs: larger `h` first by [`f64::total_cmp`], ties by the
/// smaller column index (a total order, so the choice of boxed columns is deterministic).
fn girard_order(a: &(f64, usize), b: &(f64, usize)) -> std::cmp::Ordering {
    b.0.total_cmp(&a.0).then(a.1.cmp(&b.1))
}

/// The position of column `j` with score `h` in [`girard_order`] as one integer: two ranks
/// compare as their pairs do. `total_cmp` is defined as the integer order of the key below, so
/// this is the same order exactly (NaN and signed zeros included); comparing one `u128` took
/// fewer instructions than the two-step comparison (callgrind).
#[inline]
fn rank(h: f64, j: usize) -> u128 {
    let bits = h.to_bits() as i64;
    // `f64::total_cmp`'s key, then as an unsigned number in the same order.
    let key = bits ^ ((((bits >> 63) as u64) >> 1) as i64);
    let ascending = (key as u64) ^ (1 << 63);
    (u128::from(!ascending) << 64) | j as u128
}

/// The column index of a [`rank`].
#[inline]
fn rank_column(rank: u128) -> usize {
    // The low 64 bits hold the index, which came from a usize.
    (rank as u64) as usize
}

/// The column scores of one reduction: the `(h_j, j)` pairs (which the selection reorders)
/// and the scores `h_j` in column order.
struct Scores {
    pairs: Vec<(f64, usize)>,
    by_column: Vec<f64>,
}

thread_local! {
    /// The scores of [`Zonotope::reduce_girard_into`], reused from call to call.
    static SCORES: std::cell::RefCell<Scores> = const {
        std::cell::RefCell::new(Scores {
            pairs: Vec::new(),
            by_column: Vec::new(),
        })
    };
}

impl Reduction {
    /// An identity reduction of no columns (a buffer for [`Zonotope::reduce_girard_into`]).
    pub fn empty() -> Reduction {
        Reduction {
            kept: Vec::new(),
            boxed: Vec::new(),
            input_columns: 0,
        }
    }
}

impl Zonotope {
    /// Girard reduction to at most `n·order` generators (`order ≥ 1`); the identity when the
    /// zonotope already has that few (also when `n·order` exceeds `usize`: no zonotope has that
    /// many generators).
    pub fn reduce_girard(&self, order: usize) -> (Zonotope, Reduction) {
        let mut out = Zonotope::new(crate::linalg::Vector::zeros(0), Matrix::zeros(0, 0));
        let mut reduction = Reduction::empty();
        self.reduce_girard_into(order, &mut out, &mut reduction);
        (out, reduction)
    }

    /// [`Zonotope::reduce_girard`] into existing buffers (`out`, `reduction`), which keep their
    /// allocations; the same result bit for bit.
    ///
    /// The kept columns are the `n(ρ − 1)` first in the order "larger `h` first, then smaller
    /// index": one selection finds the last of them (the pivot), and a pass in column order
    /// then sorts every column into kept or boxed by comparing it with the pivot, which yields
    /// both lists already ascending (no sort). When at most `FEW_BOXED` columns are boxed, a
    /// small sorted buffer of the last columns of the order finds them instead (the same
    /// partition: the order is total).
    pub fn reduce_girard_into(&self, order: usize, out: &mut Zonotope, reduction: &mut Reduction) {
        let (n, m) = self.generators.shape();
        let order = order.max(1);
        reduction.input_columns = m;
        reduction.kept.clear();
        reduction.boxed.clear();
        copy_vector(&mut out.center, self.center.as_slice());
        copy_vector(&mut out.rounding, self.rounding.as_slice());
        if m <= n.saturating_mul(order) {
            copy_matrix(&mut out.generators, &self.generators);
            reduction.kept.extend(0..m);
            return;
        }
        let keep_count = n * (order - 1);
        let gs = self.generators.as_slice();
        let h = |col: &[f64]| {
            let (l1, linf) = col.iter().fold((0.0f64, 0.0f64), |(s, mx), x| {
                (s + x.abs(), mx.max(x.abs()))
            });
            l1 - linf
        };
        SCORES.with(|cell| {
            let Scores {
                pairs: scores,
                by_column,
            } = &mut *cell.borrow_mut();
            by_column.clear();
            by_column.extend(gs.chunks_exact(n).map(h));
            if keep_count == 0 {
                reduction.boxed.extend(0..m);
                return;
            }
            let box_count = m - keep_count;
            if box_count <= FEW_BOXED {
                // Few columns are boxed (the usual case: a step adds a few symbols over the
                // cap): find the `box_count` last columns of the order with a small sorted
                // buffer, one comparison per column for most columns. The order is total (ties
                // broken by index), so this is the same partition as the selection below.
                // Ranks in the order (one integer comparison each, see `rank`).
                let mut last = [0u128; FEW_BOXED];
                let mut len = 0;
                for (j, &hj) in by_column.iter().enumerate() {
                    let e = rank(hj, j);
                    if len == box_count {
                        // `last[0]` is the earliest of the buffer; `e` replaces it if later.
                        if e <= last[0] {
                            continue;
                        }
                        last.copy_within(1..len, 0);
                        len -= 1;
                    }
                    // Insert `e`, keeping `last[..len]` ascending in the order.
                    let at = last[..len].iter().position(|&x| e < x).unwrap_or(len);
                    last.copy_within(at..len, at + 1);
                    last[at] = e;
                    len += 1;
                }
                let mut boxed_columns = [0usize; FEW_BOXED];
                for (b, &x) in boxed_columns.iter_mut().zip(&last[..len]) {
                    *b = rank_column(x);
                }
                let boxed_columns = &mut boxed_columns[..len];
                boxed_columns.sort_unstable();
                let mut next = 0;
                for j in 0..m {
                    if next < len && boxed_columns[next] == j {
                        reduction.boxed.push(j);
                        next += 1;
                    } else {
                        reduction.kept.push(j);
                    }
                }
                return;
            }
            scores.clear();
            scores.extend(by_column.iter().enumerate().map(|(j, &hj)| (hj, j)));
            let pivot = *scores
                .select_nth_unstable_by(keep_count - 1, girard_order)
                .1;
            // `select_nth_unstable_by` moved the pairs; go through the columns in order.
            for (j, &hj) in by_column.iter().enumerate() {
                if girard_order(&(hj, j), &pivot) != std::cmp::Ordering::Greater {
                    reduction.kept.push(j);
                } else {
                    reduction.boxed.push(j);
                }
            }
        });
        let kept = &reduction.kept;
        let boxed = &reduction.boxed;
        debug_assert_eq!(kept.len(), keep_count);
        // Every entry is written below: the kept columns copied, the diagonal block zeroed and
        // its diagonal set (no pass zeroing the whole matrix first).
        shape_matrix(&mut out.generators, n, keep_count + n);
        let g = out.generators.as_mut_slice();
        for (i, &j) in kept.iter().enumerate() {
            g[i * n..(i + 1) * n].copy_from_slice(&gs[j * n..(j + 1) * n]);
        }
        g[keep_count * n..].fill(0.0);
        let mut d_scratch = Scratch::new(n);
        let d = d_scratch.get();
        for &j in boxed {
            for (dr, x) in d.iter_mut().zip(&gs[j * n..(j + 1) * n]) {
                *dr += x.abs();
            }
        }
        for (r, dr) in d.iter().enumerate() {
            g[(keep_count + r) * n + r] = inflate(*dr, boxed.len());
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::absint::testutil::*;
    use crate::linalg::Vector;
    use rand::Rng;

    #[test]
    fn ranks_compare_as_the_girard_order_of_score_and_column() {
        // `rank` must order (h, j) exactly as "larger h first by total_cmp, then smaller j",
        // for special values and ties too.
        let mut r = rng(24);
        let special = [
            0.0,
            -0.0,
            1.0,
            -1.0,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            -f64::NAN,
            f64::MIN_POSITIVE,
            5e-324,
            f64::MAX,
        ];
        let pick = |r: &mut rand_chacha::ChaCha8Rng| {
            if r.gen_bool(0.5) {
                special[r.gen_range(0..special.len())]
            } else {
                r.gen_range(-3.0..3.0)
            }
        };
        for _ in 0..20_000 {
            let (a, b) = (
                (pick(&mut r), r.gen_range(0..4)),
                (pick(&mut r), r.gen_range(0..4)),
            );
            let order = girard_order(&a, &b);
            assert_eq!(rank(a.0, a.1).cmp(&rank(b.0, b.1)), order, "{a:?} {b:?}");
            assert_eq!(rank_column(rank(a.0, a.1)), a.1);
        }
    }

    #[test]
    fn backward_from_boxed_columns_equals_the_full_backward_bit_for_bit() {
        // A taped step keeps only the boxed columns and their signs as bytes; the adjoint built
        // from them into a dirty buffer of another shape must equal `Reduction::backward` into
        // a zero adjoint bit for bit (signed zeros included), identity reductions too.
        let mut r = rng(23);
        for case in 0..2000 {
            let n = r.gen_range(1..6);
            let order = r.gen_range(1..4);
            let m = r.gen_range(0..(n * order + 40));
            let mut z = random_zonotope(&mut r, n, m);
            for x in z.generators.iter_mut() {
                match r.gen_range(0..8) {
                    0 => *x = 0.0,
                    1 => *x = -0.0,
                    _ => {}
                }
            }
            let (red, map) = z.reduce_girard(order);
            let mut out_adj = ZonotopeAdjoint::zeros_like(&red);
            for x in out_adj
                .generators
                .iter_mut()
                .chain(out_adj.center.iter_mut())
            {
                *x = match r.gen_range(0..6) {
                    0 => -0.0,
                    1 => 0.0,
                    _ => r.gen_range(-2.0..2.0),
                };
            }
            let mut reference = ZonotopeAdjoint::zeros_like(&z);
            map.backward(&z, &out_adj, &mut reference);
            let mut signs = Vec::new();
            map.boxed_signs_into(&z, &mut signs);
            let mut fast = ZonotopeAdjoint {
                center: Vector::from_element(n + 1, f64::NAN),
                generators: Matrix::from_element(n, m + 3, f64::NAN),
            };
            Reduction::backward_from_boxed(
                n,
                map.input_columns,
                &map.boxed,
                &signs,
                &out_adj,
                &mut fast,
            );
            assert_eq!(fast.generators.shape(), (n, m), "case {case}");
            assert_eq!(
                bits(fast.center.as_slice()),
                bits(reference.center.as_slice()),
                "case {case} center"
            );
            assert_eq!(
                bits(fast.generators.as_slice()),
                bits(reference.generators.as_slice()),
                "case {case} generators"
            );
        }
    }

    #[test]
    fn girard_reduction_contains_the_input_with_the_same_kept_symbols() {
        let mut r = rng(21);
        for _ in 0..300 {
            let n = r.gen_range(1..5);
            let order = r.gen_range(1..4);
            let m = r.gen_range(0..(n * order + 8));
            let z = random_zonotope(&mut r, n, m);
            let (red, map) = z.reduce_girard(order);
            assert!(red.num_generators() <= (n * order).max(m.min(n * order)));
            assert_eq!(red.num_generators(), map.output_columns(n));
            if m <= n * order {
                assert!(map.is_identity() && red == z);
                continue;
            }
            assert_eq!(red.num_generators(), n * order);
            for k in 0..40 {
                let eps = sample_eps(&mut r, m, k);
                // The same point, written over the reduced symbols: kept ε stay, the boxed part
                // must fit in the diagonal box.
                let kept_eps: Vec<f64> = map.kept.iter().map(|&j| eps[j]).collect();
                let x = dd_eval(&z, &eps);
                assert_shared_containment_dd(&red, map.kept.len(), &kept_eps, &x, "girard");
            }
        }
    }

    /// The straightforward Girard reduction (score every column, sort by "larger h first, then
    /// smaller index", keep the first n(ρ − 1) in index order, box the rest in index order).
    fn reference_girard(z: &Zonotope, order: usize) -> (Zonotope, Reduction) {
        let (n, m) = z.generators.shape();
        let order = order.max(1);
        if m <= n.saturating_mul(order) {
            let kept = (0..m).collect();
            return (
                z.clone(),
                Reduction {
                    kept,
                    boxed: Vec::new(),
                    input_columns: m,
                },
            );
        }
        let keep_count = n * (order - 1);
        let mut h: Vec<(f64, usize)> = (0..m)
            .map(|j| {
                let col = z.generators.column(j);
                let (l1, linf) = col.iter().fold((0.0f64, 0.0f64), |(s, mx), x| {
                    (s + x.abs(), mx.max(x.abs()))
                });
                (l1 - linf, j)
            })
            .collect();
        h.sort_by(girard_order);
        let mut kept: Vec<usize> = h[..keep_count].iter().map(|x| x.1).collect();
        let mut boxed: Vec<usize> = h[keep_count..].iter().map(|x| x.1).collect();
        kept.sort_unstable();
        boxed.sort_unstable();
        let mut g = Matrix::zeros(n, keep_count + n);
        for (i, &j) in kept.iter().enumerate() {
            g.set_column(i, &z.generators.column(j));
        }
        for r in 0..n {
            let mut d = 0.0;
            for &j in &boxed {
                d += z.generators[(r, j)].abs();
            }
            g[(r, keep_count + r)] = inflate(d, boxed.len());
        }
        let out = Zonotope {
            center: z.center.clone(),
            generators: g,
            rounding: z.rounding.clone(),
        };
        (
            out,
            Reduction {
                kept,
                boxed,
                input_columns: m,
            },
        )
    }

    #[test]
    fn girard_into_reused_buffers_equals_the_sorting_reference_bit_for_bit() {
        let mut r = rng(23);
        let mut out = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
        let mut map = Reduction::empty();
        let mut reduced = 0;
        for case in 0..4000 {
            let n = r.gen_range(1..6);
            let order = r.gen_range(1..5);
            // Up to 40 columns past the cap: both the small sorted buffer (at most 16 boxed
            // columns) and the selection path beyond it.
            let m = r.gen_range(0..(n * order + 40));
            let mut z = random_zonotope(&mut r, n, m);
            // Ties: repeated columns, zero columns, axis-aligned columns (h = 0), sign flips.
            for j in 0..m {
                match r.gen_range(0..6) {
                    0 if j > 0 => {
                        let c = z.generators.column(r.gen_range(0..j)).into_owned();
                        z.generators.set_column(j, &c);
                    }
                    1 => z.generators.column_mut(j).fill(0.0),
                    2 => {
                        z.generators.column_mut(j).fill(0.0);
                        z.generators[(r.gen_range(0..n), j)] = r.gen_range(-1.0..1.0);
                    }
                    3 if j > 0 => {
                        let c = -z.generators.column(r.gen_range(0..j)).into_owned();
                        z.generators.set_column(j, &c);
                    }
                    _ => {}
                }
            }
            let (want, want_map) = reference_girard(&z, order);
            z.reduce_girard_into(order, &mut out, &mut map);
            assert_same_zonotope(&out, &want, &format!("case {case}"));
            assert_eq!(map, want_map, "case {case}");
            reduced += usize::from(!map.is_identity());
        }
        assert!(reduced > 1000, "only {reduced} cases reduced");
    }

    #[test]
    fn girard_keeps_the_least_axis_aligned_generators() {
        // Columns: (1, 0) axis-aligned h = 0; (1, 1) h = 1; (2, −1) h = 1; (0.1, 0.1) h = 0.1.
        let g = Matrix::from_column_slice(2, 4, &[1.0, 0.0, 1.0, 1.0, 2.0, -1.0, 0.1, 0.1]);
        let z = Zonotope::new(Vector::zeros(2), g);
        let (red, map) = z.reduce_girard(2);
        assert_eq!(
            red.num_generators(),
            4,
            "n·ρ = 4 columns: no reduction needed"
        );
        assert!(map.is_identity());
        let (red, map) = z.reduce_girard(1);
        assert_eq!(map.kept, Vec::<usize>::new());
        assert_eq!(red.num_generators(), 2);
        // order 1 is the interval hull.
        assert!((red.generators[(0, 0)] - 4.1).abs() < 1e-12);
        assert!((red.generators[(1, 1)] - 2.1).abs() < 1e-12);
        let g3 =
            Matrix::from_column_slice(2, 5, &[1.0, 0.0, 1.0, 1.0, 2.0, -1.0, 0.1, 0.1, 0.0, 3.0]);
        let (red, map) = Zonotope::new(Vector::zeros(2), g3).reduce_girard(2);
        assert_eq!(map.kept, vec![1, 2], "the two generators with h = 1");
        assert_eq!(red.num_generators(), 4);
    }

    #[test]
    fn girard_backward_matches_finite_differences() {
        let mut r = rng(22);
        for _ in 0..20 {
            let z = crate::absint::Zonotope::new(
                random_vector(&mut r, 3, 1.0),
                random_matrix(&mut r, 3, 11, 1.0),
            );
            let (red, map) = z.reduce_girard(2);
            let fun = Functional::random(&mut r, 3, red.num_generators());
            let mut adj = crate::absint::ZonotopeAdjoint::zeros_like(&z);
            map.backward(&z, &fun.adj, &mut adj);
            for i in 0..3 {
                for j in 0..11 {
                    let mut f = |v: f64| {
                        let mut zz = z.clone();
                        zz.generators[(i, j)] = v;
                        // hold the column choice fixed, as the adjoint does
                        let (out, m2) = zz.reduce_girard(2);
                        assert_eq!(m2.kept, map.kept);
                        fun.value(&out)
                    };
                    let fd = central_diff(&mut f, z.generators[(i, j)], 1e-7);
                    assert_close(fd, adj.generators[(i, j)], "girard");
                }
            }
        }
    }
}
