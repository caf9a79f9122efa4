//! Small dense kernels for the zonotope hot loops (column-major, as nalgebra stores matrices).
//!
//! The matrices of a closed loop are tiny (n ≤ ~8 rows, tens of generators), where loop setup
//! dominates. Each kernel dispatches on the row count `p` to a const-generic version whose inner
//! loop is unrolled and keeps its accumulators in registers; the matrix products dispatch on both
//! dimensions of `W` (≤ 8 each), larger sizes use the plain loop.
//!
//! On x86-64 CPUs with AVX every kernel runs a copy of itself compiled for AVX (4 doubles per
//! register instead of 2), chosen at run time. The AVX copy performs the same IEEE operations in
//! the same order (Rust never contracts a multiply and an add into an FMA on its own), so both
//! copies give bit-identical results.

/// Expands `$body!(k)` with the literal `k` when the count `$n` is 1 to 8, so that loops over
/// `k` rows are unrolled, and `$body!($n)` for any other count: the one row-count dispatch of
/// the unrolled DeepPoly and zonotope loops.
macro_rules! unrolled_for {
    ($n:expr, $body:ident) => {
        match $n {
            1 => $body!(1),
            2 => $body!(2),
            3 => $body!(3),
            4 => $body!(4),
            5 => $body!(5),
            6 => $body!(6),
            7 => $body!(7),
            8 => $body!(8),
            count => $body!(count),
        }
    };
}
pub(crate) use unrolled_for;

/// `sign(x) ∈ {−1, 0, 1}` (0 at 0 and NaN, the subgradient the adjoints use for `|x|`),
/// branch-free.
#[inline]
pub(crate) fn sign(x: f64) -> f64 {
    f64::from(u8::from(x > 0.0)) - f64::from(u8::from(x < 0.0))
}

/// Whether the AVX copies of the kernels can run (the detection result is cached by `std`).
#[inline(always)]
fn has_avx() -> bool {
    #[cfg(target_arch = "x86_64")]
    {
        std::arch::is_x86_feature_detected!("avx")
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        false
    }
}

