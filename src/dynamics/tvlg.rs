//! Time-varying linear-Gaussian (TVLG) models `s_{t+1} ~ N(A_t s_t + B_t a_t + c_t, Σ_t)`
//! (paper Sec. 2.2, Def. 4.10) fitted from rollouts, and the covariance propagation of Eq. 4.
//!
//! **Fit** (paper Sec. 4.2.1, GPS `DynamicsLRPrior.fit`, `reference/algorithms.md` §3). For each
//! step `t`, the `N_t` rollouts still running at `t` give points `y = [x_t; u_t; x_{t+1}]`. With
//! their empirical mean `μ̂` and (1/N_t) covariance `Σ̂`, and the GMM's normal-inverse-Wishart
//! prior `(μ₀, Φ, m, n₀)` queried at the same points, the MAP joint covariance is
//!
//! `Σ = [N_t Σ̂ + Φ + (N_t m/(N_t + m)) (μ̂ − μ₀)(μ̂ − μ₀)ᵀ] / (N_t + n₀)`, mean `μ̂` (not shrunk),
//!
//! symmetrised, plus `regularization·I` on the `[x, u]` block only. Conditioning
//! `x_{t+1} | [x_t; u_t]` gives `F = (Σ_{xu,xu}⁻¹ Σ_{xu,x'})ᵀ = [A_t B_t]`, `c_t = μ_{x'} − F μ_{xu}`
//! and `Σ_t = Σ_{x'x'} − F Σ_{xu,xu} Fᵀ` (symmetrised). Without a prior the same formulas run with
//! `Φ = 0, m = n₀ = 0` (plain least squares plus the regulariser). Finally `Σ_t` is scaled by
//! the degrees-of-freedom factor `N_t/(N_t − p)` of [`residual_dof_factor`] (`p = n + m + 1`,
//! only where `N_t > p + 1`; [`FitOptions::residual_dof_correction`]), which GPS does not do.
//!
//! **Held-out noise** ([`FitOptions::held_out_noise`], on by default; not in GPS). The n·σ boxes
//! of TVLG verification must hold *fresh* states, and a fresh state's one-step error is the
//! noise plus the error of the estimated `A_t, B_t, c_t` at that state. The corrected in-sample
//! `Σ_t` estimates only the noise, and only for linear-Gaussian data: on the trained Hopper
//! policy (contacts, residual kurtosis 30–550) the fresh one-step error was 1.6–2.2 times it on
//! the velocities, and fresh rollouts left the boxes far more often than at the rate n
//! promises. So `Σ_t` is raised to `Σ_t + (Σ_t^LOO − Σ_t)₊` ([`covariance_upper_bound`]), where
//! `Σ_t^LOO` is the covariance of the leave-one-out errors of the same MAP fit
//! ([`held_out_residual_covariance`]): a cross-validated estimate of the error the model makes on
//! a rollout it did not see, without assuming Gaussian residuals. It only ever widens `Σ_t` (so
//! the boxes only grow) and leaves `A_t, B_t, c_t` as they are.
//!
//! **Which rollouts count at step t.** A rollout contributes the transition `t` if it took step
//! `t` and that step did not diverge (a diverged step's state is not meaningful). The model's
//! horizon is the first step with fewer than [`FitOptions::min_step_samples`] contributing
//! rollouts (with a prior 1 is enough; without, the fit is only as good as the regulariser).
//!
//! **The GMM's data.** All contributing triples of the last `max_samples` rollouts (VELM's
//! setting: all of them), `K = max(2, min(max_clusters, ⌊#triples / min_samples_per_cluster⌋))`.
//! GPS keeps one rollout fewer than `max_samples` (an off-by-one in `DynamicsPriorGMM.update`);
//! we keep exactly `max_samples`.
//!
//! **Eq. 4** propagates the state covariance under a linear-Gaussian policy
//! `a = K s + k + N(0, S)`: `Ω_{t+1} = Σ_t + [A_t B_t] Δ_t [A_t B_t]ᵀ` with
//! `Δ_t = [[Ω_t, Ω_t Kᵀ], [K Ω_t, K Ω_t Kᵀ + S]]`, computed as
//! `Σ_t + (A_t + B_t K) Ω_t (A_t + B_t K)ᵀ + B_t S B_tᵀ` (the same matrix, fewer products).

use std::path::Path;

use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::gmm::{cholesky_with_jitter, symmetrize, Gmm, NiwPrior};
use crate::linalg::{Matrix, Vector};

/// One step of a TVLG model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct TvlgStep {
    /// `A_t` (n × n).
    pub a: Matrix,
    /// `B_t` (n × m).
    pub b: Matrix,
    /// `c_t` (n).
    pub c: Vector,
    /// `Σ_t` (n × n), the transition noise covariance.
    pub sigma: Matrix,
    /// How many rollouts the step was fitted from.
    pub samples: usize,
}

/// A fitted TVLG model: `steps[t]` maps step `t` to step `t + 1`.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Tvlg {
    pub state_dim: usize,
    pub action_dim: usize,
    pub steps: Vec<TvlgStep>,
    /// How it was fitted (kept with the model so a saved model says where it came from).
    pub fit: FitOptions,
    /// A time-varying linear-Gaussian fit of the actions of the rollouts the model was fitted
    /// from, used to verify a policy that is not itself linear in the model's state.
    #[serde(default)]
    pub controller: Option<FittedController>,
    /// The layout of the state the model is over (`crate::benchmark::layout`, e.g.
    /// `"thrower/2"`), set by whoever fits the model for a benchmark and compared on load by
    /// whoever uses it with one (`None`: a model fitted without a benchmark, which no
    /// benchmark takes).
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub state_layout: Option<String>,
}

/// The GMM prior's settings (`DYN_PRIOR_GMM` in GPS; defaults are VELM's, the closest public
/// relative of Marvel: 20 clusters, 40 samples per cluster, all rollouts, strength 1).
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct PriorOptions {
    pub max_clusters: usize,
    pub min_samples_per_cluster: usize,
    /// Only the last `max_samples` rollouts feed the GMM (`None`: all).
    pub max_samples: Option<usize>,
    pub strength: f64,
    /// EM iteration cap (GPS: 100).
    pub max_iterations: usize,
}

impl Default for PriorOptions {
    fn default() -> PriorOptions {
        PriorOptions {
            max_clusters: 20,
            min_samples_per_cluster: 40,
            max_samples: None,
            strength: 1.0,
            max_iterations: 100,
        }
    }
}

/// Settings of [`Tvlg::fit`].
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct FitOptions {
    /// The GMM prior (`None`: per-step least squares only).
    pub prior: Option<PriorOptions>,
    /// `sig_reg` on the `[x, u]` block (GPS / VELM: 1e-6).
    pub regularization: f64,
    /// Steps with fewer contributing rollouts end the model.
    pub min_step_samples: usize,
    /// Seed of the GMM's random initial assignment.
    pub seed: u64,
    /// Scale each step's `Σ_t` by the degrees-of-freedom factor of
    /// [`residual_dof_factor`] (on by default; models saved before it existed were fitted
    /// without it, hence the serde default `false`).
    #[serde(default)]
    pub residual_dof_correction: bool,
    /// Raise each step's `Σ_t` to the covariance of the fit's leave-one-out prediction errors
    /// where that is larger ([`held_out_residual_covariance`], [`covariance_upper_bound`]): the
    /// n·σ boxes must hold fresh states, whose one-step error is the noise plus the error of
    /// the estimated `A_t, B_t, c_t` (module docs). On by default; models saved before it
    /// existed were fitted without it, hence the serde default `false`.
    #[serde(default)]
    pub held_out_noise: bool,
}

