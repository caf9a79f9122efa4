//! Recursive-descent parser for the property syntax of the module docs.

use super::lex::{describe, tokenize, Tok, Token};
use super::{add_down, add_is_exact, add_up, Atom, Property, SpecError};

/// Parses a property over the named state variables (coefficients are indexed in the order of
/// `vars`). Errors carry the 1-based column of the offending token.
pub fn parse_property(text: &str, vars: &[String]) -> Result<Property, SpecError> {
    let tokens = tokenize(text).map_err(|e| SpecError {
        column: e.column,
        message: e.message,
    })?;
    let mut p = Parser {
        tokens,
        pos: 0,
        vars,
        depth: 0,
    };
    if matches!(p.peek(), Tok::End) {
        return Err(p.error("expected a property, found an empty text".into()));
    }
    let prop = p.or()?;
    if !matches!(p.peek(), Tok::End) {
        let found = describe(p.peek());
        return Err(p.error(format!("expected `&&`, `||` or the end, found {found}")));
    }
    Ok(prop)
}

struct Parser<'a> {
    tokens: Vec<Token>,
    pos: usize,
    vars: &'a [String],
    /// Nesting depth of parentheses (bounded, so that hostile input cannot exhaust the stack).
    depth: usize,
}

/// Deepest parenthesis nesting accepted.
pub(crate) const MAX_DEPTH: usize = 100;

/// A linear expression `coeffs · s + c` with `c ∈ [constant_lo, constant_hi]`.
///
/// Every number in the text stands for its nearest f64. Folding several of them into one constant
/// is done in interval arithmetic (outward-rounded), so the exact real sum stays enclosed and the
/// atom built from it can be made at least as strong as the written one. Coefficients must fold
/// exactly: an inexact coefficient sum (`0.1*x + 0.2*x`) is rejected, because rounding it either
/// way would change the property for unbounded states.
struct Linear {
    coeffs: Vec<f64>,
    constant_lo: f64,
    constant_hi: f64,
}

