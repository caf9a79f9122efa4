//! Nonlinear dynamics as an expression DAG parsed from text (`dynamics::parse_dynamics`).
//!
//! Every operator node has ONE definition, [`Op`], whose methods give its meanings side by side:
//! the concrete value, the abstract (affine-form) transformer and that transformer's backward.
//! The nonlinear ones are their operators' definitions in [`absint::ops`](crate::absint::ops)
//! (the same the policies use); `Op` only maps a node to its operator.

use super::{Dynamics, DynamicsError};
use crate::absint::ops::{division, product};
use crate::absint::{
    AbsintError, AffineForm, DivSaved, FormAdjoint, ProductSaved, ScalarOp, Symbols, UnaryOp,
    UnarySaved, Zonotope, ZonotopeAdjoint,
};

/// One node of the DAG. Arguments are indices of earlier nodes, so the node list is already in
/// topological order.
#[derive(Debug, Clone, PartialEq)]
pub enum Op {
    /// Input `i`: state variables first, then actions.
    Input(usize),
    Const(f64),
    Add(usize, usize),
    Sub(usize, usize),
    Mul(usize, usize),
    Div(usize, usize),
    Neg(usize),
    Square(usize),
    Sin(usize),
    Cos(usize),
    Tanh(usize),
    Exp(usize),
    /// `clip(e, lo, hi)` with constant bounds.
    Clip(usize, f64, f64),
}

/// A node and the position of the source text it came from (for error messages).
#[derive(Debug, Clone, PartialEq)]
pub struct Node {
    pub op: Op,
    pub line: usize,
    pub column: usize,
}

/// An affine form kept for a backward: only its nonzero coefficients. A node late in a long
/// expression lives in a symbol space as wide as all the symbols created before it, yet has few
/// nonzeros, so dense copies of every node's form would cost memory quadratic in the
/// expression's size.
#[derive(Debug, Clone, PartialEq)]
pub struct SparseForm {
    center: f64,
    rounding: f64,
    /// The dense form's `coeffs.len()`.
    len: usize,
    /// `(symbol, coefficient)` for every coefficient that is not `+0.0`.
    nonzeros: Vec<(usize, f64)>,
}

impl SparseForm {
    pub fn of(f: &AffineForm) -> SparseForm {
        SparseForm {
            center: f.center,
            rounding: f.rounding,
            len: f.coeffs.len(),
            nonzeros: f
                .coeffs
                .iter()
                .enumerate()
                .filter(|(_, a)| a.to_bits() != 0)
                .map(|(j, a)| (j, *a))
                .collect(),
        }
    }

    /// The form exactly as it was (bit for bit).
    pub fn to_dense(&self) -> AffineForm {
        let mut coeffs = vec![0.0; self.len];
        for &(j, a) in &self.nonzeros {
            coeffs[j] = a;
        }
        AffineForm {
            center: self.center,
            coeffs,
            rounding: self.rounding,
        }
    }
}

/// What a node's abstract forward saved for its backward: the nonlinear operations keep their
/// arguments' forms (sparse); linear ones need nothing.
#[derive(Debug, Clone, PartialEq)]
pub enum NodeSaved {
    /// Nothing (linear operations).
    None,
    /// A product by a constant argument (index `0` or `1` of the arguments, value `factor`): an
    /// exact scaling.
    Scaled {
        constant_arg: usize,
        factor: f64,
    },
    Product {
        saved: ProductSaved,
        args: [SparseForm; 2],
    },
    Unary {
        saved: UnarySaved,
        arg: SparseForm,
    },
    Div {
        recip: SparseForm,
        recip_saved: UnarySaved,
        product: ProductSaved,
        args: [SparseForm; 2],
    },
}

