//! Environment dynamics `s' = F(s, a)` for known (deterministic) systems: linear systems and
//! nonlinear systems written as expression text. Each has a concrete step, an abstract step on a
//! zonotope (the state) and an action zonotope sharing its noise symbols, and the backward of the
//! abstract step (adjoints of the inputs from the adjoint of the output), used by the verifier's
//! gradient.

pub mod expr;
mod expr_parse;
pub mod gmm;
pub mod linear;
pub mod tvlg;

pub use expr::{ExprDynamics, ExprSaved, Op};
pub use expr_parse::parse_dynamics;
pub use linear::{Discretization, LinearDynamics};
pub use tvlg::{
    FitOptions, FittedController, PriorOptions, Trajectories, Tvlg, TvlgError, TvlgStep,
};

use crate::absint::{Zonotope, ZonotopeAdjoint};

/// A deterministic transition function with its abstract semantics and that semantics' backward.
///
/// Symbols: `state` has columns `0..m`, `action` has columns `0..m'` with `m' ≥ m` where the
/// first `m` are the state's symbols (it was computed from the state by the policy). The result
/// is over the same symbols plus any new ones the step appends.
pub trait Dynamics {
    /// What the backward of one abstract step needs.
    type Saved;

    fn state_dim(&self) -> usize;
    fn action_dim(&self) -> usize;

    /// One concrete step `next = F(state, action)`.
    fn step(&self, state: &[f64], action: &[f64], next: &mut [f64]);

    /// One abstract step: a zonotope containing `F(s, a)` for every `(s, a)` of the joint
    /// zonotope `(state, action)` (sharing symbols).
    fn abstract_step(
        &self,
        state: &Zonotope,
        action: &Zonotope,
    ) -> Result<(Zonotope, Self::Saved), DynamicsError>;

    /// Backward of [`Dynamics::abstract_step`]: accumulates (`+=`) the state's and the action's
    /// adjoints from the adjoint of the next state.
    fn abstract_step_backward(
        &self,
        state: &Zonotope,
        action: &Zonotope,
        saved: &Self::Saved,
        next_adj: &ZonotopeAdjoint,
        state_adj: &mut ZonotopeAdjoint,
        action_adj: &mut ZonotopeAdjoint,
    );
}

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

/// The saved state of one abstract step of [`SystemDynamics`].
#[derive(Debug, Clone)]
pub enum SystemSaved {
    Linear,
    Expr(ExprSaved),
}

impl Dynamics for SystemDynamics {
    type Saved = SystemSaved;

    fn state_dim(&self) -> usize {
        match self {
            SystemDynamics::Linear(d) => d.state_dim(),
            SystemDynamics::Expr(d) => d.state_dim(),
        }
    }

    fn action_dim(&self) -> usize {
        match self {
            SystemDynamics::Linear(d) => d.action_dim(),
            SystemDynamics::Expr(d) => d.action_dim(),
        }
    }

    fn step(&self, state: &[f64], action: &[f64], next: &mut [f64]) {
        match self {
            SystemDynamics::Linear(d) => d.step(state, action, next),
            SystemDynamics::Expr(d) => d.step(state, action, next),
        }
    }

    fn abstract_step(
        &self,
        state: &Zonotope,
        action: &Zonotope,
    ) -> Result<(Zonotope, SystemSaved), DynamicsError> {
        match self {
            SystemDynamics::Linear(d) => d
                .abstract_step(state, action)
                .map(|(z, ())| (z, SystemSaved::Linear)),
            SystemDynamics::Expr(d) => d
                .abstract_step(state, action)
                .map(|(z, s)| (z, SystemSaved::Expr(s))),
        }
    }