impl Default for FitOptions {
    fn default() -> FitOptions {
        FitOptions {
            prior: Some(PriorOptions::default()),
            regularization: 1e-6,
            min_step_samples: 1,
            seed: 0,
            residual_dof_correction: true,
            held_out_noise: true,
        }
    }
}

/// Rollout data for a fit: states `[n, T+1, state_dim]`, actions `[n, T, action_dim]`, flat
/// row-major, and how many transitions of each rollout are usable.
#[derive(Debug, Clone, PartialEq)]
pub struct Trajectories<'a> {
    pub n: usize,
    pub horizon: usize,
    pub state_dim: usize,
    pub action_dim: usize,
    pub states: &'a [f64],
    pub actions: &'a [f64],
    /// Usable transitions per rollout (`≤ horizon`).
    pub lengths: Vec<usize>,
}

impl<'a> Trajectories<'a> {
    /// Full-length rollouts from plain arrays. Errors if the array lengths do not fit.
    pub fn new(
        n: usize,
        horizon: usize,
        state_dim: usize,
        action_dim: usize,
        states: &'a [f64],
        actions: &'a [f64],
    ) -> Result<Trajectories<'a>, TvlgError> {
        if states.len() != n * (horizon + 1) * state_dim {
            return Err(TvlgError::Shape(format!(
                "states have {} values, expected n·(T+1)·state_dim = {}",
                states.len(),
                n * (horizon + 1) * state_dim
            )));
        }
        if actions.len() != n * horizon * action_dim {
            return Err(TvlgError::Shape(format!(
                "actions have {} values, expected n·T·action_dim = {}",
                actions.len(),
                n * horizon * action_dim
            )));
        }
        Ok(Trajectories {
            n,
            horizon,
            state_dim,
            action_dim,
            states,
            actions,
            lengths: vec![horizon; n],
        })
    }

    /// State `t` of rollout `i`.
    pub fn state(&self, i: usize, t: usize) -> &[f64] {
        let off = (i * (self.horizon + 1) + t) * self.state_dim;
        &self.states[off..off + self.state_dim]
    }

    /// Action `t` of rollout `i`.
    pub fn action(&self, i: usize, t: usize) -> &[f64] {
        let off = (i * self.horizon + t) * self.action_dim;
        &self.actions[off..off + self.action_dim]
    }

    /// The rollouts that contribute transition `t`.
    pub fn at_step(&self, t: usize) -> Vec<usize> {
        (0..self.n).filter(|&i| self.lengths[i] > t).collect()
    }

    /// The points `[x_t; u_t; x_{t+1}]` of `rollouts` at step `t`, one per row.
    pub fn triples(&self, t: usize, rollouts: &[usize]) -> Matrix {
        let (n, m) = (self.state_dim, self.action_dim);
        let mut y = Matrix::zeros(rollouts.len(), 2 * n + m);
        for (r, &i) in rollouts.iter().enumerate() {
            for (j, v) in self.state(i, t).iter().enumerate() {
                y[(r, j)] = *v;
            }
            for (j, v) in self.action(i, t).iter().enumerate() {
                y[(r, n + j)] = *v;
            }
            for (j, v) in self.state(i, t + 1).iter().enumerate() {
                y[(r, n + m + j)] = *v;
            }
        }
        y
    }

    /// Every usable triple of the rollouts `first..n`, pooled over time.
    pub fn pooled_triples(&self, first: usize) -> Matrix {
        let (n, m) = (self.state_dim, self.action_dim);
        let total: usize = self.lengths[first..].iter().sum();
        let mut y = Matrix::zeros(total, 2 * n + m);
        let mut r = 0;
        for i in first..self.n {
            for t in 0..self.lengths[i] {
                for (j, v) in self.state(i, t).iter().enumerate() {
                    y[(r, j)] = *v;
                }
                for (j, v) in self.action(i, t).iter().enumerate() {
                    y[(r, n + j)] = *v;
                }
                for (j, v) in self.state(i, t + 1).iter().enumerate() {
                    y[(r, n + m + j)] = *v;
                }
                r += 1;
            }
        }
        y
    }
}

/// Why a fit or a model file failed.
#[derive(Debug, thiserror::Error)]
pub enum TvlgError {
    #[error("rollout data: {0}")]
    Shape(String),
    #[error("no step has enough rollouts to fit (need {needed} at step 0, have {have})")]
    NoData { needed: usize, have: usize },
    #[error("the fit produced a non-finite value at step {step}")]
    NonFinite { step: usize },
    #[error("{path}: {message}")]
    File { path: String, message: String },
}

/// The joint-Gaussian MAP fit and conditioning of one step (GPS `gauss_fit_joint_prior`).
/// `points` has rows `[input; output]` with `input_dim` input columns; returns
/// `(F, f, Σ_out|in)` with `output ≈ F input + f`.
pub fn gauss_fit_joint_prior(
    points: &Matrix,
    input_dim: usize,
    prior: Option<&NiwPrior>,
    regularization: f64,
) -> (Matrix, Vector, Matrix) {
    let n_pts = points.nrows();
    let w = vec![1.0 / n_pts as f64; n_pts];
    let (mu, emp) = super::gmm::weighted_moments(points, &w, 0.0, 1.0);
    let sigma = map_joint_covariance(&mu, &emp, n_pts as f64, prior, input_dim, regularization);
    condition_joint(&sigma, &mu, input_dim)
}

/// The MAP joint covariance of `count` points with mean `mu` and (1/count) covariance `emp`
/// under the NIW `prior` (module docs), symmetrised, plus `regularization·I` on the input block.
fn map_joint_covariance(
    mu: &Vector,
    emp: &Matrix,
    count: f64,
    prior: Option<&NiwPrior>,
    input_dim: usize,
    regularization: f64,
) -> Matrix {
    let mut sigma = match prior {
        Some(p) => {
            let diff = mu - &p.mu0;
            let mut s = emp * count + &p.phi;
            s.ger(count * p.m / (count + p.m), &diff, &diff, 1.0);
            s / (count + p.n0)
        }
        None => emp.clone(),
    };
    symmetrize(&mut sigma);
    for i in 0..input_dim {
        sigma[(i, i)] += regularization;
    }
    sigma
}

/// Conditions the joint Gaussian `(mu, sigma)` on its first `input_dim` coordinates:
/// `(F, f, Σ_out|in)` with `F = (Σ_in⁻¹ Σ_in,out)ᵀ`, `f = μ_out − F μ_in`.
fn condition_joint(sigma: &Matrix, mu: &Vector, input_dim: usize) -> (Matrix, Vector, Matrix) {
    let out_dim = sigma.nrows() - input_dim;
    let s_in = sigma.view((0, 0), (input_dim, input_dim)).into_owned();
    let s_in_out = sigma
        .view((0, input_dim), (input_dim, out_dim))
        .into_owned();
    let l = cholesky_with_jitter(&s_in);
    let chol = nalgebra::Cholesky::pack_dirty(l);
    // F = (Σ_in⁻¹ Σ_in,out)ᵀ.
    let f_mat = chol.solve(&s_in_out).transpose();
    let mu_in = mu.rows(0, input_dim).into_owned();
    let f_vec = mu.rows(input_dim, out_dim) - &f_mat * &mu_in;
    let s_out = sigma
        .view((input_dim, input_dim), (out_dim, out_dim))
        .into_owned();
    let mut cond = s_out - &f_mat * &s_in * f_mat.transpose();
    symmetrize(&mut cond);
    (f_mat, f_vec, cond)
}

