//! Safety properties (paper Def. 3.1): Boolean combinations (`&&`, `||`, parentheses) of linear
//! inequalities `a·s ≤ b` over named state variables, their text syntax, the concrete safety loss
//! (Def. 4.5) and the abstract safety loss over an interval box (Def. 4.6) with its subgradient.
//!
//! Syntax (documented in `docs/reference/syntax.md`):
//!
//! ```text
//! property   := or
//! or         := and ( "||" and )*
//! and        := primary ( "&&" primary )*
//! primary    := "(" property ")" | comparison
//! comparison := linear ( ("<=" | ">=" | "==") linear )+     chains: -0.5 <= x <= 0.5
//! linear     := ["-"|"+"] term ( ("+"|"-") term )*
//! term       := number ["*" ident] | ident ["*" number] | number ident
//! ```
//!
//! Strict inequalities (`<`, `>`) are rejected: a box touching the bound would have loss 0 and be
//! called safe, which a strict property does not allow. `a == b` is the conjunction of `<=` and
//! `>=`. `true` is the property every state satisfies (its loss is 0).

mod compiled;
pub(crate) mod lex;
mod parse;

pub use compiled::CompiledProperty;
pub use parse::parse_property;

/// A parse error with the 1-based column in the property text it points at.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("column {column}: {message}")]
pub struct SpecError {
    pub column: usize,
    pub message: String,
}

/// One linear inequality `coeffs · s ≤ bound` over the state variables (in their declared order).
#[derive(Debug, Clone, PartialEq)]
pub struct Atom {
    pub coeffs: Vec<f64>,
    pub bound: f64,
}

/// A safety property: a Boolean combination of atoms.
#[derive(Debug, Clone, PartialEq)]
pub enum Property {
    /// Always satisfied.
    True,
    Atom(Atom),
    And(Vec<Property>),
    Or(Vec<Property>),
}

/// `x + y` rounded upward: the nearest-rounded sum, moved one ulp up only when the exact sum is
/// larger (found with Knuth's error-free TwoSum), so exact results stay exact.
pub(crate) fn add_up(x: f64, y: f64) -> f64 {
    let s = x + y;
    let bb = s - x;
    let err = (x - (s - bb)) + (y - bb);
    if err > 0.0 {
        crate::absint::rounding::up(s)
    } else {
        s
    }
}

/// `x + y` rounded downward (the mirror of [`add_up`]).
pub(crate) fn add_down(x: f64, y: f64) -> f64 {
    -add_up(-x, -y)
}

/// Whether `x + y` is exactly representable (its TwoSum error term is 0 and it did not overflow).
pub(crate) fn add_is_exact(x: f64, y: f64) -> bool {
    let s = x + y;
    if !s.is_finite() {
        return false;
    }
    let bb = s - x;
    (x - (s - bb)) + (y - bb) == 0.0
}

/// `x · y` rounded upward (error-free product through `mul_add`). The fma residual is exact only
/// when the product does not underflow, so below the normal range the result steps up regardless
/// (unless a factor is 0, where the product is exactly 0).
pub(crate) fn mul_up(x: f64, y: f64) -> f64 {
    let p = x * y;
    if p.abs() < f64::MIN_POSITIVE {
        return if x == 0.0 || y == 0.0 {
            p
        } else {
            crate::absint::rounding::up(p)
        };
    }
    if x.mul_add(y, -p) > 0.0 {
        crate::absint::rounding::up(p)
    } else {
        p
    }
}

/// `x / y` rounded upward (`upward`) or downward. The residual `x − q·y` is computed exactly by
/// `mul_add` when nothing underflows; for tiny operands or quotients the result simply steps one
/// float outward unless the quotient is exactly 0.
fn div_directed(x: f64, y: f64, upward: bool) -> f64 {
    use crate::absint::rounding::{down, up};
    let q = x / y;
    let outward = |q: f64| if upward { up(q) } else { down(q) };
    if !q.is_finite() || x == 0.0 {
        return q;
    }
    // ≈ 2^-897: far enough above the subnormal range that q·y and the residual stay normal.
    const TINY: f64 = 1.0e-270;
    if q.abs() < TINY || x.abs() < TINY {
        return outward(q);
    }
    // exact quotient − q = residual / y
    let residual = (-q).mul_add(y, x);
    let above = (residual > 0.0) == (y > 0.0);
    if residual == 0.0 || above != upward {
        q
    } else {
        outward(q)
    }
}