impl NodeSaved {
    /// The argument forms the backward needs (none for a linear operation).
    pub fn args(&self) -> Vec<AffineForm> {
        match self {
            NodeSaved::None | NodeSaved::Scaled { .. } => Vec::new(),
            NodeSaved::Product { args, .. } | NodeSaved::Div { args, .. } => {
                args.iter().map(SparseForm::to_dense).collect()
            }
            NodeSaved::Unary { arg, .. } => vec![arg.to_dense()],
        }
    }
}

/// The three meanings of an operator. Arguments are given in [`Op::args`] order.
pub enum Pass<'a> {
    /// The concrete value: `args` are the argument values.
    Concrete { args: &'a [f64], out: &'a mut f64 },
    /// The abstract transformer on affine forms over shared symbols (new symbols from `symbols`).
    Abstract {
        args: &'a [&'a AffineForm],
        symbols: &'a mut Symbols,
        out: &'a mut Option<(AffineForm, NodeSaved)>,
    },
    /// The backward of the abstract transformer: accumulates `arg_adjs[k] +=` from `out_adj`.
    /// `args` are the forms [`NodeSaved::args`] kept (empty for a linear operation).
    Backward {
        args: &'a [&'a AffineForm],
        saved: &'a NodeSaved,
        out_adj: &'a FormAdjoint,
        arg_adjs: &'a mut [FormAdjoint],
    },
}

/// A form that is a plain constant (no symbols, no rounding): multiplying by it is a scaling.
fn as_constant(f: &AffineForm) -> Option<f64> {
    (f.rounding == 0.0 && f.coeffs.iter().all(|&a| a == 0.0)).then_some(f.center)
}

impl Op {
    /// The argument node indices.
    pub fn args(&self) -> Vec<usize> {
        match *self {
            Op::Input(_) | Op::Const(_) => vec![],
            Op::Add(a, b) | Op::Sub(a, b) | Op::Mul(a, b) | Op::Div(a, b) => vec![a, b],
            Op::Neg(a)
            | Op::Square(a)
            | Op::Sin(a)
            | Op::Cos(a)
            | Op::Tanh(a)
            | Op::Exp(a)
            | Op::Clip(a, _, _) => vec![a],
        }
    }

    /// The enclosure kind of a unary operator, for the ones the abstract domain encloses.
    fn unary_op(&self) -> Option<UnaryOp> {
        match *self {
            Op::Square(_) => Some(UnaryOp::Square),
            Op::Sin(_) => Some(UnaryOp::Sin),
            Op::Cos(_) => Some(UnaryOp::Cos),
            Op::Tanh(_) => Some(UnaryOp::Tanh),
            Op::Exp(_) => Some(UnaryOp::Exp),
            Op::Clip(_, lo, hi) => Some(UnaryOp::Clip { lo, hi }),
            _ => None,
        }
    }

