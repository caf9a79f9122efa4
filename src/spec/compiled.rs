//! A [`Property`] compiled once into flat arrays, for the loops that evaluate the abstract loss
//! of Def. 4.6 on every step of every symbolic rollout.
//!
//! The tree of `&&` / `||` becomes a node array (children as index ranges into one list), and
//! every atom keeps only its non-zero coefficients as `(variable, coefficient)` terms (a bound on
//! one variable is a single term). Evaluation allocates nothing, visits each atom once, and
//! returns bit for bit the values of [`Property::box_loss`] and [`Property::box_loss_grad`]
//! (same terms in the same order, the same outward rounding, the same tie rule: the first
//! branch), which the tests check on random properties and boxes.

use super::{add_up, mul_up, Property};

/// One node of the compiled tree.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Node {
    True,
    /// Index into [`CompiledProperty::atoms`].
    Atom(usize),
    /// Children `children[start..end]` (node indices).
    And(usize, usize),
    Or(usize, usize),
}

/// An atom `Σ coeffs_k · s_{vars_k} ≤ bound` with its terms in `terms[start..end]`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct FlatAtom {
    start: usize,
    end: usize,
    bound: f64,
}

/// A property compiled for allocation-free evaluation over boxes (see the module docs).
#[derive(Debug, Clone, PartialEq)]
pub struct CompiledProperty {
    nodes: Vec<Node>,
    children: Vec<usize>,
    atoms: Vec<FlatAtom>,
    /// `(variable index, coefficient)` of every atom's non-zero terms, in variable order.
    terms: Vec<(usize, f64)>,
    /// The root node.
    root: usize,
    /// Whether the root is a conjunction of all the atoms in order (the common shape: a box or
    /// a polytope), evaluated by one loop instead of the tree walk.
    flat_and: bool,
    /// With `flat_and` and every atom a bound `±s_i ≤ b` on one variable (a box, as φ_safe and
    /// φ_reach usually are): the atoms as [`BoundAtom`]s, read by a loop without indirection.
    bounds: Option<Vec<BoundAtom>>,
}

/// An atom `s_var ≤ bound` (`upper`) or `−s_var ≤ bound`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct BoundAtom {
    var: usize,
    upper: bool,
    bound: f64,
}

impl BoundAtom {
    /// The atom's violation, as [`CompiledProperty::atom_violation`] computes it for a single
    /// term with coefficient ±1 (the same operations).
    #[inline(always)]
    fn violation(&self, lower: &[f64], upper: &[f64]) -> f64 {
        let sum = if self.upper {
            add_up(-self.bound, upper[self.var])
        } else {
            add_up(-self.bound, -lower[self.var])
        };
        if sum.is_nan() {
            f64::INFINITY
        } else {
            sum
        }
    }
}

impl CompiledProperty {
    /// Compiles `property`.
    pub fn new(property: &Property) -> CompiledProperty {
        let mut c = CompiledProperty {
            nodes: Vec::new(),
            children: Vec::new(),
            atoms: Vec::new(),
            terms: Vec::new(),
            root: 0,
            flat_and: false,
            bounds: None,
        };
        c.root = c.add(property);
        c.flat_and = match c.nodes[c.root] {
            Node::And(s, e) => {
                e - s == c.atoms.len()
                    && c.children[s..e]
                        .iter()
                        .enumerate()
                        .all(|(k, &child)| c.nodes[child] == Node::Atom(k))
            }
            _ => false,
        };
        if c.flat_and {
            c.bounds = c
                .atoms
                .iter()
                .map(|a| match c.terms[a.start..a.end] {
                    [(var, coeff)] if coeff == 1.0 || coeff == -1.0 => Some(BoundAtom {
                        var,
                        upper: coeff == 1.0,
                        bound: a.bound,
                    }),
                    _ => None,
                })
                .collect();
        }
        c
    }

    fn add(&mut self, p: &Property) -> usize {
        let node = match p {
            Property::True => Node::True,
            Property::Atom(a) => {
                let start = self.terms.len();
                self.terms.extend(
                    a.coeffs
                        .iter()
                        .enumerate()
                        .filter(|(_, c)| **c != 0.0)
                        .map(|(i, c)| (i, *c)),
                );
                self.atoms.push(FlatAtom {
                    start,
                    end: self.terms.len(),
                    bound: a.bound,
                });
                Node::Atom(self.atoms.len() - 1)
            }
            Property::And(parts) | Property::Or(parts) => {
                let is_and = matches!(p, Property::And(_));
                let mut kids = Vec::with_capacity(parts.len());
                for q in parts {
                    self.add_children(q, is_and, &mut kids);
                }
                let start = self.children.len();
                self.children.extend(kids);
                let end = self.children.len();
                if is_and {
                    Node::And(start, end)
                } else {
                    Node::Or(start, end)
                }
            }
        };
        self.nodes.push(node);
        self.nodes.len() - 1
    }

