//! Nonlinear dynamics as an expression DAG parsed from text (`dynamics::parse_dynamics`).
//!
//! Every operator has ONE definition, [`Op`], whose methods give its meanings side by side:
//! the concrete value, the abstract (affine-form) transformer and that transformer's backward.

use super::DynamicsError;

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

    /// The concrete meaning: `arg(k)` is the value of the k-th argument (in [`Op::args`] order).
    /// `Input` has no concrete meaning of its own (the evaluator supplies inputs).
    pub fn concrete(&self, arg: &dyn Fn(usize) -> f64) -> f64 {
        match *self {
            Op::Input(_) => f64::NAN,
            Op::Const(v) => v,
            Op::Add(..) => arg(0) + arg(1),
            Op::Sub(..) => arg(0) - arg(1),
            Op::Mul(..) => arg(0) * arg(1),
            Op::Div(..) => arg(0) / arg(1),
            Op::Neg(_) => -arg(0),
            Op::Square(_) => arg(0) * arg(0),
            Op::Sin(_) => arg(0).sin(),
            Op::Cos(_) => arg(0).cos(),
            Op::Tanh(_) => arg(0).tanh(),
            Op::Exp(_) => arg(0).exp(),
            Op::Clip(_, lo, hi) => arg(0).clamp(lo, hi),
        }
    }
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

    pub fn state_dim(&self) -> usize {
        self.state_vars.len()
    }

    pub fn action_dim(&self) -> usize {
        self.action_vars.len()
    }

    /// One concrete step: evaluates every node once, in order.
    pub fn step(&self, state: &[f64], action: &[f64], next: &mut [f64]) {
        let n = self.state_dim();
        let mut values = Vec::with_capacity(self.nodes.len());
        for node in &self.nodes {
            let v = match node.op {
                Op::Input(i) if i < n => state[i],
                Op::Input(i) => action[i - n],
                ref op => {
                    let args = op.args();
                    op.concrete(&|k| values[args[k]])
                }
            };
            values.push(v);
        }
        for (out, &node) in next.iter_mut().zip(&self.outputs) {
            *out = values[node];
        }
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
