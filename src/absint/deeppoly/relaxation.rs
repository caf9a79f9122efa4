//! The activation layers of DeepPoly: every neuron's lower and upper line from its operator's
//! file in [`ops`](crate::absint::ops) (through [`Activation::deeppoly_relaxation`]), with the
//! intercepts widened by the f64 error of the line and of the concrete activation, and the
//! outward bounds of the post-activation.

use super::Relaxation;
use crate::absint::network::Activation;
use crate::absint::ops::ScalarOp;
use crate::absint::rounding::{down, down_n, up, up_n, ETA, LIBM_ULPS, UNIT_ROUNDOFF};
use crate::absint::zonotope::{copy_vector, zero_vector};
use crate::absint::IntervalBox;

/// The relaxation of a layer with pre-activation bounds `b`, into `r` (its buffers reused).
pub(super) fn relax_layer_into(act: Activation, b: &IntervalBox, r: &mut Relaxation) {
    let n = b.dims();
    zero_vector(&mut r.a_l, n);
    zero_vector(&mut r.b_l, n);
    zero_vector(&mut r.a_u, n);
    zero_vector(&mut r.b_u, n);
    r.lines.clear();
    r.ends.clear();
    for i in 0..n {
        let (l, u) = (b.lower[i], b.upper[i]);
        let (e, lo, hi) = act.deeppoly_relaxation(l, u);
        let (gl, gu) = (e.g[0], e.g[1]);
        // f64 error of a line: libm, slope, product, intercept (see module docs); plus the
        // libm error of the concrete activation `g(x)` at any x of the range (|g(x)| is at most
        // |g(l)| + |g(u)| for a monotone g, up to libm's own error in gl, gu).
        let (rel, abs) = act.op().map_or((0.0, 0.0), ScalarOp::concrete_error);
        let concrete = up(rel * up(2.0 * (gl.abs() + gu.abs())) + abs);
        let slack = |s: f64| {
            8.0 * UNIT_ROUNDOFF * (gl.abs() + gu.abs() + s.abs() * (l.abs() + u.abs()))
                + 4.0 * ETA
                + concrete
        };
        r.a_l[i] = lo.slope;
        r.b_l[i] = down(lo.intercept(&e) - slack(lo.slope));
        r.a_u[i] = hi.slope;
        r.b_u[i] = up(hi.intercept(&e) + slack(hi.slope));
        r.lines.push((lo, hi));
        r.ends.push(e);
    }
}

/// Outward bounds of the post-activation of a monotone activation (`relax` holds the values at
/// the endpoints for nonlinear layers), into `out`.
pub(super) fn post_bounds_into(b: &IntervalBox, relax: Option<&Relaxation>, out: &mut IntervalBox) {
    match relax {
        None => {
            copy_vector(&mut out.lower, b.lower.as_slice());
            copy_vector(&mut out.upper, b.upper.as_slice());
        }
        Some(r) => {
            let n = b.dims();
            zero_vector(&mut out.lower, n);
            zero_vector(&mut out.upper, n);
            // LIBM_ULPS for libm's error at the endpoint, as many again for the concrete
            // activation's own libm error at any point of the range.
            for i in 0..n {
                out.lower[i] = down_n(r.ends[i].g[0], 2 * LIBM_ULPS);
                out.upper[i] = up_n(r.ends[i].g[1], 2 * LIBM_ULPS);
            }
        }
    }
}