impl Atom {
    /// `a·s − b` at a concrete state. Variables with coefficient 0 are not read (as in
    /// [`Atom::box_violation`]), so a NaN in an unrelated variable does not affect the atom.
    pub fn violation(&self, state: &[f64]) -> f64 {
        let mut sum = -self.bound;
        for (a, s) in self.coeffs.iter().zip(state) {
            if *a != 0.0 {
                sum += a * s;
            }
        }
        sum
    }

    /// A sound upper bound of `max_{s ∈ [lower, upper]} a·s − b`: each coefficient picks the box
    /// corner that maximises its term, and every product and sum is rounded up.
    pub fn box_violation(&self, lower: &[f64], upper: &[f64]) -> f64 {
        let mut sum = -self.bound;
        for (i, &a) in self.coeffs.iter().enumerate() {
            // Products by ±1 are exact (the common case: bounds on single variables).
            let term = if a == 1.0 {
                upper[i]
            } else if a == -1.0 {
                -lower[i]
            } else if a > 0.0 {
                mul_up(a, upper[i])
            } else if a < 0.0 {
                mul_up(a, lower[i])
            } else if a == 0.0 {
                continue;
            } else {
                // A NaN coefficient bounds nothing: the atom must not read as satisfied (the
                // compiled form agrees).
                return f64::INFINITY;
            };
            sum = add_up(sum, term);
        }
        sum
    }
}

impl Property {
    /// The property compiled for allocation-free evaluation in rollout loops.
    pub fn compile(&self) -> CompiledProperty {
        CompiledProperty::new(self)
    }

    /// The conjunction of `lower_i ≤ s_i ≤ upper_i` for every coordinate.
    pub fn from_box(lower: &[f64], upper: &[f64]) -> Property {
        let n = lower.len();
        let mut parts = Vec::with_capacity(2 * n);
        for i in 0..n {
            let mut hi = vec![0.0; n];
            hi[i] = 1.0;
            parts.push(Property::Atom(Atom {
                coeffs: hi,
                bound: upper[i],
            }));
            let mut lo = vec![0.0; n];
            lo[i] = -1.0;
            parts.push(Property::Atom(Atom {
                coeffs: lo,
                bound: -lower[i],
            }));
        }
        Property::And(parts)
    }

    /// The concrete safety loss `L(s, φ)` of Def. 4.5: `max(a·s − b, 0)` for an atom, `max` for
    /// `&&`, `min` for `||`. It is 0 exactly when `s ⊨ φ`. A NaN violation (a NaN state, a
    /// diverged rollout) is `+∞`: a NaN state satisfies no atom.
    pub fn loss(&self, state: &[f64]) -> f64 {
        match self {
            Property::True => 0.0,
            Property::Atom(atom) => {
                let v = atom.violation(state);
                if v.is_nan() {
                    f64::INFINITY
                } else {
                    v.max(0.0)
                }
            }
            Property::And(parts) => parts.iter().map(|p| p.loss(state)).fold(0.0, f64::max),
            Property::Or(parts) => parts
                .iter()
                .map(|p| p.loss(state))
                .fold(f64::INFINITY, f64::min),
        }
    }

    /// Whether a concrete state satisfies the property.
    pub fn holds(&self, state: &[f64]) -> bool {
        self.loss(state) == 0.0
    }

