//! `tanh`, a policy activation and a dynamics function: value, interval range, the DeepZ
//! enclosure (slope `min(g'(l), g'(u))`) and the DeepPoly lines.
//!
//! DeepPoly lines (algorithms.md §1a), on a range wider than the degenerate one:
//!
//! | case | lower | upper |
//! |---|---|---|
//! | `0 ≤ l` | chord through `(l, g(l))` | tangent at `u` |
//! | `u ≤ 0` | tangent at `l` | chord through `(u, g(u))` |
//! | `l < 0 < u` | slope `λ' = min(g'(l), g'(u))` through `(l, g(l))` | slope `λ'` through `(u, g(u))` |

use super::enclosure::{from_values, libm_error, At, LinearBound, ScalarOp};
use super::lines::{deeppoly_neuron, Anchor, Endpoints, Line};
use crate::absint::rounding::{down_n, up_n, LIBM_ULPS};
use crate::absint::AbsintError;
use crate::absint::Interval;

/// `tanh x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Tanh;

impl ScalarOp for Tanh {
    fn name(self) -> &'static str {
        "tanh"
    }

    /// libm's `tanh`.
    #[inline]
    fn eval(self, x: f64) -> f64 {
        x.tanh()
    }

    /// `1 − tanh² x`.
    #[inline]
    fn derivative(self, x: f64) -> f64 {
        let t = x.tanh();
        1.0 - t * t
    }

    /// libm's error.
    fn concrete_error(self) -> (f64, f64) {
        libm_error()
    }

    fn enclosure(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        Ok(tanh_enclosure(l, u))
    }
}

/// The DeepZ tanh enclosure over `[l, u]` with two libm calls (the policy hot path).
fn tanh_enclosure(l: f64, u: f64) -> LinearBound {
    let (tl, tu) = (l.tanh(), u.tanh());
    let (gl, gu) = (1.0 - tl * tl, 1.0 - tu * tu);
    let (lambda, d_lambda) = if gl <= gu {
        (gl, [-2.0 * tl * gl, 0.0])
    } else {
        (gu, [0.0, -2.0 * tu * gu])
    };
    from_values(
        l,
        u,
        lambda,
        d_lambda,
        [gl, gu],
        &[(l, tl, At::Lower), (u, tu, At::Upper)],
    )
}

impl Interval {
    /// `tanh(x)` (monotone), widened by the libm error and clamped to `[−1, 1]`.
    pub fn tanh(&self) -> Interval {
        Interval::new(
            down_n(self.lo.tanh(), LIBM_ULPS).max(-1.0),
            up_n(self.hi.tanh(), LIBM_ULPS).min(1.0),
        )
    }
}

/// `(g, g', g'')` at `x` with one libm call.
#[inline]
pub(crate) fn deeppoly_point(x: f64) -> (f64, f64, f64) {
    let t = x.tanh();
    let d = 1.0 - t * t;
    (t, d, -2.0 * t * d)
}

/// The lower and upper DeepPoly lines (the table of the module docs).
#[inline]
pub(crate) fn deeppoly_lines(e: &Endpoints) -> (Line, Line) {
    let [l, u] = e.x;
    let tangent_u = Line::new(e.d[1], Anchor::Upper, [0.0, e.dd[1]]);
    let tangent_l = Line::new(e.d[0], Anchor::Lower, [e.dd[0], 0.0]);
    if l >= 0.0 {
        (Line::chord(e, Anchor::Lower), tangent_u)
    } else if u <= 0.0 {
        (tangent_l, Line::chord(e, Anchor::Upper))
    } else {
        let (s, ds) = if e.d[0] <= e.d[1] {
            (e.d[0], [e.dd[0], 0.0])
        } else {
            (e.d[1], [0.0, e.dd[1]])
        };
        (
            Line::new(s, Anchor::Lower, ds),
            Line::new(s, Anchor::Upper, ds),
        )
    }
}

/// The DeepPoly neuron `y = tanh x` over `[l, u]`.
#[inline]
pub(crate) fn deeppoly_relaxation(l: f64, u: f64) -> (Endpoints, Line, Line) {
    deeppoly_neuron(deeppoly_point, deeppoly_lines, l, u)
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::UnaryOp;
    use super::*;

    #[test]
    fn tanh_enclosure_contains_tanh_on_sampled_points_of_its_range() {
        check_enclosure_contains(UnaryOp::Tanh, 9);
    }

    #[test]
    fn tanh_interval_contains_every_sampled_value() {
        check_interval_contains(|x| x.tanh(), |x| Tanh.eval(x), 3);
    }

    #[test]
    fn tanh_form_contains_every_sampled_value() {
        check_form_contains(UnaryOp::Tanh, 33);
    }

    #[test]
    fn tanh_deeppoly_lines_bound_tanh_on_sampled_points() {
        check_deeppoly_lines_contain(deeppoly_relaxation, |x| Tanh.eval(x), 51);
    }

    #[test]
    fn tanh_enclosure_derivatives_match_central_differences() {
        check_enclosure_derivatives(UnaryOp::Tanh, &[(-0.7, 0.4), (0.2, 0.9)]);
    }

    #[test]
    fn tanh_form_backward_matches_finite_differences() {
        check_form_gradient(UnaryOp::Tanh, 43);
    }

    #[test]
    fn tanh_deeppoly_line_derivatives_match_central_differences() {
        // Every case of the table: positive, negative, mixed with either endpoint steeper.
        check_deeppoly_line_derivatives(
            deeppoly_relaxation,
            &[(0.2, 0.9), (-1.3, -0.1), (-0.4, 1.1), (-1.2, 0.3)],
        );
    }

    #[test]
    fn tanh_keeps_the_exact_range() {
        // DeepZ: the enclosure's range equals [tanh l, tanh u] up to the margin.
        let (l, u) = (-0.3, 1.2);
        let b = UnaryOp::Tanh.bound(l, u).unwrap();
        let lo = b.lambda * l + b.mu - b.beta;
        let hi = b.lambda * u + b.mu + b.beta;
        assert!((lo - l.tanh()).abs() < 1e-12 && (hi - u.tanh()).abs() < 1e-12);
    }
}
