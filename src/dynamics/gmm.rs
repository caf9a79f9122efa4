//! The Gaussian mixture model behind the TVLG dynamics prior of Guided Policy Search
//! (Levine & Abbeel 2014; `cbfinn/gps: python/gps/utility/gmm.py` and
//! `dynamics_prior_gmm.py`, summarised in `reference/algorithms.md` §3).
//!
//! The GMM is fitted by EM to all `(x_t, u_t, x_{t+1})` triples of all rollouts, pooled over
//! time. Queried at one time step's triples it returns a normal-inverse-Wishart prior
//! `(μ₀, Φ, m, n₀)` for that step's joint Gaussian, which is what lets a per-step linear
//! regression from fewer rollouts than state dimensions be well-posed.
//!
//! EM follows GPS's `GMM.update` step for step:
//! - a random hard initial assignment (seeded, so the fit is deterministic): every point goes to
//!   the nearest of K random anchor points, and each cluster starts at its members' mean and
//!   covariance `+ 2e-6·I`. This is the one deliberate difference from GPS, which draws every
//!   label uniformly and scales the scatter by `1/K`: that starts all clusters at the global
//!   mean (a saddle of the likelihood) with covariances `|cluster|/K` times too wide, and GPS's
//!   relative stop rule then fires before the clusters separate (`em_separates_…` fails that way);
//! - E-step in log space; the log-likelihood `Σ_i log Σ_k π_k N(y_i | μ_k, Σ_k)`;
//! - stop when the log-likelihood drops or changes by less than `1e-5` relative;
//! - M-step with per-cluster weights normalised over the points, clusters of mass `< 1e-4/K`
//!   "rebooted" with uniform weights `1/P`, covariances symmetrised plus `1e-6·I`;
//! - an optional warm start from a previous fit with the same `K`.
//!
//! Speed: an EM iteration is one pass over the points in fixed blocks of `EM_BLOCK` points.
//! A block's features `[ỹ_i ỹ_j (i ≤ j), ỹ]` (the points shifted by their mean, stored point
//! by point) are built once in cache and serve both halves of the iteration:
//! - the E-step's Mahalanobis distances to all K clusters are one product of the features with
//!   the clusters' weights (from one Cholesky factorisation per cluster), computed by faer's
//!   matrix product (`linalg::matmul_into`; fused multiply-adds where the CPU has FMA). On an
//!   AVX2 + FMA machine its results are bit-identical to those of the register-tiled kernel of
//!   `simd` (6 points × 8 clusters), and it is faster; `marvel bench tvlg` compares the two;
//! - the M-step's weighted moments `Σ_i r_ik [q(ỹ_i), ỹ_i]` take each point only into the
//!   clusters it has a responsibility of at least `RESP_FLOOR` = 1e-14 for (on Hopper 3 of 20
//!   on average). This is the one approximation of the EM: the sums it leaves out weigh less
//!   than `P · 1e-14` points per cluster, and on Hopper the fit takes the same 69 iterations to
//!   the same log-likelihood (to 8 digits) as with the dense sums.
//!
//! Blocks run in parallel with rayon and their sums are added in block order, so the fit is
//! bit-identical for any thread count. Tried and dropped for speed (Hopper, 50 × 500): fitting
//! the mixture on a subsample of 10 000 triples (GPS caps its data at 20 rollouts), which costs
//! 0.5 nats per point of likelihood on all triples and takes no fewer iterations (49–100
//! instead of 38–69); an initial assignment by time-step chunks (71 iterations instead of 69).

use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use crate::linalg::{self, Matrix, Vector};

/// Added to every initial cluster covariance (GPS).
const INIT_COV_REG: f64 = 2e-6;
/// Added to every M-step cluster covariance (GPS).
const MSTEP_COV_REG: f64 = 1e-6;
/// Relative log-likelihood change below which EM stops (GPS).
const EM_TOLERANCE: f64 = 1e-5;
/// Clusters whose mass falls below `REBOOT_MASS / K` get uniform weights (GPS).
const REBOOT_MASS: f64 = 1e-4;

/// A Gaussian mixture over `D`-dimensional points.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Gmm {
    /// Mixing weights `π_k` (sum to 1).
    pub mass: Vec<f64>,
    /// Cluster means `μ_k` (D).
    pub means: Vec<Vector>,
    /// Cluster covariances `Σ_k` (D × D, SPD).
    pub covariances: Vec<Matrix>,
    /// How many points the mixture was fitted to (GPS's `N`, which sets the prior's strength).
    pub num_points: usize,
    /// EM iterations that ran in the last fit.
    pub iterations: usize,
    /// Log-likelihood of the data at the last E-step.
    pub log_likelihood: f64,
}

/// The normal-inverse-Wishart prior `(μ₀, Φ, m, n₀)` for one joint Gaussian.
#[derive(Debug, Clone, PartialEq)]
pub struct NiwPrior {
    pub mu0: Vector,
    /// The prior scatter matrix (already multiplied by `m`, as GPS's `eval` does).
    pub phi: Matrix,
    pub m: f64,
    pub n0: f64,
}

/// One cluster's Gaussian in the form the E-step needs: its inverse Cholesky factor and
/// log-normaliser.
struct Whitener {
    mean: Vector,
    /// `L⁻¹` with `Σ = L Lᵀ` (lower triangular).
    l_inv: Matrix,
    /// `−½ (D log 2π + log det Σ)`.
    log_norm: f64,
}

impl Whitener {
    fn new(mean: &Vector, cov: &Matrix) -> Whitener {
        let d = mean.len();
        let l = cholesky_with_jitter(cov);
        let log_det: f64 = 2.0 * (0..d).map(|i| l[(i, i)].ln()).sum::<f64>();
        let l_inv = l
            .solve_lower_triangular(&Matrix::identity(d, d))
            .unwrap_or_else(|| Matrix::identity(d, d));
        Whitener {
            mean: mean.clone(),
            l_inv,
            log_norm: -0.5 * (d as f64 * (2.0 * std::f64::consts::PI).ln() + log_det),
        }
    }

