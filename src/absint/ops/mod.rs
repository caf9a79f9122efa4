//! The nonlinear operators, one file each (or per family), every one with the same meanings side
//! by side, as auto_LiRPA gives every operator one class: its concrete f64 value and derivative
//! (the concrete adjoint), the error of that f64 value, its min-range / DeepZ linear enclosure
//! with the partial derivatives its adjoints use (the [`ScalarOp`] methods `eval`,
//! `derivative`, `concrete_error`, `enclosure`), its interval transformer (an `impl Interval`
//! method), and, for the network activations, its DeepPoly lines (`deeppoly_relaxation`).
//! [`elementwise`] applies any operator's enclosure to the rows of a zonotope and to an affine
//! form, with the backward of both; the binary operators ([`product`], [`division`]) define
//! their affine-form transformers and adjoints in their own files.
//!
//! | file | operators |
//! |---|---|
//! | [`trig`] | sin, cos |
//! | [`tanh`] | tanh (an activation: DeepPoly lines too) |
//! | [`exp`] | exp |
//! | [`square`] | `x²` |
//! | [`relu`] | `max(x, 0)` (an activation: DeepPoly lines too) |
//! | [`clip`] | `min(max(x, lo), hi)`, and the row clip of an action zonotope |
//! | [`product`] | `x·y` on intervals and affine forms |
//! | [`division`] | `1/x` and `x/y` |
//!
//! [`UnaryOp`] names the scalar operators of the dynamics expressions and the policies and
//! dispatches each [`ScalarOp`] method to the operator's file, so both use the same definitions.
//!
//! The enclosure is built the same way for every function (min-range affine arithmetic,
//! algorithms.md §2): pick a slope `λ(l, u)`, collect every point where the error
//! `e(x) = f(x) − λx` can have an extremum on `[l, u]` (the endpoints, the interior points with
//! `f'(x) = λ`, and the kinks of piecewise-linear functions), then
//! `μ = ½(e_max + e_min)` and `β = ½(e_max − e_min)`.
//!
//! | op | slope λ | why |
//! |---|---|---|
//! | sin, cos | chord `(f(u) − f(l))/(u − l)`, computed stably as `f'(m)·sinc(h)` (`m`, `h` = midpoint, half-width); 0 when the chord's range would leave `[−1, 1]` (by more than [`trig::PERIODIC_OVERSHOOT`]) | Chebyshev-like: smallest β for wide ranges; the flat case keeps the range inside `[−1, 1]`; interior candidates `±acos λ + 2kπ` (sin), `asin(−λ)`, `π − asin(−λ)` + 2kπ (cos) |
//! | tanh | `min(g'(l), g'(u))` (DeepZ, §1b) | `e` is monotone, so the result's range is exactly `[g(l), g(u)]` |
//! | exp | `exp(l)` (min-range) | same: range stays `[e^l, e^u]` |
//! | square | `l + u` (chord = tangent at the midpoint) | smooth in `(l, u)`; β = `(u − l)²/8` |
//! | recip | `−1/max(|l|,|u|)²` (min-range) | range stays `[1/u, 1/l]`; an error if `0 ∈ [l, u]` |
//! | clip, relu | chord | exact when the range misses the kinks; DeepZ's ReLU in the mixed case |
//!
//! Gradients (Danskin): `e_max` is differentiated at the candidate that attains it, holding the
//! choice fixed. With `x*` that candidate, `∂e_max/∂l = −x*·∂λ/∂l + [x* = l]·(f'(l) − λ)` and the
//! same for `u`; interior and kink candidates contribute only through `λ` (`e'(x*) = 0` there, or
//! the kink does not move).
//!
//! Soundness margin: `β` is widened by `8u·(max|f(x*)| + |λ|·max(|l|,|u|)) + 2u(|μ| + β) + 4η`,
//! which covers the libm error of `f` (≤ 2 ulp), the rounding of `λx*`, `e`, `μ`, `β`, and the
//! second-order error of interior candidates that are only approximately stationary. The margin has
//! no derivative.
//!
//! DeepPoly lines: see [`lines`].

