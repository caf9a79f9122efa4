//! Parser of the dynamics expression syntax into an [`ExprDynamics`] DAG.
//!
//! ```text
//! program   := statement ( ";"? statement )* ";"?
//! statement := ident "'" "=" expr          next value of a state variable
//!            | ident "=" expr              an intermediate (usable by later statements)
//! expr      := product ( ("+" | "-") product )*
//! product   := unary ( ("*" | "/") unary )*
//! unary     := "-" unary | power
//! power     := atom ( "^" "2" )?
//! atom      := number | ident | ident "(" expr ("," expr)* ")" | "(" expr ")"
//! functions := sin cos tanh exp (one argument), clip(e, lo, hi) with constant lo <= hi
//! ```
//!
//! Names resolve to (in this order) an intermediate defined earlier, a state variable (its value at
//! the current step), an action variable, or a named constant. Sub-expressions whose inputs are all
//! constants are folded at parse time.

use std::collections::HashMap;

use super::expr::{ExprDynamics, Node, Op};
use super::DynamicsError;
use crate::spec::lex::{describe, tokenize, Tok, Token};

/// Parses `text` into a dynamics DAG over the given state and action variables and constants.
pub fn parse_dynamics(
    text: &str,
    state_vars: &[String],
    action_vars: &[String],
    constants: &[(String, f64)],
) -> Result<ExprDynamics, DynamicsError> {
    let tokens = tokenize(text).map_err(|e| DynamicsError::Syntax {
        line: e.line,
        column: e.column,
        message: e.message,
    })?;
    let mut p = Parser {
        tokens,
        pos: 0,
        nodes: Vec::new(),
        names: HashMap::new(),
        state_vars,
        action_vars,
        constants,
        depth: 0,
    };
    for i in 0..state_vars.len() + action_vars.len() {
        p.nodes.push(Node {
            op: Op::Input(i),
            line: 0,
            column: 0,
        });
    }
    let mut outputs: Vec<Option<usize>> = vec![None; state_vars.len()];
    while !matches!(p.peek(), Tok::End) {
        p.statement(&mut outputs)?;
        while p.eat(";") {}
    }
    let end = p.tokens[p.pos].clone();
    let mut resolved = Vec::with_capacity(outputs.len());
    for (i, out) in outputs.iter().enumerate() {
        match out {
            Some(node) => resolved.push(*node),
            None => {
                return Err(DynamicsError::Syntax {
                    line: end.line,
                    column: end.column,
                    message: format!(
                        "no equation `{}' = ...` for state variable `{}` (every state variable \
                         needs exactly one)",
                        state_vars[i], state_vars[i]
                    ),
                })
            }
        }
    }
    Ok(ExprDynamics::new(
        state_vars.to_vec(),
        action_vars.to_vec(),
        p.nodes,
        resolved,
    ))
}

struct Parser<'a> {
    tokens: Vec<Token>,
    pos: usize,
    nodes: Vec<Node>,
    names: HashMap<String, usize>,
    state_vars: &'a [String],
    action_vars: &'a [String],
    constants: &'a [(String, f64)],
    /// Nesting depth of parentheses, calls and unary minus (bounded: no stack exhaustion).
    depth: usize,
}

/// Deepest nesting accepted.
const MAX_DEPTH: usize = 100;

/// Most DAG nodes (inputs, constants and operations) an expression may have. The abstract step
/// costs time in proportion to nodes × new noise symbols, so the limit keeps one step within
/// seconds; the shipped benchmarks have under 100 nodes.
pub const MAX_NODES: usize = 10_000;

