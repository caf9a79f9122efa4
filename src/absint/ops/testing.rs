//! The checks every operator's tests run: sampled concrete points inside each abstract result
//! (enclosure, interval, affine form, DeepPoly lines) and central differences against every
//! adjoint.

use super::lines::{Endpoints, Line};
use super::{ScalarOp, UnaryOp};
use crate::absint::testutil::{
    assert_close, central_diff, dd_eval, random_zonotope, rng, sample_eps, Dd,
};
use crate::absint::{AffineForm, FormAdjoint, Interval, Symbols, Zonotope};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use std::f64::consts::PI;

/// Every scalar operator, with a wide and a degenerate clip.
pub(crate) const OPS: [UnaryOp; 9] = [
    UnaryOp::Sin,
    UnaryOp::Cos,
    UnaryOp::Tanh,
    UnaryOp::Exp,
    UnaryOp::Square,
    UnaryOp::Recip,
    UnaryOp::Relu,
    UnaryOp::Clip { lo: -0.5, hi: 0.7 },
    UnaryOp::Clip { lo: 1.0, hi: 1.0 },
];

/// Random ranges: wide, narrow, near-zero width, straddling 0 and ±π/2.
pub(crate) fn random_range(rng: &mut ChaCha8Rng) -> (f64, f64) {
    let anchors = [
        0.0,
        std::f64::consts::FRAC_PI_2,
        -std::f64::consts::FRAC_PI_2,
        PI,
        1.0,
    ];
    let c = if rng.gen_bool(0.5) {
        anchors[rng.gen_range(0..anchors.len())] + rng.gen_range(-1e-3..1e-3)
    } else {
        rng.gen_range(-6.0..6.0)
    };
    let w = match rng.gen_range(0..4) {
        0 => 0.0,
        1 => 10f64.powf(rng.gen_range(-14.0..-6.0)),
        2 => 10f64.powf(rng.gen_range(-6.0..0.0)),
        _ => rng.gen_range(0.5..12.0),
    };
    let a = rng.gen_range(0.0..=1.0) * w;
    (c - a, c - a + w)
}

/// `op`'s enclosure over random ranges contains `op.eval` at the endpoints and sampled points
/// (a range `op` cannot bound must be an error for a reason the operator names: 0 in the range
/// of a reciprocal).
pub(crate) fn check_enclosure_contains(op: UnaryOp, seed: u64) {
    let mut rng = rng(seed);
    let mut checked = 0;
    for _ in 0..1500 {
        let (l, u) = random_range(&mut rng);
        let b = match op.bound(l, u) {
            Ok(b) => b,
            Err(_) => {
                assert!(matches!(op, UnaryOp::Recip) && l <= 0.0 && u >= 0.0);
                continue;
            }
        };
        assert!(b.beta >= 0.0);
        for k in 0..20 {
            let x = match k {
                0 => l,
                1 => u,
                _ => rng.gen_range(l..=u),
            };
            let e = op.eval(x) - (b.lambda * x + b.mu);
            assert!(
                e.abs() <= b.beta,
                "{} on [{l}, {u}] at {x}: |e| = {} > beta = {}",
                op.name(),
                e.abs(),
                b.beta
            );
            checked += 1;
        }
    }
    assert!(checked > 10_000, "{}: {checked} points", op.name());
}

/// `∂(λ, μ, β)/∂(l, u)` of `op`'s enclosure against central differences on each range of
/// `cases` (smooth points: no case switch within the step).
pub(crate) fn check_enclosure_derivatives(op: UnaryOp, cases: &[(f64, f64)]) {
    let h = 1e-6;
    for &(l, u) in cases {
        let b = op.bound(l, u).unwrap();
        let values = |l: f64, u: f64| {
            let b = op.bound(l, u).unwrap();
            [b.lambda, b.mu, b.beta]
        };
        for (k, (dl, du)) in [(h, 0.0), (0.0, h)].into_iter().enumerate() {
            let p = values(l + dl, u + du);
            let m = values(l - dl, u - du);
            let fd: Vec<f64> = (0..3).map(|i| (p[i] - m[i]) / (2.0 * h)).collect();
            let an = [b.d_lambda[k], b.d_mu[k], b.d_beta[k]];
            for i in 0..3 {
                let tol = 1e-5 * (1.0 + an[i].abs());
                assert!(
                    (fd[i] - an[i]).abs() < tol,
                    "{} [{l},{u}] param {i} wrt {k}: fd {} vs {}",
                    op.name(),
                    fd[i],
                    an[i]
                );
            }
        }
    }
}