impl Parser<'_> {
    fn peek(&self) -> &Tok {
        &self.tokens[self.pos].tok
    }

    fn error(&self, message: String) -> SpecError {
        self.error_at(self.pos, message)
    }

    fn error_at(&self, pos: usize, message: String) -> SpecError {
        SpecError {
            column: self.tokens[pos].column,
            message,
        }
    }

    /// The error for a coefficient whose folded value is not an exact f64.
    fn inexact_coefficient(&self, pos: usize, var: usize) -> SpecError {
        self.error_at(
            pos,
            format!(
                "coefficient of {} is not exactly representable after folding; write it as one \
                 number",
                self.vars[var]
            ),
        )
    }

    fn eat(&mut self, sym: &str) -> bool {
        if matches!(self.peek(), Tok::Sym(s) if *s == sym) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn or(&mut self) -> Result<Property, SpecError> {
        let mut parts = vec![self.and()?];
        while self.eat("||") {
            parts.push(self.and()?);
        }
        Ok(if parts.len() == 1 {
            parts.remove(0)
        } else {
            Property::Or(parts)
        })
    }

    fn and(&mut self) -> Result<Property, SpecError> {
        let mut parts = vec![self.primary()?];
        while self.eat("&&") {
            parts.push(self.primary()?);
        }
        Ok(if parts.len() == 1 {
            parts.remove(0)
        } else {
            Property::And(parts)
        })
    }

    fn primary(&mut self) -> Result<Property, SpecError> {
        if self.eat("(") {
            self.depth += 1;
            if self.depth > MAX_DEPTH {
                return Err(self.error(format!("parentheses nested deeper than {MAX_DEPTH}")));
            }
            let inner = self.or()?;
            self.depth -= 1;
            if !self.eat(")") {
                let found = describe(self.peek());
                return Err(self.error(format!("expected `)`, found {found}")));
            }
            return Ok(inner);
        }
        if matches!(self.peek(), Tok::Ident(s) if s == "true") {
            self.pos += 1;
            return Ok(Property::True);
        }
        self.comparison()
    }

    fn comparison(&mut self) -> Result<Property, SpecError> {
        let mut left = self.linear()?;
        let mut atoms = Vec::new();
        loop {
            let op = match self.peek() {
                Tok::Sym(s @ ("<=" | ">=" | "==")) => *s,
                Tok::Sym(s @ ("<" | ">")) => {
                    let s = *s;
                    return Err(self.error(format!(
                        "strict inequality `{s}` is not supported; write `{s}=` (the boundary \
                         then counts as safe)"
                    )));
                }
                Tok::Sym("=") => {
                    return Err(self.error("expected `<=`, `>=` or `==`, found `=`".into()));
                }
                _ => break,
            };
            let op_pos = self.pos;
            self.pos += 1;
            let right = self.linear()?;
            // left op right  ⇒  (left − right) op 0
            let mut diff = Vec::with_capacity(left.coeffs.len());
            for (i, (a, b)) in left.coeffs.iter().zip(&right.coeffs).enumerate() {
                if !add_is_exact(*a, -b) {
                    return Err(self.inexact_coefficient(op_pos, i));
                }
                diff.push(a - b);
            }
            // c = left.c − right.c ∈ [lo, hi], rounded outward.
            let lo = add_down(left.constant_lo, -right.constant_hi);
            let hi = add_up(left.constant_hi, -right.constant_lo);
            if !(lo.is_finite() && hi.is_finite()) {
                return Err(self.error_at(
                    op_pos,
                    "the constants of this comparison overflow f64 when folded".into(),
                ));
            }
            // diff·s + c ≤ 0 for every c ∈ [lo, hi] ⇔ diff·s ≤ −hi: stronger than (or equal to)
            // the written atom, whose exact c is at most hi.
            let le = Atom {
                coeffs: diff.clone(),
                bound: -hi,
            };
            // diff·s + c ≥ 0 ⇐ −diff·s ≤ lo.
            let ge = Atom {
                coeffs: diff.iter().map(|a| -a).collect(),
                bound: lo,
            };
            match op {
                "<=" => atoms.push(Property::Atom(le)),
                ">=" => atoms.push(Property::Atom(ge)),
                _ => {
                    atoms.push(Property::Atom(le));
                    atoms.push(Property::Atom(ge));
                }
            }
            left = right;
        }
        if atoms.is_empty() {
            let found = describe(self.peek());
            return Err(self.error(format!(
                "expected a comparison `<=`, `>=` or `==`, found {found}"
            )));
        }
        Ok(if atoms.len() == 1 {
            atoms.remove(0)
        } else {
            Property::And(atoms)
        })
    }

    fn linear(&mut self) -> Result<Linear, SpecError> {
        let mut lin = Linear {
            coeffs: vec![0.0; self.vars.len()],
            constant_lo: 0.0,
            constant_hi: 0.0,
        };
        let mut sign = 1.0;
        if self.eat("-") {
            sign = -1.0;
        } else {
            self.eat("+");
        }
        loop {
            self.term(sign, &mut lin)?;
            if self.eat("+") {
                sign = 1.0;
            } else if self.eat("-") {
                sign = -1.0;
            } else {
                break;
            }
        }
        Ok(lin)
    }

    fn variable(&mut self, name: &str) -> Result<usize, SpecError> {
        match self.vars.iter().position(|v| v == name) {
            Some(i) => {
                self.pos += 1;
                Ok(i)
            }
            None => Err(self.error(format!(
                "unknown variable `{name}` (the state variables are {})",
                self.vars.join(", ")
            ))),
        }
    }

    fn number(&mut self) -> Option<f64> {
        if let Tok::Num(v) = *self.peek() {
            self.pos += 1;
            Some(v)
        } else {
            None
        }
    }

    /// Adds `value` to the coefficient of variable `i`, rejecting an inexact sum.
    fn add_coefficient(
        &self,
        lin: &mut Linear,
        i: usize,
        value: f64,
        pos: usize,
    ) -> Result<(), SpecError> {
        if !add_is_exact(lin.coeffs[i], value) {
            return Err(self.inexact_coefficient(pos, i));
        }
        lin.coeffs[i] += value;
        Ok(())
    }

    fn term(&mut self, sign: f64, lin: &mut Linear) -> Result<(), SpecError> {
        let start = self.pos;
        if let Some(value) = self.number() {
            let explicit = self.eat("*");
            if let Tok::Ident(name) = self.peek().clone() {
                let i = self.variable(&name)?;
                self.add_coefficient(lin, i, sign * value, start)?;
            } else if explicit {
                let found = describe(self.peek());
                return Err(self.error(format!("expected a variable after `*`, found {found}")));
            } else {
                lin.constant_lo = add_down(lin.constant_lo, sign * value);
                lin.constant_hi = add_up(lin.constant_hi, sign * value);
            }
            return Ok(());
        }
        if let Tok::Ident(name) = self.peek().clone() {
            let i = self.variable(&name)?;
            let mut value = 1.0;
            if self.eat("*") {
                value = self.number().ok_or_else(|| {
                    let found = describe(self.peek());
                    self.error(format!(
                        "expected a number after `*` (properties are linear), found {found}"
                    ))
                })?;
            }
            self.add_coefficient(lin, i, sign * value, start)?;
            return Ok(());
        }
        let found = describe(self.peek());
        Err(self.error(format!("expected a number or a variable, found {found}")))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn vars() -> Vec<String> {
        vec!["x".into(), "y".into()]
    }

    #[test]
    fn unknown_variable_error_points_at_its_column() {
        let e = parse_property("x <= 1 && zz >= 2", &vars()).unwrap_err();
        assert_eq!(e.column, 11);
        assert!(e.message.contains("unknown variable `zz`"), "{}", e.message);
    }

    #[test]
    fn syntax_errors_name_what_was_expected() {
        let e = parse_property("x <= ", &vars()).unwrap_err();
        assert_eq!(e.column, 6);
        assert!(e.message.contains("end of input"));
        let e = parse_property("(x <= 1", &vars()).unwrap_err();
        assert!(e.message.contains("expected `)`"));
        let e = parse_property("x < 1", &vars()).unwrap_err();
        assert_eq!(e.column, 3);
        assert!(e.message.contains("strict"));
        let e = parse_property("x * y <= 1", &vars()).unwrap_err();
        assert!(e.message.contains("linear"));
        let e = parse_property("x + 1", &vars()).unwrap_err();
        assert!(e.message.contains("comparison"));
        let e = parse_property("x $ 1", &vars()).unwrap_err();
        assert_eq!(e.column, 3);
    }

    #[test]
    fn deep_nesting_is_an_error_not_a_stack_overflow() {
        let text = "(".repeat(100_000) + "x <= 1" + &")".repeat(100_000);
        let e = parse_property(&text, &vars()).unwrap_err();
        assert!(e.message.contains("nested deeper"), "{}", e.message);
    }

    #[test]
    fn linear_terms_collect_on_one_side() {
        let p = parse_property("2*x - y + 1 <= 3 + x", &vars()).unwrap();
        assert_eq!(
            p,
            Property::Atom(Atom {
                coeffs: vec![1.0, -1.0],
                bound: 2.0
            })
        );
        let p = parse_property("-x*2 >= -4", &vars()).unwrap();
        assert_eq!(
            p,
            Property::Atom(Atom {
                coeffs: vec![2.0, 0.0],
                bound: 4.0
            })
        );
    }

    #[test]
    fn folded_constants_give_an_atom_at_least_as_strong_as_written() {
        // x − 0.1 ≤ 0.2 means x ≤ 0.2 + 0.1 (real sum of the two f64s); the bound may not exceed it.
        let p = parse_property("x - 0.1 <= 0.2", &vars()).unwrap();
        let Property::Atom(a) = &p else {
            panic!("{p:?}")
        };
        assert!(a.bound < 0.30000000000000004, "{}", a.bound);
        // x + 1e16 + 0.9 ≤ 1e16 ⇔ x ≤ −0.9: x = −0.5 violates it, the box [−0.5, −0.5] is unsafe.
        let q = parse_property("x + 1e16 + 0.9 <= 1e16", &vars()).unwrap();
        assert!(q.box_loss(&[-0.5, 0.0], &[-0.5, 0.0]) > 0.0, "{q:?}");
        assert!(!q.holds(&[-0.5, 0.0]));
        // `==` keeps both halves sound; `>=` rounds its folded constant the other way.
        let r = parse_property("x + 1e16 + 0.9 == 1e16", &vars()).unwrap();
        assert!(r.box_loss(&[-0.5, 0.0], &[-0.5, 0.0]) > 0.0);
        let g = parse_property("x >= 1e16 + 0.9 - 1e16", &vars()).unwrap();
        let Property::Atom(a) = &g else {
            panic!("{g:?}")
        };
        // −x ≤ −(exact 0.9 rounded): the bound is at most −0.9.
        assert!(a.bound <= -0.9, "{}", a.bound);
        // Exact folds stay exact.
        assert_eq!(
            parse_property("x + 1 <= 3", &vars()).unwrap(),
            Property::Atom(Atom {
                coeffs: vec![1.0, 0.0],
                bound: 2.0
            })
        );
    }

    #[test]
    fn inexact_folded_coefficient_is_a_positioned_error() {
        let e = parse_property("0.1*x + 0.2*x <= 1", &vars()).unwrap_err();
        assert_eq!(e.column, 9);
        assert!(e.message.contains("coefficient of x"), "{}", e.message);
        let e = parse_property("0.1*x <= -0.2*x", &vars()).unwrap_err();
        assert_eq!(e.column, 7);
        assert!(
            e.message.contains("write it as one number"),
            "{}",
            e.message
        );
        // Exact sums are fine.
        assert!(parse_property("2*x + 3*x <= 1", &vars()).is_ok());
        let e = parse_property("x + 1e308 + 1e308 <= 0", &vars()).unwrap_err();
        assert!(e.message.contains("overflow"), "{}", e.message);
    }

    #[test]
    fn or_binds_looser_than_and() {
        let p = parse_property("x <= 0 || y <= 0 && x >= 5", &vars()).unwrap();
        assert!(matches!(&p, Property::Or(parts) if parts.len() == 2));
        assert!(p.holds(&[-1.0, 9.0]));
        assert!(!p.holds(&[1.0, -1.0]));
        assert!(p.holds(&[6.0, -1.0]));
    }
}