    /// Runs one meaning of the operator: ONE match, the concrete, abstract and backward meaning
    /// of each operator side by side. `Input` is supplied by the evaluator and does nothing here.
    pub fn run(&self, pass: Pass<'_>) -> Result<(), AbsintError> {
        match (self, pass) {
            (Op::Input(_), _) => {}

            (Op::Const(v), Pass::Concrete { out, .. }) => *out = *v,
            (Op::Const(v), Pass::Abstract { out, .. }) => {
                *out = Some((AffineForm::constant(*v), NodeSaved::None))
            }
            (Op::Const(_), Pass::Backward { .. }) => {}

            (Op::Add(..), Pass::Concrete { args, out }) => *out = args[0] + args[1],
            (Op::Add(..), Pass::Abstract { args, out, .. }) => {
                *out = Some((args[0].add(args[1]), NodeSaved::None))
            }
            (
                Op::Add(..),
                Pass::Backward {
                    out_adj, arg_adjs, ..
                },
            ) => {
                arg_adjs[0].add_scaled(1.0, out_adj);
                arg_adjs[1].add_scaled(1.0, out_adj);
            }

            (Op::Sub(..), Pass::Concrete { args, out }) => *out = args[0] - args[1],
            (Op::Sub(..), Pass::Abstract { args, out, .. }) => {
                *out = Some((args[0].sub(args[1]), NodeSaved::None))
            }
            (
                Op::Sub(..),
                Pass::Backward {
                    out_adj, arg_adjs, ..
                },
            ) => {
                arg_adjs[0].add_scaled(1.0, out_adj);
                arg_adjs[1].add_scaled(-1.0, out_adj);
            }

            (Op::Neg(_), Pass::Concrete { args, out }) => *out = -args[0],
            (Op::Neg(_), Pass::Abstract { args, out, .. }) => {
                *out = Some((args[0].neg(), NodeSaved::None))
            }
            (
                Op::Neg(_),
                Pass::Backward {
                    out_adj, arg_adjs, ..
                },
            ) => arg_adjs[0].add_scaled(-1.0, out_adj),

            (Op::Mul(..), Pass::Concrete { args, out }) => *out = product::eval(args[0], args[1]),
            (Op::Mul(..), Pass::Abstract { args, symbols, out }) => {
                *out = Some(match (as_constant(args[0]), as_constant(args[1])) {
                    (_, Some(k)) => (
                        args[0].scale(k),
                        NodeSaved::Scaled {
                            constant_arg: 1,
                            factor: k,
                        },
                    ),
                    (Some(k), None) => (
                        args[1].scale(k),
                        NodeSaved::Scaled {
                            constant_arg: 0,
                            factor: k,
                        },
                    ),
                    (None, None) => {
                        let (f, saved) = args[0].mul(args[1], symbols);
                        let args = [SparseForm::of(args[0]), SparseForm::of(args[1])];
                        (f, NodeSaved::Product { saved, args })
                    }
                })
            }
            (
                Op::Mul(..),
                Pass::Backward {
                    args,
                    saved,
                    out_adj,
                    arg_adjs,
                },
            ) => match saved {
                NodeSaved::Scaled {
                    constant_arg,
                    factor,
                } => {
                    arg_adjs[1 - constant_arg].add_scaled(*factor, out_adj);
                }
                NodeSaved::Product { saved: p, .. } => {
                    let (x_adj, y_adj) = arg_adjs.split_at_mut(1);
                    AffineForm::mul_backward(
                        args[0],
                        args[1],
                        p,
                        out_adj,
                        &mut x_adj[0],
                        &mut y_adj[0],
                    );
                }
                _ => {}
            },

            (Op::Div(..), Pass::Concrete { args, out }) => *out = division::eval(args[0], args[1]),
            (Op::Div(..), Pass::Abstract { args, symbols, out }) => {
                let (f, d) = args[0].div(args[1], symbols)?;
                let saved = NodeSaved::Div {
                    recip: SparseForm::of(&d.recip),
                    recip_saved: d.recip_saved,
                    product: d.product,
                    args: [SparseForm::of(args[0]), SparseForm::of(args[1])],
                };
                *out = Some((f, saved));
            }
            (
                Op::Div(..),
                Pass::Backward {
                    args,
                    saved,
                    out_adj,
                    arg_adjs,
                },
            ) => {
                if let NodeSaved::Div {
                    recip,
                    recip_saved,
                    product,
                    ..
                } = saved
                {
                    let d = DivSaved {
                        recip: recip.to_dense(),
                        recip_saved: *recip_saved,
                        product: *product,
                    };
                    let (x_adj, y_adj) = arg_adjs.split_at_mut(1);
                    AffineForm::div_backward(
                        args[0],
                        args[1],
                        &d,
                        out_adj,
                        &mut x_adj[0],
                        &mut y_adj[0],
                    );
                }
            }

            // Square, sin, cos, tanh, exp, clip: the enclosure `λx + μ + βε_new` of `UnaryOp`.
            (op, Pass::Concrete { args, out }) => {
                *out = op.unary_op().map_or(f64::NAN, |u| u.eval(args[0]))
            }
            (op, Pass::Abstract { args, symbols, out }) => {
                if let Some(u) = op.unary_op() {
                    let (f, saved) = args[0].unary(u, symbols)?;
                    let arg = SparseForm::of(args[0]);
                    *out = Some((f, NodeSaved::Unary { saved, arg }));
                }
            }
            (
                _,
                Pass::Backward {
                    args,
                    saved,
                    out_adj,
                    arg_adjs,
                },
            ) => {
                if let NodeSaved::Unary { saved: u, .. } = saved {
                    AffineForm::unary_backward(args[0], u, out_adj, &mut arg_adjs[0]);
                }
            }
        }
        Ok(())
    }

