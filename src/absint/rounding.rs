//! Floating-point rounding policy of the abstract domains.
//!
//! Every bound the domains report must hold for the *real* result of the f64 computation, not
//! only for an idealised real-arithmetic one. The tools here are:
//!
//! - [`up`] / [`down`]: the next representable f64 above / below. A round-to-nearest result is
//!   within half an ulp of the exact value, so stepping one float outward yields a sound bound.
//! - [`gamma`]: Higham's `γ_n = n·u / (1 − n·u)` with `u = 2^-53`, the relative error bound of any
//!   n-term f64 dot product or sum, whatever the summation order and with or without FMA.
//! - [`dot_error`]: an absolute bound on `|fl(Σ x_k y_k) − Σ x_k y_k|` from `Σ |x_k y_k|`,
//!   including the underflow term.
//! - [`inflate`]: turns a non-negative quantity computed in round-to-nearest into a guaranteed
//!   upper bound of its exact value.
//!
//! Transcendental functions (`sin`, `cos`, `tanh`, `exp`) come from the platform libm, which is
//! not correctly rounded. The domains assume an error below 2 ulp (glibc documents < 1 ulp for
//! these on x86-64) and widen by [`LIBM_ULPS`] ulps wherever a libm value bounds a set.

/// Unit roundoff of f64 round-to-nearest: `2^-53`.
pub const UNIT_ROUNDOFF: f64 = f64::EPSILON / 2.0;

/// Smallest positive subnormal f64 (`2^-1074`), the absolute error unit below the normal range.
pub const ETA: f64 = f64::from_bits(1);

/// How many ulps a libm value is widened by before it bounds a set.
pub const LIBM_ULPS: u32 = 2;

/// The next f64 above `x` (`+∞` stays `+∞`, NaN stays NaN). Same as `f64::next_up`, written out
/// so the crate keeps its minimum supported Rust version.
#[inline]
pub fn up(x: f64) -> f64 {
    if x.is_nan() || x == f64::INFINITY {
        return x;
    }
    if x == 0.0 {
        return ETA;
    }
    let bits = x.to_bits();
    if x > 0.0 {
        f64::from_bits(bits + 1)
    } else {
        f64::from_bits(bits - 1)
    }
}

/// The next f64 below `x` (`−∞` stays `−∞`, NaN stays NaN).
#[inline]
pub fn down(x: f64) -> f64 {
    -up(-x)
}

/// `x` moved `n` floats upward.
#[inline]
pub fn up_n(mut x: f64, n: u32) -> f64 {
    for _ in 0..n {
        x = up(x);
    }
    x
}

/// `x` moved `n` floats downward.
#[inline]
pub fn down_n(mut x: f64, n: u32) -> f64 {
    for _ in 0..n {
        x = down(x);
    }
    x
}

/// Higham's `γ_n = n·u/(1 − n·u)`, rounded up. Valid for `n·u < 1` (any realistic size).
#[inline]
pub fn gamma(n: usize) -> f64 {
    let nu = n as f64 * UNIT_ROUNDOFF; // exact: u is a power of two and n < 2^53
    up(nu / down(1.0 - nu))
}

/// Upper bound on `|fl(Σ_{k<n} x_k·y_k) − Σ x_k·y_k|` when `abs_sum` is the f64-computed
/// `Σ |x_k·y_k|` (which itself carries a relative error below `γ_n`; using `γ_{n+2}` covers it).
/// The `n·η` term covers products that underflow.
#[inline]
pub fn dot_error(n: usize, abs_sum: f64) -> f64 {
    up(up(gamma(n + 2) * abs_sum) + n as f64 * ETA)
}

/// A guaranteed upper bound of the exact value of a non-negative quantity `x` that was computed
/// in round-to-nearest by at most `ops` additions and multiplications of non-negative numbers.
#[inline]
pub fn inflate(x: f64, ops: usize) -> f64 {
    up(up(x * (1.0 + gamma(ops + 1))) + ETA)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn up_and_down_step_exactly_one_float() {
        for &x in &[1.0, -1.0, 0.0, 1e-310, -1e-310, 3.5e300, f64::MIN_POSITIVE] {
            let u = up(x);
            let d = down(x);
            assert!(u > x && d < x, "{x}");
            assert!(down(u) == x || x == 0.0, "{x}");
            assert!(up(d) == x || x == 0.0, "{x}");
        }
        assert_eq!(up(1.0), 1.0 + f64::EPSILON);
        assert_eq!(up(f64::INFINITY), f64::INFINITY);
    }

    #[test]
    fn gamma_bounds_the_error_of_a_long_sum() {
        // Sum 0.1 a thousand times: the f64 result differs from 100 by far less than γ_1000·100.
        let mut s = 0.0;
        for _ in 0..1000 {
            s += 0.1;
        }
        // exact Σ of the f64 value 0.1 (slightly above 1/10) is 1000·0.1f64
        let exact = 1000.0 * 0.1f64; // one rounding: within u·100
        assert!((s - exact).abs() <= gamma(1000) * 100.0 + UNIT_ROUNDOFF * 100.0);
        assert!(gamma(1) > UNIT_ROUNDOFF && gamma(1) < 1.1 * UNIT_ROUNDOFF);
    }
}
