//! Linear enclosures of scalar nonlinear functions: `f(x) ∈ λx + μ + β·ε_new` for `x ∈ [l, u]`.
//!
//! One [`UnaryOp`] per function, each with its concrete value, derivative and abstract bound side
//! by side. The bound is built the same way for every function (min-range affine arithmetic,
//! algorithms.md §2): pick a slope `λ(l, u)`, collect every point where the error
//! `e(x) = f(x) − λx` can have an extremum on `[l, u]` (the endpoints, the interior points with
//! `f'(x) = λ`, and the kinks of piecewise-linear functions), then
//! `μ = ½(e_max + e_min)` and `β = ½(e_max − e_min)`.
//!
//! | op | slope λ | why |
//! |---|---|---|
//! | sin, cos | chord `(f(u) − f(l))/(u − l)`, computed stably as `f'(m)·sinc(h)` (`m`, `h` = midpoint, half-width); 0 when the chord's range would leave `[−1, 1]` (by more than [`PERIODIC_OVERSHOOT`]) | Chebyshev-like: smallest β for wide ranges; the flat case keeps the range inside `[−1, 1]`; interior candidates `±acos λ + 2kπ` (sin), `asin(−λ)`, `π − asin(−λ)` + 2kπ (cos) |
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

use super::rounding::{up, ETA, UNIT_ROUNDOFF};
use super::AbsintError;
use std::f64::consts::{PI, TAU};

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

/// How far past `[−1, 1]` a sin/cos chord enclosure may reach before the flat enclosure (the
/// exact range) replaces it.
pub const PERIODIC_OVERSHOOT: f64 = 1e-2;

/// A scalar function the abstract domains can enclose.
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

/// Which endpoint a candidate extremum is tied to (it moves with `l`, with `u`, or with neither).
#[derive(Debug, Clone, Copy, PartialEq)]
enum At {
    Lower,
    Upper,
    Fixed,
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

impl UnaryOp {
    /// Short name for messages.
    pub fn name(self) -> &'static str {
        match self {
            UnaryOp::Sin => "sin",
            UnaryOp::Cos => "cos",
            UnaryOp::Tanh => "tanh",
            UnaryOp::Exp => "exp",
            UnaryOp::Square => "square",
            UnaryOp::Recip => "reciprocal",
            UnaryOp::Relu => "relu",
            UnaryOp::Clip { .. } => "clip",
        }
    }

    /// `(rel, abs)` such that the f64 value [`UnaryOp::eval`] computes at a float `x` is within
    /// `rel·|f(x)| + abs` of the exact `f(x)`: libm functions are off by at most
    /// [`LIBM_ULPS`](super::rounding::LIBM_ULPS) ulps (an ulp of `y` is at most `2u·|y|`, or
    /// `η` below the normal range), `x·x` and `1/x` by one rounding, relu and clip are exact.
    /// Transformers add this to cover the concrete f64 evaluation, not only the exact function.
    pub fn concrete_error(self) -> (f64, f64) {
        use super::rounding::{ETA, LIBM_ULPS, UNIT_ROUNDOFF};
        let ulps = f64::from(LIBM_ULPS);
        match self {
            UnaryOp::Sin | UnaryOp::Cos | UnaryOp::Tanh | UnaryOp::Exp => {
                (2.0 * ulps * UNIT_ROUNDOFF, ulps * ETA)
            }
            UnaryOp::Square | UnaryOp::Recip => (UNIT_ROUNDOFF, ETA),
            UnaryOp::Relu | UnaryOp::Clip { .. } => (0.0, 0.0),
        }
    }

    /// The concrete function value.
    pub fn eval(self, x: f64) -> f64 {
        match self {
            UnaryOp::Sin => x.sin(),
            UnaryOp::Cos => x.cos(),
            UnaryOp::Tanh => x.tanh(),
            UnaryOp::Exp => x.exp(),
            UnaryOp::Square => x * x,
            UnaryOp::Recip => 1.0 / x,
            UnaryOp::Relu => x.max(0.0),
            UnaryOp::Clip { lo, hi } => x.max(lo).min(hi),
        }
    }

    /// The derivative (one-sided choice at kinks: 0 at `x = lo`, `x = hi`, `x = 0` for relu).
    pub fn derivative(self, x: f64) -> f64 {
        match self {
            UnaryOp::Sin => x.cos(),
            UnaryOp::Cos => -x.sin(),
            UnaryOp::Tanh => {
                let t = x.tanh();
                1.0 - t * t
            }
            UnaryOp::Exp => x.exp(),
            UnaryOp::Square => 2.0 * x,
            UnaryOp::Recip => -1.0 / (x * x),
            UnaryOp::Relu => f64::from(x > 0.0),
            UnaryOp::Clip { lo, hi } => f64::from(lo < x && x < hi),
        }
    }