    /// `log N(y_i | μ, Σ)` for every row `y_i` of `points` (P × D), written into `out`.
    fn log_density(&self, points: &Matrix, out: &mut [f64]) {
        let centered = center_rows(points, &self.mean);
        // Y = (X − 1μᵀ) L⁻ᵀ: row i is L⁻¹(y_i − μ).
        let whitened = centered * self.l_inv.transpose();
        let (p, d) = whitened.shape();
        out.iter_mut().for_each(|o| *o = 0.0);
        for j in 0..d {
            let col = whitened.column(j);
            for i in 0..p {
                out[i] += col[i] * col[i];
            }
        }
        for o in out.iter_mut() {
            *o = self.log_norm - 0.5 * *o;
        }
    }
}

/// `X − 1 μᵀ`.
fn center_rows(points: &Matrix, mean: &Vector) -> Matrix {
    let mut c = points.clone();
    for (j, mut col) in c.column_iter_mut().enumerate() {
        col.add_scalar_mut(-mean[j]);
    }
    c
}

/// The lower Cholesky factor of `cov`, adding `10^k · 1e-9 · I` jitter (k = 0, 1, …) if the
/// matrix is not numerically positive definite. GPS would raise; a fit must not die on a
/// nearly degenerate dimension (e.g. a coordinate that is constant in every rollout).
pub(crate) fn cholesky_with_jitter(cov: &Matrix) -> Matrix {
    let d = cov.nrows();
    if let Some(c) = nalgebra::Cholesky::new(cov.clone()) {
        return c.l();
    }
    let scale = (0..d)
        .map(|i| cov[(i, i)].abs())
        .fold(0.0, f64::max)
        .max(1.0);
    let mut jitter = 1e-12 * scale;
    loop {
        let m = cov + Matrix::identity(d, d) * jitter;
        if let Some(c) = nalgebra::Cholesky::new(m) {
            return c.l();
        }
        jitter *= 10.0;
        if !jitter.is_finite() || jitter > 1e12 * scale {
            return Matrix::identity(d, d) * scale.sqrt();
        }
    }
}

/// Every point's nearest of K seeded random anchor points, distances measured in per-dimension
/// standard units (the random hard initial assignment of the module docs).
fn anchor_labels(points: &Matrix, k: usize, seed: u64) -> Vec<usize> {
    let (p, d) = points.shape();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let scale: Vec<f64> = (0..d)
        .map(|j| {
            let col = points.column(j);
            let mean = col.mean();
            let var = col.iter().map(|v| (v - mean) * (v - mean)).sum::<f64>() / p.max(1) as f64;
            if var > 0.0 {
                1.0 / var.sqrt()
            } else {
                0.0
            }
        })
        .collect();
    let anchors: Vec<usize> = (0..k).map(|_| rng.gen_range(0..p.max(1))).collect();
    (0..p)
        .map(|i| {
            let dist = |a: usize| -> f64 {
                (0..d)
                    .map(|j| ((points[(i, j)] - points[(a, j)]) * scale[j]).powi(2))
                    .sum()
            };
            let mut best = (0, f64::INFINITY);
            for (kk, &a) in anchors.iter().enumerate() {
                let dk = dist(a);
                // The first of equally near anchors, as `min_by` would pick.
                if dk < best.1 {
                    best = (kk, dk);
                }
            }
            best.0
        })
        .collect()
}

/// `log Σ_i exp(v_i)`, stable.
fn log_sum_exp(v: &[f64]) -> f64 {
    let max = v.iter().copied().fold(f64::NEG_INFINITY, f64::max);
    if !max.is_finite() {
        return max;
    }
    max + v.iter().map(|x| (x - max).exp()).sum::<f64>().ln()
}

impl Gmm {
    /// Fits a `k`-cluster mixture to the rows of `points` (P × D) by EM with at most
    /// `max_iterations` iterations. `warm` (a previous fit with the same `k` and dimension) is
    /// used as the starting point instead of a random assignment.
    pub fn fit(
        points: &Matrix,
        k: usize,
        max_iterations: usize,
        seed: u64,
        warm: Option<&Gmm>,
    ) -> Gmm {
        Gmm::fit_with_posterior(points, k, max_iterations, seed, warm).0
    }

    /// [`Gmm::fit`], also returning every point's posterior responsibilities (P × K) under the
    /// returned parameters (what [`PreparedGmm::niw_prior`] would compute for those points).
    pub fn fit_with_posterior(
        points: &Matrix,
        k: usize,
        max_iterations: usize,
        seed: u64,
        warm: Option<&Gmm>,
    ) -> (Gmm, Matrix) {
        let (p, d) = points.shape();
        let k = k.max(1);
        let mut gmm = match warm {
            Some(w) if w.mass.len() == k && w.means.first().is_some_and(|m| m.len() == d) => {
                let mut g = w.clone();
                g.num_points = p;
                g
            }
            _ => Gmm::random_init(points, k, seed),
        };
        gmm.iterations = 0;
        let data = ShiftedPoints::new(points);
        let mut prev_ll = f64::NEG_INFINITY;
        let mut last: Option<EmPass> = None;
        // The uniform-weight moments a rebooted cluster gets (computed when first needed).
        let mut global: Option<(Vector, Matrix)> = None;
        for _ in 0..max_iterations {
            gmm.iterations += 1;
            let pass = gmm.em_pass(&data, true);
            let ll = pass.log_likelihood;
            gmm.log_likelihood = ll;
            // GPS's rule: stop when the log-likelihood drops or changes by less than 1e-5
            // relative. The parameters stay those the pass evaluated.
            if ll < prev_ll || (ll - prev_ll).abs() < EM_TOLERANCE * prev_ll.abs() {
                last = Some(pass);
                break;
            }
            prev_ll = ll;
            gmm.m_step(&pass, &data, &mut global);
        }
        let pass = match last {
            Some(pass) => pass,
            None => {
                let pass = gmm.em_pass(&data, false);
                gmm.log_likelihood = pass.log_likelihood;
                pass
            }
        };
        (gmm, pass.posterior(p, k))
    }

