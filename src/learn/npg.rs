//! The NPG baseline (paper Sec. 5, "Baseline"; algorithms.md §4, after mjrl's `npg_cg.py`):
//! a Gaussian policy whose mean is the linear or MLP policy and whose state-independent
//! `log_std` is learned, GAE advantages with mjrl's linear baseline, and a natural-gradient step
//! normalized to a KL budget.
//!
//! The Fisher matrix is computed analytically instead of by KL Hessian-vector products: for a
//! Gaussian with mean `μ_θ(s)` and log standard deviations `ω`, `F_θθ = E[J(s)ᵀ diag(σ⁻²) J(s)]`
//! with `J = ∂μ/∂θ`, `F_ωω = 2 I`, and no cross terms; that is the matrix mjrl's HVP multiplies
//! by (the Hessian of the same mean KL). `(F + damping I) x = g` is then solved as mjrl does, by
//! 10 conjugate-gradient iterations warm-started at `g` (an exact solve diverges on MLPs, see
//! [`conjugate_gradient`]). Defaults (mjrl's): γ = 0.995, λ = 0.97, damping 1e-4, normalized
//! step δ = 0.01 (larger steps, e.g. its examples' 0.1, make the MLP policies of Table 1
//! diverge), 40 episodes per iteration.

use serde::{Deserialize, Serialize};

use crate::learn::native_env::{BenchmarkEnv, Episode};
use crate::learn::policy_init::mean_and_jacobian;
use crate::linalg::{Matrix, Vector};
use crate::policy::Policy;

/// NPG settings.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct NpgConfig {
    pub episodes: usize,
    pub gamma: f64,
    pub gae_lambda: f64,
    /// `δ_n` of mjrl: `α = sqrt(δ_n / gᵀF⁻¹g)`.
    pub step_size: f64,
    pub damping: f64,
    pub min_log_std: f64,
    /// The baseline's mean policy is verified (its abstract loss measured) every
    /// `verify_every`-th iteration and at the last one: the verifier, not the NPG step, is what
    /// a baseline iteration costs (a full partition of S0 per call). Between two measurements
    /// the progress rows repeat the last measured loss, so the first verified iteration reported
    /// is the first measured one (a multiple of `verify_every`). 1: every iteration.
    #[serde(default = "every_iteration")]
    pub verify_every: usize,
}

fn every_iteration() -> usize {
    1
}

impl Default for NpgConfig {
    fn default() -> NpgConfig {
        NpgConfig {
            episodes: 40,
            gamma: 0.995,
            gae_lambda: 0.97,
            step_size: 0.01,
            damping: 1e-4,
            min_log_std: -3.0,
            verify_every: 1,
        }
    }
}

/// mjrl's `LinearBaseline`: ridge regression of the returns on
/// `[clip(s, ±10), t/1000, (t/1000)², (t/1000)³, 1]`.
#[derive(Debug, Clone, PartialEq, Default, Serialize, Deserialize)]
pub struct LinearBaseline {
    /// Empty until the first fit (then predicts 0).
    pub weights: Vec<f64>,
}

fn features(s: &[f64], t: usize) -> Vec<f64> {
    let tt = t as f64 / 1000.0;
    let mut f: Vec<f64> = s.iter().map(|x| x.clamp(-10.0, 10.0)).collect();
    f.extend([tt, tt * tt, tt * tt * tt, 1.0]);
    f
}

impl LinearBaseline {
    pub fn predict(&self, s: &[f64], t: usize) -> f64 {
        if self.weights.is_empty() {
            return 0.0;
        }
        features(s, t)
            .iter()
            .zip(&self.weights)
            .map(|(a, b)| a * b)
            .sum()
    }

    /// Fits the returns of `episodes` (regularization 1e-5, ×10 until the solve is finite).
    pub fn fit(&mut self, episodes: &[Episode], returns: &[Vec<f64>]) {
        let Some(dim) = episodes.first().map(|e| e.states[0].len() + 4) else {
            return;
        };
        let mut xtx = Matrix::zeros(dim, dim);
        let mut xty = Vector::zeros(dim);
        for (e, ret) in episodes.iter().zip(returns) {
            for (t, r) in ret.iter().enumerate() {
                let f = Vector::from_vec(features(&e.states[t], t));
                xtx += &f * f.transpose();
                xty += &f * *r;
            }
        }
        let mut reg = 1e-5;
        for _ in 0..10 {
            let a = &xtx + Matrix::identity(dim, dim) * reg;
            if let Some(ch) = a.cholesky() {
                let w = ch.solve(&xty);
                if w.iter().all(|x| x.is_finite()) {
                    self.weights = w.iter().copied().collect();
                    return;
                }
            }
            reg *= 10.0;
        }
    }
}

