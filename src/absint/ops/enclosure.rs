//! The shared vocabulary of the operators: the [`ScalarOp`] trait every scalar operator
//! implements, its [`LinearBound`] enclosure, and the min-range construction of that enclosure
//! from the candidate extrema of `e(x) = f(x) − λx` (see the [module docs](super)).

use crate::absint::rounding::{up, ETA, LIBM_ULPS, UNIT_ROUNDOFF};
use crate::absint::AbsintError;

/// A scalar function the abstract domains can enclose: the same methods for every operator.
pub trait ScalarOp: Copy {
    /// Short name for messages.
    fn name(self) -> &'static str;

    /// The concrete f64 value.
    fn eval(self, x: f64) -> f64;

    /// The derivative (the concrete adjoint; one-sided choice at kinks).
    fn derivative(self, x: f64) -> f64;

    /// `(rel, abs)` such that the f64 value [`ScalarOp::eval`] computes at a float `x` is within
    /// `rel·|f(x)| + abs` of the exact `f(x)`. Transformers add this to cover the concrete f64
    /// evaluation, not only the exact function.
    fn concrete_error(self) -> (f64, f64);

    /// The enclosure over `[l, u]`, for `l ≤ u`, neither NaN ([`ScalarOp::bound`] checks).
    fn enclosure(self, l: f64, u: f64) -> Result<LinearBound, AbsintError>;

    /// The enclosure of `f` over `[l, u]` (expects `l ≤ u`, both finite). A NaN or reversed
    /// range (a diverged abstraction) is an error, so the part is reported unverified, never
    /// safe; so is an enclosure whose slope, center or radius is not finite (an infinite input
    /// range, or `1/x²` overflowing near 0), because `f64::max` and friends would silently turn
    /// a NaN radius into a small one further on, and so is one whose derivatives are not finite.
    fn bound(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        if l.is_nan() || u.is_nan() || l > u {
            return Err(AbsintError::NotAnInterval {
                what: self.name(),
                lo: l,
                hi: u,
            });
        }
        let b = self.enclosure(l, u)?;
        let finite = |v: &[f64]| v.iter().all(|x| x.is_finite());
        // The derivatives too: one non-finite gradient entry would make the optimizer skip
        // the whole partition's step, silently.
        if finite(&[b.lambda, b.mu, b.beta])
            && finite(&b.d_lambda)
            && finite(&b.d_mu)
            && finite(&b.d_beta)
        {
            Ok(b)
        } else {
            Err(AbsintError::Overflow {
                what: self.name(),
                lo: l,
                hi: u,
            })
        }
    }
}

/// `f(x) ∈ λ·x + μ + β·ε_new` for every `x ∈ [l, u]` and some `ε_new ∈ [−1, 1]`, with the
/// partial derivatives of `λ, μ, β` in `(l, u)` (index 0: `∂/∂l`, 1: `∂/∂u`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LinearBound {
    pub lambda: f64,
    pub mu: f64,
    /// Half-width of the error band, already including the rounding margin (≥ 0).
    pub beta: f64,
    pub d_lambda: [f64; 2],
    pub d_mu: [f64; 2],
    pub d_beta: [f64; 2],
}

/// `(rel, abs)` of a libm function: off by at most [`LIBM_ULPS`] ulps (an ulp of `y` is at most
/// `2u·|y|`, or `η` below the normal range).
pub fn libm_error() -> (f64, f64) {
    let ulps = f64::from(LIBM_ULPS);
    (2.0 * ulps * UNIT_ROUNDOFF, ulps * ETA)
}

/// `(rel, abs)` of one correctly rounded f64 operation (`x·x`, `1/x`).
pub fn one_rounding_error() -> (f64, f64) {
    (UNIT_ROUNDOFF, ETA)
}

/// Which endpoint a candidate extremum is tied to (it moves with `l`, with `u`, or with neither).
#[derive(Debug, Clone, Copy, PartialEq)]
pub(crate) enum At {
    Lower,
    Upper,
    Fixed,
}

/// The range `{λx + μ + βε : x ∈ [l, u], ε ∈ [−1, 1]}` of an enclosure.
pub(crate) fn enclosure_range(b: &LinearBound, l: f64, u: f64) -> (f64, f64) {
    let (a, c) = (b.lambda * l, b.lambda * u);
    (a.min(c) + b.mu - b.beta, a.max(c) + b.mu + b.beta)
}

/// μ, β from the extremes of `e(x) = f(x) − λx` over the candidates, with Danskin derivatives.
pub(crate) fn from_candidates<O: ScalarOp>(
    op: O,
    l: f64,
    u: f64,
    lambda: f64,
    d_lambda: [f64; 2],
    cands: &[(f64, At)],
) -> LinearBound {
    let mut vals = [(0.0, 0.0, At::Fixed); 8];
    let mut many = Vec::new();
    let vals: &mut [(f64, f64, At)] = if cands.len() <= vals.len() {
        &mut vals[..cands.len()]
    } else {
        many.resize(cands.len(), (0.0, 0.0, At::Fixed));
        &mut many
    };
    for (v, &(x, at)) in vals.iter_mut().zip(cands) {
        *v = (x, op.eval(x), at);
    }
    let slopes = [op.derivative(l), op.derivative(u)];
    from_values(l, u, lambda, d_lambda, slopes, vals)
}

/// [`from_candidates`] with the function values `(x, f(x), anchor)` and `f'(l), f'(u)` given.
pub(crate) fn from_values(
    l: f64,
    u: f64,
    lambda: f64,
    d_lambda: [f64; 2],
    slopes: [f64; 2],
    vals: &[(f64, f64, At)],
) -> LinearBound {
    let (mut e_max, mut e_min) = (f64::NEG_INFINITY, f64::INFINITY);
    let (mut at_max, mut at_min) = ((vals[0].0, vals[0].2), (vals[0].0, vals[0].2));
    let mut f_abs: f64 = 0.0;
    for &(x, fx, at) in vals {
        f_abs = f_abs.max(fx.abs());
        let e = fx - lambda * x;
        if e > e_max {
            e_max = e;
            at_max = (x, at);
        }
        if e < e_min {
            e_min = e;
            at_min = (x, at);
        }
    }
    let de = |(x, at): (f64, At)| -> [f64; 2] {
        let mut d = [-x * d_lambda[0], -x * d_lambda[1]];
        match at {
            At::Lower => d[0] += slopes[0] - lambda,
            At::Upper => d[1] += slopes[1] - lambda,
            At::Fixed => {}
        }
        d
    };
    let (dmax, dmin) = (de(at_max), de(at_min));
    let mu = 0.5 * (e_max + e_min);
    let beta = 0.5 * (e_max - e_min);
    let x_abs = l.abs().max(u.abs());
    let u8 = 8.0 * UNIT_ROUNDOFF;
    let margin =
        u8 * (f_abs + lambda.abs() * x_abs) + 2.0 * UNIT_ROUNDOFF * (mu.abs() + beta) + 4.0 * ETA;
    LinearBound {
        lambda,
        mu,
        // A NaN β (never expected; `bound` refuses it) must not become 0 through `max`.
        beta: if beta.is_nan() {
            f64::NAN
        } else {
            up(up(beta.max(0.0)) + up(margin))
        },
        d_lambda,
        d_mu: [0.5 * (dmax[0] + dmin[0]), 0.5 * (dmax[1] + dmin[1])],
        d_beta: [0.5 * (dmax[0] - dmin[0]), 0.5 * (dmax[1] - dmin[1])],
    }
}