/// The covariance `(1/N) Σ_i e_i e_iᵀ` of the *leave-one-out* prediction errors of the fit of
/// [`gauss_fit_joint_prior`]: `e_i = output_i − F₋ᵢ input_i − f₋ᵢ`, where `(F₋ᵢ, f₋ᵢ)` is the same
/// MAP fit from all points but `i` (exact, by downdating the mean and scatter; the NIW `prior`
/// is kept as given). This is what the fitted model's one-step error is on a point it was not
/// fitted to: the noise *plus* the error of the estimated `F, f` at that point, with whatever
/// distribution the data have. `None` when fewer than 3 points are given (a fit from one point
/// says nothing) or a leave-one-out fit is degenerate (a non-finite error).
pub fn held_out_residual_covariance(
    points: &Matrix,
    input_dim: usize,
    prior: Option<&NiwPrior>,
    regularization: f64,
) -> Option<Matrix> {
    let (n_pts, d) = points.shape();
    if n_pts < 3 {
        return None;
    }
    let (p, q) = (input_dim, d - input_dim);
    let nf = n_pts as f64;
    let rest = nf - 1.0;
    let w = vec![1.0 / nf; n_pts];
    let (mu, emp) = super::gmm::weighted_moments(points, &w, 0.0, 1.0);
    // Without point i (d_i = y_i − μ, δ = μ − μ₀), the MAP joint covariance times its
    // normaliser (N − 1 + n₀) is `M − α d_i d_iᵀ − β (δ d_iᵀ + d_i δᵀ)` with one `M` for all i
    // (the downdated scatter and the downdated prior term of the module docs). The conditioning
    // only needs `Σ₋ᵢ,in⁻¹ d_i,in`, which the push-through (Woodbury) identity gives from one
    // Cholesky factorisation of `M_in` per step and a 2 × 2 solve per point.
    let (mut big_m, delta, alpha, beta) = match prior {
        Some(pr) => {
            let delta = &mu - &pr.mu0;
            let c = rest * pr.m / (rest + pr.m);
            let mut mm = &emp * nf + &pr.phi;
            mm.ger(c, &delta, &delta, 1.0);
            for i in 0..p {
                mm[(i, i)] += regularization * (rest + pr.n0);
            }
            (mm, delta, nf / rest - c / (rest * rest), c / rest)
        }
        None => {
            let mut mm = &emp * nf;
            for i in 0..p {
                mm[(i, i)] += regularization * rest;
            }
            (mm, Vector::zeros(d), nf / rest, 0.0)
        }
    };
    symmetrize(&mut big_m);
    let g = big_m.view((0, 0), (p, p)).into_owned();
    let chol = nalgebra::Cholesky::pack_dirty(cholesky_with_jitter(&g));
    let m_in_out = big_m.view((0, p), (p, q)).into_owned();
    let delta_in = delta.rows(0, p).into_owned();
    let delta_out = delta.rows(p, q).into_owned();
    // `G⁻¹δ_in` and every point's `G⁻¹d_in`, as one solve with N + 1 right-hand sides (each
    // column gets the same operations as a solve of its own, without a vector per point).
    let mut rhs = Matrix::zeros(p, n_pts + 1);
    rhs.column_mut(n_pts).copy_from(&delta_in);
    for i in 0..n_pts {
        for r in 0..p {
            rhs[(r, i)] = points[(i, r)] - mu[r];
        }
    }
    chol.solve_mut(&mut rhs);
    let g_delta: Vector = rhs.column(n_pts).into_owned();
    let delta_g_delta = delta_in.dot(&g_delta);
    let mut acc = Matrix::zeros(q, q);
    for i in 0..n_pts {
        let dev = points.row(i).transpose() - &mu;
        let d_in = dev.rows(0, p).into_owned();
        let d_out = dev.rows(p, q);
        let g_d: Vector = rhs.column(i).into_owned();
        let (dgd, dg_delta) = (d_in.dot(&g_d), d_in.dot(&g_delta));
        // (G + U C Uᵀ)⁻¹ d = G⁻¹d − G⁻¹U (I + C UᵀG⁻¹U)⁻¹ C UᵀG⁻¹d, U = [d, δ],
        // C = [[−α, −β], [−β, 0]].
        let (k11, k12) = (
            1.0 - alpha * dgd - beta * dg_delta,
            -alpha * dg_delta - beta * delta_g_delta,
        );
        let (k21, k22) = (-beta * dgd, 1.0 - beta * dg_delta);
        let (r1, r2) = (-alpha * dgd - beta * dg_delta, -beta * dgd);
        let det = k11 * k22 - k12 * k21;
        let (s1, s2) = ((k22 * r1 - k12 * r2) / det, (k11 * r2 - k21 * r1) / det);
        let v = &g_d * (1.0 - s1) - &g_delta * s2;
        let (dv, delta_v) = (d_in.dot(&v), delta_in.dot(&v));
        // F₋ᵢ d_in = Σ₋ᵢ,in,outᵀ v, with Σ₋ᵢ,in,out = M_in,out − α d_in d_outᵀ − β (δ_in d_outᵀ + d_in δ_outᵀ).
        let pred =
            m_in_out.tr_mul(&v) - d_out * (alpha * dv + beta * delta_v) - &delta_out * (beta * dv);
        // y_i − μ₋ᵢ = N/(N−1) d_i.
        let e = (d_out - pred) * (nf / rest);
        if e.iter().any(|x| !x.is_finite()) {
            return None;
        }
        acc.ger(1.0 / nf, &e, &e, 1.0);
    }
    symmetrize(&mut acc);
    Some(acc)
}

/// The smallest covariance (in the Loewner order, along the eigenvectors of the difference)
/// that is at least both `a` and `b`: `a + (b − a)₊`, where `(·)₊` keeps the positive
/// eigenvalues. It is `a` where `b ⪯ a` and `b` where `a ⪯ b`.
pub fn covariance_upper_bound(a: &Matrix, b: &Matrix) -> Matrix {
    let mut diff = b - a;
    symmetrize(&mut diff);
    let eig = diff.symmetric_eigen();
    let pos = eig.eigenvalues.map(|v| v.max(0.0));
    let mut out =
        a + &eig.eigenvectors * Matrix::from_diagonal(&pos) * eig.eigenvectors.transpose();
    symmetrize(&mut out);
    out
}

/// The degrees-of-freedom factor `N / (N − p)` of a residual covariance fitted from `N`
/// samples with `p = inputs + 1` regression coefficients per output (the gains and the offset).
/// The conditional covariance of a fitted joint Gaussian is the in-sample residual scatter
/// `RSS / N`, whose expectation is `(N − p)/N` times the noise: with Thrower's 26 inputs and
/// 50 rollouts the noise came out at about half its size, and fresh rollouts left the n·σ
/// boxes far more often than the coverage promises. `RSS / (N − p)` is the textbook unbiased
/// estimate. It applies only where the regression is overdetermined (`N > p + 1`); with fewer
/// samples the in-sample residual is (near) zero, the GMM prior is what sets `Σ_t`, and the
/// factor is 1.
pub fn residual_dof_factor(samples: usize, inputs: usize) -> f64 {
    let p = inputs + 1;
    if samples > p + 1 {
        samples as f64 / (samples - p) as f64
    } else {
        1.0
    }
}

impl Tvlg {
    /// Fits the model to `data` (see the module docs).
    pub fn fit(data: &Trajectories<'_>, options: &FitOptions) -> Result<Tvlg, TvlgError> {
        Tvlg::fit_warm(data, options, None).map(|(m, _)| m)
    }

