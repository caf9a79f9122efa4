//! The fixed workload on which the verifier's speed is measured (`marvel bench verify`) and its
//! outputs are compared with the committed reference (the reference-output test): the linearized
//! cart-pole's LQR gain and a tanh MLP that acts like it. One definition, so that the benchmark
//! and the tests measure and check the same policies.

use crate::absint::{Activation, Layer};
use crate::linalg::{Matrix, Vector};
use crate::policy::Policy;

/// LQR gain of the Euler cart-pole with Q = I, R = 1: stabilizing, but its box does not return
/// into S0 within 200 steps, so the rollout runs the whole horizon with a positive loss.
pub const GAIN: [f64; 4] = [0.953, 2.215, -31.255, -8.018];

/// A 2×(4×4) tanh MLP that acts like the linear gain `K` near the origin:
/// `a = 10 K tanh(tanh(0.1 s))`.
pub fn mlp_like_gain(gain: &[f64; 4]) -> Policy {
    Policy::mlp(vec![
        Layer {
            weight: Matrix::identity(4, 4) * 0.1,
            bias: Vector::zeros(4),
            activation: Activation::Tanh,
        },
        Layer {
            weight: Matrix::identity(4, 4),
            bias: Vector::zeros(4),
            activation: Activation::Tanh,
        },
        Layer {
            weight: Matrix::from_row_slice(1, 4, gain) * 10.0,
            bias: Vector::zeros(1),
            activation: Activation::Linear,
        },
    ])
}

/// A linear CartPole policy verified on S0 as one part (K = 191): the LQR start after four CEGIS
/// iterations. The fixture of the tests that need a verified policy of the default benchmark.
#[cfg(test)]
pub(crate) fn verified_cartpole_policy() -> Policy {
    Policy::linear(
        Matrix::from_row_slice(
            1,
            4,
            &[
                1.3106033402103572,
                2.087245136677635,
                30.20033151277139,
                7.582295307328145,
            ],
        ),
        Vector::from_vec(vec![0.0020587074410266318]),
    )
}
