//! The KL-constrained verification step of Eq. 7 (paper Sec. 4.2.4):
//! `θ = θ_old − sqrt(2δ / gᵀH⁻¹g) · H⁻¹g`, with `g` the gradient of the TVLG abstract safety
//! loss and `H` the Fisher information of the linear-Gaussian policy `N(K s + k, diag σ²)`
//! estimated from the sampled states (`reference/algorithms.md` §4, analytic Fisher).
//!
//! With `θ = (K, k, log σ)` the Fisher is block diagonal: for action `j` the mean parameters
//! `(K_j·, k_j)` have `F_j = E[φφᵀ]/σ_j²` with `φ = [s; 1]`, `log σ_j` has `F = 2`, and the cross
//! terms vanish. Each block is solved exactly by Cholesky, with mjrl's damping `1e-4·I`. The step
//! makes the quadratic model of the mean KL equal `δ`: `½ Δθᵀ F Δθ = δ`.
//!
//! The quadratic model is exact for the mean parameters but not for `log σ`: shrinking σ (which
//! the abstract loss always asks for, since less noise means narrower boxes) costs more KL than
//! the model predicts (+17 % at δ = 0.05, +70 % at δ = 0.5). So the step is then shortened until
//! the exact closed-form mean KL on the same states is at most δ, and [`KlStep::kl`] reports
//! the KL achieved: the trust region of Eq. 7 is a bound, not an approximation.

use serde::{Deserialize, Serialize};

use crate::dynamics::gmm::cholesky_with_jitter;
use crate::linalg::{Matrix, Vector};
use crate::verify::tvlg::{LinearGaussianPolicy, PolicyGradient};

/// mjrl's Fisher damping.
pub const FISHER_DAMPING: f64 = 1e-4;

/// The result of one KL-constrained step.
#[derive(Debug, Clone)]
pub struct KlStep {
    pub policy: LinearGaussianPolicy,
    /// `gᵀ F⁻¹ g`.
    pub g_finv_g: f64,
    /// `½ Δθᵀ F Δθ` of the step taken (δ, or less when the step was shortened).
    pub predicted_kl: f64,
    /// The exact mean KL between the old and the new policy on the given states (≤ δ).
    pub kl: f64,
    /// How much of Eq. 7's full step was taken (1, or less when shortened to respect δ).
    pub step_fraction: f64,
}

/// `E[φφᵀ]` over the rows of `states` (N × n), `φ = [s; 1]`.
fn feature_moment(states: &Matrix) -> Matrix {
    let (rows, n) = states.shape();
    let mut phi = Matrix::from_element(rows, n + 1, 1.0);
    phi.columns_mut(0, n).copy_from(states);
    phi.tr_mul(&phi) / rows.max(1) as f64
}

/// The mean `KL(π_old(·|s) ‖ π_new(·|s))` over the rows of `states`.
pub fn mean_kl(old: &LinearGaussianPolicy, new: &LinearGaussianPolicy, states: &Matrix) -> f64 {
    let rows = states.nrows();
    let m = old.bias.len();
    let mut total = 0.0;
    for r in 0..rows {
        let s = states.row(r).transpose();
        let mo = &old.gain * &s + &old.bias;
        let mn = &new.gain * &s + &new.bias;
        for j in 0..m {
            let (so, sn) = (old.log_std[j].exp(), new.log_std[j].exp());
            total += ((mo[j] - mn[j]).powi(2) + so * so - sn * sn) / (2.0 * sn * sn)
                + new.log_std[j]
                - old.log_std[j];
        }
    }
    total / rows.max(1) as f64
}