    /// [`Tvlg::fit`] with the GMM's EM started from `warm` (the previous iteration's prior, as
    /// GPS does when the cluster count is unchanged); returns the model and the fitted GMM.
    pub fn fit_warm(
        data: &Trajectories<'_>,
        options: &FitOptions,
        warm: Option<&Gmm>,
    ) -> Result<(Tvlg, Option<Gmm>), TvlgError> {
        let (n, m) = (data.state_dim, data.action_dim);
        let need = options.min_step_samples.max(1);
        let have = data.at_step(0).len();
        if have < need {
            return Err(TvlgError::NoData { needed: need, have });
        }
        // The GMM, and each pooled triple's posterior responsibilities under it: the prior of
        // step t is built from the mean responsibility of that step's triples, so for the
        // rollouts the GMM saw no second E-step is needed.
        let mut first = 0;
        let gmm = match &options.prior {
            Some(p) => {
                first = p.max_samples.map_or(0, |ms| data.n.saturating_sub(ms));
                let pooled = data.pooled_triples(first);
                let k = (pooled.nrows() / p.min_samples_per_cluster.max(1))
                    .min(p.max_clusters)
                    .max(2);
                let (g, post) =
                    Gmm::fit_with_posterior(&pooled, k, p.max_iterations, options.seed, warm);
                Some((g, post, p.strength))
            }
            None => None,
        };
        // Row of rollout i's triple at step 0 in the pooled matrix.
        let mut offsets = vec![0usize; data.n];
        let mut acc = 0;
        for (off, len) in offsets.iter_mut().zip(&data.lengths).skip(first) {
            *off = acc;
            acc += len;
        }
        let prepared = gmm.as_ref().map(|(g, _, _)| g.prepare());
        // The model ends at the first step with too few rollouts; the steps before it are
        // fitted independently (in parallel: each step's result does not depend on the thread
        // count, and the first failing step is reported, as a serial loop would).
        let horizon = (0..data.horizon)
            .find(|&t| data.at_step(t).len() < need)
            .unwrap_or(data.horizon);
        let fit_step = |t: usize| -> Result<TvlgStep, TvlgError> {
            let rollouts = data.at_step(t);
            let y = data.triples(t, &rollouts);
            let prior = match (&gmm, &prepared) {
                (Some((g, post, strength)), Some(prep)) => Some(if rollouts[0] >= first {
                    let k = g.mass.len();
                    let mut w = vec![0.0; k];
                    for &i in &rollouts {
                        for (kk, wk) in w.iter_mut().enumerate() {
                            *wk += post[(offsets[i] + t, kk)];
                        }
                    }
                    w.iter_mut().for_each(|wk| *wk /= rollouts.len() as f64);
                    g.niw_prior_from_weights(&w, *strength)
                } else {
                    prep.niw_prior(&y, *strength)
                }),
                _ => None,
            };
            let (f, c, mut sigma) =
                gauss_fit_joint_prior(&y, n + m, prior.as_ref(), options.regularization);
            if options.residual_dof_correction {
                sigma *= residual_dof_factor(rollouts.len(), n + m);
            }
            // Without a prior a held-out fit needs more points than coefficients.
            if options.held_out_noise && (prior.is_some() || rollouts.len() > n + m + 2) {
                match held_out_residual_covariance(
                    &y,
                    n + m,
                    prior.as_ref(),
                    options.regularization,
                ) {
                    Some(held_out) => sigma = covariance_upper_bound(&sigma, &held_out),
                    // Fewer than 3 points: no held-out estimate exists; the in-sample (prior-
                    // dominated) Σ_t stays.
                    None if rollouts.len() < 3 => {}
                    // A degenerate leave-one-out fit: keeping the in-sample Σ_t would be the
                    // optimistic choice exactly where it is least trustworthy, so no model.
                    None => return Err(TvlgError::NonFinite { step: t }),
                }
            }
            if f.iter()
                .chain(c.iter())
                .chain(sigma.iter())
                .any(|v| !v.is_finite())
            {
                return Err(TvlgError::NonFinite { step: t });
            }
            Ok(TvlgStep {
                a: f.columns(0, n).into_owned(),
                b: f.columns(n, m).into_owned(),
                c,
                sigma,
                samples: rollouts.len(),
            })
        };
        let results: Vec<Result<TvlgStep, TvlgError>> =
            (0..horizon).into_par_iter().map(fit_step).collect();
        let steps = results.into_iter().collect::<Result<Vec<_>, _>>()?;
        drop(prepared);
        Ok((
            Tvlg {
                state_dim: n,
                action_dim: m,
                steps,
                fit: *options,
                controller: None,
                state_layout: None,
            },
            gmm.map(|(g, _, _)| g),
        ))
    }

    /// The model's horizon (number of steps).
    pub fn horizon(&self) -> usize {
        self.steps.len()
    }

    /// Eq. 4 for a time-invariant policy `a = K s + k + N(0, S)` from `Ω_0`: returns
    /// `Ω_0 … Ω_T`.
    pub fn propagate_covariance(
        &self,
        gain: &Matrix,
        action_cov: &Matrix,
        omega0: &Matrix,
    ) -> Vec<Matrix> {
        self.propagate_covariance_tv(|_| (gain, action_cov), omega0)
    }

