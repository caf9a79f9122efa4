//! `sin` and `cos`: value, interval range, and the chord enclosure (flat where the chord would
//! range past `[−1, 1]`).

use super::enclosure::{enclosure_range, from_candidates, libm_error, At, LinearBound, ScalarOp};
use crate::absint::rounding::{down_n, up_n, LIBM_ULPS};
use crate::absint::AbsintError;
use crate::absint::Interval;
use std::f64::consts::{FRAC_PI_2, PI, TAU};

/// How far past `[−1, 1]` a sin/cos chord enclosure may reach before the flat enclosure (the
/// exact range) replaces it.
pub const PERIODIC_OVERSHOOT: f64 = 1e-2;

/// `sin x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Sin;

/// `cos x`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Cos;

impl ScalarOp for Sin {
    fn name(self) -> &'static str {
        "sin"
    }

    /// libm's `sin`.
    #[inline]
    fn eval(self, x: f64) -> f64 {
        x.sin()
    }

    /// `cos x`.
    #[inline]
    fn derivative(self, x: f64) -> f64 {
        x.cos()
    }

    /// libm's error.
    fn concrete_error(self) -> (f64, f64) {
        libm_error()
    }

    fn enclosure(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        Ok(periodic_enclosure(self, l, u))
    }
}

impl ScalarOp for Cos {
    fn name(self) -> &'static str {
        "cos"
    }

    /// libm's `cos`.
    #[inline]
    fn eval(self, x: f64) -> f64 {
        x.cos()
    }

    /// `−sin x`.
    #[inline]
    fn derivative(self, x: f64) -> f64 {
        -x.sin()
    }

    /// libm's error.
    fn concrete_error(self) -> (f64, f64) {
        libm_error()
    }

    fn enclosure(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        Ok(periodic_enclosure(self, l, u))
    }
}

/// What sets sin and cos apart in their enclosure: the slope's formula and the stationary points.
trait Wave: ScalarOp {
    const IS_SIN: bool;
}

impl Wave for Sin {
    const IS_SIN: bool = true;
}

impl Wave for Cos {
    const IS_SIN: bool = false;
}

/// `sin(h)/h`, accurate near 0.
fn sinc(h: f64) -> f64 {
    if h.abs() < 1e-4 {
        let h2 = h * h;
        1.0 - h2 / 6.0 + h2 * h2 / 120.0
    } else {
        h.sin() / h
    }
}

/// `d/dh sinc(h) = (h cos h − sin h)/h²`, accurate near 0.
fn sinc_prime(h: f64) -> f64 {
    if h.abs() < 1e-4 {
        -h / 3.0 + h * h * h / 30.0
    } else {
        (h * h.cos() - h.sin()) / (h * h)
    }
}

/// The enclosure of `op` (sin or cos) over `[l, u]` (`l ≤ u`, not NaN).
fn periodic_enclosure<W: Wave>(op: W, l: f64, u: f64) -> LinearBound {
    let x_abs = l.abs().max(u.abs());
    if x_abs.is_nan() || x_abs >= 1e6 || u - l > 64.0 * PI {
        return trivial_periodic_bound();
    }
    let (m, h) = (0.5 * (l + u), 0.5 * (u - l));
    let (sm, cm) = m.sin_cos();
    let (s, sp) = (sinc(h), sinc_prime(h));
    // sin: λ = cos m · sinc h; cos: λ = −sin m · sinc h
    let (lam, dm, dh) = if W::IS_SIN {
        (cm * s, -sm * s, cm * sp)
    } else {
        (-sm * s, -cm * s, -sm * sp)
    };
    let dl = [0.5 * (dm - dh), 0.5 * (dm + dh)];
    let chord = periodic_bound(op, l, u, lam, dl);
    // sin and cos lie in [−1, 1], but the chord's enclosure can reach past it (to ±1.21 on a
    // half period): its range is intersected with [−1, 1] by taking the flat enclosure (λ = 0,
    // range exactly f's range on [l, u]) instead, so that a wide angle range does not inflate
    // the products and quotients downstream. An overshoot below `PERIODIC_OVERSHOOT` (the
    // chord's tilt near an extremum, where the chord keeps the correlation with x at a
    // negligible cost) keeps the chord.
    let (lo, hi) = enclosure_range(&chord, l, u);
    if lo < -1.0 - PERIODIC_OVERSHOOT || hi > 1.0 + PERIODIC_OVERSHOOT {
        return periodic_bound(op, l, u, 0.0, [0.0, 0.0]);
    }
    chord
}