    /// Adds `q` as children of an `&&` (`is_and`) or `||` node: a nested node of the same kind is
    /// spliced in (`(a && b) && c` is `a && b && c`: the maximum of maxima, and the first largest
    /// atom is the same one), and `true` under `&&` is dropped (it only adds a 0 to a maximum of
    /// non-negative values).
    fn add_children(&mut self, q: &Property, is_and: bool, kids: &mut Vec<usize>) {
        match (q, is_and) {
            (Property::And(inner), true) | (Property::Or(inner), false) => {
                for r in inner {
                    self.add_children(r, is_and, kids);
                }
            }
            (Property::True, true) => {}
            _ => kids.push(self.add(q)),
        }
    }

    /// [`Atom::box_violation`](super::Atom::box_violation) of atom `k`, NaN read as `+∞`.
    #[inline(always)]
    fn atom_violation(&self, k: usize, lower: &[f64], upper: &[f64]) -> f64 {
        let a = &self.atoms[k];
        let terms = &self.terms[a.start..a.end];
        if let [(i, c)] = *terms {
            // A bound on one variable (the common atom), without the loop.
            let sum = if c == 1.0 {
                add_up(-a.bound, upper[i])
            } else if c == -1.0 {
                add_up(-a.bound, -lower[i])
            } else if c > 0.0 {
                add_up(-a.bound, mul_up(c, upper[i]))
            } else {
                add_up(-a.bound, mul_up(c, lower[i]))
            };
            return if sum.is_nan() { f64::INFINITY } else { sum };
        }
        let mut sum = -a.bound;
        for &(i, c) in terms {
            let term = if c == 1.0 {
                upper[i]
            } else if c == -1.0 {
                -lower[i]
            } else if c > 0.0 {
                mul_up(c, upper[i])
            } else {
                mul_up(c, lower[i])
            };
            sum = add_up(sum, term);
        }
        if sum.is_nan() {
            f64::INFINITY
        } else {
            sum
        }
    }

    /// The value of node `k` and the atom whose gradient it takes (if any): the loss of
    /// [`Property::box_loss_grad`], evaluated once per atom.
    fn eval(&self, k: usize, lower: &[f64], upper: &[f64]) -> (f64, Option<usize>) {
        if k == self.root && self.flat_and {
            // The first largest violation (every value is ≥ 0, so the first atom always wins
            // over the initial −1).
            let (mut best, mut arg) = (-1.0, 0);
            match &self.bounds {
                Some(bounds) => {
                    for (a, atom) in bounds.iter().enumerate() {
                        let v = atom.violation(lower, upper).max(0.0);
                        if v > best {
                            best = v;
                            arg = a;
                        }
                    }
                }
                None => {
                    for a in 0..self.atoms.len() {
                        let v = self.atom_violation(a, lower, upper).max(0.0);
                        if v > best {
                            best = v;
                            arg = a;
                        }
                    }
                }
            }
            return match best {
                b if b < 0.0 => (0.0, None),
                b => (b, (b > 0.0 && b.is_finite()).then_some(arg)),
            };
        }
        match self.nodes[k] {
            Node::True => (0.0, None),
            Node::Atom(a) => {
                let v = self.atom_violation(a, lower, upper).max(0.0);
                (v, (v > 0.0 && v.is_finite()).then_some(a))
            }
            Node::And(s, e) | Node::Or(s, e) => {
                let is_and = matches!(self.nodes[k], Node::And(..));
                let mut best: Option<(f64, Option<usize>)> = None;
                for &child in &self.children[s..e] {
                    let (v, atom) = self.eval(child, lower, upper);
                    let better = match best {
                        None => true,
                        Some((b, _)) => (is_and && v > b) || (!is_and && v < b),
                    };
                    if better {
                        best = Some((v, atom));
                    }
                }
                match best {
                    Some((v, atom)) if v > 0.0 => (v, atom),
                    Some((v, _)) => (v.max(0.0), None),
                    None if is_and => (0.0, None),
                    None => (f64::INFINITY, None),
                }
            }
        }
    }

    /// [`Property::box_loss`]: the abstract loss over `[lower, upper]` (0 proves the property on
    /// the whole box).
    pub fn box_loss(&self, lower: &[f64], upper: &[f64]) -> f64 {
        self.eval(self.root, lower, upper).0
    }

    /// Whether the box `[lower, upper]` satisfies the property: exactly `box_loss(..) == 0.0`,
    /// but a conjunction stops at its first violated atom. The symbolic rollout asks this of
    /// φ_reach at every step, where the answer is nearly always "no" after one or two atoms.
    pub fn holds_on_box(&self, lower: &[f64], upper: &[f64]) -> bool {
        if self.flat_and {
            // `box_loss` is the maximum of `max(v_a, 0)` (NaN read as +∞), which is 0 iff every
            // atom's violation is ≤ 0.
            return match &self.bounds {
                Some(bounds) => bounds.iter().all(|b| b.violation(lower, upper) <= 0.0),
                None => (0..self.atoms.len()).all(|a| self.atom_violation(a, lower, upper) <= 0.0),
            };
        }
        self.box_loss(lower, upper) == 0.0
    }

