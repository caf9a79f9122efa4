//! Environment dynamics `s' = F(s, a)` for known (deterministic) systems: linear systems and
//! nonlinear systems written as expression text. Each has a concrete step, an abstract step on a
//! zonotope (the state) and an action zonotope sharing its noise symbols, and the backward of the
//! abstract step (adjoints of the inputs from the adjoint of the output), used by `grad`.

pub mod expr;
mod expr_parse;
pub mod linear;

pub use expr::{ExprDynamics, Op};
pub use expr_parse::parse_dynamics;
pub use linear::{Discretization, LinearDynamics};

/// An error in a dynamics definition or in its abstract evaluation. Positions are 1-based and
/// refer to the dynamics text.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DynamicsError {
    #[error("line {line}, column {column}: {message}")]
    Syntax {
        line: usize,
        column: usize,
        message: String,
    },
    /// The abstraction cannot bound an operation (a division whose divisor range contains 0).
    #[error("line {line}, column {column}: {message}")]
    Abstract {
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{0}")]
    Shape(String),
}

/// Known dynamics of a benchmark.
#[derive(Debug, Clone, PartialEq)]
pub enum SystemDynamics {
    Linear(LinearDynamics),
    Expr(ExprDynamics),
}

impl SystemDynamics {
    pub fn state_dim(&self) -> usize {
        match self {
            SystemDynamics::Linear(d) => d.state_dim(),
            SystemDynamics::Expr(d) => d.state_dim(),
        }
    }

    pub fn action_dim(&self) -> usize {
        match self {
            SystemDynamics::Linear(d) => d.action_dim(),
            SystemDynamics::Expr(d) => d.action_dim(),
        }
    }

    /// One concrete step `next = F(state, action)`.
    pub fn step(&self, state: &[f64], action: &[f64], next: &mut [f64]) {
        match self {
            SystemDynamics::Linear(d) => d.step(state, action, next),
            SystemDynamics::Expr(d) => d.step(state, action, next),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    #[test]
    fn parsed_pendulum_steps_like_the_hand_written_formula() {
        let d = parse_dynamics(
            "theta' = theta + dt*omega; omega' = omega + dt*(g/(2*l)*sin(theta) + 3/(m*l^2)*u)",
            &names(&["theta", "omega"]),
            &names(&["u"]),
            &[
                ("dt".into(), 0.02),
                ("g".into(), 9.81),
                ("l".into(), 2.0),
                ("m".into(), 0.25),
            ],
        )
        .unwrap();
        let mut next = [0.0; 2];
        d.step(&[0.3, -0.2], &[0.5], &mut next);
        let omega = -0.2 + 0.02 * (9.81 / 4.0 * 0.3f64.sin() + 3.0 / (0.25 * 4.0) * 0.5);
        assert!((next[0] - (0.3 - 0.02 * 0.2)).abs() < 1e-15);
        assert!((next[1] - omega).abs() < 1e-15);
    }

    #[test]
    fn intermediates_and_clip_are_shared_nodes() {
        let d = parse_dynamics(
            "f = clip(u, -1, 1)\n x' = x + f^2\n v' = tanh(v) - exp(f) * cos(x)",
            &names(&["x", "v"]),
            &names(&["u"]),
            &[],
        )
        .unwrap();
        let mut next = [0.0; 2];
        d.step(&[0.5, 0.25], &[3.0], &mut next);
        assert_eq!(next[0], 1.5);
        assert!((next[1] - (0.25f64.tanh() - 1f64.exp() * 0.5f64.cos())).abs() < 1e-15);
    }

    fn err(text: &str) -> DynamicsError {
        parse_dynamics(
            text,
            &names(&["x", "v"]),
            &names(&["u"]),
            &[("dt".into(), 0.1)],
        )
        .unwrap_err()
    }

    #[test]
    fn bad_dynamics_text_gets_a_positioned_error() {
        let e = err("x' = x + dt*w; v' = v");
        assert!(
            matches!(
                e,
                DynamicsError::Syntax {
                    line: 1,
                    column: 13,
                    ..
                }
            ),
            "{e:?}"
        );
        assert!(e.to_string().contains("unknown name `w`"), "{e}");
        assert!(err("x' = x +; v' = v").to_string().contains("column 9"));
        assert!(err("x' = x").to_string().contains("no equation `v' = ...`"));
        assert!(err("x' = x; x' = v; v' = v")
            .to_string()
            .contains("second equation"));
        assert!(err("y' = x; x' = x; v' = v")
            .to_string()
            .contains("not a state variable"));
        assert!(err("x' = x^3; v' = v").to_string().contains("exponent 2"));
        assert!(err("x' = foo(x); v' = v")
            .to_string()
            .contains("unknown function"));
        assert!(err("x' = x / 0; v' = v").to_string().contains("constant 0"));
        assert!(err("x' = clip(x, u, 1); v' = v")
            .to_string()
            .contains("constant bounds"));
        assert!(err("x' = x\nv' = v @ 2")
            .to_string()
            .starts_with("line 2, column 8"));
    }

    #[test]
    fn constant_subexpressions_are_folded() {
        let d = parse_dynamics(
            "x' = x + (2*dt + 1)*v; v' = v",
            &names(&["x", "v"]),
            &names(&["u"]),
            &[("dt".into(), 0.1)],
        )
        .unwrap();
        assert!(d
            .nodes
            .iter()
            .any(|n| matches!(n.op, Op::Const(c) if (c - 1.2).abs() < 1e-15)));
    }
}