/// `sin, cos ∈ [−1, 1]`: slope 0, no correlation, used for huge or far-away ranges.
fn trivial_periodic_bound() -> LinearBound {
    LinearBound {
        lambda: 0.0,
        mu: 0.0,
        beta: 1.0,
        d_lambda: [0.0; 2],
        d_mu: [0.0; 2],
        d_beta: [0.0; 2],
    }
}

/// The sin or cos enclosure of slope `lam` (with `∂λ/∂(l, u)` = `d_lambda`) over `[l, u]`:
/// the candidates of `e(x) = f(x) − λx` are the endpoints and the interior points with
/// `f'(x) = λ` (`±acos λ + 2kπ` for sin, `asin(−λ)`, `π − asin(−λ)` + 2kπ for cos).
fn periodic_bound<W: Wave>(op: W, l: f64, u: f64, lam: f64, d_lambda: [f64; 2]) -> LinearBound {
    let lc = lam.clamp(-1.0, 1.0);
    let bases = if W::IS_SIN {
        let r = lc.acos();
        [r, -r]
    } else {
        let r = (-lc).asin();
        [r, PI - r]
    };
    let mut many: Vec<(f64, At)> = Vec::with_capacity(8);
    many.extend([(l, At::Lower), (u, At::Upper)]);
    for b in bases {
        let mut k = ((l - b) / TAU).ceil();
        loop {
            let x = b + k * TAU;
            if x > u {
                break;
            }
            if x >= l {
                many.push((x, At::Fixed));
            }
            k += 1.0;
        }
    }
    from_candidates(op, l, u, lam, d_lambda, &many)
}

impl Interval {
    /// `sin(x)`: endpoint values plus ±1 where a maximum `π/2 + 2kπ` or a minimum `−π/2 + 2kπ`
    /// lies in the interval. The extremum test is widened by a relative 1e-12 so that a rounding
    /// of `2kπ` can only add an extremum, never lose one.
    pub fn sin(&self) -> Interval {
        periodic_range(self, f64::sin, FRAC_PI_2)
    }

    /// `cos(x)`: like [`Interval::sin`], with maxima at `2kπ` and minima at `π + 2kπ`.
    pub fn cos(&self) -> Interval {
        periodic_range(self, f64::cos, 0.0)
    }
}

/// Range of sin or cos (a shifted sine whose maxima sit at `max_at + 2kπ`) over `x`.
fn periodic_range(x: &Interval, f: fn(f64) -> f64, max_at: f64) -> Interval {
    if !(x.lo.is_finite() && x.hi.is_finite()) || x.width() >= TAU {
        return Interval::new(-1.0, 1.0);
    }
    let (a, b) = (f(x.lo), f(x.hi));
    let mut lo = down_n(a.min(b), LIBM_ULPS).max(-1.0);
    let mut hi = up_n(a.max(b), LIBM_ULPS).min(1.0);
    let slack = 1e-12 * (1.0 + x.lo.abs().max(x.hi.abs()));
    if contains_periodic_point(x, max_at, slack) {
        hi = 1.0;
    }
    if contains_periodic_point(x, max_at + PI, slack) {
        lo = -1.0;
    }
    Interval::new(lo, hi)
}