    /// Eq. 4 with a per-step controller: `controller(t) = (K_t, S_t)`.
    pub fn propagate_covariance_tv<'c>(
        &self,
        controller: impl Fn(usize) -> (&'c Matrix, &'c Matrix),
        omega0: &Matrix,
    ) -> Vec<Matrix> {
        let mut out = Vec::with_capacity(self.steps.len() + 1);
        out.push(omega0.clone());
        for (t, s) in self.steps.iter().enumerate() {
            let (k, cov) = controller(t);
            let closed = &s.a + &s.b * k;
            let prev = &out[t];
            let mut next =
                &s.sigma + &closed * prev * closed.transpose() + &s.b * cov * s.b.transpose();
            symmetrize(&mut next);
            out.push(next);
        }
        out
    }

    /// Writes the model as JSON, atomically (temporary file, then rename).
    pub fn save(&self, path: &Path) -> Result<(), TvlgError> {
        let err = |message: String| TvlgError::File {
            path: path.display().to_string(),
            message,
        };
        let out = crate::io::AtomicOutput::new(path).map_err(|e| err(e.to_string()))?;
        let text = serde_json::to_string(self).map_err(|e| err(e.to_string()))?;
        std::fs::write(out.temp_path(), text).map_err(|e| err(e.to_string()))?;
        out.commit().map_err(|e| err(e.to_string()))
    }

    /// Reads a model written by [`Tvlg::save`], checking every step's shapes.
    pub fn load(path: &Path) -> Result<Tvlg, TvlgError> {
        let name = path.display().to_string();
        let err = |message: String| TvlgError::File {
            path: name.clone(),
            message,
        };
        let text = crate::io::input::read_text(path, crate::io::input::MODEL_FILE)
            .map_err(|e| err(format!("cannot read: {e}")))?;
        let model: Tvlg = serde_json::from_str(&text).map_err(|e| {
            err(format!(
                "line {}, column {}: {} (expected a TVLG model written by marvel)",
                e.line(),
                e.column(),
                e
            ))
        })?;
        model.validate().map_err(err)?;
        Ok(model)
    }

    /// Checks what [`Tvlg::load`] cannot take on trust from a file: every step's and the fitted
    /// controller's shapes, finite numbers, and covariances that are symmetric with a
    /// non-negative diagonal (a NaN or negative variance would otherwise shrink the n·σ
    /// widening of the verification boxes instead of growing it). The error names the field.
    pub fn validate(&self) -> Result<(), String> {
        let (n, m) = (self.state_dim, self.action_dim);
        let finite = |field: String, x: &[f64]| match x.iter().position(|v| !v.is_finite()) {
            Some(i) => Err(format!(
                "field `{field}`: entry {i} is {}, expected a finite number",
                x[i]
            )),
            None => Ok(()),
        };
        let covariance = |field: String, c: &Matrix| -> Result<(), String> {
            for i in 0..c.nrows() {
                if c[(i, i)] < 0.0 {
                    return Err(format!(
                        "field `{field}`: diagonal entry {i} is {}, expected a variance >= 0",
                        c[(i, i)]
                    ));
                }
                for j in 0..i {
                    let (a, b) = (c[(i, j)], c[(j, i)]);
                    if (a - b).abs() > 1e-9 * (1.0 + a.abs().max(b.abs())) {
                        return Err(format!(
                            "field `{field}`: entries ({i}, {j}) = {a} and ({j}, {i}) = {b}, expected a symmetric matrix"
                        ));
                    }
                }
            }
            Ok(())
        };
        let shape = |field: String, got: (usize, usize), want: (usize, usize)| {
            if got == want {
                Ok(())
            } else {
                Err(format!(
                    "field `{field}`: shape {got:?}, expected {want:?} for state_dim {n}, action_dim {m}"
                ))
            }
        };
        for (t, s) in self.steps.iter().enumerate() {
            shape(format!("steps[{t}].a"), s.a.shape(), (n, n))?;
            shape(format!("steps[{t}].b"), s.b.shape(), (n, m))?;
            shape(format!("steps[{t}].c"), (s.c.len(), 1), (n, 1))?;
            shape(format!("steps[{t}].sigma"), s.sigma.shape(), (n, n))?;
            finite(format!("steps[{t}].a"), s.a.as_slice())?;
            finite(format!("steps[{t}].b"), s.b.as_slice())?;
            finite(format!("steps[{t}].c"), s.c.as_slice())?;
            finite(format!("steps[{t}].sigma"), s.sigma.as_slice())?;
            covariance(format!("steps[{t}].sigma"), &s.sigma)?;
        }
        if let Some(c) = &self.controller {
            let len = c.gains.len();
            if c.biases.len() != len || c.covariances.len() != len {
                return Err(format!(
                    "field `controller`: {} gains, {} biases and {} covariances, expected equal counts",
                    len,
                    c.biases.len(),
                    c.covariances.len()
                ));
            }
            for t in 0..len {
                shape(format!("controller.gains[{t}]"), c.gains[t].shape(), (m, n))?;
                shape(
                    format!("controller.biases[{t}]"),
                    (c.biases[t].len(), 1),
                    (m, 1),
                )?;
                shape(
                    format!("controller.covariances[{t}]"),
                    c.covariances[t].shape(),
                    (m, m),
                )?;
                finite(format!("controller.gains[{t}]"), c.gains[t].as_slice())?;
                finite(format!("controller.biases[{t}]"), c.biases[t].as_slice())?;
                finite(
                    format!("controller.covariances[{t}]"),
                    c.covariances[t].as_slice(),
                )?;
                covariance(format!("controller.covariances[{t}]"), &c.covariances[t])?;
            }
        }
        Ok(())
    }
}

/// A time-varying linear-Gaussian controller `u_t ~ N(K_t x_t + k_t, S_t)` fitted to the
/// actions a policy actually took (VELM's `ControllerPriorGMM` with one cluster: the prior is the
/// Gaussian of all `(x, u)` pairs pooled over time). It stands in for a policy that is not
/// linear in the verification state (an MLP, or a policy that sees gym observations).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FittedController {
    pub gains: Vec<Matrix>,
    pub biases: Vec<Vector>,
    pub covariances: Vec<Matrix>,
    /// [`crate::policy::Policy::content_hash`] of the policy whose actions were fitted, so that
    /// a saved model is not used to stand in for a different policy (`None`: not recorded).
    #[serde(default)]
    pub policy_sha256: Option<String>,
    /// Whether `S_t` was raised to the covariance of the leave-one-out action errors
    /// ([`FitOptions::held_out_noise`] of the fit): a measurement with an in-sample `S_t` is
    /// not comparable with one of a held-out `S_t`, so every file says which.
    pub held_out_noise: bool,
}

impl FittedController {
    /// Fits `K_t, k_t, S_t` for every step `0..horizon` of `data` that has rollouts, with the
    /// noise rule of the model fit in `options`: `S_t` scaled by the degrees-of-freedom factor
    /// of [`residual_dof_factor`] ([`FitOptions::residual_dof_correction`]) and raised to the
    /// covariance of the leave-one-out action errors ([`FitOptions::held_out_noise`]). The
    /// controller stands in for the policy in a symbolic rollout whose boxes must hold *fresh*
    /// rollouts, so its action noise needs the same held-out estimate as the model's `Σ_t`
    /// (module docs); with the in-sample `S_t` the fitted controller was the one part of the
    /// closed loop still fitted optimistically.
    pub fn fit(
        data: &Trajectories<'_>,
        horizon: usize,
        options: &FitOptions,
    ) -> Result<FittedController, TvlgError> {
        let (n, m) = (data.state_dim, data.action_dim);
        let regularization = options.regularization;
        let pooled = data.pooled_triples(0);
        let xu = pooled.columns(0, n + m).into_owned();
        let prior = if xu.nrows() > 0 {
            Some(Gmm::fit(&xu, 1, 1, 0, None).niw_prior(&xu, 1.0))
        } else {
            None
        };
        let mut out = FittedController {
            gains: Vec::new(),
            biases: Vec::new(),
            covariances: Vec::new(),
            policy_sha256: None,
            held_out_noise: options.held_out_noise,
        };
        for t in 0..horizon {
            let rollouts = data.at_step(t);
            let y = data.triples(t, &rollouts).columns(0, n + m).into_owned();
            let (k, b, mut s) = gauss_fit_joint_prior(&y, n, prior.as_ref(), regularization);
            if options.residual_dof_correction {
                s *= residual_dof_factor(rollouts.len(), n);
            }
            if options.held_out_noise {
                match held_out_residual_covariance(&y, n, prior.as_ref(), regularization) {
                    Some(held_out) => s = covariance_upper_bound(&s, &held_out),
                    // Fewer than 3 points: no held-out estimate; the prior-dominated S_t stays.
                    None if rollouts.len() < 3 => {}
                    // As in the model fit: no optimistic fallback where the fit is degenerate.
                    None => return Err(TvlgError::NonFinite { step: t }),
                }
            }
            out.gains.push(k);
            out.biases.push(b);
            out.covariances.push(s);
        }
        Ok(out)
    }
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;
    use rand_distr::{Distribution, StandardNormal};

    /// A known time-varying linear-Gaussian system and a linear-Gaussian policy.
    pub(crate) struct Truth {
        pub steps: Vec<TvlgStep>,
        pub gain: Matrix,
        pub bias: Vector,
        pub action_std: Vector,
        /// An open-loop excitation added to the action at each step (zero unless a test sets it).
        pub drive: Vec<Vector>,
    }