    /// The concrete value from the argument values (a convenience over [`Op::run`]).
    pub fn concrete(&self, arg: &dyn Fn(usize) -> f64) -> f64 {
        let args: Vec<f64> = (0..self.args().len()).map(arg).collect();
        let mut out = f64::NAN;
        // The concrete meaning never fails.
        let _ = self.run(Pass::Concrete {
            args: &args,
            out: &mut out,
        });
        out
    }
}

/// What the backward of one abstract DAG evaluation needs: every node's saved state (its memory
/// is proportional to the nonzeros of the nonlinear operations' arguments).
#[derive(Debug, Clone, PartialEq)]
pub struct ExprSaved {
    pub saved: Vec<NodeSaved>,
}

/// Dynamics `s' = f(s, u)` given by a DAG with one output node per state variable.
#[derive(Debug, Clone, PartialEq)]
pub struct ExprDynamics {
    pub state_vars: Vec<String>,
    pub action_vars: Vec<String>,
    pub nodes: Vec<Node>,
    pub outputs: Vec<usize>,
}

impl ExprDynamics {
    pub(crate) fn new(
        state_vars: Vec<String>,
        action_vars: Vec<String>,
        nodes: Vec<Node>,
        outputs: Vec<usize>,
    ) -> ExprDynamics {
        ExprDynamics {
            state_vars,
            action_vars,
            nodes,
            outputs,
        }
    }

    /// For each node, the index of the last node that uses it (`usize::MAX` for an output,
    /// which lives to the end): its form can be dropped once that node is evaluated.
    fn last_uses(&self) -> Vec<usize> {
        let mut last = vec![0; self.nodes.len()];
        for (k, node) in self.nodes.iter().enumerate() {
            for a in node.op.args() {
                last[a] = k;
            }
        }
        for &o in &self.outputs {
            last[o] = usize::MAX;
        }
        last
    }

    /// The error for node `node` failing in the abstract domain.
    pub(crate) fn node_error(&self, node: usize, message: String) -> DynamicsError {
        DynamicsError::Abstract {
            line: self.nodes[node].line,
            column: self.nodes[node].column,
            message,
        }
    }
}

impl Dynamics for ExprDynamics {
    type Saved = ExprSaved;

    fn state_dim(&self) -> usize {
        self.state_vars.len()
    }

    fn action_dim(&self) -> usize {
        self.action_vars.len()
    }

    /// Evaluates every node once, in order.
    fn step(&self, state: &[f64], action: &[f64], next: &mut [f64]) {
        let n = self.state_dim();
        let mut values: Vec<f64> = Vec::with_capacity(self.nodes.len());
        let mut args: Vec<f64> = Vec::with_capacity(2);
        for node in &self.nodes {
            let v = match node.op {
                Op::Input(i) if i < n => state[i],
                Op::Input(i) => action[i - n],
                ref op => {
                    args.clear();
                    args.extend(op.args().iter().map(|&a| values[a]));
                    let mut out = f64::NAN;
                    let _ = op.run(Pass::Concrete {
                        args: &args,
                        out: &mut out,
                    });
                    out
                }
            };
            values.push(v);
        }
        for (out, &node) in next.iter_mut().zip(&self.outputs) {
            *out = values[node];
        }
    }