fn random_interval(rng: &mut ChaCha8Rng) -> Interval {
    let scale = 10f64.powf(rng.gen_range(-8.0..1.5));
    let c = rng.gen_range(-5.0..5.0);
    let r = scale * rng.gen_range(0.0..1.0);
    Interval::new(c - r, c + r)
}

/// A point of `x`: an endpoint or a uniform sample.
pub(crate) fn sample_in(rng: &mut ChaCha8Rng, x: &Interval) -> f64 {
    match rng.gen_range(0..10) {
        0 => x.lo,
        1 => x.hi,
        _ => rng.gen_range(x.lo..=x.hi),
    }
}

/// The interval transformer `abs` of `f` contains `f(x)` at sampled points of random intervals.
pub(crate) fn check_interval_contains(
    abs: impl Fn(&Interval) -> Interval,
    f: impl Fn(f64) -> f64,
    seed: u64,
) {
    let mut rng = rng(seed);
    for _ in 0..3000 {
        let a = random_interval(&mut rng);
        let y = abs(&a);
        for _ in 0..20 {
            let x = sample_in(&mut rng, &a);
            assert!(y.contains(f(x)), "{x} in {a:?}: {} outside {y:?}", f(x));
        }
    }
}

/// A random affine form over `m` symbols.
pub(crate) fn random_form(r: &mut ChaCha8Rng, m: usize) -> AffineForm {
    random_zonotope(r, 1, m).row(0)
}

/// The double-double value of `f` at `eps`.
pub(crate) fn form_dd(f: &AffineForm, m: usize, eps: &[f64]) -> Dd {
    let z = Zonotope::from_rows(std::slice::from_ref(f), m);
    dd_eval(&z, eps)[0]
}

/// `|y − (center + Σ_{j<m} a_j ε_j)| ≤ Σ_{j≥m} |a_j| + rounding`, and `y` in the form's range.
pub(crate) fn assert_form_contains(out: &AffineForm, m: usize, eps: &[f64], y: Dd, what: &str) {
    let mut s = Dd::new(out.center);
    for (j, e) in eps.iter().enumerate().take(m) {
        s = s.add(Dd::new(out.coeff(j)).mul_f(*e));
    }
    let dev = y.sub(s).to_f64().abs();
    let y = y.to_f64();
    let new_r: f64 = out.coeffs.iter().skip(m).map(|a| a.abs()).sum::<f64>() + out.rounding;
    assert!(
        dev <= new_r * (1.0 + 1e-12),
        "{what}: deviation {dev:e} > {new_r:e}"
    );
    assert!(out.range().contains(y), "{what}: {y} outside range");
}

/// [`AffineForm::unary`] of `op` contains `op` of every sampled point of random forms (over
/// the shared symbols plus its new one); a form it refuses must range over 0 (a reciprocal).
pub(crate) fn check_form_contains(op: UnaryOp, seed: u64) {
    let mut r = rng(seed);
    for _ in 0..200 {
        let m = r.gen_range(1..5);
        let x = random_form(&mut r, m);
        let un = x.unary(op, &mut Symbols::new(m));
        for k in 0..25 {
            let eps = sample_eps(&mut r, m, k);
            let fx = form_dd(&x, m, &eps).apply(|v| op.eval(v), |v| op.derivative(v));
            match &un {
                Ok((f, _)) => assert_form_contains(f, m, &eps, fx, op.name()),
                Err(_) => assert!(x.range().contains_zero()),
            }
        }
    }
}

/// Central differences of `f` in every entry of `x` against `adj`.
pub(crate) fn check_form_gradient_of(
    x: &AffineForm,
    adj: &FormAdjoint,
    f: &mut dyn FnMut(&AffineForm) -> f64,
    what: &str,
) {
    let h = 1e-6;
    let mut g = |v: f64| {
        let mut xx = x.clone();
        xx.center = v;
        f(&xx)
    };
    assert_close(
        central_diff(&mut g, x.center, h),
        adj.center,
        &format!("{what} center"),
    );
    for j in 0..x.coeffs.len() {
        let mut g = |v: f64| {
            let mut xx = x.clone();
            xx.coeffs[j] = v;
            f(&xx)
        };
        assert_close(
            central_diff(&mut g, x.coeffs[j], h),
            adj.coeff(j),
            &format!("{what} a{j}"),
        );
    }
}