/// The learner's state between iterations (what `--resume` restores).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct NpgState {
    pub log_std: Vec<f64>,
    pub baseline: LinearBaseline,
}

/// What one NPG iteration did.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct NpgStats {
    /// Mean undiscounted return of the sampled (noisy) episodes.
    pub mean_return: f64,
    /// The step length α.
    pub alpha: f64,
}

/// Discounted returns with terminal value 0.
pub fn discounted(rewards: &[f64], gamma: f64) -> Vec<f64> {
    let mut out = vec![0.0; rewards.len()];
    let mut acc = 0.0;
    for t in (0..rewards.len()).rev() {
        acc = rewards[t] + gamma * acc;
        out[t] = acc;
    }
    out
}

/// GAE advantages of one episode under `baseline`.
pub fn gae(e: &Episode, baseline: &LinearBaseline, gamma: f64, lambda: f64) -> Vec<f64> {
    let len = e.len();
    let mut values: Vec<f64> = (0..len)
        .map(|t| baseline.predict(&e.states[t], t))
        .collect();
    // mjrl: the value after the last step is 0 if the path terminated, else the last value.
    let last = if e.terminated || len == 0 {
        0.0
    } else {
        values[len - 1]
    };
    values.push(last);
    let mut adv = vec![0.0; len];
    let mut acc = 0.0;
    for t in (0..len).rev() {
        let delta = e.rewards[t] + gamma * values[t + 1] - values[t];
        acc = delta + gamma * lambda * acc;
        adv[t] = acc;
    }
    adv
}

/// A Gaussian version of `policy` with the learner's `log_std`.
pub fn gaussian(policy: &Policy, state: &NpgState) -> Policy {
    let mut p = policy.clone();
    p.log_std = Some(Vector::from_vec(state.log_std.clone()));
    p
}

/// The initial NPG state: σ = min(1, a quarter of the action range) per action (mjrl starts at
/// σ = 1; actions bounded to ±1 need less), and no baseline yet.
pub fn initial_state(env: &BenchmarkEnv<'_>) -> NpgState {
    let m = env.benchmark.action_dim();
    let log_std = (0..m)
        .map(|j| {
            let sigma = match &env.benchmark.action_bounds {
                Some((lo, hi)) => (0.25 * (hi[j] - lo[j])).min(1.0),
                None => 1.0,
            };
            sigma.max(1e-3).ln()
        })
        .collect();
    NpgState {
        log_std,
        baseline: LinearBaseline::default(),
    }
}

/// mjrl's `cg_solve`: `iters` conjugate-gradient iterations on `a x = b`, warm-started at
/// `x₀ = b`, stopping when the squared residual is below `tol`. Truncated CG is what keeps the
/// step sane where the Fisher matrix is ill-conditioned (an MLP whose output layer is near 0
/// gives its first layer an almost singular block): an exact solve would take huge steps there.
pub fn conjugate_gradient(a: &Matrix, b: &Vector, iters: usize, tol: f64) -> Vector {
    let mut x = b.clone();
    let mut r = b - a * &x;
    let mut p = r.clone();
    let mut rr = r.dot(&r);
    for _ in 0..iters {
        if rr < tol {
            break;
        }
        let ap = a * &p;
        let pap = p.dot(&ap);
        if pap.is_nan() || pap <= 0.0 {
            break;
        }
        let alpha = rr / pap;
        x += &p * alpha;
        r -= &ap * alpha;
        let next = r.dot(&r);
        p = &r + &p * (next / rr);
        rr = next;
    }
    x
}