    /// Evaluates the DAG on affine forms: inputs are the rows of the state and action zonotopes
    /// (shared symbols), new symbols are appended after the action's columns. A division whose
    /// divisor range contains 0 (or an overflowing `exp`) is an error naming the node's position.
    /// A node's form is dropped after its last use, so only the live forms are dense.
    fn abstract_step(
        &self,
        state: &Zonotope,
        action: &Zonotope,
    ) -> Result<(Zonotope, ExprSaved), DynamicsError> {
        let n = self.state_dim();
        let mut symbols = Symbols::new(state.num_generators().max(action.num_generators()));
        let mut forms: Vec<AffineForm> = Vec::with_capacity(self.nodes.len());
        let mut saved = Vec::with_capacity(self.nodes.len());
        let last_uses = self.last_uses();
        for (k, node) in self.nodes.iter().enumerate() {
            let (form, s) = match node.op {
                Op::Input(i) if i < n => (state.row(i), NodeSaved::None),
                Op::Input(i) => (action.row(i - n), NodeSaved::None),
                ref op => {
                    let idx = op.args();
                    let args: Vec<&AffineForm> = idx.iter().map(|&a| &forms[a]).collect();
                    let mut out = None;
                    op.run(Pass::Abstract {
                        args: &args,
                        symbols: &mut symbols,
                        out: &mut out,
                    })
                    .map_err(|e| self.node_error(k, e.to_string()))?;
                    out.ok_or_else(|| {
                        self.node_error(k, "operator without abstract meaning".into())
                    })?
                }
            };
            forms.push(form);
            saved.push(s);
            if last_uses[k] <= k {
                // Never used (an intermediate or input no equation reads).
                forms[k] = AffineForm::constant(0.0);
            }
            for a in node.op.args() {
                if last_uses[a] == k {
                    forms[a] = AffineForm::constant(0.0);
                }
            }
        }
        let rows: Vec<AffineForm> = self.outputs.iter().map(|&o| forms[o].clone()).collect();
        let z = Zonotope::from_rows(&rows, symbols.count());
        Ok((z, ExprSaved { saved }))
    }