/// A random linear functional `w·(center, coeffs)` over `n` symbols.
pub(crate) fn functional(r: &mut ChaCha8Rng, n: usize) -> FormAdjoint {
    FormAdjoint {
        center: r.gen_range(-1.0..1.0),
        coeffs: (0..n).map(|_| r.gen_range(-1.0..1.0)).collect(),
    }
}

/// `w·f`.
pub(crate) fn apply_functional(w: &FormAdjoint, f: &AffineForm) -> f64 {
    w.center * f.center
        + f.coeffs
            .iter()
            .enumerate()
            .map(|(j, a)| a * w.coeff(j))
            .sum::<f64>()
}

/// [`AffineForm::unary_backward`] of `op` against central differences of a random functional
/// of [`AffineForm::unary`], on forms centered in `[−1, 1]` with coefficients in `±0.3`.
pub(crate) fn check_form_gradient(op: UnaryOp, seed: u64) {
    let mut r = rng(seed);
    for _ in 0..10 {
        let m = 3;
        let x = AffineForm::new(
            r.gen_range(-1.0..1.0),
            (0..m).map(|_| r.gen_range(-0.3..0.3)).collect(),
        );
        let w = functional(&mut r, m + 2);
        let (_, us) = x.unary(op, &mut Symbols::new(m)).unwrap();
        let mut xa = FormAdjoint::zeros(m);
        AffineForm::unary_backward(&x, &us, &w, &mut xa);
        check_form_gradient_of(
            &x,
            &xa,
            &mut |xx| apply_functional(&w, &xx.unary(op, &mut Symbols::new(m)).unwrap().0),
            op.name(),
        );
    }
}

/// DeepPoly lines `lines(l, u)` (with the endpoints they were built from) bound `g` from
/// below and above at sampled points of random ranges.
pub(crate) fn check_deeppoly_lines_contain(
    lines: impl Fn(f64, f64) -> (Endpoints, Line, Line),
    g: impl Fn(f64) -> f64,
    seed: u64,
) {
    let mut rng = rng(seed);
    for _ in 0..3000 {
        let (l, u) = random_range(&mut rng);
        let (e, lo, hi) = lines(l, u);
        let (bl, bu) = (lo.intercept(&e), hi.intercept(&e));
        for k in 0..20 {
            let x = match k {
                0 => l,
                1 => u,
                _ => rng.gen_range(l..=u),
            };
            let y = g(x);
            // Real-arithmetic soundness up to the f64 error of the lines themselves (the
            // transformer widens their intercepts by a bound on it).
            let tol = 1e-12 * (1.0 + y.abs() + x.abs());
            assert!(
                lo.slope * x + bl <= y + tol,
                "lower line above g at {x} on [{l}, {u}]"
            );
            assert!(
                hi.slope * x + bu >= y - tol,
                "upper line below g at {x} on [{l}, {u}]"
            );
        }
    }
}

/// `∂(slope, intercept)/∂(l, u)` of DeepPoly lines against central differences on each range
/// of `cases` (no case switch within the step).
pub(crate) fn check_deeppoly_line_derivatives(
    lines: impl Fn(f64, f64) -> (Endpoints, Line, Line),
    cases: &[(f64, f64)],
) {
    let h = 1e-6;
    for &(l, u) in cases {
        let (e, lo, hi) = lines(l, u);
        let values = |l: f64, u: f64| {
            let (e, lo, hi) = lines(l, u);
            [lo.slope, lo.intercept(&e), hi.slope, hi.intercept(&e)]
        };
        let (dlo, dhi) = (lo.intercept_d(&e), hi.intercept_d(&e));
        for (k, (dl, du)) in [(h, 0.0), (0.0, h)].into_iter().enumerate() {
            let p = values(l + dl, u + du);
            let m = values(l - dl, u - du);
            let an = [lo.ds[k], dlo[k], hi.ds[k], dhi[k]];
            for i in 0..4 {
                let fd = (p[i] - m[i]) / (2.0 * h);
                assert_close(fd, an[i], &format!("[{l}, {u}] line value {i} wrt {k}"));
            }
        }
    }
}