    fn abstract_step_backward(
        &self,
        state: &Zonotope,
        action: &Zonotope,
        saved: &SystemSaved,
        next_adj: &ZonotopeAdjoint,
        state_adj: &mut ZonotopeAdjoint,
        action_adj: &mut ZonotopeAdjoint,
    ) {
        match (self, saved) {
            (SystemDynamics::Linear(d), _) => {
                d.abstract_step_backward(state, action, &(), next_adj, state_adj, action_adj)
            }
            (SystemDynamics::Expr(d), SystemSaved::Expr(s)) => {
                d.abstract_step_backward(state, action, s, next_adj, state_adj, action_adj)
            }
            // A saved state from another system is a programming error; nothing flows back.
            (SystemDynamics::Expr(_), SystemSaved::Linear) => {}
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
    fn deep_nesting_is_an_error_not_a_stack_overflow() {
        let deep = format!("x' = {}x{}; v' = v", "(".repeat(50_000), ")".repeat(50_000));
        assert!(err(&deep).to_string().contains("nested deeper"));
        let negs = format!("x' = {}x; v' = v", "-".repeat(50_000));
        assert!(err(&negs).to_string().contains("nested deeper"));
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

#[cfg(test)]
mod abstract_tests {
    use super::*;
    use crate::absint::Zonotope;
    use crate::linalg::{Matrix, Vector};
    use rand::{Rng, SeedableRng};
    use rand_chacha::ChaCha8Rng;

    fn names(v: &[&str]) -> Vec<String> {
        v.iter().map(|s| s.to_string()).collect()
    }

    /// The gym cart-pole equations of `benchmarks/cartpole.toml`, read from the file's TOML
    /// directly (the benchmark reader sits above this module).
    fn cartpole() -> ExprDynamics {
        let file: toml::Table = include_str!("../../benchmarks/cartpole.toml")
            .parse()
            .unwrap();
        let names = |key: &str| -> Vec<String> {
            let list = file[key].as_array().unwrap();
            list.iter()
                .map(|v| v.as_str().unwrap().to_string())
                .collect()
        };
        let dynamics = file["dynamics"].as_table().unwrap();
        let mut constants: Vec<(String, f64)> = dynamics["constants"]
            .as_table()
            .unwrap()
            .iter()
            .map(|(k, v)| (k.clone(), v.as_float().unwrap()))
            .collect();
        constants.sort_by(|a, b| a.0.cmp(&b.0));
        let equations = dynamics["equations"].as_str().unwrap();
        parse_dynamics(
            equations,
            &names("variables"),
            &names("actions"),
            &constants,
        )
        .unwrap()
    }

    /// A random state zonotope (n × m) and an action zonotope over its symbols plus one more.
    fn random_pair(rng: &mut ChaCha8Rng, n: usize, p: usize, scale: f64) -> (Zonotope, Zonotope) {
        let m = n + 2;
        let c = Vector::from_fn(n, |_, _| rng.gen_range(-scale..scale));
        let g = Matrix::from_fn(n, m, |_, _| rng.gen_range(-scale..scale) * 0.3);
        let state = Zonotope::new(c, g);
        let k = Matrix::from_fn(p, n, |_, _| rng.gen_range(-2.0..2.0));
        let mut action = state.affine_map(&k, None).with_columns(m + 1);
        for i in 0..p {
            action.generators[(i, m)] = rng.gen_range(0.0..0.1);
        }
        (state, action)
    }

    fn eps(rng: &mut ChaCha8Rng, m: usize) -> Vec<f64> {
        (0..m)
            .map(|_| match rng.gen_range(0..4) {
                0 => -1.0,
                1 => 1.0,
                _ => rng.gen_range(-1.0..=1.0),
            })
            .collect()
    }

    #[test]
    fn abstract_cartpole_step_contains_sampled_concrete_steps() {
        let d = cartpole();
        let mut rng = ChaCha8Rng::seed_from_u64(11);
        for _ in 0..200 {
            let (state, action) = random_pair(&mut rng, 4, 1, 0.3);
            let (next, _) = d.abstract_step(&state, &action).unwrap();
            let bx = next.concretize();
            for _ in 0..50 {
                let e = eps(&mut rng, action.num_generators());
                let s = state.eval(&e);
                let a = action.eval(&e);
                let mut out = [0.0; 4];
                d.step(s.as_slice(), a.as_slice(), &mut out);
                assert!(bx.contains(&out), "{out:?} outside {bx:?}");
            }
        }
    }

    #[test]
    fn abstract_linear_step_contains_sampled_concrete_steps() {
        let a = Matrix::from_row_slice(2, 2, &[0.9, 0.2, -0.3, 1.1]);
        let b = Matrix::from_row_slice(2, 1, &[0.0, 0.5]);
        let d = LinearDynamics::discrete(a, b, Vector::from_vec(vec![0.1, -0.2]));
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        for _ in 0..200 {
            let (state, action) = random_pair(&mut rng, 2, 1, 2.0);
            let (next, ()) = d.abstract_step(&state, &action).unwrap();
            let bx = next.concretize();
            for _ in 0..50 {
                let e = eps(&mut rng, action.num_generators());
                let mut out = [0.0; 2];
                d.step(
                    state.eval(&e).as_slice(),
                    action.eval(&e).as_slice(),
                    &mut out,
                );
                assert!(bx.contains(&out));
            }
        }
    }

    /// A smooth scalar of the next zonotope: a weighted sum of its center and generators.
    fn scalar(z: &Zonotope, w: &Zonotope) -> f64 {
        z.center.dot(&w.center)
            + z.generators
                .iter()
                .zip(w.generators.iter())
                .map(|(a, b)| a * b)
                .sum::<f64>()
    }

    #[test]
    fn expression_step_backward_matches_finite_differences() {
        let d = cartpole();
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        let (state, action) = random_pair(&mut rng, 4, 1, 0.2);
        let (next, saved) = d.abstract_step(&state, &action).unwrap();
        let w = Zonotope::new(
            Vector::from_fn(4, |_, _| rng.gen_range(-1.0..1.0)),
            Matrix::from_fn(4, next.num_generators(), |_, _| rng.gen_range(-1.0..1.0)),
        );
        let out_adj = ZonotopeAdjoint {
            center: w.center.clone(),
            generators: w.generators.clone(),
        };
        let mut s_adj = ZonotopeAdjoint::zeros_like(&state);
        let mut a_adj = ZonotopeAdjoint::zeros_like(&action);
        d.abstract_step_backward(&state, &action, &saved, &out_adj, &mut s_adj, &mut a_adj);
        let f = |s: &Zonotope, a: &Zonotope| scalar(&d.abstract_step(s, a).unwrap().0, &w);
        let h = 1e-6;
        let mut worst: f64 = 0.0;
        for i in 0..4 {
            for j in 0..state.num_generators() + 1 {
                let (mut sp, mut sm) = (state.clone(), state.clone());
                if j == state.num_generators() {
                    sp.center[i] += h;
                    sm.center[i] -= h;
                } else {
                    sp.generators[(i, j)] += h;
                    sm.generators[(i, j)] -= h;
                }
                let fd = (f(&sp, &action) - f(&sm, &action)) / (2.0 * h);
                let an = if j == state.num_generators() {
                    s_adj.center[i]
                } else {
                    s_adj.generators[(i, j)]
                };
                worst = worst.max((fd - an).abs() / (1.0 + fd.abs()));
            }
        }
        for j in 0..action.num_generators() {
            let (mut ap, mut am) = (action.clone(), action.clone());
            ap.generators[(0, j)] += h;
            am.generators[(0, j)] -= h;
            let fd = (f(&state, &ap) - f(&state, &am)) / (2.0 * h);
            worst = worst.max((fd - a_adj.generators[(0, j)]).abs() / (1.0 + fd.abs()));
        }
        assert!(worst < 1e-5, "worst relative error {worst}");
    }

    #[test]
    fn unboundable_division_is_an_error_with_its_position() {
        let d = parse_dynamics(
            "x' = x + 1 / v\nv' = v",
            &names(&["x", "v"]),
            &names(&["u"]),
            &[],
        )
        .unwrap();
        let state = Zonotope::new(
            Vector::from_vec(vec![0.0, 0.0]),
            Matrix::from_row_slice(2, 2, &[1.0, 0.0, 0.0, 1.0]),
        );
        let action = Zonotope::new(Vector::zeros(1), Matrix::zeros(1, 2));
        let e = d.abstract_step(&state, &action).unwrap_err();
        assert!(
            matches!(
                e,
                DynamicsError::Abstract {
                    line: 1,
                    column: 12,
                    ..
                }
            ),
            "{e:?}"
        );
        assert!(e.to_string().contains("contains 0"), "{e}");
    }
}