    /// One E-step over all points, with the sums the M-step needs when `with_moments`.
    fn em_pass(&self, data: &ShiftedPoints, with_moments: bool) -> EmPass {
        let params = self.e_step_params(&data.shift);
        let blocks: Vec<BlockSums> = (0..data.blocks())
            .into_par_iter()
            .map_init(Vec::new, |buf, b| {
                data.block_features_into(b, buf);
                block_pass(&params, buf, data.feature_dim(), with_moments)
            })
            .collect();
        // Reductions in block order: the same sums whatever the thread count.
        let k = self.mass.len();
        let mut log_likelihood = 0.0;
        let mut resp_mass = vec![0.0; k];
        let mut moments = with_moments.then(|| Matrix::zeros(data.feature_dim(), k));
        for blk in &blocks {
            log_likelihood += blk.log_likelihood;
            for (acc, v) in resp_mass.iter_mut().zip(&blk.resp_mass) {
                *acc += v;
            }
            if let (Some(m), Some(bm)) = (moments.as_mut(), blk.moments.as_ref()) {
                *m += bm;
            }
        }
        EmPass {
            log_likelihood,
            resp_mass,
            moments,
            blocks,
        }
    }

    /// The M-step from one pass's sums: with the shifted points `ỹ` and the responsibilities
    /// `r_ik`, `N_k = Σ_i r_ik`, `m_k = Σ_i r_ik ỹ_i / N_k`, `E_k[ỹỹᵀ] = Σ_i r_ik q(ỹ_i) / N_k`;
    /// then `π_k = N_k / P`, `μ_k = m_k + shift` and `Σ_k = E_k[ỹỹᵀ] − m_k m_kᵀ + 1e-6·I`.
    /// (The shift keeps that difference well conditioned; its error is far below the
    /// regulariser.) A cluster of mass below `1e-4/K` is "rebooted" with uniform weights `1/P`,
    /// i.e. the moments of all points.
    fn m_step(
        &mut self,
        pass: &EmPass,
        data: &ShiftedPoints,
        global: &mut Option<(Vector, Matrix)>,
    ) {
        let Some(moments) = pass.moments.as_ref() else {
            return;
        };
        let (p, d) = data.shifted.shape();
        let k = self.mass.len();
        let s = d * (d + 1) / 2;
        let total: f64 = pass.resp_mass.iter().sum();
        let reboot = REBOOT_MASS / k as f64;
        for kk in 0..k {
            let nk = pass.resp_mass[kk];
            self.mass[kk] = if total > 0.0 { nk / total } else { 0.0 };
            if self.mass[kk] < reboot || nk <= 0.0 {
                let (mu, sigma) = global.get_or_insert_with(|| {
                    let (mu, sigma) =
                        weighted_moments(&data.shifted, &vec![1.0 / p as f64; p], 0.0, 1.0);
                    (mu + &data.shift, sigma)
                });
                self.means[kk] = mu.clone();
                let mut sigma = sigma.clone();
                for i in 0..d {
                    sigma[(i, i)] += MSTEP_COV_REG;
                }
                self.covariances[kk] = sigma;
                continue;
            }
            let m = Vector::from_fn(d, |j, _| moments[(s + j, kk)] / nk);
            let mut sigma = Matrix::zeros(d, d);
            let mut idx = 0;
            for i in 0..d {
                for j in i..d {
                    let v = moments[(idx, kk)] / nk - m[i] * m[j];
                    sigma[(i, j)] = v;
                    sigma[(j, i)] = v;
                    idx += 1;
                }
            }
            for i in 0..d {
                sigma[(i, i)] += MSTEP_COV_REG;
            }
            self.means[kk] = &m + &data.shift;
            self.covariances[kk] = sigma;
        }
    }

    /// Every cluster's E-step constants for points shifted by `shift`: with
    /// `Λ = Σ⁻¹ = L⁻ᵀL⁻¹` (one Cholesky factorisation per cluster) and `μ̃ = μ − shift`,
    /// `(ỹ − μ̃)ᵀ Λ (ỹ − μ̃) = q(ỹ)·w(Λ) − 2 ỹᵀ Λ μ̃ + μ̃ᵀ Λ μ̃`, where `q(ỹ)` are the products
    /// `ỹ_i ỹ_j` (i ≤ j) and `w(Λ)` the matching entries of `Λ` (off-diagonal ones doubled).
    fn e_step_params(&self, shift: &Vector) -> EStepParams {
        let d = shift.len();
        let k = self.mass.len();
        let s = d * (d + 1) / 2;
        let mut weights = Matrix::zeros(k, s + d);
        let mut offset = Vec::with_capacity(k);
        let mut base = Vec::with_capacity(k);
        for kk in 0..k {
            let l = cholesky_with_jitter(&self.covariances[kk]);
            let log_det: f64 = 2.0 * (0..d).map(|i| l[(i, i)].ln()).sum::<f64>();
            let l_inv = l
                .solve_lower_triangular(&Matrix::identity(d, d))
                .unwrap_or_else(|| Matrix::identity(d, d));
            let lambda = l_inv.tr_mul(&l_inv);
            let mu = &self.means[kk] - shift;
            let b = &lambda * &mu;
            let mut col = weights.row_mut(kk);
            let mut idx = 0;
            for i in 0..d {
                for j in i..d {
                    col[idx] = if i == j {
                        lambda[(i, i)]
                    } else {
                        2.0 * lambda[(i, j)]
                    };
                    idx += 1;
                }
            }
            for i in 0..d {
                col[s + i] = -2.0 * b[i];
            }
            offset.push(mu.dot(&b));
            let log_norm = -0.5 * (d as f64 * (2.0 * std::f64::consts::PI).ln() + log_det);
            base.push(self.mass[kk].ln() + log_norm);
        }
        EStepParams {
            weights,
            offset,
            base,
        }
    }

    /// The random hard initial assignment (see the module docs).
    fn random_init(points: &Matrix, k: usize, seed: u64) -> Gmm {
        Gmm::from_labels(points, k, &anchor_labels(points, k, seed))
    }

