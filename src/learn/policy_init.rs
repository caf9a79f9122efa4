//! Building the policy a learner starts from, and the Jacobian of a policy's mean action with
//! respect to its parameters θ (for the NPG's score function and Fisher matrix).

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;

use crate::absint::{Activation, Layer};
use crate::benchmark::Benchmark;
use crate::dynamics::Dynamics;
use crate::learn::training::PolicyShape;
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyKind};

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

/// A fresh draw of [`initial_policy`] for `policy`'s architecture, written into `policy`'s
/// parameters (its clip, noise and layout stay): the restart of a learner that is stuck
/// (`restart_every` of [`crate::learn::training::TrainingSpec`]). A policy without parameters
/// is left as it is.
pub fn redraw(policy: &mut Policy, rng: &mut ChaCha8Rng) {
    let shape = match &policy.kind {
        PolicyKind::Linear { .. } => PolicyShape::Linear,
        PolicyKind::Mlp { layers } => PolicyShape::Mlp {
            hidden: layers[..layers.len().saturating_sub(1)]
                .iter()
                .map(|l| l.bias.len())
                .collect(),
        },
        PolicyKind::Zero | PolicyKind::Uniform { .. } => return,
    };
    let fresh = initial_policy(&shape, policy.obs_dim, policy.act_dim, rng);
    policy.set_params(fresh.params().as_slice());
}

