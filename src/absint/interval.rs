//! Interval arithmetic: scalar [`Interval`]s and axis-aligned [`IntervalBox`]es.
//!
//! Every operation rounds outward (one float below the lower, one above the upper round-to-nearest
//! result; libm functions by [`LIBM_ULPS`](super::rounding::LIBM_ULPS) floats), so the result
//! contains the exact real result for every real input in the operands. The nonlinear operations
//! (products, quotients, `exp`, `tanh`, `sin`, …) are their operators' own, in
//! [`ops`](super::ops).

use super::rounding::{down, up};
use super::AbsintError;
use crate::linalg::Vector;

/// A closed interval `[lo, hi]` of reals (`lo ≤ hi`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Interval {
    pub lo: f64,
    pub hi: f64,
}

impl Interval {
    /// `[lo, hi]`; debug-asserts `lo ≤ hi`.
    pub fn new(lo: f64, hi: f64) -> Interval {
        debug_assert!(lo <= hi, "interval [{lo}, {hi}]");
        Interval { lo, hi }
    }

    /// The degenerate interval `[x, x]`.
    pub fn point(x: f64) -> Interval {
        Interval { lo: x, hi: x }
    }

    /// `hi − lo`.
    pub fn width(&self) -> f64 {
        self.hi - self.lo
    }

    /// The midpoint (rounded to nearest; not a bound).
    pub fn mid(&self) -> f64 {
        0.5 * (self.lo + self.hi)
    }

    /// Half the width (rounded to nearest; not a bound).
    pub fn radius(&self) -> f64 {
        0.5 * (self.hi - self.lo)
    }

    /// Whether `x ∈ [lo, hi]`.
    pub fn contains(&self, x: f64) -> bool {
        self.lo <= x && x <= self.hi
    }

    /// Whether `0 ∈ [lo, hi]`.
    pub fn contains_zero(&self) -> bool {
        self.lo <= 0.0 && 0.0 <= self.hi
    }

    /// The smallest interval containing both.
    pub fn hull(&self, other: &Interval) -> Interval {
        Interval::new(self.lo.min(other.lo), self.hi.max(other.hi))
    }

    /// The intersection, or `None` if it is empty.
    pub fn intersect(&self, other: &Interval) -> Option<Interval> {
        let lo = self.lo.max(other.lo);
        let hi = self.hi.min(other.hi);
        (lo <= hi).then_some(Interval { lo, hi })
    }

    /// `[−hi, −lo]` (exact).
    pub fn neg(&self) -> Interval {
        Interval::new(-self.hi, -self.lo)
    }

    /// Sum, outward rounded.
    pub fn add(&self, o: &Interval) -> Interval {
        Interval::new(down(self.lo + o.lo), up(self.hi + o.hi))
    }

    /// Difference, outward rounded.
    pub fn sub(&self, o: &Interval) -> Interval {
        Interval::new(down(self.lo - o.hi), up(self.hi - o.lo))
    }

    /// Product with a scalar, outward rounded.
    pub fn scale(&self, s: f64) -> Interval {
        let (a, b) = (self.lo * s, self.hi * s);
        Interval::new(down(a.min(b)), up(a.max(b)))
    }

    /// `|x|` (exact).
    pub fn abs(&self) -> Interval {
        if self.lo >= 0.0 {
            *self
        } else if self.hi <= 0.0 {
            self.neg()
        } else {
            Interval::new(0.0, (-self.lo).max(self.hi))
        }
    }
}

impl std::ops::Add for Interval {
    type Output = Interval;
    fn add(self, o: Interval) -> Interval {
        Interval::add(&self, &o)
    }
}

impl std::ops::Sub for Interval {
    type Output = Interval;
    fn sub(self, o: Interval) -> Interval {
        Interval::sub(&self, &o)
    }
}

impl std::ops::Mul for Interval {
    type Output = Interval;
    fn mul(self, o: Interval) -> Interval {
        Interval::mul(&self, &o)
    }
}

impl std::ops::Neg for Interval {
    type Output = Interval;
    fn neg(self) -> Interval {
        Interval::neg(&self)
    }
}

/// An axis-aligned box `{x : lower ≤ x ≤ upper}`: the initial set S0 and the per-step box of a
/// symbolic rollout.
#[derive(Debug, Clone, PartialEq)]
pub struct IntervalBox {
    pub lower: Vector,
    pub upper: Vector,
}

impl IntervalBox {
    /// The box `[lower, upper]`; an error if the lengths differ or some `lower_i > upper_i` (or NaN).
    pub fn new(lower: Vector, upper: Vector) -> Result<IntervalBox, AbsintError> {
        if lower.len() != upper.len() {
            return Err(AbsintError::DimensionMismatch {
                what: "interval box lower/upper",
                expected: lower.len(),
                found: upper.len(),
            });
        }
        for i in 0..lower.len() {
            if lower[i]
                .partial_cmp(&upper[i])
                .is_none_or(|o| o == std::cmp::Ordering::Greater)
            {
                return Err(AbsintError::EmptyBox {
                    dim: i,
                    lo: lower[i],
                    hi: upper[i],
                });
            }
        }
        Ok(IntervalBox { lower, upper })
    }