/// Defines `pub(crate) fn $name($args)` that runs `$body` (an `#[inline(always)]` function
/// with the same arguments) compiled for AVX when the CPU has it, else for the baseline target.
macro_rules! avx_dispatch {
    ($(#[$doc:meta])* $name:ident, $avx:ident, $body:ident, ($($arg:ident: $ty:ty),*)) => {
        $(#[$doc])*
        pub(crate) fn $name($($arg: $ty),*) {
            #[cfg(target_arch = "x86_64")]
            if has_avx() {
                // SAFETY: the CPU supports AVX (checked just above).
                return unsafe { $avx($($arg),*) };
            }
            $body($($arg),*)
        }

        #[cfg(target_arch = "x86_64")]
        #[target_feature(enable = "avx")]
        unsafe fn $avx($($arg: $ty),*) {
            $body($($arg),*)
        }
    };
}

/// Calls `$f::<P, N>$args` for `1 ≤ p, n ≤ 8` (both dimensions of `W` known at compile time,
/// so the inner loops are fully unrolled and `W` sits in registers), else evaluates `$fallback`.
macro_rules! dispatch_small {
    ($p:expr, $n:expr, $f:ident, $args:tt, $fallback:expr) => {
        match $p {
            1 => dispatch_small!(@n 1, $n, $f, $args, $fallback),
            2 => dispatch_small!(@n 2, $n, $f, $args, $fallback),
            3 => dispatch_small!(@n 3, $n, $f, $args, $fallback),
            4 => dispatch_small!(@n 4, $n, $f, $args, $fallback),
            5 => dispatch_small!(@n 5, $n, $f, $args, $fallback),
            6 => dispatch_small!(@n 6, $n, $f, $args, $fallback),
            7 => dispatch_small!(@n 7, $n, $f, $args, $fallback),
            8 => dispatch_small!(@n 8, $n, $f, $args, $fallback),
            _ => $fallback,
        }
    };
    (@n $P:literal, $n:expr, $f:ident, $args:tt, $fallback:expr) => {
        match $n {
            1 => $f::<$P, 1> $args,
            2 => $f::<$P, 2> $args,
            3 => $f::<$P, 3> $args,
            4 => $f::<$P, 4> $args,
            5 => $f::<$P, 5> $args,
            6 => $f::<$P, 6> $args,
            7 => $f::<$P, 7> $args,
            8 => $f::<$P, 8> $args,
            _ => $fallback,
        }
    };
}

/// Column `j` of length `K` of a column-major matrix, as an array (the length is then known to
/// the compiler).
///
/// The fixed-size kernels index their columns by a count computed with a division by the
/// constant `K`, instead of zipping `chunks_exact` iterators: in the AVX copies the compiler
/// left the zipped length to an out-of-line call that divides at run time, twice per kernel
/// call (≈ 40 instructions and two integer divisions, for products of a few hundred).
#[inline(always)]
fn col<const K: usize>(x: &[f64], j: usize) -> &[f64; K] {
    x[j * K..(j + 1) * K]
        .try_into()
        .expect("a range of K elements")
}

/// [`col`], mutable.
#[inline(always)]
fn col_mut<const K: usize>(x: &mut [f64], j: usize) -> &mut [f64; K] {
    (&mut x[j * K..(j + 1) * K])
        .try_into()
        .expect("a range of K elements")
}

/// The p × n matrix `w` (column-major) as `N` columns of `P`, copied to the stack.
#[inline(always)]
fn small_matrix<const P: usize, const N: usize>(w: &[f64]) -> [[f64; P]; N] {
    let mut out = [[0.0; P]; N];
    for (k, o) in out.iter_mut().enumerate().take(w.len() / P) {
        *o = *col::<P>(w, k);
    }
    out
}

avx_dispatch!(
    /// `out[:, j] += W · g[:, j]` for every column `j`: `W` is p × n, `g` is n × m, `out` p × m.
    gemm_acc, gemm_acc_avx, gemm_acc_body,
    (p: usize, n: usize, w: &[f64], g: &[f64], out: &mut [f64])
);

#[inline(always)]
fn gemm_acc_body(p: usize, n: usize, w: &[f64], g: &[f64], out: &mut [f64]) {
    if p == 0 || n == 0 {
        return;
    }
    dispatch_small!(p, n, gemm_acc_fixed, (w, g, out), {
        for (gcol, ocol) in g.chunks_exact(n).zip(out.chunks_exact_mut(p)) {
            for (wcol, &gk) in w.chunks_exact(p).zip(gcol) {
                for (o, &wik) in ocol.iter_mut().zip(wcol) {
                    *o += wik * gk;
                }
            }
        }
    })
}

#[inline(always)]
fn gemm_acc_fixed<const P: usize, const N: usize>(w: &[f64], g: &[f64], out: &mut [f64]) {
    let w = small_matrix::<P, N>(w);
    for j in 0..(g.len() / N).min(out.len() / P) {
        let (gcol, ocol) = (col::<N>(g, j), col_mut::<P>(out, j));
        let mut acc = *ocol;
        for k in 0..N {
            for i in 0..P {
                acc[i] += w[k][i] * gcol[k];
            }
        }
        *ocol = acc;
    }
}

avx_dispatch!(
    /// `out[:, j] = W · g[:, j]` for every column `j` (`out` is overwritten, not read): the same
    /// values bit for bit as zeroing `out` and calling [`gemm_acc`] (each sum starts from +0.0
    /// and adds the same products in the same order), without the pass that zeroes `out`.
    gemm_set, gemm_set_avx, gemm_set_body,
    (p: usize, n: usize, w: &[f64], g: &[f64], out: &mut [f64])
);

#[inline(always)]
fn gemm_set_body(p: usize, n: usize, w: &[f64], g: &[f64], out: &mut [f64]) {
    if p == 0 {
        return;
    }
    if n == 0 {
        out.fill(0.0);
        return;
    }
    dispatch_small!(p, n, gemm_set_fixed, (w, g, out), {
        for (gcol, ocol) in g.chunks_exact(n).zip(out.chunks_exact_mut(p)) {
            ocol.fill(0.0);
            for (wcol, &gk) in w.chunks_exact(p).zip(gcol) {
                for (o, &wik) in ocol.iter_mut().zip(wcol) {
                    *o += wik * gk;
                }
            }
        }
    })
}

#[inline(always)]
fn gemm_set_fixed<const P: usize, const N: usize>(w: &[f64], g: &[f64], out: &mut [f64]) {
    let w = small_matrix::<P, N>(w);
    for j in 0..(g.len() / N).min(out.len() / P) {
        let (gcol, ocol) = (col::<N>(g, j), col_mut::<P>(out, j));
        let mut acc = [0.0f64; P];
        for k in 0..N {
            for i in 0..P {
                acc[i] += w[k][i] * gcol[k];
            }
        }
        *ocol = acc;
    }
}

avx_dispatch!(
    /// `out[:, j] += Wᵀ · a[:, j]` for every column `j`: `W` is p × n, `a` is p × m, `out` n × m.
    gemm_tn_acc, gemm_tn_acc_avx, gemm_tn_acc_body,
    (p: usize, n: usize, w: &[f64], a: &[f64], out: &mut [f64])
);

#[inline(always)]
fn gemm_tn_acc_body(p: usize, n: usize, w: &[f64], a: &[f64], out: &mut [f64]) {
    if p == 0 || n == 0 {
        return;
    }
    dispatch_small!(p, n, gemm_tn_acc_fixed, (w, a, out), {
        for (acol, ocol) in a.chunks_exact(p).zip(out.chunks_exact_mut(n)) {
            for (wcol, o) in w.chunks_exact(p).zip(ocol.iter_mut()) {
                *o += wcol.iter().zip(acol).map(|(x, y)| x * y).sum::<f64>();
            }
        }
    })
}

/// Output entry `k` is the dot product `s_k = (((0 + w_0k a_0) + w_1k a_1) + …)` summed in
/// the order of `i`, then `out_k += s_k`. The loop runs over `i` outside and `k` inside, so the
/// N sums advance together in vector registers; each sum still adds its terms in the same
/// order, so the result is the same as one dot product after another.
#[inline(always)]
fn gemm_tn_acc_fixed<const P: usize, const N: usize>(w: &[f64], a: &[f64], out: &mut [f64]) {
    // `wt[i][k] = W[i, k]`: row i of W, the coefficients of a_i in every sum.
    let w = small_matrix::<P, N>(w);
    let mut wt = [[0.0; N]; P];
    for k in 0..N {
        for i in 0..P {
            wt[i][k] = w[k][i];
        }
    }
    for j in 0..(a.len() / P).min(out.len() / N) {
        let (acol, ocol) = (col::<P>(a, j), col_mut::<N>(out, j));
        let mut s = [0.0f64; N];
        for i in 0..P {
            for k in 0..N {
                s[k] += wt[i][k] * acol[i];
            }
        }
        for k in 0..N {
            ocol[k] += s[k];
        }
    }
}

avx_dispatch!(
    /// `W_adj += a · gᵀ` summed over columns: `a` is p × m, `g` is n × m, `W_adj` p × n.
    gemm_nt_acc, gemm_nt_acc_avx, gemm_nt_acc_body,
    (p: usize, n: usize, a: &[f64], g: &[f64], w_adj: &mut [f64])
);

#[inline(always)]
fn gemm_nt_acc_body(p: usize, n: usize, a: &[f64], g: &[f64], w_adj: &mut [f64]) {
    if p == 0 || n == 0 {
        return;
    }
    dispatch_small!(p, n, gemm_nt_acc_fixed, (a, g, w_adj), {
        for (acol, gcol) in a.chunks_exact(p).zip(g.chunks_exact(n)) {
            for (wcol, &gk) in w_adj.chunks_exact_mut(p).zip(gcol) {
                for (wv, &ai) in wcol.iter_mut().zip(acol) {
                    *wv += ai * gk;
                }
            }
        }
    })
}

#[inline(always)]
fn gemm_nt_acc_fixed<const P: usize, const N: usize>(a: &[f64], g: &[f64], w_adj: &mut [f64]) {
    let mut acc = small_matrix::<P, N>(w_adj);
    for j in 0..(a.len() / P).min(g.len() / N) {
        let (acol, gcol) = (col::<P>(a, j), col::<N>(g, j));
        for k in 0..N {
            for i in 0..P {
                acc[k][i] += acol[i] * gcol[k];
            }
        }
    }
    for (k, c) in acc.into_iter().enumerate().take(w_adj.len() / P) {
        *col_mut::<P>(w_adj, k) = c;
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

avx_dispatch!(
    /// `out[e] = sign(x[e])` as a byte (−1, 0 or 1; 0 for ±0 and NaN), over the shorter of the
    /// two slices.
    sign_bytes, sign_bytes_avx, sign_bytes_body,
    (x: &[f64], out: &mut [i8])
);

#[inline(always)]
fn sign_bytes_body(x: &[f64], out: &mut [i8]) {
    for (o, &v) in out.iter_mut().zip(x) {
        *o = i8::from(v > 0.0) - i8::from(v < 0.0);
    }
}

avx_dispatch!(
    /// `a[:, j] += d ⊙ sign(g[:, j])` for every column `j` of the n-row column-major `g` (as
    /// many as `a` has too): the concretization's backward, each entry updated once.
    sign_scale_acc, sign_scale_acc_avx, sign_scale_acc_body,
    (n: usize, g: &[f64], d: &[f64], a: &mut [f64])
);

#[inline(always)]
fn sign_scale_acc_body(n: usize, g: &[f64], d: &[f64], a: &mut [f64]) {
    if n == 0 {
        return;
    }
    // The row count as a literal for the common sizes (the loop over the rows unrolled).
    macro_rules! rows {
        ($k:literal) => {
            sign_scale_fixed::<$k>(g, d, a)
        };
        ($k:ident) => {
            for (gc, ac) in g.chunks_exact($k).zip(a.chunks_exact_mut($k)) {
                for ((av, &gv), &dv) in ac.iter_mut().zip(gc).zip(d) {
                    *av += dv * sign(gv);
                }
            }
        };
    }
    unrolled_for!(n, rows)
}

#[inline(always)]
fn sign_scale_fixed<const N: usize>(g: &[f64], d: &[f64], a: &mut [f64]) {
    let d: &[f64; N] = col::<N>(d, 0);
    for j in 0..(g.len() / N).min(a.len() / N) {
        let (gc, ac) = (col::<N>(g, j), col_mut::<N>(a, j));
        for r in 0..N {
            ac[r] += d[r] * sign(gc[r]);
        }
    }
}

avx_dispatch!(
    /// Per-row `Σ_j |g_ij|` of an n × m column-major matrix, added into `out` (length n).
    abs_row_sums_acc, abs_row_sums_acc_avx, abs_row_sums_acc_body,
    (n: usize, g: &[f64], out: &mut [f64])
);

#[inline(always)]
fn abs_row_sums_acc_body(n: usize, g: &[f64], out: &mut [f64]) {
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

#[inline(always)]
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
    fn gemm_set_equals_zeroing_then_gemm_acc_bit_for_bit() {
        let mut r = rng(52);
        for p in 1..11 {
            for n in 0..11 {
                for m in [0, 1, 5, 17] {
                    let w = random_matrix(&mut r, p, n, 1.0);
                    let mut g = random_matrix(&mut r, n, m, 1.0);
                    // Signed zeros and exact cancellations, where `0 + x` and `x` differ.
                    if n > 0 && m > 0 {
                        g[(0, 0)] = -0.0;
                        g[(n - 1, m - 1)] = 0.0;
                    }
                    let mut reference = crate::linalg::Matrix::zeros(p, m);
                    gemm_acc(p, n, w.as_slice(), g.as_slice(), reference.as_mut_slice());
                    // A dirty output buffer: every entry must be overwritten.
                    let mut out = crate::linalg::Matrix::from_element(p, m, f64::NAN);
                    gemm_set(p, n, w.as_slice(), g.as_slice(), out.as_mut_slice());
                    let bits = |x: &crate::linalg::Matrix| -> Vec<u64> {
                        x.iter().map(|v| v.to_bits()).collect()
                    };
                    assert_eq!(bits(&out), bits(&reference), "p {p} n {n} m {m}");
                }
            }
        }
    }

    #[test]
    fn sign_scale_acc_equals_the_plain_loop_bit_for_bit() {
        // Every dispatched row count and the fallback, with zeros of both signs and NaN in `g`.
        let mut r = rng(53);
        for n in 1..11 {
            for m in [0, 1, 7, 40] {
                let mut g = random_matrix(&mut r, n, m, 1.0);
                for (e, x) in g.iter_mut().enumerate() {
                    match e % 7 {
                        0 => *x = 0.0,
                        1 => *x = -0.0,
                        2 if e % 3 == 0 => *x = f64::NAN,
                        _ => {}
                    }
                }
                let d: Vec<f64> = (0..n).map(|i| i as f64 - 1.5).collect();
                let a0 = random_matrix(&mut r, n, m + 2, 1.0);
                let mut reference = a0.clone();
                for j in 0..m {
                    for i in 0..n {
                        reference[(i, j)] += d[i] * sign(g[(i, j)]);
                    }
                }
                let mut out = a0.clone();
                sign_scale_acc(n, g.as_slice(), &d, out.as_mut_slice());
                let bits = |x: &crate::linalg::Matrix| -> Vec<u64> {
                    x.iter().map(|v| v.to_bits()).collect()
                };
                assert_eq!(bits(&out), bits(&reference), "n {n} m {m}");
            }
        }
    }

    #[test]
    fn kernels_agree_with_nalgebra_for_every_dispatched_size() {
        let mut r = rng(51);
        for p in 1..11 {
            for n in 1..11 {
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