    /// The abstract safety loss `L_D` of Def. 4.6 over the box `[lower, upper]` (the interval
    /// concretization of an abstract state). Computed with upward rounding, so a result of 0
    /// proves every state of the box satisfies the property (Thm. 4.7).
    pub fn box_loss(&self, lower: &[f64], upper: &[f64]) -> f64 {
        match self {
            Property::True => 0.0,
            Property::Atom(atom) => {
                let v = atom.box_violation(lower, upper);
                // A NaN bound (a diverged abstraction) must never read as "safe".
                if v.is_nan() {
                    f64::INFINITY
                } else {
                    v.max(0.0)
                }
            }
            Property::And(parts) => parts
                .iter()
                .map(|p| p.box_loss(lower, upper))
                .fold(0.0, f64::max),
            Property::Or(parts) => parts
                .iter()
                .map(|p| p.box_loss(lower, upper))
                .fold(f64::INFINITY, f64::min),
        }
    }

    /// The abstract loss together with its (sub)gradient w.r.t. the box: `d_lower[i] += scale ·
    /// ∂L/∂lower_i`, `d_upper[i] += scale · ∂L/∂upper_i`. Through `max`/`min` the gradient is
    /// that of the selected branch (the first one on ties); a hinge at 0 has gradient 0.
    pub fn box_loss_grad(
        &self,
        lower: &[f64],
        upper: &[f64],
        scale: f64,
        d_lower: &mut [f64],
        d_upper: &mut [f64],
    ) -> f64 {
        match self {
            Property::True => 0.0,
            Property::Atom(atom) => {
                let value = self.box_loss(lower, upper);
                if value > 0.0 && value.is_finite() {
                    for (i, &a) in atom.coeffs.iter().enumerate() {
                        if a > 0.0 {
                            d_upper[i] += scale * a;
                        } else if a < 0.0 {
                            d_lower[i] += scale * a;
                        }
                    }
                }
                value
            }
            Property::And(parts) | Property::Or(parts) => {
                // One evaluation per branch; the selected branch (first on ties) gets the gradient.
                let is_and = matches!(self, Property::And(_));
                let mut best: Option<(usize, f64)> = None;
                for (k, p) in parts.iter().enumerate() {
                    let v = p.box_loss(lower, upper);
                    let better = match best {
                        None => true,
                        Some((_, b)) => (is_and && v > b) || (!is_and && v < b),
                    };
                    if better {
                        best = Some((k, v));
                    }
                }
                match best {
                    Some((k, v)) if v > 0.0 => {
                        parts[k].box_loss_grad(lower, upper, scale, d_lower, d_upper)
                    }
                    Some((_, v)) => v.max(0.0),
                    None => {
                        if is_and {
                            0.0
                        } else {
                            f64::INFINITY
                        }
                    }
                }
            }
        }
    }

    /// If the property is a box (a conjunction of bounds on single variables, each variable bounded
    /// above and below), its `(lower, upper)` corners. Used for S0 and to detect `φ_reach = S0`.
    pub fn as_box(&self, dim: usize) -> Option<(Vec<f64>, Vec<f64>)> {
        let mut lower = vec![f64::NEG_INFINITY; dim];
        let mut upper = vec![f64::INFINITY; dim];
        if !self.collect_box(&mut lower, &mut upper) {
            return None;
        }
        if lower.iter().chain(&upper).any(|v| !v.is_finite()) {
            return None;
        }
        Some((lower, upper))
    }

    fn collect_box(&self, lower: &mut [f64], upper: &mut [f64]) -> bool {
        match self {
            Property::True => true,
            Property::Atom(atom) => {
                let nonzero: Vec<usize> = (0..atom.coeffs.len())
                    .filter(|&i| atom.coeffs[i] != 0.0)
                    .collect();
                if nonzero.len() != 1 {
                    return false;
                }
                let i = nonzero[0];
                let a = atom.coeffs[i];
                // The box must contain the written set (it is S0): round the quotient outward.
                if a > 0.0 {
                    upper[i] = upper[i].min(div_directed(atom.bound, a, true));
                } else {
                    lower[i] = lower[i].max(div_directed(atom.bound, a, false));
                }
                true
            }
            Property::And(parts) => parts.iter().all(|p| p.collect_box(lower, upper)),
            Property::Or(_) => false,
        }
    }