    /// The box `center ± radius` (radius taken as `|radius|`), outward rounded.
    pub fn from_center_radius(center: &Vector, radius: &Vector) -> IntervalBox {
        let lower = Vector::from_fn(center.len(), |i, _| down(center[i] - radius[i].abs()));
        let upper = Vector::from_fn(center.len(), |i, _| up(center[i] + radius[i].abs()));
        IntervalBox { lower, upper }
    }

    /// The box of the given intervals.
    pub fn from_intervals(iv: &[Interval]) -> IntervalBox {
        IntervalBox {
            lower: Vector::from_iterator(iv.len(), iv.iter().map(|i| i.lo)),
            upper: Vector::from_iterator(iv.len(), iv.iter().map(|i| i.hi)),
        }
    }

    /// Number of dimensions.
    pub fn dims(&self) -> usize {
        self.lower.len()
    }

    /// Coordinate `i` as an interval.
    pub fn interval(&self, i: usize) -> Interval {
        Interval::new(self.lower[i], self.upper[i])
    }

    /// `(lower + upper)/2` (rounded to nearest).
    pub fn center(&self) -> Vector {
        (&self.lower + &self.upper) * 0.5
    }

    /// `(upper − lower)/2` (rounded to nearest).
    pub fn radius(&self) -> Vector {
        (&self.upper - &self.lower) * 0.5
    }

    /// Whether `point` lies in the box (false on a dimension mismatch).
    pub fn contains(&self, point: &[f64]) -> bool {
        point.len() == self.dims()
            && point
                .iter()
                .enumerate()
                .all(|(i, &x)| self.lower[i] <= x && x <= self.upper[i])
    }

    /// Whether `other ⊆ self` (false if any of the four corner vectors has a different length;
    /// the fields are public, so a box built without [`IntervalBox::new`] may be ragged).
    pub fn contains_box(&self, other: &IntervalBox) -> bool {
        let n = self.dims();
        self.upper.len() == n
            && other.lower.len() == n
            && other.upper.len() == n
            && (0..n).all(|i| self.lower[i] <= other.lower[i] && other.upper[i] <= self.upper[i])
    }

    /// The two halves of the box split at the midpoint of dimension `dim`. Both halves share the
    /// midpoint, so their union is exactly the box.
    pub fn bisect(&self, dim: usize) -> (IntervalBox, IntervalBox) {
        let mid = 0.5 * (self.lower[dim] + self.upper[dim]);
        let mut left = self.clone();
        let mut right = self.clone();
        left.upper[dim] = mid;
        right.lower[dim] = mid;
        (left, right)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_interval(rng: &mut ChaCha8Rng) -> Interval {
        let scale = 10f64.powf(rng.gen_range(-8.0..1.5));
        let c = rng.gen_range(-5.0..5.0);
        let r = scale * rng.gen_range(0.0..1.0);
        Interval::new(c - r, c + r)
    }

    fn sample(rng: &mut ChaCha8Rng, x: &Interval) -> f64 {
        match rng.gen_range(0..10) {
            0 => x.lo,
            1 => x.hi,
            _ => rng.gen_range(x.lo..=x.hi),
        }
    }

    #[test]
    fn linear_interval_operations_contain_every_sampled_result() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        for _ in 0..3000 {
            let a = random_interval(&mut rng);
            let b = random_interval(&mut rng);
            let (sum, diff, neg, ab) = (a + b, a - b, -a, a.abs());
            let s = rng.gen_range(-3.0..3.0);
            let sc = a.scale(s);
            for _ in 0..20 {
                let x = sample(&mut rng, &a);
                let y = sample(&mut rng, &b);
                assert!(sum.contains(x + y) && diff.contains(x - y) && neg.contains(-x));
                assert!(ab.contains(x.abs()) && sc.contains(s * x));
            }
        }
    }

    #[test]
    fn bisect_splits_at_the_midpoint_and_covers_the_box() {
        let b = IntervalBox::new(
            Vector::from_vec(vec![0.0, -1.0]),
            Vector::from_vec(vec![1.0, 3.0]),
        )
        .unwrap();
        let (l, r) = b.bisect(1);
        assert_eq!(l.upper[1], 1.0);
        assert_eq!(r.lower[1], 1.0);
        assert!(b.contains_box(&l) && b.contains_box(&r));
        assert!(b.contains(&[0.5, 2.0]) && !b.contains(&[1.5, 0.0]));
        assert!(
            IntervalBox::new(Vector::from_vec(vec![1.0]), Vector::from_vec(vec![0.0])).is_err()
        );
    }

    #[test]
    fn contains_box_is_false_for_ragged_boxes_instead_of_panicking() {
        let b = IntervalBox::new(
            Vector::from_vec(vec![-1.0, -1.0]),
            Vector::from_vec(vec![1.0, 1.0]),
        )
        .unwrap();
        let ragged = IntervalBox {
            lower: Vector::from_vec(vec![-1.0, -1.0]),
            upper: Vector::from_vec(vec![]),
        };
        assert!(!ragged.contains_box(&b));
        assert!(!b.contains_box(&ragged));
        assert!(b.contains_box(&b));
    }
}
