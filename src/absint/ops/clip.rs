//! `clip(x, lo, hi) = min(max(x, lo), hi)`: value, interval range, the chord enclosure (exact
//! when the range misses the kinks), and the row clip of an action zonotope (the policies'
//! `action_clip` and the actuator limits).

use super::enclosure::{from_candidates, At, LinearBound, ScalarOp};
use crate::absint::{AbsintError, ElementwiseSaved, Interval, Zonotope};
use crate::linalg::Vector;

/// `min(max(x, lo), hi)`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Clip {
    pub lo: f64,
    pub hi: f64,
}

impl ScalarOp for Clip {
    fn name(self) -> &'static str {
        "clip"
    }

    /// `max(x, lo)`, then `min(·, hi)` (exact).
    #[inline]
    fn eval(self, x: f64) -> f64 {
        x.max(self.lo).min(self.hi)
    }

    /// 1 strictly inside `(lo, hi)`, else 0.
    #[inline]
    fn derivative(self, x: f64) -> f64 {
        f64::from(self.lo < x && x < self.hi)
    }

    /// Exact.
    fn concrete_error(self) -> (f64, f64) {
        (0.0, 0.0)
    }

    fn enclosure(self, l: f64, u: f64) -> Result<LinearBound, AbsintError> {
        Ok(kinked_chord(self, l, u, [self.lo, self.hi]))
    }
}

/// The chord enclosure of a piecewise-linear `op` with kinks `kinks` over `[l, u]`: slope
/// `(f(u) − f(l))/(u − l)` (the derivative at `l` on a point range), candidates the endpoints
/// and the kinks inside the range.
pub(super) fn kinked_chord<O: ScalarOp>(op: O, l: f64, u: f64, kinks: [f64; 2]) -> LinearBound {
    let mut cands: [(f64, At); 4] = [(l, At::Lower); 4];
    cands[1] = (u, At::Upper);
    let mut n = 2;
    for kink in kinks {
        if l < kink && kink < u {
            cands[n] = (kink, At::Fixed);
            n += 1;
        }
    }
    let w = u - l;
    let (lambda, d_lambda) = if w > 0.0 {
        let lam = (op.eval(u) - op.eval(l)) / w;
        (
            lam,
            [(lam - op.derivative(l)) / w, (op.derivative(u) - lam) / w],
        )
    } else {
        (op.derivative(l), [0.0, 0.0])
    };
    from_candidates(op, l, u, lambda, d_lambda, &cands[..n])
}

impl Interval {
    /// `clip(x, lo, hi)` (monotone and exact).
    pub fn clip(&self, lo: f64, hi: f64) -> Interval {
        let c = Clip { lo, hi };
        Interval::new(c.eval(self.lo), c.eval(self.hi))
    }
}

/// Clips every row of `z` to `[low_i, high_i]` with the clip enclosure (one new symbol per
/// row). Bounds of another length than `z`'s rows are an error.
pub fn clip_rows(
    z: &Zonotope,
    clip: &(Vector, Vector),
) -> Result<(Zonotope, ElementwiseSaved), AbsintError> {
    let (low, high) = clip;
    if low.len() != z.dims() || high.len() != z.dims() {
        return Err(AbsintError::DimensionMismatch {
            what: "action clip bounds",
            expected: z.dims(),
            found: low.len().min(high.len()),
        });
    }
    let ops: Vec<Clip> = (0..z.dims())
        .map(|i| Clip {
            lo: low[i],
            hi: high[i],
        })
        .collect();
    z.elementwise(&ops)
}

#[cfg(test)]
mod tests {
    use super::super::testing::*;
    use super::super::UnaryOp;
    use super::*;
    use crate::absint::testutil::rng;

    const WIDE: UnaryOp = UnaryOp::Clip { lo: -0.5, hi: 0.7 };
    const POINT: UnaryOp = UnaryOp::Clip { lo: 1.0, hi: 1.0 };

    #[test]
    fn clip_enclosure_contains_the_clip_on_sampled_points_of_its_range() {
        check_enclosure_contains(WIDE, 13);
        check_enclosure_contains(POINT, 14);
    }

    #[test]
    fn clip_interval_contains_every_sampled_value() {
        check_interval_contains(|x| x.clip(-0.5, 0.7), |x| WIDE.eval(x), 6);
    }

    #[test]
    fn clip_form_contains_every_sampled_value() {
        check_form_contains(WIDE, 36);
    }

    #[test]
    fn clip_enclosure_derivatives_match_central_differences() {
        check_enclosure_derivatives(WIDE, &[(-1.0, 0.3), (-0.2, 1.5), (-0.3, 0.4)]);
    }

    #[test]
    fn clip_form_backward_matches_finite_differences() {
        check_form_gradient(WIDE, 46);
    }

    #[test]
    fn clip_rows_contains_every_sampled_clipped_point_and_refuses_other_lengths() {
        let mut r = rng(61);
        let z = crate::absint::testutil::random_zonotope(&mut r, 3, 4);
        let clip = (
            Vector::from_vec(vec![-0.5, -1.0, 0.0]),
            Vector::from_vec(vec![0.5, 1.0, 0.2]),
        );
        let (out, saved) = clip_rows(&z, &clip).unwrap();
        assert_eq!(out.num_generators(), 4 + 3);
        for k in 0..50 {
            let eps = crate::absint::testutil::sample_eps(&mut r, 4, k);
            let x = z.eval(&eps);
            let y: Vec<f64> = (0..3).map(|i| x[i].max(clip.0[i]).min(clip.1[i])).collect();
            let b = out.concretize();
            assert!(b.contains(&y), "{y:?} outside {b:?}");
        }
        assert_eq!(saved.bounds.len(), 3);
        let short = (Vector::from_vec(vec![0.0]), Vector::from_vec(vec![1.0]));
        assert!(matches!(
            clip_rows(&z, &short),
            Err(AbsintError::DimensionMismatch { .. })
        ));
    }
}