/// Eq. 7 from `policy` along the loss gradient `grad`, with KL threshold `delta`, Fisher from
/// `states` (N × n, the states the old policy visited). A zero gradient returns the policy
/// unchanged.
pub fn kl_constrained_step(
    policy: &LinearGaussianPolicy,
    grad: &PolicyGradient,
    states: &Matrix,
    delta: f64,
) -> KlStep {
    let (m, n) = policy.gain.shape();
    let moment = feature_moment(states);
    // F⁻¹g per block.
    let mut dir_gain = Matrix::zeros(m, n);
    let mut dir_bias = Vector::zeros(m);
    let mut dir_log_std = Vector::zeros(m);
    let mut quad = 0.0;
    for j in 0..m {
        let var = (2.0 * policy.log_std[j]).exp();
        let mut f = &moment / var;
        for i in 0..=n {
            f[(i, i)] += FISHER_DAMPING;
        }
        let chol = nalgebra::Cholesky::pack_dirty(cholesky_with_jitter(&f));
        let mut g = Vector::zeros(n + 1);
        for i in 0..n {
            g[i] = grad.gain[(j, i)];
        }
        g[n] = grad.bias[j];
        let x = chol.solve(&g);
        quad += g.dot(&x);
        for i in 0..n {
            dir_gain[(j, i)] = x[i];
        }
        dir_bias[j] = x[n];
        let fs = 2.0 + FISHER_DAMPING;
        dir_log_std[j] = grad.log_std[j] / fs;
        quad += grad.log_std[j] * dir_log_std[j];
    }
    let unchanged = KlStep {
        policy: policy.clone(),
        g_finv_g: quad,
        predicted_kl: 0.0,
        kl: 0.0,
        step_fraction: 0.0,
    };
    if quad <= 0.0 || !quad.is_finite() || delta.is_nan() || delta <= 0.0 {
        return unchanged;
    }
    let full = (2.0 * delta / quad).sqrt();
    let step = |alpha: f64| LinearGaussianPolicy {
        gain: &policy.gain - &dir_gain * alpha,
        bias: &policy.bias - &dir_bias * alpha,
        log_std: &policy.log_std - &dir_log_std * alpha,
    };
    // Shorten until the exact KL is within δ. For small steps KL ∝ α², so rescaling by
    // sqrt(δ/KL) lands close; the factor 0.9 guarantees progress when it does not.
    let mut alpha = full;
    for _ in 0..60 {
        let new = step(alpha);
        let kl = mean_kl(policy, &new, states);
        if kl <= delta {
            return KlStep {
                policy: new,
                g_finv_g: quad,
                predicted_kl: 0.5 * alpha * alpha * quad,
                kl,
                step_fraction: alpha / full,
            };
        }
        alpha *= if kl.is_finite() {
            (delta / kl).sqrt().min(0.9)
        } else {
            0.5
        };
    }
    unchanged
}

/// The trust-region settings of the loop's steps (`[tvlg]` `rollback`, `step_shrink`,
/// `step_grow`, `step_scale_min`, `step_scale_max`).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TrustSettings {
    /// On a rejected step, restart from the best policy so far instead of the rejected one.
    pub rollback: bool,
    /// The factor on the step scale after a rejected step (in (0, 1]).
    pub shrink: f64,
    /// The factor on the step scale after an accepted step (>= 1).
    pub grow: f64,
    /// The bounds of the step scale.
    pub min_scale: f64,
    pub max_scale: f64,
}

impl TrustSettings {
    /// Whether the acceptance test changes anything: a rollback, or a scale that can move.
    pub fn active(&self) -> bool {
        self.rollback || self.shrink != 1.0 || self.grow != 1.0
    }
}

/// Whether the step that led to a policy is kept.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Verdict {
    /// Its verified loss is not above the best so far: it is the new best.
    Accepted,
    /// Its verified loss is above the best so far.
    Rejected,
}

/// The trust region of the loop with the standard acceptance test of trust-region methods: a
/// step is kept when the verified loss of the policy it led to (under the model fitted from that
/// policy's own rollouts) is not above the lowest so far, and the step scale then grows;
/// otherwise the scale shrinks and, with `rollback`, the next step starts again from the best
/// policy (GPS/MDGPS adapt their step multiplier the same way). The scale multiplies both the
/// Eq. 7 bound `δ` and the NPG step `δ_n`. Kept in the run's state, so a resumed run decides as
/// an uninterrupted one.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct TrustRegion {
    /// The factor on `kl_step` and `npg_step` of the next step.
    pub scale: f64,
    /// θ (K row-major, k, log σ) of the policy with the lowest verified loss so far.
    pub best_theta: Vec<f64>,
    /// Its verified loss (`f64::MAX` while no model covered the horizon).
    pub best_loss: f64,
    /// The iteration it was sampled at.
    pub best_iteration: usize,
}