    fn abstract_step_backward(
        &self,
        state: &Zonotope,
        action: &Zonotope,
        saved: &ExprSaved,
        next_adj: &ZonotopeAdjoint,
        state_adj: &mut ZonotopeAdjoint,
        action_adj: &mut ZonotopeAdjoint,
    ) {
        let n = self.state_dim();
        let mut adjs: Vec<FormAdjoint> = vec![FormAdjoint::default(); self.nodes.len()];
        for (i, &o) in self.outputs.iter().enumerate() {
            let row = FormAdjoint {
                center: next_adj.center[i],
                coeffs: next_adj.generators.row(i).iter().copied().collect(),
            };
            adjs[o].add_scaled(1.0, &row);
        }
        for k in (0..self.nodes.len()).rev() {
            let out_adj = std::mem::take(&mut adjs[k]);
            if out_adj.center == 0.0 && out_adj.coeffs.iter().all(|&c| c == 0.0) {
                continue;
            }
            match self.nodes[k].op {
                Op::Input(i) => {
                    // Only the input's own symbols have a coefficient to receive an adjoint.
                    let (adj, row, cols) = if i < n {
                        (&mut *state_adj, i, state.num_generators())
                    } else {
                        (&mut *action_adj, i - n, action.num_generators())
                    };
                    adj.ensure_columns(cols);
                    adj.center[row] += out_adj.center;
                    for (j, c) in out_adj.coeffs.iter().enumerate().take(cols) {
                        adj.generators[(row, j)] += c;
                    }
                }
                ref op => {
                    let idx = op.args();
                    let kept = saved.saved[k].args();
                    let args: Vec<&AffineForm> = kept.iter().collect();
                    let mut arg_adjs = vec![FormAdjoint::default(); idx.len()];
                    let _ = op.run(Pass::Backward {
                        args: &args,
                        saved: &saved.saved[k],
                        out_adj: &out_adj,
                        arg_adjs: &mut arg_adjs,
                    });
                    for (a, adj) in idx.iter().zip(&arg_adjs) {
                        adjs[*a].add_scaled(1.0, adj);
                    }
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::expr_parse::MAX_NODES;
    use crate::dynamics::parse_dynamics;
    use crate::linalg::Vector;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    /// `theta' = theta + Σ_k c_k sin(theta) omega`, `omega' = omega + u`: every term creates new
    /// noise symbols, so late nodes live in a wide symbol space.
    fn long_expression(terms: usize) -> ExprDynamics {
        let sum: Vec<String> = (0..terms)
            .map(|k| format!("{}e-4 * sin(theta) * omega", k % 7 + 1))
            .collect();
        let text = format!("theta' = theta + {}\nomega' = omega + u", sum.join(" + "));
        parse_dynamics(&text, &names(&["theta", "omega"]), &names(&["u"]), &[]).unwrap()
    }

    fn stored_coefficients(saved: &ExprSaved) -> usize {
        let sparse = |f: &SparseForm| f.nonzeros.len();
        saved
            .saved
            .iter()
            .map(|s| match s {
                NodeSaved::None | NodeSaved::Scaled { .. } => 0,
                NodeSaved::Product { args, .. } => args.iter().map(sparse).sum(),
                NodeSaved::Unary { arg, .. } => sparse(arg),
                NodeSaved::Div { recip, args, .. } => {
                    sparse(recip) + args.iter().map(sparse).sum::<usize>()
                }
            })
            .sum()
    }

    fn boxes() -> (Zonotope, Zonotope) {
        (
            Zonotope::from_center_radius(
                &Vector::from_vec(vec![0.1, -0.2]),
                &Vector::from_vec(vec![0.01, 0.02]),
            ),
            Zonotope::from_center_radius(
                &Vector::from_vec(vec![0.5]),
                &Vector::from_vec(vec![0.1]),
            ),
        )
    }

    #[test]
    fn the_saved_state_of_an_abstract_step_grows_linearly_with_the_expression() {
        let (s, a) = boxes();
        let (_, small) = long_expression(200).abstract_step(&s, &a).unwrap();
        let (_, large) = long_expression(400).abstract_step(&s, &a).unwrap();
        let (small, large) = (stored_coefficients(&small), stored_coefficients(&large));
        // Dense copies of every node's form grew 4× for 2× the terms.
        assert!(large <= 2 * small + 16, "{small} -> {large} coefficients");
    }

    #[test]
    fn sparse_forms_give_back_the_dense_form_bit_for_bit() {
        let f = AffineForm {
            center: 1.5,
            coeffs: vec![0.0, -0.0, 2.0, 0.0, f64::MIN_POSITIVE, 0.0],
            rounding: 1e-17,
        };
        let back = SparseForm::of(&f).to_dense();
        assert_eq!(back.center.to_bits(), f.center.to_bits());
        assert_eq!(back.rounding.to_bits(), f.rounding.to_bits());
        let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
        assert_eq!(bits(&back.coeffs), bits(&f.coeffs));
        assert_eq!(SparseForm::of(&f).nonzeros.len(), 3);
    }

    #[test]
    fn an_expression_over_the_node_limit_is_an_error_at_its_position() {
        // One addition per term.
        let text = format!("x' = x{}", " + x".repeat(MAX_NODES));
        let e = parse_dynamics(&text, &names(&["x"]), &names(&["u"]), &[])
            .unwrap_err()
            .to_string();
        assert!(
            e.contains(&format!("more than {MAX_NODES} operations and constants")),
            "{e}"
        );
        assert!(e.starts_with("line 1, column "), "{e}");
    }
}