    /// The mixture that starts EM from a hard assignment (labels `< K`): cluster `k` gets its
    /// members' mean and covariance `+ 2e-6·I`, and mass `1/K`.
    fn from_labels(points: &Matrix, k: usize, labels: &[usize]) -> Gmm {
        let p = points.nrows();
        let mut means = Vec::with_capacity(k);
        let mut covariances = Vec::with_capacity(k);
        let mut members: Vec<Vec<usize>> = vec![Vec::new(); k];
        for (i, &l) in labels.iter().enumerate() {
            members[l].push(i);
        }
        for rows in &members {
            if rows.is_empty() {
                // An empty cluster (possible with tiny P): start it at the global moments.
                let (mu, sigma) =
                    weighted_moments(points, &vec![1.0 / p as f64; p], INIT_COV_REG, 1.0);
                means.push(mu);
                covariances.push(sigma);
                continue;
            }
            // The members' own covariance. (GPS writes `(1/K)·scatter`, which is `|cluster|/K`
            // times that: for 25 000 points and 20 clusters, ~60× too wide, and EM then stalls
            // under the relative stop rule before the clusters separate.)
            let own = points.select_rows(rows.iter());
            let w = vec![1.0 / rows.len() as f64; rows.len()];
            let (mu, sigma) = weighted_moments(&own, &w, INIT_COV_REG, 1.0);
            means.push(mu);
            covariances.push(sigma);
        }
        Gmm {
            mass: vec![1.0 / k as f64; k],
            means,
            covariances,
            num_points: p,
            iterations: 0,
            log_likelihood: f64::NEG_INFINITY,
        }
    }

    /// `log π_k + log N(y_i | μ_k, Σ_k)` into `log_obs` (P × K), by whitening each cluster (the
    /// reference the fast E-step is tested against).
    #[cfg(test)]
    fn e_step(&self, points: &Matrix, log_obs: &mut Matrix) {
        self.prepare().e_step(points, log_obs);
    }

    /// The per-cluster factorisations, for repeated queries (one per TVLG step).
    pub fn prepare(&self) -> PreparedGmm<'_> {
        PreparedGmm {
            gmm: self,
            whiteners: self
                .means
                .iter()
                .zip(&self.covariances)
                .map(|(m, c)| Whitener::new(m, c))
                .collect(),
        }
    }

    /// GPS's NIW prior for the query points (see [`PreparedGmm::niw_prior`]).
    pub fn niw_prior(&self, query: &Matrix, strength: f64) -> NiwPrior {
        self.prepare().niw_prior(query, strength)
    }
}

/// A [`Gmm`] with its clusters factorised once.
pub struct PreparedGmm<'a> {
    gmm: &'a Gmm,
    whiteners: Vec<Whitener>,
}

impl PreparedGmm<'_> {
    /// `log π_k + log N(y_i | μ_k, Σ_k)` into `log_obs` (P × K).
    fn e_step(&self, points: &Matrix, log_obs: &mut Matrix) {
        let p = points.nrows();
        let mut out = vec![0.0; p];
        for (kk, wh) in self.whiteners.iter().enumerate() {
            wh.log_density(points, &mut out);
            let lm = self.gmm.mass[kk].ln();
            for (i, o) in out.iter().enumerate() {
                log_obs[(i, kk)] = o + lm;
            }
        }
    }

    /// The mean posterior responsibility of each cluster over the query points.
    pub fn cluster_weights(&self, query: &Matrix) -> Vec<f64> {
        let (q, k) = (query.nrows(), self.gmm.mass.len());
        if q == 0 {
            return self.gmm.mass.clone();
        }
        let mut log_obs = Matrix::zeros(q, k);
        self.e_step(query, &mut log_obs);
        let mut row = vec![0.0; k];
        let mut log_w = Matrix::zeros(q, k);
        for i in 0..q {
            for (kk, r) in row.iter_mut().enumerate() {
                *r = log_obs[(i, kk)];
            }
            let lse = log_sum_exp(&row);
            for kk in 0..k {
                log_w[(i, kk)] = log_obs[(i, kk)] - lse;
            }
        }
        (0..k)
            .map(|kk| (log_sum_exp(log_w.column(kk).as_slice()) - (q as f64).ln()).exp())
            .collect()
    }

    /// GPS's `GMM.inference` followed by `DynamicsPriorGMM.eval`: the NIW prior for the joint
    /// Gaussian of the query points. `μ₀ = Σ w_k μ_k`, `Φ = Σ w_k (Σ_k + (μ_k − μ₀)(μ_k − μ₀)ᵀ)`,
    /// `m = 1`, `n₀ = (P − 2 − D)/P`, both times `strength`, and `Φ ← m·Φ`.
    pub fn niw_prior(&self, query: &Matrix, strength: f64) -> NiwPrior {
        self.gmm
            .niw_prior_from_weights(&self.cluster_weights(query), strength)
    }
}

impl Gmm {
    /// The NIW prior for given cluster weights `w_k` (the mean responsibilities of the query
    /// points), as in [`PreparedGmm::niw_prior`].
    pub fn niw_prior_from_weights(&self, w: &[f64], strength: f64) -> NiwPrior {
        let d = self.means[0].len();
        let mut mu0 = Vector::zeros(d);
        for (wk, mk) in w.iter().zip(&self.means) {
            mu0.axpy(*wk, mk, 1.0);
        }
        let mut phi = Matrix::zeros(d, d);
        for ((wk, mk), sk) in w.iter().zip(&self.means).zip(&self.covariances) {
            let diff = mk - &mu0;
            phi += sk * *wk;
            phi.ger(*wk, &diff, &diff, 1.0);
        }
        let n = self.num_points.max(1) as f64;
        let m = strength;
        let n0 = strength * (n - 2.0 - d as f64) / n;
        NiwPrior {
            mu0,
            phi: phi * m,
            m,
            n0,
        }
    }
}

/// Points per block of an EM pass. Fixed (not derived from the thread count), so every sum is
/// taken in the same order whatever the number of threads; small enough that a block's
/// features (`EM_BLOCK × (S + D)`, 700 kB for Hopper's D = 25) stay in the cache between the
/// E-step and the M-step products.
const EM_BLOCK: usize = 256;

/// `exp(x)`, flushed to 0 below `e^−708` (where `exp` would leave the fast path for the
/// subnormal range; a responsibility that small changes no sum).
fn exp_or_zero(x: f64) -> f64 {
    if x < -708.0 {
        0.0
    } else {
        x.exp()
    }
}