/// Sets the output layer of `policy` to 0 (every parameter of a linear policy), so that it is the
/// zero controller; an MLP's hidden layers keep their weights, and its output weights get a
/// gradient from the first step on (`∂a/∂W_out` is the last hidden layer's activation).
pub fn zero_output_layer(policy: &mut Policy) {
    match &mut policy.kind {
        PolicyKind::Linear { gain, bias } => {
            gain.fill(0.0);
            bias.fill(0.0);
        }
        PolicyKind::Mlp { layers } => {
            if let Some(last) = layers.last_mut() {
                last.weight.fill(0.0);
                last.bias.fill(0.0);
            }
        }
        PolicyKind::Zero | PolicyKind::Uniform { .. } => {}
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

/// The pre-activation scale of [`embed_linear`]: at the corner of S0 farthest from the linear
/// policy's zero the LQR channel's first tanh unit sees ±`EMBED_SCALE`; two tanh layers there are
/// 0.7 % below linear (`tanh(tanh(x)) ≈ x − 2x³/3`), inside S0 less. Chosen on MagneticPtr and
/// InverPendulum (seeds 0-2): at 0.25 and 0.5 the start's curvature makes its abstract loss 10 to
/// 10⁵ times the linear LQR policy's, and InverPendulum did not verify within 500 iterations.
pub const EMBED_SCALE: f64 = 0.1;

/// Writes the affine policy `linear` (`a = K s + k`, e.g. [`lqr_policy`]) into the tanh MLP
/// `mlp`, so that the MLP starts as that policy up to tanh's curvature: action `i` gets its own
/// channel through hidden unit `i` of every hidden layer,
/// `a_i = (1 / σ_i) · tanh(… tanh(σ_i (K_i s + k_i)))`, with σ_i chosen so that
/// `|σ_i (K_i s + k_i)| ≤ EMBED_SCALE` on S0 (tanh is close to linear there, and DeepPoly's tanh
/// relaxation is tight) and weight 1 between the hidden layers' channel units (so that every layer's
/// channel pre-activation has the same size: a smaller weight there would let the first Adam
/// steps on the zero weights from the other units swamp it). The channel's weights from the other
/// units and the output weights of the other units are zero, so they do not perturb the start; the
/// other units keep their seeded random input weights, and their zero output weights get a
/// gradient from the first step on, so training can use them.
///
/// Why: the paper's Table 1 policies are 4 × 4 tanh MLPs. From mjrl's random start (output layer
/// scaled 1e-2) an MLP produces actions of about 1e-2, and with Adam's per-weight steps of at most
/// the learning rate the output weights need hundreds of iterations before the policy can even
/// command the actions a stabilising controller needs (MagneticPtr: |u| up to 11 on S0); on the way
/// the hidden units saturate and the abstraction of the policy becomes loose. The LQR channel
/// starts the MLP where a linear policy starts with `init = "lqr"`. The channel's first-layer
/// weights are small (about `EMBED_SCALE / sup|K s|`), so the learning rate must be too (1e-3 on
/// MagneticPtr and InverPendulum). An error when a hidden layer has fewer units than the policy
/// has actions, or the policies' shapes do not match.
pub fn embed_linear(
    linear: &Policy,
    mlp: &mut Policy,
    s0: &(Vec<f64>, Vec<f64>),
) -> Result<(), String> {
    let PolicyKind::Linear { gain, bias } = &linear.kind else {
        return Err("embed_linear: the policy to embed is not linear".into());
    };
    let m = gain.nrows();
    let PolicyKind::Mlp { layers } = &mut mlp.kind else {
        return Err("embed_linear: the target policy is not an MLP".into());
    };
    let hidden = layers.len().saturating_sub(1);
    if hidden == 0 || layers[0].weight.ncols() != gain.ncols() || layers[hidden].weight.nrows() != m
    {
        return Err("embed_linear: the linear policy and the MLP have different shapes".into());
    }
    if layers[..hidden].iter().any(|l| l.weight.nrows() < m) {
        return Err(format!(
            "an LQR start needs at least {m} unit(s) per hidden layer (one per action)"
        ));
    }
    let (lo, hi) = s0;
    let sigma: Vec<f64> = (0..m)
        .map(|i| {
            // sup over S0 of |K_i s + k_i|: center value plus the gain times the half-widths.
            let center = bias[i]
                + (0..gain.ncols())
                    .map(|j| gain[(i, j)] * 0.5 * (lo[j] + hi[j]))
                    .sum::<f64>();
            let sup = center.abs()
                + (0..gain.ncols())
                    .map(|j| gain[(i, j)].abs() * 0.5 * (hi[j] - lo[j]))
                    .sum::<f64>();
            if sup > 0.0 && sup.is_finite() {
                EMBED_SCALE / sup
            } else {
                1.0
            }
        })
        .collect();
    for (k, layer) in layers.iter_mut().enumerate() {
        for i in 0..m {
            if k == 0 {
                for j in 0..layer.weight.ncols() {
                    layer.weight[(i, j)] = sigma[i] * gain[(i, j)];
                }
                layer.bias[i] = sigma[i] * bias[i];
            } else if k < hidden {
                layer.weight.row_mut(i).fill(0.0);
                layer.weight[(i, i)] = 1.0;
                layer.bias[i] = 0.0;
            } else {
                layer.weight.row_mut(i).fill(0.0);
                layer.weight[(i, i)] = 1.0 / sigma[i];
                layer.bias[i] = 0.0;
            }
        }
    }
    Ok(())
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
    fn an_mlp_with_the_embedded_lqr_gain_acts_like_the_linear_policy_on_s0() {
        let b = Benchmark::resolve("magnetic-ptr").unwrap();
        let lqr = lqr_policy(&b, 1.0).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let mut mlp = initial_policy(&PolicyShape::Mlp { hidden: vec![4, 4] }, 3, 1, &mut rng);
        embed_linear(&lqr, &mut mlp, &b.s0).unwrap();
        // Within tanh's curvature (two tanh layers at |z| <= EMBED_SCALE: at most 1 % below linear,
        // never above, never of the other sign) on a grid of S0, and exact at the equilibrium.
        let (mut a, mut l) = (vec![0.0], vec![0.0]);
        let mut largest = 0.0f64;
        for i in 0..=4 {
            for j in 0..=4 {
                for k in 0..=4 {
                    let s = [
                        -1.0 + 0.5 * i as f64,
                        -1.0 + 0.5 * j as f64,
                        -1.0 + 0.5 * k as f64,
                    ];
                    mlp.mean_action(&s, &mut a);
                    lqr.mean_action(&s, &mut l);
                    largest = largest.max(l[0].abs());
                    assert!(
                        a[0] * l[0] >= 0.0 && a[0].abs() <= l[0].abs() + 1e-12,
                        "{s:?}"
                    );
                    assert!(
                        a[0].abs() >= 0.99 * l[0].abs(),
                        "{s:?}: {} vs {}",
                        a[0],
                        l[0]
                    );
                }
            }
        }
        // The gain is large: an MLP from the random start commands about 1e-2.
        assert!(largest > 5.0, "{largest}");
        mlp.mean_action(&[0.0, 0.0, 0.0], &mut a);
        assert!(a[0].abs() < 1e-12);
        // One hidden layer works too; a hidden layer narrower than the action count cannot
        // carry the channels.
        let mut one_layer = initial_policy(&PolicyShape::Mlp { hidden: vec![4] }, 3, 1, &mut rng);
        embed_linear(&lqr, &mut one_layer, &b.s0).unwrap();
        one_layer.mean_action(&[0.5, 0.5, 0.5], &mut a);
        lqr.mean_action(&[0.5, 0.5, 0.5], &mut l);
        assert!(
            a[0] * l[0] > 0.0 && a[0].abs() >= 0.99 * l[0].abs(),
            "{a:?} {l:?}"
        );
        let two = Policy::linear(Matrix::zeros(2, 3), Vector::zeros(2));
        let mut thin = initial_policy(&PolicyShape::Mlp { hidden: vec![1] }, 3, 2, &mut rng);
        let e = embed_linear(&two, &mut thin, &b.s0).unwrap_err();
        assert!(e.contains("at least 2 unit(s) per hidden layer"), "{e}");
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

    #[test]
    fn a_zero_start_commands_no_action_anywhere() {
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let shape = PolicyShape::Mlp { hidden: vec![4, 4] };
        let mut mlp = initial_policy(&shape, 3, 2, &mut rng);
        let mut linear = initial_policy(&PolicyShape::Linear, 3, 2, &mut rng);
        let act = |p: &Policy, s: &[f64]| {
            let mut a = vec![0.0; 2];
            p.mean_action(s, &mut a);
            a
        };
        assert!(act(&mlp, &[0.5, -0.7, 0.2]).iter().any(|&a| a != 0.0));
        zero_output_layer(&mut mlp);
        zero_output_layer(&mut linear);
        for s in [[0.5, -0.7, 0.2], [-1.0, 1.0, 3.0]] {
            assert!(act(&mlp, &s).iter().all(|&a| a == 0.0));
            assert!(act(&linear, &s).iter().all(|&a| a == 0.0));
        }
        // The hidden layers keep their seeded weights (the output weights get a gradient).
        assert!(mlp.params().iter().any(|&x| x != 0.0));
    }
}
