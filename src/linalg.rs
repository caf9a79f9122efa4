//! The one matrix vocabulary of marvel: nalgebra's dynamically sized matrices and vectors, and
//! faer's dense kernels behind small functions on them.
//!
//! Every module speaks in these aliases so that a state, a generator matrix or a policy gain
//! reads the same everywhere. The functions below take and return the same nalgebra types and
//! hand the work to faer through views of the same column-major storage (no copies in or out);
//! callers never see a second matrix type. Every faer call runs sequentially (`Par::Seq`):
//! the fits parallelise over steps and point blocks themselves, and a result must not depend
//! on the thread count.
//!
//! faer's matrix product computes the GMM's E-step (`dynamics::gmm`). The fits' Cholesky
//! factorisations and solves stay nalgebra's: faer's round differently (the fit would change
//! in its last bits) and are no faster where it counts (docs/design.md, "Performance notes");
//! [`cholesky_lower`] and [`cholesky_solve_in_place`] are what `marvel bench tvlg` measures
//! that with.

use faer::dyn_stack::{MemBuffer, MemStack, StackReq};
use faer::linalg::cholesky::llt;
use faer::{Accum, MatMut, MatRef, Par};

/// A dense column vector of `f64` (a state, an action, a zonotope center).
pub type Vector = nalgebra::DVector<f64>;
/// A dense matrix of `f64` (a gain `K`, a dynamics matrix `A`, a generator matrix).
pub type Matrix = nalgebra::DMatrix<f64>;

fn view(m: &Matrix) -> MatRef<'_, f64> {
    MatRef::from_column_major_slice(m.as_slice(), m.nrows(), m.ncols())
}

fn view_mut(m: &mut Matrix) -> MatMut<'_, f64> {
    let (r, c) = m.shape();
    MatMut::from_column_major_slice_mut(m.as_mut_slice(), r, c)
}

/// The lower Cholesky factor `L` of a symmetric positive-definite `a` (`a = L Lᵀ`, read from
/// the lower triangle), or `None` when a pivot is not positive and finite (the matrix is not
/// numerically positive definite). The strict upper triangle of the factor is zero.
pub fn cholesky_lower(a: &Matrix) -> Option<Matrix> {
    let n = a.nrows();
    if a.ncols() != n {
        return None;
    }
    let mut l = a.clone();
    let params = Default::default();
    let mut buf = MemBuffer::new(llt::factor::cholesky_in_place_scratch::<f64>(
        n,
        Par::Seq,
        params,
    ));
    llt::factor::cholesky_in_place(
        view_mut(&mut l),
        Default::default(),
        Par::Seq,
        MemStack::new(&mut buf),
        params,
    )
    .ok()?;
    for j in 0..n {
        let d = l[(j, j)];
        if !(d > 0.0 && d.is_finite()) {
            return None;
        }
        for i in 0..j {
            l[(i, j)] = 0.0;
        }
    }
    Some(l)
}

/// Solves `(L Lᵀ) X = B` in place (`b` becomes `X`) with a Cholesky factor `l` from
/// [`cholesky_lower`], all columns of `b` at once.
pub fn cholesky_solve_in_place(l: &Matrix, b: &mut Matrix) {
    llt::solve::solve_in_place(
        view(l),
        view_mut(b),
        Par::Seq,
        MemStack::new(&mut MemBuffer::new(StackReq::EMPTY)),
    );
}

/// `out = A B` for column-major `a` (`m × k`) and `b` (`k × n`, given as its column-major
/// elements), overwriting `out` (`m × n`, column-major elements).
pub fn matmul_into(a: &Matrix, b: &[f64], n: usize, out: &mut [f64]) {
    let (m, k) = a.shape();
    faer::linalg::matmul::matmul(
        MatMut::from_column_major_slice_mut(out, m, n),
        Accum::Replace,
        view(a),
        MatRef::from_column_major_slice(b, k, n),
        1.0,
        Par::Seq,
    );
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A well-conditioned SPD matrix with distinct entries.
    fn spd(n: usize) -> Matrix {
        let g = Matrix::from_fn(n, n, |i, j| ((i * 7 + j * 3) % 11) as f64 / 11.0 - 0.4);
        &g * g.transpose() + Matrix::identity(n, n) * n as f64
    }

    #[test]
    fn cholesky_factor_reproduces_the_matrix_and_is_lower_triangular() {
        for n in [1, 4, 25, 70] {
            let a = spd(n);
            let l = cholesky_lower(&a).expect("SPD");
            let err = (&l * l.transpose() - &a).norm() / a.norm();
            assert!(err < 1e-14, "n = {n}: relative error {err:e}");
            for j in 0..n {
                for i in 0..j {
                    assert_eq!(l[(i, j)], 0.0);
                }
            }
            let nal = nalgebra::Cholesky::new(a.clone()).unwrap().l();
            assert!((&l - nal).norm() < 1e-12 * a.norm(), "n = {n}");
        }
    }

    #[test]
    fn cholesky_refuses_indefinite_and_non_finite_matrices() {
        let mut a = spd(5);
        a[(2, 2)] = -1.0;
        assert!(cholesky_lower(&a).is_none());
        let mut a = spd(5);
        a[(3, 3)] = f64::NAN;
        assert!(cholesky_lower(&a).is_none());
        assert!(cholesky_lower(&Matrix::zeros(3, 3)).is_none());
        assert!(cholesky_lower(&Matrix::zeros(3, 2)).is_none());
    }

    #[test]
    fn cholesky_solve_agrees_with_nalgebra() {
        let a = spd(14);
        let b = Matrix::from_fn(14, 9, |i, j| (i as f64 - 2.0 * j as f64).sin());
        let l = cholesky_lower(&a).unwrap();
        let mut x = b.clone();
        cholesky_solve_in_place(&l, &mut x);
        assert!((&a * &x - &b).norm() < 1e-12 * b.norm());
        let nal = nalgebra::Cholesky::new(a).unwrap().solve(&b);
        assert!((x - nal).norm() < 1e-12 * b.norm());
    }

    #[test]
    fn matmul_agrees_with_nalgebra() {
        let a = Matrix::from_fn(20, 350, |i, j| ((i * 31 + j * 17) % 13) as f64 - 6.0);
        let b = Matrix::from_fn(350, 23, |i, j| ((i * 5 + j * 11) % 7) as f64 * 0.25);
        let mut out = vec![f64::NAN; 20 * 23];
        matmul_into(&a, b.as_slice(), 23, &mut out);
        // Small integers and quarters: every sum is exact, whatever its order.
        assert_eq!(out, (&a * &b).as_slice());
    }
}