/// The points minus their mean (column-major P × D), for the EM passes.
struct ShiftedPoints {
    shift: Vector,
    shifted: Matrix,
    /// The same points stored point by point (`rows[i·D + j]`), for building features.
    rows: Vec<f64>,
}

impl ShiftedPoints {
    fn new(points: &Matrix) -> ShiftedPoints {
        let d = points.ncols();
        let shift = Vector::from_fn(d, |j, _| points.column(j).mean());
        let shifted = center_rows(points, &shift);
        let rows = shifted.transpose().as_slice().to_vec();
        ShiftedPoints {
            shift,
            shifted,
            rows,
        }
    }

    fn blocks(&self) -> usize {
        self.shifted.nrows().div_ceil(EM_BLOCK)
    }

    /// `S + D`: the quadratic features and the coordinates.
    fn feature_dim(&self) -> usize {
        let d = self.shifted.ncols();
        d * (d + 1) / 2 + d
    }

    /// Block `b`'s features, one column per point: `[ỹ_i ỹ_j (i ≤ j), ỹ_1 … ỹ_D]`.
    #[cfg(test)]
    fn block_features(&self, b: usize) -> Matrix {
        let mut f = Vec::new();
        self.block_features_into(b, &mut f);
        let fd = self.feature_dim();
        Matrix::from_vec(fd, f.len() / fd, f)
    }

    /// [`ShiftedPoints::block_features`] into a reused buffer (every element is overwritten,
    /// so a buffer of the right length is not cleared first).
    fn block_features_into(&self, b: usize, out: &mut Vec<f64>) {
        let d = self.shifted.ncols();
        let start = b * EM_BLOCK;
        let len = EM_BLOCK.min(self.shifted.nrows() - start);
        let fd = self.feature_dim();
        out.resize(fd * len, 0.0);
        let rows = &self.rows[start * d..(start + len) * d];
        for (y, col) in rows.chunks_exact(d).zip(out.chunks_exact_mut(fd)) {
            simd::point_features(y, col);
        }
    }
}

/// The per-cluster E-step constants (see [`Gmm::e_step_params`]).
struct EStepParams {
    /// `[w(Λ_k); −2 Λ_k μ̃_k]` as row k (K × (S + D)).
    weights: Matrix,
    /// `μ̃_kᵀ Λ_k μ̃_k`.
    offset: Vec<f64>,
    /// `log π_k − ½ (D log 2π + log det Σ_k)`.
    base: Vec<f64>,
}

/// `log π_k + log N(y_i | μ_k, Σ_k)` for a block's points (K × B, one column per point): one
/// product ([`e_step_product`]).
fn block_log_obs(params: &EStepParams, features: &[f64], fd: usize) -> Matrix {
    let k = params.weights.nrows();
    let len = features.len() / fd;
    let mut lo = Matrix::zeros(k, len);
    e_step_product(&params.weights, features, fd, lo.as_mut_slice());
    for mut col in lo.column_iter_mut() {
        for ((v, c), base) in col.iter_mut().zip(&params.offset).zip(&params.base) {
            *v = base - 0.5 * (*v + c).max(0.0);
        }
    }
    lo
}

/// The E-step's product `out = W F` (K × B, column-major) of the clusters' weights `W`
/// (K × (S + D)) with a block's features `F` ((S + D) × B, one column per point), by faer's
/// matrix product.
pub(crate) fn e_step_product(weights: &Matrix, features: &[f64], fd: usize, out: &mut [f64]) {
    linalg::matmul_into(weights, features, features.len() / fd, out);
}

/// [`e_step_product`] by the register-tiled kernel of [`simd::log_obs`].
pub(crate) fn e_step_product_tiled(weights: &Matrix, features: &[f64], fd: usize, out: &mut [f64]) {
    simd::log_obs(weights.as_slice(), weights.nrows(), features, fd, out);
}

/// Responsibilities below this are left out of the M-step sums (the E-step and the
/// log-likelihood use all of them). A cluster's `N_k` and moments miss at most `P · 1e-14` of
/// weight (2.5e-10 points for Hopper's 25 000), and a point whose responsibility is that small
/// lies far out in the cluster's tail, where its weight times its Mahalanobis distance is
/// smaller still; in exchange a point feeds only the clusters it is near (Hopper: 3.0 of 20 on
/// average) instead of all K.
const RESP_FLOOR: f64 = 1e-14;

/// One block's share of an EM pass.
struct BlockSums {
    log_likelihood: f64,
    /// Posterior responsibilities (K × B, one column per point).
    resp: Matrix,
    /// `Σ_i r_ik`.
    resp_mass: Vec<f64>,
    /// `Σ_i r_ik [q(ỹ_i), ỹ_i]` as column k ((S + D) × K), over the `r_ik ≥ RESP_FLOOR`.
    moments: Option<Matrix>,
}

/// The E-step of one block (responsibilities in log space, normalised per point), and the
/// M-step's weighted feature sums, each point added to the clusters it has a responsibility
/// of at least [`RESP_FLOOR`] for.
fn block_pass(params: &EStepParams, features: &[f64], fd: usize, with_moments: bool) -> BlockSums {
    let mut resp = block_log_obs(params, features, fd);
    let k = resp.nrows();
    let mut log_likelihood = 0.0;
    let mut resp_mass = vec![0.0; k];
    // Per cluster, the block's points (index, responsibility) that feed its M-step sums.
    let mut members: Vec<Vec<(usize, f64)>> = vec![Vec::new(); if with_moments { k } else { 0 }];
    for (i, col) in resp.as_mut_slice().chunks_exact_mut(k).enumerate() {
        let max = col.iter().copied().fold(f64::NEG_INFINITY, f64::max);
        let mut sum = 0.0;
        for v in col.iter_mut() {
            *v = exp_or_zero(*v - max);
            sum += *v;
        }
        log_likelihood += max + sum.ln();
        let inv = 1.0 / sum;
        for (v, rm) in col.iter_mut().zip(resp_mass.iter_mut()) {
            *v *= inv;
            *rm += *v;
        }
        if with_moments {
            for (kk, &r) in col.iter().enumerate() {
                if r >= RESP_FLOOR {
                    members[kk].push((i, r));
                }
            }
        }
    }
    let moments = with_moments.then(|| {
        let mut m = Matrix::zeros(fd, k);
        for (list, out) in members.iter().zip(m.as_mut_slice().chunks_exact_mut(fd)) {
            simd::weighted_sum(features, fd, list, out);
        }
        m
    });
    BlockSums {
        log_likelihood,
        resp,
        resp_mass,
        moments,
    }
}

