//! Floating-point rounding policy of the abstract domains.
//!
//! Every bound the domains report must hold for the *real* result of the f64 computation, not
//! only for an idealised real-arithmetic one. The tools here are:
//!
//! - [`up`] / [`down`]: a float one or two ulps above / below. A round-to-nearest result is
//!   within half an ulp of the exact value, so stepping at least one float outward yields a
//!   sound bound.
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

/// A float strictly above `x` by at least one ulp (at most two): `x + (|x|·2^-52 + η)`.
/// Round-to-nearest of that sum is at least the next float above `x`, because the exact sum is.
/// Non-finite values are returned unchanged. Branch-light, for the hot loops.
/// (The step is computed unconditionally and the non-finite case selected afterwards, which
/// compiles to a blend instead of a branch.)
#[inline]
pub fn up(x: f64) -> f64 {
    let y = x + (x.abs() * f64::EPSILON + ETA);
    if x.is_finite() {
        y
    } else {
        x
    }
}

/// A float strictly below `x` by at least one ulp (at most two); see [`up`].
#[inline]
pub fn down(x: f64) -> f64 {
    let y = x - (x.abs() * f64::EPSILON + ETA);
    if x.is_finite() {
        y
    } else {
        x
    }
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
    if nu > 0.25 {
        return f64::INFINITY;
    }
    // 1/(1 − ν) ≤ 1 + 2ν for ν ≤ 1/2, so ν(1 + 2ν) ≥ γ_n; `up` covers the two roundings.
    up(up(nu * (1.0 + 2.0 * nu)))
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
    inflate_by(x, inflate_factor(ops))
}

/// The factor `1 + γ_{ops+1}` of [`inflate`], for loops that inflate many values by the same
/// operation count: `inflate(x, ops) == inflate_by(x, inflate_factor(ops))` bit for bit.
#[inline]
pub fn inflate_factor(ops: usize) -> f64 {
    1.0 + gamma(ops + 1)
}

/// [`inflate`] with its factor computed beforehand by [`inflate_factor`].
#[inline]
pub fn inflate_by(x: f64, factor: f64) -> f64 {
    up(up(x * factor) + ETA)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn up_and_down_step_one_or_two_floats_outward() {
        for &x in &[
            1.0,
            -1.0,
            0.0,
            1.5,
            1e-310,
            -1e-310,
            3.5e300,
            f64::MIN_POSITIVE,
        ] {
            let (u, d) = (up(x), down(x));
            assert!(u > x && d < x, "{x}");
            let next_up = f64::from_bits(if x >= 0.0 {
                x.to_bits() + 1
            } else {
                x.to_bits() - 1
            });
            let x_ = if x == 0.0 { 0.0 } else { x };
            assert!(u >= next_up || x_ == 0.0 && u > 0.0, "{x}");
            // at most two ulps: stepping back twice from u reaches x or below
            assert!(down(down(u)) <= x, "{x}");
        }
        assert_eq!(up(1.0), 1.0 + f64::EPSILON);
        assert_eq!(up(f64::INFINITY), f64::INFINITY);
        assert!(up(f64::NAN).is_nan());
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