impl TrustRegion {
    /// The trust region before the first iteration: scale 1, the start policy as the best.
    pub fn new(theta: Vec<f64>) -> Self {
        TrustRegion {
            scale: 1.0,
            best_theta: theta,
            best_loss: f64::MAX,
            best_iteration: 0,
        }
    }

    /// The acceptance test of the policy `theta` sampled at `iteration` with verified loss
    /// `loss` (`f64::MAX` for none): accepted when `loss` is not above the best so far (it
    /// becomes the best, the scale grows), else rejected (the scale shrinks; the best is kept).
    /// A loss that is not a number counts as no loss.
    pub fn judge(
        &mut self,
        theta: &[f64],
        loss: f64,
        iteration: usize,
        settings: &TrustSettings,
    ) -> Verdict {
        let loss = if loss.is_nan() { f64::MAX } else { loss };
        if loss <= self.best_loss {
            self.best_theta = theta.to_vec();
            self.best_loss = loss;
            self.best_iteration = iteration;
            self.scale = (self.scale * settings.grow).min(settings.max_scale);
            Verdict::Accepted
        } else {
            self.scale = (self.scale * settings.shrink).max(settings.min_scale);
            Verdict::Rejected
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::absint::IntervalBox;
    use crate::dynamics::tvlg::tests::{simulate, truth};
    use crate::dynamics::tvlg::{FitOptions, Tvlg};
    use crate::spec::Property;
    use crate::verify::tvlg::{
        rollout_loss_gradient, symbolic_rollout, tvlg_rollout_loss, Controller,
    };

    #[test]
    fn eq7_step_along_log_sigma_alone_stays_within_the_kl_bound() {
        // The loss gradient in log σ is positive (less noise, narrower boxes), so Eq. 7 shrinks
        // σ; the quadratic model underestimates that KL, and the step must be shortened.
        let n = 2;
        let policy = LinearGaussianPolicy {
            gain: Matrix::zeros(1, n),
            bias: Vector::zeros(1),
            log_std: Vector::from_element(1, 0.0),
        };
        let grad = PolicyGradient {
            gain: Matrix::zeros(1, n),
            bias: Vector::zeros(1),
            log_std: Vector::from_element(1, 1.0),
        };
        let states = Matrix::from_fn(50, n, |r, j| ((r * 7 + j * 3) % 11) as f64 / 11.0 - 0.5);
        for delta in [0.01, 0.05, 0.1, 0.5] {
            let step = kl_constrained_step(&policy, &grad, &states, delta);
            assert!(step.kl <= delta, "δ = {delta}: KL {}", step.kl);
            assert!(step.kl >= 0.8 * delta, "δ = {delta}: KL {}", step.kl);
            assert!(step.policy.log_std[0] < 0.0);
            assert!(
                step.step_fraction < 1.0,
                "δ = {delta}: the full step overshoots"
            );
        }
    }

    #[test]
    fn eq7_step_respects_the_kl_bound_and_lowers_the_loss() {
        let (n, m, horizon) = (3, 2, 10);
        let tr = truth(n, m, horizon, 41);
        let model = Tvlg {
            state_dim: n,
            action_dim: m,
            steps: tr.steps.clone(),
            fit: FitOptions::default(),
            controller: None,
            state_layout: None,
        };
        let policy = LinearGaussianPolicy {
            gain: tr.gain.clone(),
            bias: tr.bias.clone(),
            log_std: Vector::from_vec(vec![-1.0, -1.5]),
        };
        let s0 = IntervalBox {
            lower: Vector::from_element(n, -0.3),
            upper: Vector::from_element(n, 0.3),
        };
        let safe = Property::from_box(&[-0.35, -0.3, -0.25], &[0.3, 0.35, 0.25]);
        let (_, loss, grad) =
            rollout_loss_gradient(&model, &policy, &s0, 2.0, horizon, &safe, None);
        assert!(loss.total > 0.0);
        let (states, _) = simulate(&tr, 200, 0.3, 42);
        let sm = Matrix::from_fn(200 * horizon, n, |r, j| {
            let (i, t) = (r / horizon, r % horizon);
            states[(i * (horizon + 1) + t) * n + j]
        });
        for delta in [1e-4, 1e-3, 1e-2, 0.1, 0.5] {
            let step = kl_constrained_step(&policy, &grad, &sm, delta);
            let kl = mean_kl(&policy, &step.policy, &sm);
            assert_eq!(kl, step.kl);
            assert!(kl <= delta, "δ = {delta}: KL after the step {kl}");
            assert!(
                kl >= 0.8 * delta,
                "δ = {delta}: the step should use its budget, KL {kl}"
            );
            assert!(step.predicted_kl <= delta * (1.0 + 1e-12));
            let after = tvlg_rollout_loss(
                &symbolic_rollout(&model, Controller::Policy(&step.policy), &s0, 2.0, horizon),
                horizon,
                &safe,
                None,
            );
            assert!(
                after.total < loss.total,
                "δ = {delta}: loss {} → {}",
                loss.total,
                after.total
            );
        }
    }

    fn trust(rollback: bool) -> TrustSettings {
        TrustSettings {
            rollback,
            shrink: 0.5,
            grow: 2.0,
            min_scale: 0.1,
            max_scale: 4.0,
        }
    }

    #[test]
    fn a_worse_step_is_rejected_the_scale_shrinks_and_the_best_policy_is_kept() {
        let s = trust(true);
        let mut tr = TrustRegion::new(vec![0.0, 0.0]);
        // No model yet (every loss f64::MAX): not worse, accepted.
        assert_eq!(tr.judge(&[0.0, 0.0], f64::MAX, 0, &s), Verdict::Accepted);
        assert_eq!(tr.judge(&[1.0, 0.0], 5.0, 1, &s), Verdict::Accepted);
        assert_eq!((tr.best_loss, tr.best_iteration, tr.scale), (5.0, 1, 4.0));
        // Worse: rejected, the scale halves, the best stays the policy of iteration 1.
        assert_eq!(tr.judge(&[2.0, 0.0], 7.0, 2, &s), Verdict::Rejected);
        assert_eq!(tr.scale, 2.0);
        assert_eq!(tr.best_theta, vec![1.0, 0.0]);
        assert_eq!((tr.best_loss, tr.best_iteration), (5.0, 1));
        // No loss at all (the fit failed) or NaN is worse than a finite one.
        assert_eq!(tr.judge(&[3.0, 0.0], f64::MAX, 3, &s), Verdict::Rejected);
        assert_eq!(tr.judge(&[3.0, 0.0], f64::NAN, 4, &s), Verdict::Rejected);
        assert_eq!(tr.judge(&[3.0, 0.0], 9.0, 5, &s), Verdict::Rejected);
        assert_eq!(tr.scale, 0.25);
        assert_eq!(tr.judge(&[3.0, 0.0], 9.0, 6, &s), Verdict::Rejected);
        assert_eq!(tr.scale, 0.125);
        assert_eq!(tr.judge(&[3.0, 0.0], 9.0, 7, &s), Verdict::Rejected);
        assert_eq!(tr.scale, 0.1, "bounded below");
        assert_eq!(tr.best_theta, vec![1.0, 0.0]);
        // An equal loss is not worse: accepted, the best moves, the scale grows again.
        assert_eq!(tr.judge(&[4.0, 0.0], 5.0, 8, &s), Verdict::Accepted);
        assert_eq!(tr.best_theta, vec![4.0, 0.0]);
        assert_eq!(tr.scale, 0.2);
        assert_eq!(tr.judge(&[5.0, 0.0], 0.0, 9, &s), Verdict::Accepted);
        assert_eq!((tr.best_loss, tr.best_iteration), (0.0, 9));
    }

    #[test]
    fn trust_settings_of_scale_one_without_rollback_change_nothing() {
        let off = TrustSettings {
            rollback: false,
            shrink: 1.0,
            grow: 1.0,
            min_scale: 0.01,
            max_scale: 1.0,
        };
        assert!(!off.active());
        assert!(TrustSettings {
            rollback: true,
            ..off
        }
        .active());
        assert!(TrustSettings { shrink: 0.5, ..off }.active());
        assert!(TrustSettings { grow: 1.5, ..off }.active());
    }
}
