//! Small dense kernels for the zonotope hot loops (column-major, as nalgebra stores matrices).
//!
//! The matrices of a closed loop are tiny (n ≤ ~8 rows, tens of generators), where loop setup
//! dominates. Each kernel dispatches on the row count `p` to a const-generic version whose inner
//! loop is unrolled and keeps its accumulators in registers; larger `p` use the plain loop.

/// `out[:, j] += W · g[:, j]` for every column `j`: `W` is p × n, `g` is n × m, `out` p × m.
pub(crate) fn gemm_acc(p: usize, n: usize, w: &[f64], g: &[f64], out: &mut [f64]) {
    if p == 0 || n == 0 {
        return;
    }
    match p {
        1 => gemm_acc_fixed::<1>(n, w, g, out),
        2 => gemm_acc_fixed::<2>(n, w, g, out),
        3 => gemm_acc_fixed::<3>(n, w, g, out),
        4 => gemm_acc_fixed::<4>(n, w, g, out),
        5 => gemm_acc_fixed::<5>(n, w, g, out),
        6 => gemm_acc_fixed::<6>(n, w, g, out),
        7 => gemm_acc_fixed::<7>(n, w, g, out),
        8 => gemm_acc_fixed::<8>(n, w, g, out),
        _ => {
            for (gcol, ocol) in g.chunks_exact(n).zip(out.chunks_exact_mut(p)) {
                for (wcol, &gk) in w.chunks_exact(p).zip(gcol) {
                    for (o, &wik) in ocol.iter_mut().zip(wcol) {
                        *o += wik * gk;
                    }
                }
            }
        }
    }
}

fn gemm_acc_fixed<const P: usize>(n: usize, w: &[f64], g: &[f64], out: &mut [f64]) {
    for (gcol, ocol) in g.chunks_exact(n).zip(out.chunks_exact_mut(P)) {
        let mut acc = [0.0f64; P];
        acc.copy_from_slice(ocol);
        for (wcol, &gk) in w.chunks_exact(P).zip(gcol) {
            for i in 0..P {
                acc[i] += wcol[i] * gk;
            }
        }
        ocol.copy_from_slice(&acc);
    }
}

/// `out[:, j] += Wᵀ · a[:, j]` for every column `j`: `W` is p × n, `a` is p × m, `out` n × m.
pub(crate) fn gemm_tn_acc(p: usize, n: usize, w: &[f64], a: &[f64], out: &mut [f64]) {
    if p == 0 || n == 0 {
        return;
    }
    match p {
        1 => gemm_tn_acc_fixed::<1>(n, w, a, out),
        2 => gemm_tn_acc_fixed::<2>(n, w, a, out),
        3 => gemm_tn_acc_fixed::<3>(n, w, a, out),
        4 => gemm_tn_acc_fixed::<4>(n, w, a, out),
        5 => gemm_tn_acc_fixed::<5>(n, w, a, out),
        6 => gemm_tn_acc_fixed::<6>(n, w, a, out),
        7 => gemm_tn_acc_fixed::<7>(n, w, a, out),
        8 => gemm_tn_acc_fixed::<8>(n, w, a, out),
        _ => {
            for (acol, ocol) in a.chunks_exact(p).zip(out.chunks_exact_mut(n)) {
                for (wcol, o) in w.chunks_exact(p).zip(ocol.iter_mut()) {
                    *o += wcol.iter().zip(acol).map(|(x, y)| x * y).sum::<f64>();
                }
            }
        }
    }
}

fn gemm_tn_acc_fixed<const P: usize>(n: usize, w: &[f64], a: &[f64], out: &mut [f64]) {
    for (acol, ocol) in a.chunks_exact(P).zip(out.chunks_exact_mut(n)) {
        let mut av = [0.0f64; P];
        av.copy_from_slice(acol);
        for (wcol, o) in w.chunks_exact(P).zip(ocol.iter_mut()) {
            let mut s = 0.0;
            for i in 0..P {
                s += wcol[i] * av[i];
            }
            *o += s;
        }
    }
}

/// `W_adj += a · gᵀ` summed over columns: `a` is p × m, `g` is n × m, `W_adj` p × n.
pub(crate) fn gemm_nt_acc(p: usize, n: usize, a: &[f64], g: &[f64], w_adj: &mut [f64]) {
    if p == 0 || n == 0 {
        return;
    }
    match p {
        1 => gemm_nt_acc_fixed::<1>(n, a, g, w_adj),
        2 => gemm_nt_acc_fixed::<2>(n, a, g, w_adj),
        3 => gemm_nt_acc_fixed::<3>(n, a, g, w_adj),
        4 => gemm_nt_acc_fixed::<4>(n, a, g, w_adj),
        5 => gemm_nt_acc_fixed::<5>(n, a, g, w_adj),
        6 => gemm_nt_acc_fixed::<6>(n, a, g, w_adj),
        7 => gemm_nt_acc_fixed::<7>(n, a, g, w_adj),
        8 => gemm_nt_acc_fixed::<8>(n, a, g, w_adj),
        _ => {
            for (acol, gcol) in a.chunks_exact(p).zip(g.chunks_exact(n)) {
                for (wcol, &gk) in w_adj.chunks_exact_mut(p).zip(gcol) {
                    for (wv, &ai) in wcol.iter_mut().zip(acol) {
                        *wv += ai * gk;
                    }
                }
            }
        }
    }
}