    /// The enclosure of `f` over `[l, u]` (expects `l ≤ u`, both finite). A NaN or reversed range
    /// (a diverged abstraction) is an error, so the part is reported unverified, never safe; so
    /// is an enclosure whose slope, center or radius is not finite (an infinite input range, or
    /// `1/x²` overflowing near 0), because `f64::max` and friends would silently turn a NaN
    /// radius into a small one further on, and so is one whose derivatives are not finite.
    pub fn bound(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        let b = self.bound_unchecked(l, u)?;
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

    fn bound_unchecked(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        if l.is_nan() || u.is_nan() || l > u {
            return Err(AbsintError::NotAnInterval {
                what: self.name(),
                lo: l,
                hi: u,
            });
        }
        let x_abs = l.abs().max(u.abs());
        let mut cands: [(f64, At); 8] = [(l, At::Lower); 8];
        cands[1] = (u, At::Upper);
        let mut n = 2;
        let (lambda, d_lambda) = match self {
            UnaryOp::Sin | UnaryOp::Cos => {
                if x_abs.is_nan() || x_abs >= 1e6 || u - l > 64.0 * PI {
                    return Ok(trivial_periodic_bound());
                }
                let (m, h) = (0.5 * (l + u), 0.5 * (u - l));
                let (sm, cm) = m.sin_cos();
                let (s, sp) = (sinc(h), sinc_prime(h));
                // sin: λ = cos m · sinc h; cos: λ = −sin m · sinc h
                let (lam, dm, dh) = if self == UnaryOp::Sin {
                    (cm * s, -sm * s, cm * sp)
                } else {
                    (-sm * s, -cm * s, -sm * sp)
                };
                let dl = [0.5 * (dm - dh), 0.5 * (dm + dh)];
                let chord = periodic_bound(self, l, u, lam, dl);
                // sin and cos lie in [−1, 1], but the chord's enclosure can reach past it (to
                // ±1.21 on a half period): its range is intersected with [−1, 1] by taking the
                // flat enclosure (λ = 0, range exactly f's range on [l, u]) instead, so that a
                // wide angle range does not inflate the products and quotients downstream. An
                // overshoot below `PERIODIC_OVERSHOOT` (the chord's tilt near an extremum, where
                // the chord keeps the correlation with x at a negligible cost) keeps the chord.
                let (lo, hi) = enclosure_range(&chord, l, u);
                if lo < -1.0 - PERIODIC_OVERSHOOT || hi > 1.0 + PERIODIC_OVERSHOOT {
                    return Ok(periodic_bound(self, l, u, 0.0, [0.0, 0.0]));
                }
                return Ok(chord);
            }
            UnaryOp::Tanh => return Ok(tanh_bound(l, u)),
            UnaryOp::Exp => {
                if !u.exp().is_finite() {
                    return Err(AbsintError::Overflow {
                        what: "exp",
                        lo: l,
                        hi: u,
                    });
                }
                let el = l.exp();
                (el, [el, 0.0])
            }
            UnaryOp::Square => {
                cands[2] = (0.5 * (l + u), At::Fixed);
                n = 3;
                (l + u, [1.0, 1.0])
            }
            UnaryOp::Recip => {
                if l <= 0.0 && 0.0 <= u {
                    return Err(AbsintError::DivisionByZeroRange { lo: l, hi: u });
                }
                // −(1/u)², not −1/u²: u² underflows to 0 long before (1/u)² overflows.
                if l > 0.0 {
                    let r = 1.0 / u;
                    (-(r * r), [0.0, 2.0 * r * r * r])
                } else {
                    let r = 1.0 / l;
                    (-(r * r), [2.0 * r * r * r, 0.0])
                }
            }
            UnaryOp::Relu | UnaryOp::Clip { .. } => {
                let (lo, hi) = match self {
                    UnaryOp::Clip { lo, hi } => (lo, hi),
                    _ => (0.0, f64::INFINITY),
                };
                for kink in [lo, hi] {
                    if l < kink && kink < u {
                        cands[n] = (kink, At::Fixed);
                        n += 1;
                    }
                }
                let w = u - l;
                if w > 0.0 {
                    let lam = (self.eval(u) - self.eval(l)) / w;
                    (
                        lam,
                        [
                            (lam - self.derivative(l)) / w,
                            (self.derivative(u) - lam) / w,
                        ],
                    )
                } else {
                    (self.derivative(l), [0.0, 0.0])
                }
            }
        };
        Ok(from_candidates(self, l, u, lambda, d_lambda, &cands[..n]))
    }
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
fn periodic_bound(op: UnaryOp, l: f64, u: f64, lam: f64, d_lambda: [f64; 2]) -> LinearBound {
    let lc = lam.clamp(-1.0, 1.0);
    let bases = if op == UnaryOp::Sin {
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

/// The range `{λx + μ + βε : x ∈ [l, u], ε ∈ [−1, 1]}` of an enclosure.
fn enclosure_range(b: &LinearBound, l: f64, u: f64) -> (f64, f64) {
    let (a, c) = (b.lambda * l, b.lambda * u);
    (a.min(c) + b.mu - b.beta, a.max(c) + b.mu + b.beta)
}

/// μ, β from the extremes of `e(x) = f(x) − λx` over the candidates, with Danskin derivatives.
fn from_candidates(
    op: UnaryOp,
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
fn from_values(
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

/// The DeepZ tanh enclosure with two libm calls (the policy hot path).
fn tanh_bound(l: f64, u: f64) -> LinearBound {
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

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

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
    fn random_range(rng: &mut ChaCha8Rng) -> (f64, f64) {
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
        // 1/x on [1e-160, 2e-160] is [5e159, 1e160]: its slope −1/l² overflows, so it is an error,
        // never a bound with a NaN radius.
        assert!(UnaryOp::Recip.bound(1e-160, 2e-160).is_err());
        // Here λ = −1/u² is finite but its derivative 2/u³ overflows.
        assert!(UnaryOp::Recip.bound(1e-110, 2e-110).is_err());
        assert!(UnaryOp::Recip.bound(1e-90, 2e-90).is_ok());
    }

    #[test]
    fn a_nan_or_reversed_range_is_an_error_not_a_bound() {
        for op in OPS {
            for (l, u) in [(f64::NAN, f64::NAN), (0.0, f64::NAN), (1.0, 0.0)] {
                assert!(
                    matches!(op.bound(l, u), Err(AbsintError::NotAnInterval { .. })),
                    "{op:?} on [{l}, {u}]"
                );
            }
        }
    }

    #[test]
    fn every_unary_bound_contains_f_on_sampled_points_of_its_range() {
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut checked = 0;
        for op in OPS {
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
        }
        assert!(checked > 100_000);
    }

    #[test]
    fn tanh_and_exp_keep_the_exact_range() {
        // DeepZ / min-range: the enclosure's range equals [f(l), f(u)] up to the margin.
        for (op, l, u) in [(UnaryOp::Tanh, -0.3, 1.2), (UnaryOp::Exp, -1.0, 2.0)] {
            let b = op.bound(l, u).unwrap();
            let lo = b.lambda * l + b.mu - b.beta;
            let hi = b.lambda * u + b.mu + b.beta;
            assert!((lo - op.eval(l)).abs() < 1e-12 && (hi - op.eval(u)).abs() < 1e-12);
        }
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
    fn reciprocal_of_a_range_containing_zero_is_an_error() {
        assert!(matches!(
            UnaryOp::Recip.bound(-0.1, 0.2),
            Err(AbsintError::DivisionByZeroRange { .. })
        ));
        assert!(UnaryOp::Exp.bound(0.0, 800.0).is_err());
    }

    #[test]
    fn bound_derivatives_match_central_differences_at_smooth_points() {
        let h = 1e-6;
        let cases: [(UnaryOp, f64, f64); 11] = [
            (UnaryOp::Sin, 0.3, 1.1),
            (UnaryOp::Sin, -2.0, 1.4),
            // flat (clamped) enclosures
            (UnaryOp::Sin, -1.4, 1.6),
            (UnaryOp::Cos, -1.0, 2.5),
            (UnaryOp::Cos, -0.4, 2.5),
            (UnaryOp::Tanh, -0.7, 0.4),
            (UnaryOp::Tanh, 0.2, 0.9),
            (UnaryOp::Exp, -0.5, 0.8),
            (UnaryOp::Square, -0.3, 1.7),
            (UnaryOp::Recip, 0.5, 2.0),
            (UnaryOp::Clip { lo: -0.5, hi: 0.7 }, -1.0, 0.3),
        ];
        for (op, l, u) in cases {
            let b = op.bound(l, u).unwrap();
            let margin_free = |l: f64, u: f64| {
                let b = op.bound(l, u).unwrap();
                [b.lambda, b.mu, b.beta]
            };
            for (k, (dl, du)) in [(h, 0.0), (0.0, h)].into_iter().enumerate() {
                let p = margin_free(l + dl, u + du);
                let m = margin_free(l - dl, u - du);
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
}