/// Whether some `p + 2kπ` lies in `[lo − slack, hi + slack]`.
fn contains_periodic_point(x: &Interval, p: f64, slack: f64) -> bool {
    let k = ((x.lo - slack - p) / TAU).ceil();
    p + k * TAU <= x.hi + slack
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::UnaryOp;
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn sin_and_cos_enclosures_contain_f_on_sampled_points_of_their_range() {
        check_enclosure_contains(UnaryOp::Sin, 7);
        check_enclosure_contains(UnaryOp::Cos, 8);
    }

    #[test]
    fn sin_and_cos_intervals_contain_every_sampled_value() {
        check_interval_contains(|x| x.sin(), |x| Sin.eval(x), 1);
        check_interval_contains(|x| x.cos(), |x| Cos.eval(x), 2);
    }

    #[test]
    fn sin_and_cos_forms_contain_every_sampled_value() {
        check_form_contains(UnaryOp::Sin, 31);
        check_form_contains(UnaryOp::Cos, 32);
    }

    #[test]
    fn sin_and_cos_enclosure_derivatives_match_central_differences() {
        check_enclosure_derivatives(
            UnaryOp::Sin,
            // the last one is flat (clamped)
            &[(0.3, 1.1), (-2.0, 1.4), (-1.4, 1.6)],
        );
        check_enclosure_derivatives(UnaryOp::Cos, &[(-1.0, 2.5), (-0.4, 2.5)]);
    }

    #[test]
    fn sin_and_cos_form_backward_match_finite_differences() {
        check_form_gradient(UnaryOp::Sin, 41);
        check_form_gradient(UnaryOp::Cos, 42);
    }

    #[test]
    fn sin_chord_on_a_symmetric_eighth_period_has_the_hand_computed_error() {
        // On [−π/4, π/4], chord slope λ = sin(π/4)/(π/4); e(x) = sin x − λx peaks at acos λ.
        // (On [−π/2, π/2] the chord would range past ±1, so the flat enclosure is taken.)
        let b = UnaryOp::Sin.bound(-PI / 4.0, PI / 4.0).unwrap();
        let lam = (PI / 4.0).sin() / (PI / 4.0);
        let xs = lam.acos();
        let expected_beta = xs.sin() - lam * xs;
        assert!((b.lambda - lam).abs() < 1e-15);
        assert!(b.mu.abs() < 1e-15);
        assert!((b.beta - expected_beta).abs() < 1e-14);
    }

    #[test]
    fn sin_and_cos_enclosures_never_range_past_one_by_more_than_the_overshoot() {
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        let mut flat = 0;
        for op in [UnaryOp::Sin, UnaryOp::Cos] {
            for _ in 0..5000 {
                let (l, u) = random_range(&mut rng);
                let b = op.bound(l, u).unwrap();
                let (lo, hi) = enclosure_range(&b, l, u);
                let tol = PERIODIC_OVERSHOOT + 1e-12;
                assert!(
                    lo >= -1.0 - tol && hi <= 1.0 + tol,
                    "{} on [{l}, {u}]: enclosure range [{lo}, {hi}]",
                    op.name()
                );
                flat += usize::from(b.lambda == 0.0 && u - l > 0.5);
            }
        }
        assert!(flat > 100, "the clamped case was exercised {flat} times");
    }

    #[test]
    fn sin_on_a_half_period_takes_the_flat_enclosure_with_the_exact_range() {
        // The chord on [−π/2, π/2] ranges over ±1.21; the flat enclosure is sin's range [−1, 1].
        let (l, u) = (-1.4, 1.6);
        let b = UnaryOp::Sin.bound(l, u).unwrap();
        assert_eq!(b.lambda, 0.0);
        let (lo, hi) = enclosure_range(&b, l, u);
        assert!(
            (lo - l.sin()).abs() < 1e-12 && (hi - 1.0).abs() < 1e-12,
            "[{lo}, {hi}]"
        );
        // On a narrow range the chord (slope ≈ cos m) is kept.
        let b = UnaryOp::Sin.bound(0.1, 0.3).unwrap();
        assert!((b.lambda - 0.2f64.cos() * (0.1f64.sin() / 0.1)).abs() < 1e-12);
    }

    #[test]
    fn sin_and_cos_intervals_reach_their_extrema_inside_the_interval() {
        let s = Interval::new(1.0, 2.0).sin();
        assert_eq!(s.hi, 1.0);
        assert!(s.lo <= 1f64.sin() && s.lo > 0.8);
        let c = Interval::new(3.0, 3.5).cos();
        assert_eq!(c.lo, -1.0);
        assert_eq!(Interval::new(-0.1, 0.1).cos().hi, 1.0);
        let narrow = Interval::new(0.2, 0.3).sin();
        assert!(narrow.hi < 0.3 && narrow.lo > 0.19);
    }
}