fn gemm_nt_acc_fixed<const P: usize>(n: usize, a: &[f64], g: &[f64], w_adj: &mut [f64]) {
    for (acol, gcol) in a.chunks_exact(P).zip(g.chunks_exact(n)) {
        let mut av = [0.0f64; P];
        av.copy_from_slice(acol);
        for (wcol, &gk) in w_adj.chunks_exact_mut(P).zip(gcol) {
            for i in 0..P {
                wcol[i] += av[i] * gk;
            }
        }
    }
}

/// The center part of an affine map with its error bookkeeping, for row vectors of length p:
/// `c_out += W c`, `abs += |W|(|c| + s)`, `prop += |W| e` (`W` is p × n; `c`, `e`, `s` length n),
/// and with an uncertain matrix also `prop += W_err (|c| + s + e)`.
#[allow(clippy::too_many_arguments)]
pub(crate) fn center_acc(
    p: usize,
    n: usize,
    w: &[f64],
    w_err: Option<&[f64]>,
    c: &[f64],
    e: &[f64],
    s: &[f64],
    c_out: &mut [f64],
    abs: &mut [f64],
    prop: &mut [f64],
) {
    if let Some(we) = w_err {
        for (k, wcol) in we.chunks_exact(p.max(1)).enumerate().take(n) {
            let mk = c[k].abs() + s[k] + e[k];
            for (pr, x) in prop.iter_mut().zip(wcol) {
                *pr += x.abs() * mk;
            }
        }
    }
    macro_rules! fixed {
        ($P:literal) => {{
            let mut co = [0.0f64; $P];
            let mut ab = [0.0f64; $P];
            let mut pr = [0.0f64; $P];
            co.copy_from_slice(&c_out[..$P]);
            ab.copy_from_slice(&abs[..$P]);
            pr.copy_from_slice(&prop[..$P]);
            for (k, wcol) in w.chunks_exact($P).enumerate().take(n) {
                let (ck, mk, ek) = (c[k], c[k].abs() + s[k], e[k]);
                for i in 0..$P {
                    let wa = wcol[i].abs();
                    co[i] += wcol[i] * ck;
                    ab[i] += wa * mk;
                    pr[i] += wa * ek;
                }
            }
            c_out[..$P].copy_from_slice(&co);
            abs[..$P].copy_from_slice(&ab);
            prop[..$P].copy_from_slice(&pr);
        }};
    }
    match p {
        0 => {}
        1 => fixed!(1),
        2 => fixed!(2),
        3 => fixed!(3),
        4 => fixed!(4),
        5 => fixed!(5),
        6 => fixed!(6),
        7 => fixed!(7),
        8 => fixed!(8),
        _ => {
            for (k, wcol) in w.chunks_exact(p).enumerate().take(n) {
                let (ck, mk, ek) = (c[k], c[k].abs() + s[k], e[k]);
                for i in 0..p {
                    let wa = wcol[i].abs();
                    c_out[i] += wcol[i] * ck;
                    abs[i] += wa * mk;
                    prop[i] += wa * ek;
                }
            }
        }
    }
}

/// Per-row `Σ_j |g_ij|` of an n × m column-major matrix, added into `out` (length n).
pub(crate) fn abs_row_sums_acc(n: usize, g: &[f64], out: &mut [f64]) {
    if n == 0 {
        return;
    }
    match n {
        1 => abs_rows_fixed::<1>(g, out),
        2 => abs_rows_fixed::<2>(g, out),
        3 => abs_rows_fixed::<3>(g, out),
        4 => abs_rows_fixed::<4>(g, out),
        5 => abs_rows_fixed::<5>(g, out),
        6 => abs_rows_fixed::<6>(g, out),
        7 => abs_rows_fixed::<7>(g, out),
        8 => abs_rows_fixed::<8>(g, out),
        _ => {
            for col in g.chunks_exact(n) {
                for (o, x) in out.iter_mut().zip(col) {
                    *o += x.abs();
                }
            }
        }
    }
}

fn abs_rows_fixed<const N: usize>(g: &[f64], out: &mut [f64]) {
    let mut acc = [0.0f64; N];
    for col in g.chunks_exact(N) {
        for i in 0..N {
            acc[i] += col[i].abs();
        }
    }
    for (o, a) in out.iter_mut().zip(acc) {
        *o += a;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::absint::testutil::*;

    #[test]
    fn kernels_agree_with_nalgebra_for_every_dispatched_size() {
        let mut r = rng(51);
        for p in 1..11 {
            for n in 1..6 {
                let m = 3;
                let w = random_matrix(&mut r, p, n, 1.0);
                let g = random_matrix(&mut r, n, m, 1.0);
                let a = random_matrix(&mut r, p, m, 1.0);
                let mut out = crate::linalg::Matrix::zeros(p, m);
                gemm_acc(p, n, w.as_slice(), g.as_slice(), out.as_mut_slice());
                assert!((out - &w * &g).abs().max() < 1e-13);
                let mut out = crate::linalg::Matrix::zeros(n, m);
                gemm_tn_acc(p, n, w.as_slice(), a.as_slice(), out.as_mut_slice());
                assert!((out - w.transpose() * &a).abs().max() < 1e-13);
                let mut wa = crate::linalg::Matrix::zeros(p, n);
                gemm_nt_acc(p, n, a.as_slice(), g.as_slice(), wa.as_mut_slice());
                assert!((wa - &a * g.transpose()).abs().max() < 1e-13);
                let mut s = vec![0.0; p];
                abs_row_sums_acc(p, a.as_slice(), &mut s);
                for i in 0..p {
                    assert!((s[i] - a.row(i).abs().sum()).abs() < 1e-13);
                }
            }
        }
    }
}