/// The result of one EM pass over all points.
struct EmPass {
    log_likelihood: f64,
    resp_mass: Vec<f64>,
    moments: Option<Matrix>,
    blocks: Vec<BlockSums>,
}

impl EmPass {
    /// The responsibilities of all points (P × K).
    fn posterior(&self, p: usize, k: usize) -> Matrix {
        let mut out = Matrix::zeros(p, k);
        for (b, blk) in self.blocks.iter().enumerate() {
            out.rows_mut(b * EM_BLOCK, blk.resp.ncols())
                .tr_copy_from(&blk.resp);
        }
        out
    }
}

/// Weighted mean `μ = Σ w_i y_i` and covariance `scale·Σ w_i (y_i − μ)(y_i − μ)ᵀ`, symmetrised,
/// plus `reg·I`. The weights are used as given (they sum to 1 in every caller).
pub(crate) fn weighted_moments(
    points: &Matrix,
    w: &[f64],
    reg: f64,
    scale: f64,
) -> (Vector, Matrix) {
    let (p, d) = points.shape();
    let wv = Vector::from_column_slice(w);
    let mu: Vector = points.tr_mul(&wv);
    let mut scaled = center_rows(points, &mu);
    for mut col in scaled.column_iter_mut() {
        for i in 0..p {
            col[i] *= w[i].max(0.0).sqrt();
        }
    }
    let mut sigma = scaled.tr_mul(&scaled) * scale;
    symmetrize(&mut sigma);
    for i in 0..d {
        sigma[(i, i)] += reg;
    }
    (mu, sigma)
}

/// `Σ ← ½(Σ + Σᵀ)`.
pub(crate) fn symmetrize(m: &mut Matrix) {
    let n = m.nrows();
    for i in 0..n {
        for j in (i + 1)..n {
            let v = 0.5 * (m[(i, j)] + m[(j, i)]);
            m[(i, j)] = v;
            m[(j, i)] = v;
        }
    }
}

