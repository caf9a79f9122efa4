//! Building the policy a learner starts from, and the Jacobian of a policy's mean action with
//! respect to its parameters θ (for the NPG's score function and Fisher matrix).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::learn::training::PolicyShape;
use crate::linalg::{Matrix, Vector};
use crate::policy::{Activation, Layer, Policy, PolicyKind};

/// The initial policy: a linear policy starts at zero (mjrl scales its initial weights by 1e-2;
/// zero is the same up to that noise and keeps the start independent of the seed); an MLP gets
/// tanh hidden layers with weights `N(0, 1/fan_in)` and biases 0, and an output layer scaled by
/// 1e-2 (as mjrl's policies), so the first actions are close to 0 and the tanh units are in their
/// linear range.
pub fn initial_policy(shape: &PolicyShape, obs_dim: usize, act_dim: usize, rng: &mut ChaCha8Rng) -> Policy {
    match shape {
        PolicyShape::Linear => Policy::linear(Matrix::zeros(act_dim, obs_dim), Vector::zeros(act_dim)),
        PolicyShape::Mlp { hidden } => {
            let mut widths = vec![obs_dim];
            widths.extend(hidden.iter().copied());
            widths.push(act_dim);
            let mut layers = Vec::new();
            for k in 0..widths.len() - 1 {
                let (fan_in, fan_out) = (widths[k], widths[k + 1]);
                let last = k + 2 == widths.len();
                let scale = (1.0 / fan_in as f64).sqrt() * if last { 1e-2 } else { 1.0 };
                let weight = Matrix::from_fn(fan_out, fan_in, |_, _| {
                    let z: f64 = rng.sample(StandardNormal);
                    scale * z
                });
                layers.push(Layer {
                    weight,
                    bias: Vector::zeros(fan_out),
                    activation: if last { Activation::Linear } else { Activation::Tanh },
                });
            }
            Policy::mlp(layers)
        }
    }
}

/// The mean action `μ(s)` and its Jacobian `∂μ/∂θ` (`act_dim × num_params`, columns in the
/// order of `Policy::params`). The optional mean clip is ignored (learned policies leave the
/// actuator limits to the environment, so the mean is smooth in θ).
pub fn mean_and_jacobian(policy: &Policy, state: &[f64]) -> (Vec<f64>, Matrix) {
    let p = policy.num_params();
    let m = policy.act_dim;
    let mut jac = Matrix::zeros(m, p);
    match &policy.kind {
        PolicyKind::Linear { gain, bias } => {
            let n = gain.ncols();
            let mut mu = vec![0.0; m];
            for i in 0..m {
                mu[i] = bias[i] + (0..n).map(|j| gain[(i, j)] * state[j]).sum::<f64>();
                for j in 0..n {
                    jac[(i, i * n + j)] = state[j];
                }
                jac[(i, m * n + i)] = 1.0;
            }
            (mu, jac)
        }
        PolicyKind::Mlp { layers } => {
            // Forward, keeping each layer's input and activation derivative.
            let mut inputs: Vec<Vec<f64>> = Vec::with_capacity(layers.len());
            let mut derivs: Vec<Vec<f64>> = Vec::with_capacity(layers.len());
            let mut x = state.to_vec();
            for l in layers {
                let rows = l.weight.nrows();
                let mut y = vec![0.0; rows];
                let mut d = vec![1.0; rows];
                for i in 0..rows {
                    let z = l.bias[i] + (0..x.len()).map(|j| l.weight[(i, j)] * x[j]).sum::<f64>();
                    let (v, dv) = match l.activation {
                        Activation::Tanh => {
                            let t = z.tanh();
                            (t, 1.0 - t * t)
                        }
                        Activation::Relu => (z.max(0.0), if z > 0.0 { 1.0 } else { 0.0 }),
                        Activation::Linear => (z, 1.0),
                    };
                    y[i] = v;
                    d[i] = dv;
                }
                inputs.push(x);
                derivs.push(d);
                x = y;
            }
            let mu = x;
            // Offsets of each layer's parameters in θ.
            let mut offsets = Vec::with_capacity(layers.len());
            let mut off = 0;
            for l in layers {
                offsets.push(off);
                off += l.weight.len() + l.bias.len();
            }
            for k in 0..m {
                // Adjoint of the last layer's output: e_k.
                let mut adj = vec![0.0; m];
                adj[k] = 1.0;
                for (li, l) in layers.iter().enumerate().rev() {
                    let (rows, cols) = (l.weight.nrows(), l.weight.ncols());
                    let dz: Vec<f64> = (0..rows).map(|i| adj[i] * derivs[li][i]).collect();
                    let o = offsets[li];
                    for i in 0..rows {
                        for j in 0..cols {
                            jac[(k, o + i * cols + j)] = dz[i] * inputs[li][j];
                        }
                        jac[(k, o + rows * cols + i)] = dz[i];
                    }
                    let mut next = vec![0.0; cols];
                    for (j, nj) in next.iter_mut().enumerate() {
                        *nj = (0..rows).map(|i| l.weight[(i, j)] * dz[i]).sum();
                    }
                    adj = next;
                }
            }
            (mu, jac)
        }
        PolicyKind::Zero | PolicyKind::Uniform { .. } => {
            let mut mu = vec![0.0; m];
            policy.mean_action(state, &mut mu);
            (mu, jac)
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn mean_jacobian_matches_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for shape in [PolicyShape::Linear, PolicyShape::Mlp { hidden: vec![4, 3] }] {
            let mut policy = initial_policy(&shape, 3, 2, &mut rng);
            let theta: Vec<f64> = (0..policy.num_params()).map(|i| 0.3 * ((i * 7 % 11) as f64 - 5.0) / 5.0).collect();
            policy.set_params(&theta);
            let s = [0.4, -0.7, 0.2];
            let (mu, jac) = mean_and_jacobian(&policy, &s);
            let mut direct = vec![0.0; 2];
            policy.mean_action(&s, &mut direct);
            for k in 0..2 {
                assert!((mu[k] - direct[k]).abs() < 1e-12);
            }
            let h = 1e-6;
            for p in 0..theta.len() {
                let mut plus = theta.clone();
                plus[p] += h;
                let mut minus = theta.clone();
                minus[p] -= h;
                let (mut a, mut b) = (vec![0.0; 2], vec![0.0; 2]);
                let mut q = policy.clone();
                q.set_params(&plus);
                q.mean_action(&s, &mut a);
                q.set_params(&minus);
                q.mean_action(&s, &mut b);
                for k in 0..2 {
                    let fd = (a[k] - b[k]) / (2.0 * h);
                    assert!((fd - jac[(k, p)]).abs() < 1e-7 * (1.0 + fd.abs()), "{shape:?} param {p} output {k}: {fd} vs {}", jac[(k, p)]);
                }
            }
        }
    }
}