    /// [`Property::box_loss_grad`]: the loss, with `scale · ∂L/∂lower` added into `d_lower` and
    /// `scale · ∂L/∂upper` into `d_upper`.
    pub fn box_loss_grad(
        &self,
        lower: &[f64],
        upper: &[f64],
        scale: f64,
        d_lower: &mut [f64],
        d_upper: &mut [f64],
    ) -> f64 {
        let (v, atom) = self.eval(self.root, lower, upper);
        if let Some(k) = atom {
            let a = &self.atoms[k];
            for &(i, c) in &self.terms[a.start..a.end] {
                if c > 0.0 {
                    d_upper[i] += scale * c;
                } else {
                    d_lower[i] += scale * c;
                }
            }
        }
        v
    }
}

#[cfg(test)]
mod tests {
    use super::super::Atom;
    use super::*;
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn random_property(r: &mut ChaCha8Rng, n: usize, depth: usize) -> Property {
        let kind = if depth == 0 { 0 } else { r.gen_range(0..4) };
        match kind {
            0 | 1 => {
                let coeffs = (0..n)
                    .map(|_| match r.gen_range(0..5) {
                        0 => 1.0,
                        1 => -1.0,
                        2 => r.gen_range(-3.0..3.0),
                        _ => 0.0,
                    })
                    .collect();
                Property::Atom(Atom {
                    coeffs,
                    bound: r.gen_range(-2.0..2.0),
                })
            }
            2 => Property::And(
                (0..r.gen_range(0..4))
                    .map(|_| random_property(r, n, depth - 1))
                    .collect(),
            ),
            _ => {
                if r.gen_bool(0.1) {
                    Property::True
                } else {
                    Property::Or(
                        (0..r.gen_range(0..4))
                            .map(|_| random_property(r, n, depth - 1))
                            .collect(),
                    )
                }
            }
        }
    }

    #[test]
    fn compiled_loss_gradient_and_holds_equal_the_tree_evaluation_bit_for_bit() {
        let mut r = ChaCha8Rng::seed_from_u64(31);
        // How often `holds_on_box` said no / yes (both must occur), and whether a flat
        // conjunction (its early-exit path) was among the properties.
        let mut held = [0usize; 2];
        let (mut flat_and_seen, mut bounds_seen) = (false, 0);
        for k in 0..3000 {
            let n = r.gen_range(1..5);
            // Every third property a box (the bound-atom path), with some bounds infinite.
            let p = if k % 3 == 0 {
                let lo: Vec<f64> = (0..n).map(|_| r.gen_range(-1.5..0.5)).collect();
                let hi: Vec<f64> = lo
                    .iter()
                    .map(|l| {
                        if r.gen_bool(0.1) {
                            f64::INFINITY
                        } else {
                            l + r.gen_range(0.0..1.5)
                        }
                    })
                    .collect();
                Property::from_box(&lo, &hi)
            } else {
                random_property(&mut r, n, 3)
            };
            let c = CompiledProperty::new(&p);
            bounds_seen += usize::from(c.bounds.is_some());
            for _ in 0..5 {
                let lower: Vec<f64> = (0..n).map(|_| r.gen_range(-2.0..1.0)).collect();
                let mut upper: Vec<f64> = lower.iter().map(|l| l + r.gen_range(0.0..2.0)).collect();
                if r.gen_bool(0.05) {
                    upper[0] = f64::NAN;
                }
                let v = p.box_loss(&lower, &upper);
                assert_eq!(c.box_loss(&lower, &upper).to_bits(), v.to_bits(), "{p:?}");
                let holds = c.holds_on_box(&lower, &upper);
                assert_eq!(holds, v == 0.0, "{p:?}");
                held[usize::from(holds)] += 1;
                flat_and_seen |= c.flat_and;
                let (mut dl, mut du) = (vec![0.0; n], vec![0.0; n]);
                let (mut cl, mut cu) = (vec![0.0; n], vec![0.0; n]);
                let g = p.box_loss_grad(&lower, &upper, 0.7, &mut dl, &mut du);
                let cg = c.box_loss_grad(&lower, &upper, 0.7, &mut cl, &mut cu);
                assert_eq!(g.to_bits(), cg.to_bits());
                assert_eq!((dl, du), (cl, cu), "{p:?}");
            }
        }
        assert!(
            held[0] > 100 && held[1] > 100,
            "holds_on_box outcomes {held:?}"
        );
        assert!(flat_and_seen);
        assert!(
            bounds_seen >= 900,
            "box properties compiled to bound atoms: {bounds_seen}"
        );
    }
}