/// One NPG iteration: sample `config.episodes` episodes with `seed`, step `policy`'s parameters
/// and `state.log_std` along the natural gradient, refit the baseline.
pub fn npg_step(
    env: &BenchmarkEnv<'_>,
    policy: &mut Policy,
    state: &mut NpgState,
    config: &NpgConfig,
    seed: u64,
) -> NpgStats {
    let noisy = gaussian(policy, state);
    let episodes = env.sample(&noisy, config.episodes, seed);
    let mean_return =
        episodes.iter().map(Episode::total_reward).sum::<f64>() / episodes.len().max(1) as f64;
    let returns: Vec<Vec<f64>> = episodes
        .iter()
        .map(|e| discounted(&e.rewards, config.gamma))
        .collect();
    let mut advantages: Vec<Vec<f64>> = episodes
        .iter()
        .map(|e| gae(e, &state.baseline, config.gamma, config.gae_lambda))
        .collect();
    // Whiten the advantages (mean 0, std + 1e-6).
    let count: usize = advantages.iter().map(Vec::len).sum();
    if count == 0 {
        return NpgStats {
            mean_return,
            alpha: 0.0,
        };
    }
    whiten(&mut advantages);

    let p = policy.num_params();
    let m = policy.act_dim;
    let inv_var: Vec<f64> = state.log_std.iter().map(|l| (-2.0 * l).exp()).collect();
    let mut g = Vector::zeros(p + m);
    let mut fisher = Matrix::zeros(p, p);
    for (e, adv) in episodes.iter().zip(&advantages) {
        for (t, &a_hat) in adv.iter().enumerate() {
            let (mu, jac) = mean_and_jacobian(policy, &e.states[t]);
            let a = &e.actions[t];
            for k in 0..m {
                let diff = a[k] - mu[k];
                let z = diff * inv_var[k];
                for q in 0..p {
                    g[q] += jac[(k, q)] * z * a_hat;
                }
                g[p + k] += (diff * diff * inv_var[k] - 1.0) * a_hat;
            }
            // F_θθ += Jᵀ diag(σ⁻²) J.
            let mut scaled = jac.clone();
            for (k, w) in inv_var.iter().enumerate() {
                scaled.row_mut(k).scale_mut(*w);
            }
            fisher.gemm_tr(1.0, &jac, &scaled, 1.0);
        }
    }
    g /= count as f64;
    fisher /= count as f64;
    let mut direction = Vector::zeros(p + m);
    let fd = fisher + Matrix::identity(p, p) * config.damping;
    let x = conjugate_gradient(&fd, &g.rows(0, p).into_owned(), 10, 1e-10);
    direction.rows_mut(0, p).copy_from(&x);
    for k in 0..m {
        direction[p + k] = g[p + k] / (2.0 + config.damping);
    }
    let quad = g.dot(&direction);
    let alpha = (config.step_size / (quad.abs() + 1e-20)).sqrt();
    let mut theta = policy.params();
    for q in 0..p {
        theta[q] += alpha * direction[q];
    }
    if theta.iter().all(|x| x.is_finite()) {
        policy.set_params(theta.as_slice());
        for k in 0..m {
            state.log_std[k] =
                (state.log_std[k] + alpha * direction[p + k]).max(config.min_log_std);
        }
    }
    state.baseline.fit(&episodes, &returns);
    NpgStats { mean_return, alpha }
}

/// Whitens advantages over all episodes together: mean 0, divided by (std + 1e-6), as mjrl does.
pub fn whiten(advantages: &mut [Vec<f64>]) {
    let count: usize = advantages.iter().map(Vec::len).sum();
    if count == 0 {
        return;
    }
    let mean = advantages.iter().flatten().sum::<f64>() / count as f64;
    let var = advantages
        .iter()
        .flatten()
        .map(|a| (a - mean).powi(2))
        .sum::<f64>()
        / count as f64;
    let std = var.sqrt() + 1e-6;
    advantages
        .iter_mut()
        .flatten()
        .for_each(|a| *a = (*a - mean) / std);
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::benchmark::Benchmark;
    use crate::learn::policy_init::initial_policy;
    use crate::learn::training::TrainingSpec;
    use rand::SeedableRng;

    #[test]
    fn gae_with_zero_baseline_and_lambda_one_is_the_discounted_return() {
        let e = Episode {
            states: vec![vec![0.0]; 4],
            actions: vec![vec![0.0]; 3],
            rewards: vec![1.0, 2.0, 3.0],
            terminated: true,
        };
        let adv = gae(&e, &LinearBaseline::default(), 0.9, 1.0);
        let ret = discounted(&e.rewards, 0.9);
        for (a, r) in adv.iter().zip(&ret) {
            assert!((a - r).abs() < 1e-12);
        }
        assert!((ret[0] - (1.0 + 0.9 * 2.0 + 0.81 * 3.0)).abs() < 1e-12);
    }

    #[test]
    fn npg_improves_the_return_on_the_satellite_and_is_deterministic() {
        let b = Benchmark::resolve("satellite").unwrap();
        let t = TrainingSpec::of(&b).unwrap();
        let env = BenchmarkEnv {
            benchmark: &b,
            reward: &t.reward,
            episode_steps: 20,
        };
        let run = || {
            let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(1);
            let mut policy = initial_policy(&PolicyShape::Linear, 2, 1, &mut rng);
            let mut state = initial_state(&env);
            let config = NpgConfig::default();
            let first = env.mean_return(&policy, 64, 99);
            for i in 0..30 {
                npg_step(&env, &mut policy, &mut state, &config, 1000 + i);
            }
            (first, env.mean_return(&policy, 64, 99), policy.params())
        };
        let (first, last, theta) = run();
        assert!(last > first + 50.0, "return {first} -> {last}");
        assert_eq!(theta, run().2);
    }
    use crate::learn::training::PolicyShape;
}