pub mod clip;
pub mod division;
pub mod elementwise;
pub mod enclosure;
pub mod exp;
pub mod lines;
pub mod product;
pub mod relu;
pub mod square;
pub mod tanh;
pub mod trig;

#[cfg(test)]
pub(crate) mod testing;

pub use elementwise::{ElementwiseSaved, UnarySaved};
pub use enclosure::{LinearBound, ScalarOp};

use super::AbsintError;

/// A scalar operator of the dynamics expressions and the policies (see the module docs).
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum UnaryOp {
    Sin,
    Cos,
    Tanh,
    Exp,
    Square,
    /// `1/x`; the range must exclude 0.
    Recip,
    /// `max(x, 0)`.
    Relu,
    /// `min(max(x, lo), hi)`.
    Clip {
        lo: f64,
        hi: f64,
    },
}

/// Calls `$method` of the operator `$op` names (each is a unit struct, or `Clip` with its bounds).
macro_rules! dispatch {
    ($op:expr, $method:ident ($($arg:expr),*)) => {
        match $op {
            UnaryOp::Sin => trig::Sin.$method($($arg),*),
            UnaryOp::Cos => trig::Cos.$method($($arg),*),
            UnaryOp::Tanh => tanh::Tanh.$method($($arg),*),
            UnaryOp::Exp => exp::Exp.$method($($arg),*),
            UnaryOp::Square => square::Square.$method($($arg),*),
            UnaryOp::Recip => division::Recip.$method($($arg),*),
            UnaryOp::Relu => relu::Relu.$method($($arg),*),
            UnaryOp::Clip { lo, hi } => clip::Clip { lo, hi }.$method($($arg),*),
        }
    };
}

impl ScalarOp for UnaryOp {
    fn name(self) -> &'static str {
        dispatch!(self, name())
    }

    #[inline]
    fn eval(self, x: f64) -> f64 {
        dispatch!(self, eval(x))
    }

    #[inline]
    fn derivative(self, x: f64) -> f64 {
        dispatch!(self, derivative(x))
    }

    fn concrete_error(self) -> (f64, f64) {
        dispatch!(self, concrete_error())
    }

    fn enclosure(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        dispatch!(self, enclosure(l, u))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn extreme_ranges_give_an_error_or_a_finite_sound_enclosure() {
        let ops = [
            UnaryOp::Sin,
            UnaryOp::Cos,
            UnaryOp::Tanh,
            UnaryOp::Exp,
            UnaryOp::Square,
            UnaryOp::Recip,
            UnaryOp::Relu,
            UnaryOp::Clip { lo: -1.0, hi: 1.0 },
        ];
        let ranges = [
            (1e-300, 1e-299),
            (1e-160, 2e-160),
            (5e-324, 1e-323),
            (-2e-160, -1e-160),
            (f64::NEG_INFINITY, 0.5),
            (-0.5, f64::INFINITY),
            (1e150, 1e154),
            (-1e300, 1e300),
        ];
        for op in ops {
            for (l, u) in ranges {
                let Ok(b) = op.bound(l, u) else { continue };
                assert!(
                    b.lambda.is_finite() && b.mu.is_finite() && b.beta.is_finite(),
                    "{op:?} on [{l}, {u}]: {b:?}"
                );
                for k in 0..=100 {
                    let x = l + (u - l) * (k as f64 / 100.0);
                    let x = if x.is_finite() {
                        x.clamp(l, u)
                    } else {
                        continue;
                    };
                    let fx = op.eval(x);
                    let residual = (fx - (b.lambda * x + b.mu)).abs();
                    assert!(
                        residual <= b.beta,
                        "{op:?} on [{l}, {u}] at {x}: {residual} > {}",
                        b.beta
                    );
                }
            }
        }
    }

    #[test]
    fn a_nan_or_reversed_range_is_an_error_not_a_bound() {
        for op in testing::OPS {
            for (l, u) in [(f64::NAN, f64::NAN), (0.0, f64::NAN), (1.0, 0.0)] {
                assert!(
                    matches!(op.bound(l, u), Err(AbsintError::NotAnInterval { .. })),
                    "{op:?} on [{l}, {u}]"
                );
            }
        }
    }
}