    /// Largest variable index + 1 that any atom mentions with a non-zero coefficient.
    pub fn dim(&self) -> usize {
        match self {
            Property::True => 0,
            Property::Atom(a) => a.coeffs.len(),
            Property::And(p) | Property::Or(p) => p.iter().map(Property::dim).max().unwrap_or(0),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn vars() -> Vec<String> {
        ["x", "y", "theta"].iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn chained_bounds_parse_to_a_conjunction_of_atoms() {
        let p = parse_property("-0.5 <= x <= 0.5 && -0.21 <= theta <= 0.21", &vars()).unwrap();
        assert!(p.holds(&[0.4, 100.0, 0.2]));
        assert!(!p.holds(&[0.6, 0.0, 0.0]));
        assert!(!p.holds(&[0.0, 0.0, -0.3]));
        assert!(p.as_box(3).is_none(), "y is unbounded, so not a box");
    }

    #[test]
    fn concrete_loss_follows_definition_4_5() {
        let p = parse_property("2*x - y <= 3 || x >= 10", &vars()).unwrap();
        // 2*4 - 1 - 3 = 4 ; 10 - 4 = 6 ; min = 4
        assert_eq!(p.loss(&[4.0, 1.0, 0.0]), 4.0);
        let q = parse_property("(x <= 1 && y <= 1) || theta <= -5", &vars()).unwrap();
        // max(2, 3) = 3 ; theta: 0 + 5 = 5 ; min = 3
        assert_eq!(q.loss(&[3.0, 4.0, 0.0]), 3.0);
        assert_eq!(q.loss(&[1.0, 1.0, 0.0]), 0.0);
    }

    #[test]
    fn box_loss_bounds_the_concrete_loss_of_every_sampled_state() {
        let p = parse_property(
            "(-1 <= x - 0.5*y <= 1 && theta <= 0.3) || 2*theta + x >= 1.5",
            &vars(),
        )
        .unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        for _ in 0..2000 {
            let lower: Vec<f64> = (0..3).map(|_| rng.gen_range(-2.0..1.0)).collect();
            let upper: Vec<f64> = lower.iter().map(|l| l + rng.gen_range(0.0..1.5)).collect();
            let bound = p.box_loss(&lower, &upper);
            for _ in 0..20 {
                let s: Vec<f64> = (0..3).map(|i| rng.gen_range(lower[i]..=upper[i])).collect();
                assert!(p.loss(&s) <= bound, "sampled loss above the box loss");
            }
        }
    }

    #[test]
    fn box_loss_gradient_matches_finite_differences() {
        let p = parse_property(
            "(x - 0.5*y <= 1 && theta <= 0.3) || 2*theta >= 1.5",
            &vars(),
        )
        .unwrap();
        let lower = vec![0.1, -1.3, 0.2];
        let upper = vec![1.7, 0.4, 0.9];
        let mut dl = vec![0.0; 3];
        let mut du = vec![0.0; 3];
        p.box_loss_grad(&lower, &upper, 1.0, &mut dl, &mut du);
        let h = 1e-6;
        for i in 0..3 {
            for (which, grad) in [(0, &dl), (1, &du)] {
                let mut lp = lower.clone();
                let mut up_ = upper.clone();
                let mut lm = lower.clone();
                let mut um = upper.clone();
                if which == 0 {
                    lp[i] += h;
                    lm[i] -= h;
                } else {
                    up_[i] += h;
                    um[i] -= h;
                }
                let fd = (p.box_loss(&lp, &up_) - p.box_loss(&lm, &um)) / (2.0 * h);
                assert!(
                    (fd - grad[i]).abs() < 1e-6,
                    "coordinate {i}: {fd} vs {}",
                    grad[i]
                );
            }
        }
    }

    #[test]
    fn box_property_round_trips_through_as_box() {
        let p = parse_property("-1 <= x <= 1 && 0 <= y <= 2 && theta == 0.5", &vars()).unwrap();
        let (l, u) = p.as_box(3).unwrap();
        assert_eq!(l, vec![-1.0, 0.0, 0.5]);
        assert_eq!(u, vec![1.0, 2.0, 0.5]);
        assert_eq!(Property::from_box(&l, &u).as_box(3), Some((l, u)));
    }

    #[test]
    fn underflowing_product_is_rounded_up_in_the_box_loss() {
        // exact 1e-300 · 1e-24 = 1e-324 > 0, but the f64 product underflows to 0.
        let p = parse_property("1e-300*x <= 0", &vars()).unwrap();
        assert!(p.box_loss(&[1e-24, 0.0, 0.0], &[1e-24, 0.0, 0.0]) > 0.0);
        assert!(mul_up(1e-300, 1e-24) > 0.0);
        assert!(mul_up(-1e-300, 1e-24) >= -1e-300 * 1e-24);
        assert_eq!(mul_up(0.0, 1e-300), 0.0);
        assert_eq!(mul_up(3.0, 0.5), 1.5);
    }

    #[test]
    fn as_box_rounds_outward_so_s0_contains_the_written_set() {
        let p = parse_property(
            "0 <= 3*x <= 1 && -1 <= 3*y <= 0 && 0.5 <= 2*theta <= 1",
            &vars(),
        )
        .unwrap();
        let (l, u) = p.as_box(3).unwrap();
        // 1/3 is not an f64: the upper bound must be at or above it (3·u ≥ 1 exactly).
        assert!(3.0f64.mul_add(u[0], -1.0) >= 0.0, "{}", u[0]);
        assert!(3.0f64.mul_add(l[1], 1.0) <= 0.0, "{}", l[1]);
        // Exact quotients stay exact.
        assert_eq!((l[0], u[1]), (0.0, 0.0));
        assert_eq!((l[2], u[2]), (0.25, 0.5));
        // Tiny quotients step outward too.
        assert!(div_directed(1e-300, 1e300, true) > 0.0);
        assert!(div_directed(1e-300, 1e300, false) < 0.0);
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..5000 {
            let x: f64 = rng.gen_range(-10.0..10.0);
            let y: f64 = rng.gen_range(0.1..10.0) * if rng.gen_bool(0.5) { 1.0 } else { -1.0 };
            let up = div_directed(x, y, true);
            let down = div_directed(x, y, false);
            // sign(up·y − x) = sign(y) means up ≥ x/y exactly.
            let ru = up.mul_add(y, -x);
            let rd = down.mul_add(y, -x);
            assert!(ru == 0.0 || (ru > 0.0) == (y > 0.0), "{x}/{y} up {up}");
            assert!(rd == 0.0 || (rd < 0.0) == (y > 0.0), "{x}/{y} down {down}");
        }
    }

    #[test]
    fn an_atom_with_a_nan_coefficient_is_violated_on_every_box() {
        let atom = Atom {
            coeffs: vec![f64::NAN, 1.0],
            bound: 10.0,
        };
        assert_eq!(atom.box_violation(&[0.0, 0.0], &[1.0, 1.0]), f64::INFINITY);
        let p = Property::Atom(atom);
        assert_eq!(p.box_loss(&[0.0, 0.0], &[1.0, 1.0]), f64::INFINITY);
        assert_eq!(
            p.compile().box_loss(&[0.0, 0.0], &[1.0, 1.0]),
            f64::INFINITY,
            "the compiled form agrees with the tree"
        );
    }

    #[test]
    fn a_nan_state_satisfies_no_atom() {
        let p = parse_property("-1 <= x <= 1 || y >= 0", &vars()).unwrap();
        let nan = [f64::NAN, f64::NAN, 0.0];
        assert_eq!(p.loss(&nan), f64::INFINITY);
        assert!(!p.holds(&nan));
        assert!(
            p.holds(&[0.0, f64::NAN, 0.0]),
            "x satisfies the first branch"
        );
        assert_eq!(p.box_loss(&nan, &nan), f64::INFINITY);
    }

    #[test]
    fn box_loss_is_zero_only_when_the_box_is_inside() {
        let p = parse_property("x <= 0.5", &vars()).unwrap();
        assert_eq!(p.box_loss(&[0.0, 0.0, 0.0], &[0.5, 0.0, 0.0]), 0.0);
        assert!(
            p.box_loss(
                &[0.0, 0.0, 0.0],
                &[crate::absint::rounding::up(0.5), 0.0, 0.0]
            ) > 0.0
        );
    }
}