    pub(crate) fn truth(n: usize, m: usize, horizon: usize, seed: u64) -> Truth {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut normal = || -> f64 { StandardNormal.sample(&mut rng) };
        let base_a = Matrix::from_fn(n, n, |i, j| if i == j { 0.9 } else { 0.0 });
        let pert = Matrix::from_fn(n, n, |_, _| 0.1 * normal());
        let b = Matrix::from_fn(n, m, |_, _| 0.3 * normal());
        let noise_l = Matrix::from_fn(n, n, |i, j| {
            if j <= i {
                0.02 * normal() + if i == j { 0.05 } else { 0.0 }
            } else {
                0.0
            }
        });
        let steps = (0..horizon)
            .map(|t| {
                let s = (t as f64 * 0.3).sin();
                TvlgStep {
                    a: &base_a + &pert * s,
                    b: b.clone() * (1.0 + 0.2 * s),
                    c: Vector::from_fn(n, |i, _| 0.01 * (i as f64 + 1.0) * s),
                    sigma: &noise_l * noise_l.transpose(),
                    samples: 0,
                }
            })
            .collect();
        let gain = Matrix::from_fn(m, n, |_, _| 0.2 * normal());
        let bias = Vector::from_fn(m, |_, _| 0.1 * normal());
        Truth {
            steps,
            gain,
            bias,
            action_std: Vector::from_element(m, 0.3),
            drive: vec![Vector::zeros(m); horizon],
        }
    }

    /// `count` rollouts of the true system from uniform `x_0 ∈ [−r, r]^n`.
    pub(crate) fn simulate(tr: &Truth, count: usize, r: f64, seed: u64) -> (Vec<f64>, Vec<f64>) {
        let n = tr.steps[0].a.nrows();
        let m = tr.steps[0].b.ncols();
        let horizon = tr.steps.len();
        let chols: Vec<Matrix> = tr
            .steps
            .iter()
            .map(|s| cholesky_with_jitter(&s.sigma))
            .collect();
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        let mut states = Vec::with_capacity(count * (horizon + 1) * n);
        let mut actions = Vec::with_capacity(count * horizon * m);
        for _ in 0..count {
            let mut x =
                Vector::from_fn(n, |_, _| r * (2.0 * rand::Rng::gen::<f64>(&mut rng) - 1.0));
            states.extend(x.iter());
            for (t, s) in tr.steps.iter().enumerate() {
                let z = Vector::from_fn(m, |_, _| StandardNormal.sample(&mut rng));
                let u = &tr.gain * &x + &tr.bias + &tr.drive[t] + z.component_mul(&tr.action_std);
                actions.extend(u.iter());
                let w = Vector::from_fn(n, |_, _| StandardNormal.sample(&mut rng));
                x = &s.a * &x + &s.b * &u + &s.c + &chols[t] * w;
                states.extend(x.iter());
            }
        }
        (states, actions)
    }

    /// Mean squared error of the predicted next-state mean on `fresh` rollouts, divided by the
    /// true noise variance `tr Σ_t` (1 = as large as the noise itself).
    pub(crate) fn prediction_error(model: &Tvlg, tr: &Truth, fresh: &Trajectories<'_>) -> f64 {
        let mut total = 0.0;
        let mut count = 0.0;
        for (t, (fit, want)) in model.steps.iter().zip(&tr.steps).enumerate() {
            for i in 0..fresh.n {
                let x = Vector::from_column_slice(fresh.state(i, t));
                let u = Vector::from_column_slice(fresh.action(i, t));
                let d = (&fit.a - &want.a) * &x + (&fit.b - &want.b) * &u + (&fit.c - &want.c);
                total += d.norm_squared() / want.sigma.trace();
                count += 1.0;
            }
        }
        total / count
    }

    fn rel_err(a: &Matrix, b: &Matrix) -> f64 {
        (a - b).norm() / b.norm().max(1e-12)
    }

    #[test]
    fn fit_recovers_a_known_linear_gaussian_system() {
        let (n, m, horizon) = (3, 2, 6);
        let tr = truth(n, m, horizon, 1);
        let count = 4000;
        let (s, a) = simulate(&tr, count, 1.0, 2);
        let data = Trajectories::new(count, horizon, n, m, &s, &a).unwrap();
        let opts = FitOptions {
            prior: None,
            ..FitOptions::default()
        };
        let model = Tvlg::fit(&data, &opts).unwrap();
        assert_eq!(model.horizon(), horizon);
        for (t, (fit, want)) in model.steps.iter().zip(&tr.steps).enumerate() {
            assert!(
                rel_err(&fit.a, &want.a) < 0.03,
                "A_{t}: {} vs {}",
                fit.a,
                want.a
            );
            assert!(
                rel_err(&fit.b, &want.b) < 0.05,
                "B_{t}: {} vs {}",
                fit.b,
                want.b
            );
            assert!(
                (&fit.c - &want.c).amax() < 0.01,
                "c_{t}: {} vs {}",
                fit.c,
                want.c
            );
            assert!(
                rel_err(&fit.sigma, &want.sigma) < 0.1,
                "Σ_{t}: {} vs {}",
                fit.sigma,
                want.sigma
            );
        }
        // The GMM prior must not bias a fit that has plenty of data.
        let with_prior = Tvlg::fit(&data, &FitOptions::default()).unwrap();
        for (fit, want) in with_prior.steps.iter().zip(&tr.steps) {
            assert!(rel_err(&fit.a, &want.a) < 0.03);
            assert!(rel_err(&fit.sigma, &want.sigma) < 0.1);
        }
    }

    #[test]
    fn residual_covariance_is_unbiased_from_few_rollouts() {
        // 40 rollouts, 8 states + 2 actions: p = 11 coefficients per output, so the in-sample
        // residual scatter is (40 − 11)/40 = 0.73 of the noise; the corrected Σ_t is not.
        // (The in-sample noise estimate alone: the held-out one estimates the prediction
        // error instead, see the next test.)
        let (n, m, horizon, count) = (8, 2, 40, 40);
        let tr = truth(n, m, horizon, 11);
        let (s, a) = simulate(&tr, count, 1.0, 12);
        let data = Trajectories::new(count, horizon, n, m, &s, &a).unwrap();
        let ratio = |correct: bool| {
            let opts = FitOptions {
                prior: None,
                residual_dof_correction: correct,
                held_out_noise: false,
                ..FitOptions::default()
            };
            let model = Tvlg::fit(&data, &opts).unwrap();
            let fitted: f64 = model.steps.iter().map(|st| st.sigma.trace()).sum();
            let truth: f64 = tr.steps.iter().map(|st| st.sigma.trace()).sum();
            fitted / truth
        };
        let (raw, corrected) = (ratio(false), ratio(true));
        assert!((raw - 29.0 / 40.0).abs() < 0.06, "uncorrected: {raw}");
        assert!((corrected - 1.0).abs() < 0.08, "corrected: {corrected}");
        assert_eq!(residual_dof_factor(40, 10), 40.0 / 29.0);
        // Underdetermined steps are left to the prior.
        assert_eq!(residual_dof_factor(12, 10), 1.0);
    }

    /// `Σ_t tr E[e eᵀ]` of the one-step prediction errors `e = x_{t+1} − A_t x_t − B_t u_t − c_t`
    /// of `model` on the rollouts of `fresh`, and `Σ_t tr Σ_t` of the model.
    fn fresh_error_and_model_traces(model: &Tvlg, fresh: &Trajectories<'_>) -> (f64, f64) {
        let mut err = 0.0;
        for (t, st) in model.steps.iter().enumerate() {
            for i in 0..fresh.n {
                let x = Vector::from_column_slice(fresh.state(i, t));
                let u = Vector::from_column_slice(fresh.action(i, t));
                let next = Vector::from_column_slice(fresh.state(i, t + 1));
                err += (next - &st.a * x - &st.b * u - &st.c).norm_squared() / fresh.n as f64;
            }
        }
        (err, model.steps.iter().map(|st| st.sigma.trace()).sum())
    }