impl Parser<'_> {
    fn enter(&mut self) -> Result<(), DynamicsError> {
        self.depth += 1;
        if self.depth > MAX_DEPTH {
            return Err(self.error(format!("expression nested deeper than {MAX_DEPTH}")));
        }
        Ok(())
    }

    fn peek(&self) -> &Tok {
        &self.tokens[self.pos].tok
    }

    fn error_at(&self, token: usize, message: String) -> DynamicsError {
        let t = &self.tokens[token];
        DynamicsError::Syntax {
            line: t.line,
            column: t.column,
            message,
        }
    }

    fn error(&self, message: String) -> DynamicsError {
        self.error_at(self.pos, message)
    }

    fn expected(&self, what: &str) -> DynamicsError {
        let found = describe(self.peek());
        self.error(format!("expected {what}, found {found}"))
    }

    fn eat(&mut self, sym: &str) -> bool {
        if matches!(self.peek(), Tok::Sym(s) if *s == sym) {
            self.pos += 1;
            true
        } else {
            false
        }
    }

    fn statement(&mut self, outputs: &mut [Option<usize>]) -> Result<(), DynamicsError> {
        let name_token = self.pos;
        let Tok::Ident(name) = self.peek().clone() else {
            return Err(self.expected("an equation `name' = expression`"));
        };
        self.pos += 1;
        let primed = self.eat("'");
        if !self.eat("=") {
            return Err(self.expected("`=`"));
        }
        let value = self.expr()?;
        if primed {
            let Some(i) = self.state_vars.iter().position(|v| *v == name) else {
                return Err(self.error_at(
                    name_token,
                    format!(
                        "`{name}'` is not a state variable (the state variables are {})",
                        self.state_vars.join(", ")
                    ),
                ));
            };
            if outputs[i].is_some() {
                return Err(self.error_at(name_token, format!("second equation for `{name}'`")));
            }
            outputs[i] = Some(value);
        } else {
            let taken = self.state_vars.contains(&name)
                || self.action_vars.contains(&name)
                || self.constants.iter().any(|(c, _)| *c == name)
                || self.names.contains_key(&name)
                || is_function(&name);
            if taken {
                return Err(self.error_at(
                    name_token,
                    format!(
                        "`{name}` is already a variable, constant, function or intermediate; \
                         write `{name}'` for the next state"
                    ),
                ));
            }
            self.names.insert(name, value);
        }
        Ok(())
    }

    fn push(&mut self, op: Op, token: usize) -> Result<usize, DynamicsError> {
        if self.nodes.len() >= MAX_NODES {
            return Err(self.error_at(
                token,
                format!("the equations have more than {MAX_NODES} operations and constants"),
            ));
        }
        let t = &self.tokens[token];
        let (line, column) = (t.line, t.column);
        // Constant folding: an operation on constants is a constant.
        let args = op.args();
        if !matches!(op, Op::Const(_) | Op::Input(_))
            && args
                .iter()
                .all(|&a| matches!(self.nodes[a].op, Op::Const(_)))
        {
            let values: Vec<f64> = args
                .iter()
                .map(|&a| match self.nodes[a].op {
                    Op::Const(v) => v,
                    _ => 0.0,
                })
                .collect();
            let value = op.concrete(&|k| values[k]);
            self.nodes.push(Node {
                op: Op::Const(value),
                line,
                column,
            });
        } else {
            self.nodes.push(Node { op, line, column });
        }
        Ok(self.nodes.len() - 1)
    }

    fn expr(&mut self) -> Result<usize, DynamicsError> {
        let mut left = self.product()?;
        loop {
            let token = self.pos;
            if self.eat("+") {
                let right = self.product()?;
                left = self.push(Op::Add(left, right), token)?;
            } else if self.eat("-") {
                let right = self.product()?;
                left = self.push(Op::Sub(left, right), token)?;
            } else {
                return Ok(left);
            }
        }
    }

    fn product(&mut self) -> Result<usize, DynamicsError> {
        let mut left = self.unary()?;
        loop {
            let token = self.pos;
            if self.eat("*") {
                let right = self.unary()?;
                left = self.push(Op::Mul(left, right), token)?;
            } else if self.eat("/") {
                let right = self.unary()?;
                if matches!(self.nodes[right].op, Op::Const(v) if v == 0.0) {
                    return Err(self.error_at(token, "division by the constant 0".into()));
                }
                left = self.push(Op::Div(left, right), token)?;
            } else {
                return Ok(left);
            }
        }
    }

    fn unary(&mut self) -> Result<usize, DynamicsError> {
        let token = self.pos;
        if self.eat("-") {
            self.enter()?;
            let inner = self.unary()?;
            self.depth -= 1;
            return self.push(Op::Neg(inner), token);
        }
        self.power()
    }

    fn power(&mut self) -> Result<usize, DynamicsError> {
        let base = self.atom()?;
        let token = self.pos;
        if self.eat("^") {
            match self.peek() {
                Tok::Num(v) if *v == 2.0 => {
                    self.pos += 1;
                    return self.push(Op::Square(base), token);
                }
                _ => return Err(self.expected("the exponent 2 (only squares `^2` are supported)")),
            }
        }
        Ok(base)
    }

    fn atom(&mut self) -> Result<usize, DynamicsError> {
        let token = self.pos;
        match self.peek().clone() {
            Tok::Num(v) => {
                self.pos += 1;
                self.push(Op::Const(v), token)
            }
            Tok::Sym("(") => {
                self.pos += 1;
                self.enter()?;
                let inner = self.expr()?;
                self.depth -= 1;
                if !self.eat(")") {
                    return Err(self.expected("`)`"));
                }
                Ok(inner)
            }
            Tok::Ident(name) => {
                self.pos += 1;
                if matches!(self.peek(), Tok::Sym("(")) {
                    return self.call(&name, token);
                }
                self.resolve(&name, token)
            }
            _ => Err(self.expected("a number, a name or `(`")),
        }
    }

    fn resolve(&mut self, name: &str, token: usize) -> Result<usize, DynamicsError> {
        if let Some(&node) = self.names.get(name) {
            return Ok(node);
        }
        if let Some(i) = self.state_vars.iter().position(|v| v == name) {
            return Ok(i);
        }
        if let Some(i) = self.action_vars.iter().position(|v| v == name) {
            return Ok(self.state_vars.len() + i);
        }
        if let Some((_, v)) = self.constants.iter().find(|(c, _)| c == name) {
            let v = *v;
            return self.push(Op::Const(v), token);
        }
        if is_function(name) {
            return Err(self.error_at(token, format!("function `{name}` needs `(`")));
        }
        let mut known: Vec<&str> = self
            .state_vars
            .iter()
            .chain(self.action_vars)
            .map(String::as_str)
            .collect();
        known.extend(self.constants.iter().map(|(c, _)| c.as_str()));
        Err(self.error_at(
            token,
            format!(
                "unknown name `{name}` (known: {}, and intermediates defined above)",
                known.join(", ")
            ),
        ))
    }

    fn call(&mut self, name: &str, token: usize) -> Result<usize, DynamicsError> {
        self.pos += 1; // "("
        self.enter()?;
        let mut args = vec![self.expr()?];
        while self.eat(",") {
            args.push(self.expr()?);
        }
        self.depth -= 1;
        if !self.eat(")") {
            return Err(self.expected("`,` or `)`"));
        }
        let arity = if name == "clip" { 3 } else { 1 };
        if !is_function(name) {
            return Err(self.error_at(
                token,
                format!("unknown function `{name}` (known: sin, cos, tanh, exp, clip)"),
            ));
        }
        if args.len() != arity {
            return Err(self.error_at(
                token,
                format!("`{name}` takes {arity} argument(s), found {}", args.len()),
            ));
        }
        let op = match name {
            "sin" => Op::Sin(args[0]),
            "cos" => Op::Cos(args[0]),
            "tanh" => Op::Tanh(args[0]),
            "exp" => Op::Exp(args[0]),
            _ => {
                let constant = |n: usize| match self.nodes[n].op {
                    Op::Const(v) => Some(v),
                    _ => None,
                };
                let (Some(lo), Some(hi)) = (constant(args[1]), constant(args[2])) else {
                    return Err(self.error_at(
                        token,
                        "`clip(e, lo, hi)` needs constant bounds lo and hi".into(),
                    ));
                };
                if lo > hi {
                    return Err(self.error_at(
                        token,
                        format!("`clip` bounds are reversed: lo = {lo} > hi = {hi}"),
                    ));
                }
                Op::Clip(args[0], lo, hi)
            }
        };
        self.push(op, token)
    }
}

fn is_function(name: &str) -> bool {
    matches!(name, "sin" | "cos" | "tanh" | "exp" | "clip")
}
