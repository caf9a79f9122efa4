//! Building the policy a learner starts from, and the Jacobian of a policy's mean action with
//! respect to its parameters θ (for the NPG's score function and Fisher matrix).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::benchmark::Benchmark;
use crate::dynamics::Dynamics;
use crate::learn::training::PolicyShape;
use crate::linalg::{Matrix, Vector};
use crate::policy::{Activation, Layer, Policy, PolicyKind};

/// The initial policy: a linear policy gets mjrl's initialisation, gains `1e-2 · N(0, 1)` and a
/// zero bias (so the start depends on the seed, as mjrl's does); an MLP gets
/// tanh hidden layers with weights `N(0, 1/fan_in)` and biases 0, and an output layer scaled by
/// 1e-2 (as mjrl's policies), so the first actions are close to 0 and the tanh units are in their
/// linear range.
pub fn initial_policy(
    shape: &PolicyShape,
    obs_dim: usize,
    act_dim: usize,
    rng: &mut ChaCha8Rng,
) -> Policy {
    match shape {
        PolicyShape::Linear => {
            let gain = Matrix::from_fn(act_dim, obs_dim, |_, _| {
                let z: f64 = rng.sample(StandardNormal);
                1e-2 * z
            });
            Policy::linear(gain, Vector::zeros(act_dim))
        }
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
                    activation: if last {
                        Activation::Linear
                    } else {
                        Activation::Tanh
                    },
                });
            }
            Policy::mlp(layers)
        }
    }
}

/// The linear policy `u = −K (s − c)` with `K` the discrete-time LQR gain of the dynamics
/// linearized at `c` (the center of S0) with action 0, for the cost `Σ_t |s_t − c|² + r |u_t|²`.
/// The Jacobians come from central differences of the concrete step; the Riccati recursion
/// `P ← Q + Aᵀ P A − Aᵀ P B (R + Bᵀ P B)⁻¹ Bᵀ P A` runs to convergence. Meant for a benchmark whose
/// S0 is centred on an equilibrium (CartPole's upright pole); an error when the linearization
/// cannot be stabilized (the recursion does not converge).
pub fn lqr_policy(benchmark: &Benchmark, r: f64) -> Result<Policy, String> {
    let (n, m) = (benchmark.state_dim(), benchmark.action_dim());
    let c: Vec<f64> = benchmark
        .s0
        .0
        .iter()
        .zip(&benchmark.s0.1)
        .map(|(l, h)| 0.5 * (l + h))
        .collect();
    let step = |s: &[f64], u: &[f64]| {
        let mut next = vec![0.0; n];
        benchmark.dynamics.step(s, u, &mut next);
        next
    };
    let h = 1e-6;
    let zero = vec![0.0; m];
    let mut a = Matrix::zeros(n, n);
    for j in 0..n {
        let (mut p, mut q) = (c.clone(), c.clone());
        p[j] += h;
        q[j] -= h;
        let (fp, fq) = (step(&p, &zero), step(&q, &zero));
        for i in 0..n {
            a[(i, j)] = (fp[i] - fq[i]) / (2.0 * h);
        }
    }
    let mut b = Matrix::zeros(n, m);
    for j in 0..m {
        let (mut p, mut q) = (zero.clone(), zero.clone());
        p[j] += h;
        q[j] -= h;
        let (fp, fq) = (step(&c, &p), step(&c, &q));
        for i in 0..n {
            b[(i, j)] = (fp[i] - fq[i]) / (2.0 * h);
        }
    }
    let k = lqr_gain(&a, &b, &Matrix::identity(n, n), &(Matrix::identity(m, m) * r)).map_err(|e| {
        format!(
            "benchmark {}: the dynamics linearized at the center of S0 cannot be stabilized by LQR ({e})",
            benchmark.name
        )
    })?;
    let bias = &k * Vector::from_vec(c);
    Ok(Policy::linear(-k, bias))
}

/// The gain `K` of the discrete-time infinite-horizon LQR for `s' = A s + B u` and the cost
/// `Σ_t sᵀ Q s + uᵀ R u` (the optimal action is `u = −K s`): the Riccati recursion
/// `P ← Q + Aᵀ P A − Aᵀ P B (R + Bᵀ P B)⁻¹ Bᵀ P A` run to convergence. An error when it does
/// not converge (the pair cannot be stabilized) or meets a singular matrix.
pub fn lqr_gain(a: &Matrix, b: &Matrix, q: &Matrix, r: &Matrix) -> Result<Matrix, String> {
    let gain_of = |p: &Matrix| -> Option<Matrix> {
        let btp = b.transpose() * p;
        (r + &btp * b).try_inverse().map(|inv| inv * btp * a)
    };
    let mut p = q.clone();
    for _ in 0..100_000 {
        let k = gain_of(&p).ok_or("the LQR recursion met a singular matrix")?;
        let next = q + a.transpose() * &p * (a - b * &k);
        let change = (&next - &p).amax();
        p = next;
        if !p.iter().all(|x| x.is_finite()) {
            break;
        }
        if change <= 1e-12 * p.amax().max(1.0) {
            return gain_of(&p).ok_or_else(|| "the LQR recursion met a singular matrix".into());
        }
    }
    Err("the LQR recursion does not converge (the linear dynamics cannot be stabilized)".into())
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
    fn the_lqr_policy_balances_the_nonlinear_cartpole() {
        let b = Benchmark::resolve("cartpole").unwrap();
        let policy = lqr_policy(&b, 1.0).unwrap();
        // Without control the pole falls; with the LQR gain a tilted start returns upright.
        let mut s = vec![0.05, -0.05, 0.05, 0.05];
        let (mut u, mut next) = (vec![0.0], vec![0.0; 4]);
        for _ in 0..500 {
            policy.mean_action(&s, &mut u);
            b.dynamics.step(&s, &u, &mut next);
            std::mem::swap(&mut s, &mut next);
        }
        assert!(s.iter().all(|x| x.abs() < 1e-3), "{s:?}");
        // The force pushes the cart under a pole that tilts right (theta > 0).
        let th = policy.params();
        assert!(th[2] > 1.0, "{th:?}");
    }

    #[test]
    fn lqr_of_an_unstabilizable_system_is_an_error() {
        let text = r#"
name = "runaway"
variables = ["x"]
actions = ["u"]
horizon = 10
s0 = "-0.1 <= x <= 0.1"
safe = "-1 <= x <= 1"
[dynamics]
A = [[2.0]]
B = [[0.0]]
"#;
        let b = Benchmark::parse(text, "runaway.toml").unwrap();
        let e = lqr_policy(&b, 1.0).unwrap_err();
        assert!(
            e.contains("runaway") && e.contains("cannot be stabilized"),
            "{e}"
        );
    }

    #[test]
    fn mean_jacobian_matches_central_differences() {
        let mut rng = ChaCha8Rng::seed_from_u64(5);
        for shape in [PolicyShape::Linear, PolicyShape::Mlp { hidden: vec![4, 3] }] {
            let mut policy = initial_policy(&shape, 3, 2, &mut rng);
            let theta: Vec<f64> = (0..policy.num_params())
                .map(|i| 0.3 * ((i * 7 % 11) as f64 - 5.0) / 5.0)
                .collect();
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
                    assert!(
                        (fd - jac[(k, p)]).abs() < 1e-7 * (1.0 + fd.abs()),
                        "{shape:?} param {p} output {k}: {fd} vs {}",
                        jac[(k, p)]
                    );
                }
            }
        }
    }
}