    #[test]
    fn held_out_sigma_matches_the_one_step_error_on_fresh_rollouts_where_the_in_sample_one_is_short(
    ) {
        // 30 rollouts, 8 states + 2 actions (p = 11): the fitted A_t, B_t, c_t are off by
        // enough that a fresh rollout's one-step error is about (N − 1)/(N − p − 1) = 1.6 times
        // the noise. The unbiased noise estimate covers only the noise; the held-out
        // (leave-one-out) estimate covers the error the boxes actually meet.
        let (n, m, horizon, count) = (8, 2, 40, 30);
        let tr = truth(n, m, horizon, 13);
        let (s, a) = simulate(&tr, count, 1.0, 14);
        let data = Trajectories::new(count, horizon, n, m, &s, &a).unwrap();
        let (fs, fa) = simulate(&tr, 2000, 1.0, 15);
        let fresh = Trajectories::new(2000, horizon, n, m, &fs, &fa).unwrap();
        for prior in [None, Some(PriorOptions::default())] {
            let ratio = |held_out: bool| {
                let model = Tvlg::fit(
                    &data,
                    &FitOptions {
                        prior,
                        held_out_noise: held_out,
                        ..FitOptions::default()
                    },
                )
                .unwrap();
                let (err, fitted) = fresh_error_and_model_traces(&model, &fresh);
                fitted / err
            };
            let (in_sample, held_out) = (ratio(false), ratio(true));
            if prior.is_none() {
                assert!(
                    in_sample < 0.8,
                    "the in-sample Σ_t covers {in_sample} of the fresh error"
                );
                assert!(
                    (0.9..1.15).contains(&held_out),
                    "the held-out Σ_t is {held_out} of the fresh error"
                );
            } else {
                // The GMM prior (pooled over the time-varying steps) already widens Σ_t here;
                // the held-out estimate only ever raises it.
                assert!(
                    held_out >= in_sample.max(0.9),
                    "with the prior: held-out {held_out}, in-sample {in_sample}"
                );
            }
        }
    }

    #[test]
    fn held_out_residuals_equal_refits_without_each_point() {
        // The downdated leave-one-out fit against fitting the other N − 1 points from scratch.
        let (n, m, horizon, count) = (3, 2, 2, 12);
        let tr = truth(n, m, horizon, 17);
        let (s, a) = simulate(&tr, count, 1.0, 18);
        let data = Trajectories::new(count, horizon, n, m, &s, &a).unwrap();
        let y = data.triples(1, &data.at_step(1));
        let gmm = Gmm::fit(&data.pooled_triples(0), 2, 20, 0, None);
        for prior in [None, Some(gmm.niw_prior(&y, 1.0))] {
            let got = held_out_residual_covariance(&y, n + m, prior.as_ref(), 1e-6).unwrap();
            let mut want = Matrix::zeros(n, n);
            for i in 0..count {
                let rest = y.clone().remove_row(i);
                let (f, c, _) = gauss_fit_joint_prior(&rest, n + m, prior.as_ref(), 1e-6);
                let row = y.row(i).transpose();
                let e = row.rows(n + m, n) - &f * row.rows(0, n + m) - c;
                want += &e * e.transpose() / count as f64;
            }
            assert!(
                (&got - &want).amax() < 1e-10 * want.amax(),
                "{got} vs {want}"
            );
        }
        assert!(
            held_out_residual_covariance(&y.rows(0, 2).into_owned(), n + m, None, 1e-6).is_none()
        );
    }

    #[test]
    fn covariance_upper_bound_dominates_both_and_is_the_larger_when_ordered() {
        let mut rng = ChaCha8Rng::seed_from_u64(19);
        let mut spd = |d: usize| {
            let l = Matrix::from_fn(d, d, |_, _| StandardNormal.sample(&mut rng));
            &l * l.transpose()
        };
        for _ in 0..200 {
            let (a, b) = (spd(4), spd(4));
            let u = covariance_upper_bound(&a, &b);
            for other in [&a, &b] {
                let gap = (&u - other).symmetric_eigenvalues().min();
                assert!(gap >= -1e-9 * u.amax(), "not an upper bound: {gap}");
            }
            // Ordered pairs: the bound is the larger one.
            let bigger = &a + &b;
            assert!((covariance_upper_bound(&a, &bigger) - &bigger).amax() < 1e-9 * bigger.amax());
            assert!((covariance_upper_bound(&bigger, &a) - &bigger).amax() < 1e-9 * bigger.amax());
        }
    }

    fn is_spd(m: &Matrix) -> bool {
        (m - m.transpose()).amax() < 1e-9 * m.amax().max(1.0)
            && nalgebra::Cholesky::new(m.clone()).is_some()
    }

    #[test]
    fn gmm_prior_makes_a_fit_from_fewer_rollouts_than_state_dimensions_well_posed() {
        // 8 states, 2 actions, 5 rollouts per step: each step's regression has 10 unknowns per
        // row but only 5 samples. The GMM prior, fitted to all 5 × 60 triples, fills the gap.
        let (n, m, horizon) = (8, 2, 60);
        let mut tr = truth(n, m, horizon, 3);
        // A time-invariant system, so that pooling over time carries the information.
        let first = tr.steps[0].clone();
        tr.steps.iter_mut().for_each(|s| *s = first.clone());
        let count = 5;
        let (s, a) = simulate(&tr, count, 1.0, 4);
        let data = Trajectories::new(count, horizon, n, m, &s, &a).unwrap();
        let (fs, fa) = simulate(&tr, 200, 1.0, 99);
        let fresh = Trajectories::new(200, horizon, n, m, &fs, &fa).unwrap();
        let prior_fit = Tvlg::fit(&data, &FitOptions::default()).unwrap();
        let plain_fit = Tvlg::fit(
            &data,
            &FitOptions {
                prior: None,
                ..FitOptions::default()
            },
        )
        .unwrap();
        let true_min = first.sigma.symmetric_eigenvalues().min();
        let mut worst_ratio = f64::INFINITY;
        for (t, p) in prior_fit.steps.iter().enumerate() {
            for v in
                p.a.iter()
                    .chain(p.b.iter())
                    .chain(p.c.iter())
                    .chain(p.sigma.iter())
            {
                assert!(v.is_finite(), "step {t}");
            }
            assert!(is_spd(&p.sigma), "Σ_{t} is not SPD: {}", p.sigma);
            worst_ratio = worst_ratio.min(p.sigma.symmetric_eigenvalues().min() / true_min);
            let trace_ratio = p.sigma.trace() / first.sigma.trace();
            assert!(
                (0.1..10.0).contains(&trace_ratio),
                "tr Σ_{t} / tr Σ = {trace_ratio}"
            );
        }
        // The noise model keeps a real spread in every direction (no collapse to 0).
        assert!(
            worst_ratio > 0.05,
            "smallest eigenvalue of Σ_t / the true one: {worst_ratio}"
        );
        let prior_err = prediction_error(&prior_fit, &tr, &fresh);
        let plain_err = prediction_error(&plain_fit, &tr, &fresh);
        // Mean predictions on fresh rollouts are off by less than the noise itself ...
        assert!(
            prior_err < 2.5,
            "prediction error with the prior: {prior_err} × noise"
        );
        // ... while the per-step regression alone is many times worse.
        assert!(
            plain_err > 5.0 * prior_err,
            "without the prior {plain_err}, with {prior_err}"
        );
    }