/// The M-step's inner loops (and the E-step's register-tiled product, the baseline faer's is
/// measured against), compiled twice: for AVX2 (chosen at run time when the CPU has it) and for
/// the baseline target. Both versions do the same operations in the same
/// order element by element (no fused multiply-add, no reassociation), so the results are
/// bit-identical whichever runs; AVX2 only processes four elements per instruction instead of
/// two.
mod simd {
    /// `out = [y_i y_j (i ≤ j), y]`, the features of one point.
    pub(super) fn point_features(y: &[f64], out: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { point_features_avx2(y, out) };
        }
        point_features_body(y, out)
    }

    /// `out += Σ_(i, r) ∈ list r · points[i·fd .. (i+1)·fd]`, summed in list order for every
    /// element.
    pub(super) fn weighted_sum(points: &[f64], fd: usize, list: &[(usize, f64)], out: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") {
            // SAFETY: the CPU supports AVX2 (checked just above).
            return unsafe { weighted_sum_avx2(points, fd, list, out) };
        }
        weighted_sum_body(points, fd, list, out)
    }

    /// `out[i·K + k] = Σ_f features[i·fd + f] · weights[f·K + k]` for every point `i` (the
    /// E-step's product of a block's features with the clusters' weights), the sum over `f`
    /// taken in order. With FMA (chosen at run time) each step is one fused multiply-add, so
    /// the result can differ in the last bits from a machine without; it never depends on the
    /// thread count.
    pub(super) fn log_obs(weights: &[f64], k: usize, features: &[f64], fd: usize, out: &mut [f64]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            // SAFETY: the CPU supports AVX2 and FMA (checked just above).
            return unsafe { log_obs_fma(weights, k, features, fd, out) };
        }
        log_obs_body::<Plain>(weights, k, features, fd, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2,fma")]
    unsafe fn log_obs_fma(weights: &[f64], k: usize, features: &[f64], fd: usize, out: &mut [f64]) {
        log_obs_body::<Fused>(weights, k, features, fd, out)
    }

    /// `a·b + c`, either rounded twice or fused.
    trait MulAdd {
        fn mul_add(a: f64, b: f64, c: f64) -> f64;
    }
    struct Plain;
    impl MulAdd for Plain {
        #[inline(always)]
        fn mul_add(a: f64, b: f64, c: f64) -> f64 {
            a * b + c
        }
    }
    #[cfg(target_arch = "x86_64")]
    struct Fused;
    #[cfg(target_arch = "x86_64")]
    impl MulAdd for Fused {
        #[inline(always)]
        fn mul_add(a: f64, b: f64, c: f64) -> f64 {
            a.mul_add(b, c)
        }
    }

    #[inline(always)]
    fn log_obs_body<M: MulAdd>(
        weights: &[f64],
        k: usize,
        features: &[f64],
        fd: usize,
        out: &mut [f64],
    ) {
        let len = features.len() / fd;
        let mut i = 0;
        while i + 6 <= len {
            log_obs_points::<M, 6>(
                weights,
                k,
                &features[i * fd..(i + 6) * fd],
                fd,
                &mut out[i * k..(i + 6) * k],
            );
            i += 6;
        }
        while i < len {
            log_obs_points::<M, 1>(
                weights,
                k,
                &features[i * fd..(i + 1) * fd],
                fd,
                &mut out[i * k..(i + 1) * k],
            );
            i += 1;
        }
    }

    /// [`log_obs`] for `P` points, clusters in register tiles of 8, then 4, then 1.
    #[inline(always)]
    fn log_obs_points<M: MulAdd, const P: usize>(
        weights: &[f64],
        k: usize,
        features: &[f64],
        fd: usize,
        out: &mut [f64],
    ) {
        let c = log_obs_tile::<M, P, 8>(weights, k, features, fd, out, 0);
        let c = log_obs_tile::<M, P, 4>(weights, k, features, fd, out, c);
        log_obs_tile::<M, P, 1>(weights, k, features, fd, out, c);
    }

    #[inline(always)]
    fn log_obs_tile<M: MulAdd, const P: usize, const KT: usize>(
        weights: &[f64],
        k: usize,
        features: &[f64],
        fd: usize,
        out: &mut [f64],
        from: usize,
    ) -> usize {
        let mut c = from;
        let points: [&[f64]; P] = std::array::from_fn(|p| &features[p * fd..(p + 1) * fd]);
        while c + KT <= k {
            let mut acc = [[0.0; KT]; P];
            for (f, wrow) in weights.chunks_exact(k).enumerate().take(fd) {
                let w: &[f64; KT] = match wrow[c..c + KT].try_into() {
                    Ok(w) => w,
                    Err(_) => unreachable!("a slice of KT elements"),
                };
                for (row, pt) in acc.iter_mut().zip(&points) {
                    let x = pt[f];
                    for (a, wv) in row.iter_mut().zip(w) {
                        *a = M::mul_add(x, *wv, *a);
                    }
                }
            }
            for (p, row) in acc.iter().enumerate() {
                out[p * k + c..p * k + c + KT].copy_from_slice(row);
            }
            c += KT;
        }
        c
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn point_features_avx2(y: &[f64], out: &mut [f64]) {
        point_features_body(y, out)
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx2")]
    unsafe fn weighted_sum_avx2(points: &[f64], fd: usize, list: &[(usize, f64)], out: &mut [f64]) {
        weighted_sum_body(points, fd, list, out)
    }

    #[inline(always)]
    fn point_features_body(y: &[f64], out: &mut [f64]) {
        let d = y.len();
        let (quad, lin) = out.split_at_mut(out.len() - d);
        let mut idx = 0;
        for i in 0..d {
            let yi = y[i];
            let n = d - i;
            for (o, yj) in quad[idx..idx + n].iter_mut().zip(&y[i..]) {
                *o = yi * yj;
            }
            idx += n;
        }
        lin.copy_from_slice(y);
    }

    #[inline(always)]
    fn weighted_sum_body(points: &[f64], fd: usize, list: &[(usize, f64)], out: &mut [f64]) {
        let c = weighted_sum_chunks::<32>(points, fd, list, out, 0);
        let c = weighted_sum_chunks::<8>(points, fd, list, out, c);
        weighted_sum_chunks::<1>(points, fd, list, out, c);
    }

    /// [`weighted_sum`] on the elements `from..` in chunks of `W` held in registers (`W`
    /// independent sums, so the additions need not wait for each other); returns where the
    /// chunks ended.
    #[inline(always)]
    fn weighted_sum_chunks<const W: usize>(
        points: &[f64],
        fd: usize,
        list: &[(usize, f64)],
        out: &mut [f64],
        from: usize,
    ) -> usize {
        let mut c = from;
        while c + W <= fd {
            let mut acc = [0.0; W];
            acc.copy_from_slice(&out[c..c + W]);
            for &(i, r) in list {
                let x = &points[i * fd + c..i * fd + c + W];
                for (a, v) in acc.iter_mut().zip(x) {
                    *a += r * v;
                }
            }
            out[c..c + W].copy_from_slice(&acc);
            c += W;
        }
        c
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand_distr::{Distribution, StandardNormal};

    fn two_blobs(p: usize, seed: u64) -> Matrix {
        let mut rng = ChaCha8Rng::seed_from_u64(seed);
        Matrix::from_fn(p, 2, |i, _| {
            let z: f64 = StandardNormal.sample(&mut rng);
            let offset = if i % 2 == 0 { -5.0 } else { 5.0 };
            offset + 0.5 * z
        })
    }

    #[test]
    fn em_separates_two_well_separated_blobs() {
        let pts = two_blobs(400, 1);
        let g = Gmm::fit(&pts, 2, 100, 7, None);
        let mut centers: Vec<f64> = g.means.iter().map(|m| m[0]).collect();
        centers.sort_by(f64::total_cmp);
        assert!(
            (centers[0] + 5.0).abs() < 0.2 && (centers[1] - 5.0).abs() < 0.2,
            "{centers:?} after {} iterations, ll {}",
            g.iterations,
            g.log_likelihood
        );
        for m in &g.mass {
            assert!((m - 0.5).abs() < 0.05, "{:?}", g.mass);
        }
        for s in &g.covariances {
            assert!((s[(0, 0)] - 0.25).abs() < 0.08, "{s}");
        }
    }

    #[test]
    fn em_is_deterministic_given_the_seed() {
        let pts = two_blobs(300, 2);
        let a = Gmm::fit(&pts, 3, 50, 11, None);
        let b = Gmm::fit(&pts, 3, 50, 11, None);
        assert_eq!(a, b);
    }

    #[test]
    fn em_is_bit_identical_for_any_thread_count() {
        // Several EM blocks, so the parallel passes really split the points.
        let pts = two_blobs(5 * EM_BLOCK + 17, 6);
        let fit_on = |threads: usize| {
            rayon::ThreadPoolBuilder::new()
                .num_threads(threads)
                .build()
                .unwrap()
                .install(|| Gmm::fit_with_posterior(&pts, 4, 30, 3, None))
        };
        let (one, post_one) = fit_on(1);
        for threads in [2, 3] {
            let (g, post) = fit_on(threads);
            assert_eq!(g, one, "{threads} threads");
            assert_eq!(post, post_one, "{threads} threads");
        }
    }

    #[test]
    fn em_log_likelihood_does_not_decrease_over_iterations() {
        let pts = two_blobs(300, 3);
        let mut last = f64::NEG_INFINITY;
        for iters in 1..8 {
            let g = Gmm::fit(&pts, 3, iters, 5, None);
            assert!(
                g.log_likelihood >= last - 1e-9 * last.abs(),
                "{iters}: {} < {last}",
                g.log_likelihood
            );
            last = g.log_likelihood;
        }
    }

    #[test]
    fn feature_e_step_equals_the_whitening_e_step() {
        let mut rng = ChaCha8Rng::seed_from_u64(8);
        // Off-origin data with very different scales per dimension (like a robot's state).
        let pts = Matrix::from_fn(300, 4, |_, j| {
            let z: f64 = StandardNormal.sample(&mut rng);
            [1.25, -3.0, 10.0, 0.0][j] + [1e-3, 0.1, 5.0, 1.0][j] * z
        });
        let g = Gmm::fit(&pts, 3, 5, 2, None);
        let mut a = Matrix::zeros(300, 3);
        g.e_step(&pts, &mut a);
        let data = ShiftedPoints::new(&pts);
        let params = g.e_step_params(&data.shift);
        assert!(data.blocks() > 1, "the test must span several blocks");
        for blk in 0..data.blocks() {
            let f = data.block_features(blk);
            let b = block_log_obs(&params, f.as_slice(), f.nrows());
            for i in 0..b.ncols() {
                for kk in 0..3 {
                    let (x, y) = (a[(blk * EM_BLOCK + i, kk)], b[(kk, i)]);
                    assert!((x - y).abs() <= 1e-7 * (1.0 + x.abs()), "{x} vs {y}");
                }
            }
        }
    }

    #[test]
    fn m_step_sums_over_near_clusters_equal_the_dense_sums() {
        // Overlapping and separated clusters, so some responsibilities are tiny but nonzero.
        let mut rng = ChaCha8Rng::seed_from_u64(12);
        let pts = Matrix::from_fn(3 * EM_BLOCK + 40, 3, |i, j| {
            let z: f64 = StandardNormal.sample(&mut rng);
            [0.0, 3.0, 40.0][i % 3] + [1.0, 0.5, 2.0][j] * z
        });
        let g = Gmm::fit(&pts, 4, 3, 1, None);
        let data = ShiftedPoints::new(&pts);
        let pass = g.em_pass(&data, true);
        let sparse = pass.moments.as_ref().unwrap();
        let post = pass.posterior(pts.nrows(), 4);
        let mut dense = Matrix::zeros(data.feature_dim(), 4);
        let mut skipped = 0;
        for b in 0..data.blocks() {
            let f = data.block_features(b);
            for i in 0..f.ncols() {
                for kk in 0..4 {
                    let r = post[(b * EM_BLOCK + i, kk)];
                    skipped += usize::from(r > 0.0 && r < RESP_FLOOR);
                    dense.column_mut(kk).axpy(r, &f.column(i), 1.0);
                }
            }
        }
        assert!(
            skipped > 0,
            "the test must have responsibilities below the floor"
        );
        for kk in 0..4 {
            let (a, b) = (sparse.column(kk), dense.column(kk));
            let err = (a - b).norm() / b.norm();
            assert!(err < 1e-12, "cluster {kk}: relative difference {err:e}");
        }
    }

    #[test]
    fn e_step_products_and_m_step_sums_match_the_plain_loops() {
        let mut rng = ChaCha8Rng::seed_from_u64(13);
        let (k, fd, len) = (20, 350, 23);
        let mut draw = |n: usize| -> Vec<f64> {
            (0..n)
                .map(|_| StandardNormal.sample(&mut rng))
                .collect::<Vec<f64>>()
        };
        let (weights, features) = (draw(fd * k), draw(fd * len));
        let mut fast = vec![0.0; len * k];
        simd::log_obs(&weights, k, &features, fd, &mut fast);
        // The E-step's product by faer, on the same operands.
        let mut faer = vec![f64::NAN; len * k];
        e_step_product(
            &Matrix::from_column_slice(k, fd, &weights),
            &features,
            fd,
            &mut faer,
        );
        for i in 0..len {
            for kk in 0..k {
                let want: f64 = (0..fd)
                    .map(|f| features[i * fd + f] * weights[f * k + kk])
                    .sum();
                for got in [fast[i * k + kk], faer[i * k + kk]] {
                    assert!((got - want).abs() < 1e-12 * fd as f64, "{got} vs {want}");
                }
            }
        }
        // The M-step sums: bit-identical to one `+= r·x` per point, in list order.
        let list: Vec<(usize, f64)> = (0..len).step_by(2).map(|i| (i, 0.1 * i as f64)).collect();
        let mut fast = draw(fd);
        let mut plain = fast.clone();
        simd::weighted_sum(&features, fd, &list, &mut fast);
        for &(i, r) in &list {
            for (o, x) in plain.iter_mut().zip(&features[i * fd..(i + 1) * fd]) {
                *o += r * x;
            }
        }
        assert_eq!(fast, plain);
        // The features of one point.
        let y = draw(5);
        let mut q = vec![0.0; 15 + 5];
        simd::point_features(&y, &mut q);
        let mut idx = 0;
        for i in 0..5 {
            for j in i..5 {
                assert_eq!(q[idx], y[i] * y[j]);
                idx += 1;
            }
        }
        assert_eq!(&q[15..], &y[..]);
    }

    #[test]
    fn returned_posterior_is_the_posterior_under_the_returned_parameters() {
        let pts = two_blobs(300, 9);
        for iters in [0, 3, 100] {
            let (g, post) = Gmm::fit_with_posterior(&pts, 3, iters, 4, None);
            let rows: Vec<usize> = (0..300).step_by(7).collect();
            let query = Matrix::from_fn(rows.len(), 2, |r, c| pts[(rows[r], c)]);
            let want = g.prepare().cluster_weights(&query);
            for (kk, w) in want.iter().enumerate() {
                let got = rows.iter().map(|&r| post[(r, kk)]).sum::<f64>() / rows.len() as f64;
                assert!(
                    (got - w).abs() < 1e-9,
                    "{iters} iterations, cluster {kk}: {got} vs {w}"
                );
            }
        }
    }

    #[test]
    fn niw_prior_of_one_cluster_is_the_data_moments() {
        let pts = two_blobs(200, 4);
        let g = Gmm::fit(&pts, 1, 10, 1, None);
        let prior = g.niw_prior(&pts, 1.0);
        let (mu, sigma) = weighted_moments(&pts, &vec![1.0 / 200.0; 200], MSTEP_COV_REG, 1.0);
        assert!((prior.mu0 - mu).norm() < 1e-9);
        assert!((prior.phi - sigma).norm() < 1e-9);
        assert_eq!(prior.m, 1.0);
        assert!((prior.n0 - (200.0 - 2.0 - 2.0) / 200.0).abs() < 1e-12);
    }
}