    #[test]
    fn eq4_matches_the_empirical_covariance_of_simulated_rollouts() {
        let (n, m, horizon) = (3, 2, 8);
        let tr = truth(n, m, horizon, 5);
        let count = 20000;
        // All rollouts start at the same point, so Ω_0 = 0.
        let (s, _) = simulate(&tr, count, 0.0, 6);
        let model = Tvlg {
            state_dim: n,
            action_dim: m,
            steps: tr.steps.clone(),
            fit: FitOptions::default(),
            controller: None,
            state_layout: None,
        };
        let cov_a = Matrix::from_diagonal(&tr.action_std.map(|x| x * x));
        let omegas = model.propagate_covariance(&tr.gain, &cov_a, &Matrix::zeros(n, n));
        for (t, omega) in omegas.iter().enumerate().skip(1) {
            let pts = Matrix::from_fn(count, n, |i, j| s[(i * (horizon + 1) + t) * n + j]);
            let (_, emp) = super::super::gmm::weighted_moments(
                &pts,
                &vec![1.0 / count as f64; count],
                0.0,
                1.0,
            );
            assert!(
                rel_err(&emp, omega) < 0.05,
                "Ω_{t}: {omega} vs empirical {emp}"
            );
        }
    }

    #[test]
    fn saved_model_loads_back_identical_and_bad_files_name_the_field() {
        let (n, m, horizon) = (3, 2, 4);
        let tr = truth(n, m, horizon, 7);
        let (s, a) = simulate(&tr, 30, 1.0, 8);
        let data = Trajectories::new(30, horizon, n, m, &s, &a).unwrap();
        let model = Tvlg::fit(&data, &FitOptions::default()).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.json");
        model.save(&path).unwrap();
        assert_eq!(Tvlg::load(&path).unwrap(), model);
        let mut bad = model.clone();
        bad.steps[2].b = Matrix::zeros(n, m + 1);
        std::fs::write(&path, serde_json::to_string(&bad).unwrap()).unwrap();
        let e = Tvlg::load(&path).unwrap_err().to_string();
        assert!(e.contains("steps[2].b") && e.contains("model.json"), "{e}");
        std::fs::write(&path, "{ not json").unwrap();
        let e = Tvlg::load(&path).unwrap_err().to_string();
        assert!(e.contains("line 1"), "{e}");
    }

    #[test]
    fn a_model_file_with_bad_numbers_or_a_bad_controller_names_the_field() {
        let (n, m, horizon) = (3, 2, 4);
        let tr = truth(n, m, horizon, 7);
        let (s, a) = simulate(&tr, 30, 1.0, 8);
        let data = Trajectories::new(30, horizon, n, m, &s, &a).unwrap();
        let mut model = Tvlg::fit(&data, &FitOptions::default()).unwrap();
        model.controller =
            Some(FittedController::fit(&data, horizon, &FitOptions::default()).unwrap());
        assert_eq!(model.validate(), Ok(()));
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("model.json");
        type Corruption = fn(&mut Tvlg);
        let cases: [(&str, Corruption); 6] = [
            ("steps[1].sigma", |t| t.steps[1].sigma[(0, 0)] = -1.0),
            ("steps[0].sigma", |t| t.steps[0].sigma[(0, 1)] += 1.0),
            ("steps[2].a", |t| t.steps[2].a[(1, 1)] = f64::INFINITY),
            ("field `controller`", |t| {
                t.controller.as_mut().unwrap().biases.pop();
            }),
            ("controller.gains[0]", |t| {
                t.controller.as_mut().unwrap().gains[0] = Matrix::zeros(2, 2)
            }),
            ("controller.covariances[3]", |t| {
                t.controller.as_mut().unwrap().covariances[3][(1, 1)] = -0.5
            }),
        ];
        for (field, corrupt) in cases {
            let mut bad = model.clone();
            corrupt(&mut bad);
            // serde_json writes non-finite numbers as null, which the reader refuses by itself;
            // check `validate` directly for those and the file path for the rest.
            let e = bad.validate().unwrap_err();
            assert!(e.contains(field), "{field}: {e}");
            if bad.steps.iter().all(|s| s.a.iter().all(|v| v.is_finite())) {
                std::fs::write(&path, serde_json::to_string(&bad).unwrap()).unwrap();
                let e = Tvlg::load(&path).unwrap_err().to_string();
                assert!(
                    e.contains(field) && e.contains("model.json"),
                    "{field}: {e}"
                );
            }
        }
    }

    #[test]
    fn fit_is_deterministic_given_the_seed() {
        let (n, m, horizon) = (4, 2, 20);
        let tr = truth(n, m, horizon, 9);
        let (s, a) = simulate(&tr, 10, 1.0, 10);
        let data = Trajectories::new(10, horizon, n, m, &s, &a).unwrap();
        let a1 = Tvlg::fit(&data, &FitOptions::default()).unwrap();
        let a2 = Tvlg::fit(&data, &FitOptions::default()).unwrap();
        assert_eq!(a1, a2);
    }

    #[test]
    fn wrong_array_lengths_are_reported() {
        let e = Trajectories::new(2, 3, 2, 1, &[0.0; 10], &[0.0; 6]).unwrap_err();
        assert!(
            e.to_string().contains("expected n·(T+1)·state_dim = 16"),
            "{e}"
        );
    }

    /// The fitted controller's `S_t` should bound the action error on rollouts it was not
    /// fitted from, as the model's `Σ_t` does (`held_out_noise`): with 20 rollouts of a
    /// 6-state, 2-action linear-Gaussian policy, the in-sample `S_t` (even with the
    /// degrees-of-freedom factor) is short of the fresh error by the estimation error of
    /// `K_t, k_t`. The held-out `S_t` closes most of that gap, not all of it (fresh error
    /// 1.12 × its width against 1.37 × the in-sample one), and is never narrower.
    #[test]
    fn fitted_controller_held_out_noise_closes_most_of_the_gap_to_the_fresh_action_error() {
        let (n, m, horizon) = (6, 2, 40);
        let tr = truth(n, m, horizon, 31);
        let (s, a) = simulate(&tr, 20, 1.0, 32);
        let data = Trajectories::new(20, horizon, n, m, &s, &a).unwrap();
        let held_out = FittedController::fit(&data, horizon, &FitOptions::default()).unwrap();
        let in_sample = FittedController::fit(
            &data,
            horizon,
            &FitOptions {
                held_out_noise: false,
                ..FitOptions::default()
            },
        )
        .unwrap();
        let fresh_count = 2000;
        let (fs, fa) = simulate(&tr, fresh_count, 1.0, 33);
        // The fresh mean squared action error over S_t's diagonal, both summed over the steps
        // and actions.
        let ratio = |c: &FittedController| -> f64 {
            let (mut total, mut width) = (0.0, 0.0);
            for t in 0..horizon {
                for j in 0..m {
                    let mut sq = 0.0;
                    for r in 0..fresh_count {
                        let x = Vector::from_fn(n, |i, _| fs[(r * (horizon + 1) + t) * n + i]);
                        let pred = (&c.gains[t] * &x + &c.biases[t])[j];
                        sq += (fa[(r * horizon + t) * m + j] - pred).powi(2);
                    }
                    total += sq / fresh_count as f64;
                    width += c.covariances[t][(j, j)];
                }
            }
            total / width
        };
        let (old, new) = (ratio(&in_sample), ratio(&held_out));
        // Measured: 1.37 and 1.12. The held-out S_t is still a little short, as the model's Σ_t
        // is with a prior: the pooled prior has seen the held-out point (the model-fit test).
        assert!(old > 1.25, "in-sample S_t was expected short: {old}");
        assert!(
            new < 1.15 && new < old - 0.2,
            "held-out {new}, in-sample {old}"
        );
        for t in 0..horizon {
            let gap = (&held_out.covariances[t] - &in_sample.covariances[t])
                .symmetric_eigenvalues()
                .min();
            assert!(
                gap >= -1e-12,
                "step {t}: the held-out S_t is not wider ({gap})"
            );
        }
    }
}
