//! TVLG verification (paper Sec. 4.2.2–4.2.3): the symbolic rollout of the means (Eq. 5) on
//! zonotopes, the covariances `Ω_t` of Eq. 4 left unabstracted, each step's interval
//! concretization widened by `n·sqrt(diag Ω_t)` (the coverage `n`), and the rollout loss of
//! Def. 4.8 on those boxes, with its gradient w.r.t. the linear-Gaussian policy `(K, k, log σ)`.
//!
//! **What a result means.** A zero loss says: under the *learned model* `G[π]`, every state whose
//! deviation from its mean is within `n` standard deviations in every coordinate satisfies the
//! properties. It is a statement about the model at coverage `n`, not about the real
//! environment; every report of a TVLG result says so ([`TvlgRollout::semantics`]).
//!
//! **The bloat is not fed back.** The zonotope `Z_t` is the exact set of means `μ_t` reachable
//! from S0 under Eq. 3 (affine maps only, so it is exact up to the f64 rounding term, and it
//! never needs order reduction: the symbols are S0's `n`, plus the rounding terms turned into
//! symbols when they stop being negligible). The spread of the
//! sampled states around their mean is carried by `Ω_t`, which Eq. 4 already propagates through
//! the dynamics. Feeding the widened box back into the next mean step would count the noise twice
//! (once in `Ω_{t+1}`, once in the mean set), and grow the boxes like a sum of standard deviations
//! instead of their root-sum-square. VELM does the same (its `add_noise` result is discarded).
//!
//! **S0 and Ω_0.** `μ_0 ∈ S0` and `Ω_0 = 0` (Def. 4.10): the initial states themselves are in
//! the mean set. (VELM starts from `Ω_0 = Σ_0` instead; for a model fitted from rollouts that
//! start in S0 the paper's choice is the consistent one.)

use crate::absint::rounding::{down, up};
use crate::absint::{IntervalBox, Zonotope, ZonotopeAdjoint};
use crate::dynamics::tvlg::{FittedController, Tvlg};
use crate::linalg::{Matrix, Vector};
use crate::policy::{Policy, PolicyKind};
use crate::spec::Property;

use super::loss::{first_reach, rollout_loss, rollout_loss_grad, RolloutLoss};

/// The coverage `n` used when none is given (the paper's example: 99.99 % per coordinate).
pub const DEFAULT_COVERAGE: f64 = 5.0;

/// The policy `π(·|s) = N(K s + k, diag(exp(2 log σ)))` of Sec. 4.2 on the model's state.
#[derive(Debug, Clone, PartialEq)]
pub struct LinearGaussianPolicy {
    /// `K` (m × n).
    pub gain: Matrix,
    /// `k` (m).
    pub bias: Vector,
    /// `log σ` (m); the action covariance `S` is `diag(exp(2 log σ))`.
    pub log_std: Vector,
}

impl LinearGaussianPolicy {
    /// The linear-Gaussian policy of a marvel policy file: a `linear` policy without a mean clip.
    /// A policy without `log_std` is deterministic (`S = 0`; its `log σ` is reported as −∞ and
    /// has no gradient).
    pub fn from_policy(policy: &Policy) -> Result<LinearGaussianPolicy, String> {
        let (gain, bias) = match &policy.kind {
            PolicyKind::Linear { gain, bias } => (gain.clone(), bias.clone()),
            _ => {
                return Err(
                    "TVLG verification needs a linear policy `a = K s + k` (Sec. 4.2)".into(),
                )
            }
        };
        if policy.action_clip.is_some() {
            return Err("TVLG verification needs a linear policy without a mean clip (the clip is not linear)".into());
        }
        let log_std = policy
            .log_std
            .clone()
            .unwrap_or_else(|| Vector::from_element(policy.act_dim, f64::NEG_INFINITY));
        if let Some(j) = log_std.iter().position(|l| !(2.0 * l).exp().is_finite()) {
            return Err(format!(
                "log_std[{j}] = {} gives an action variance exp(2 log σ) that is not a finite \
                 number",
                log_std[j]
            ));
        }
        Ok(LinearGaussianPolicy {
            gain,
            bias,
            log_std,
        })
    }

    /// `S = diag(exp(2 log σ))`.
    pub fn action_covariance(&self) -> Matrix {
        Matrix::from_diagonal(&self.log_std.map(|l| (2.0 * l).exp()))
    }
}

/// The controller in the closed loop: the policy itself, or a time-varying linear-Gaussian fit
/// of what a (non-linear) policy did in the rollouts.
#[derive(Debug, Clone, Copy)]
pub enum Controller<'a> {
    Policy(&'a LinearGaussianPolicy),
    Fitted(&'a FittedController),
}

impl Controller<'_> {
    fn gain(&self, t: usize) -> &Matrix {
        match self {
            Controller::Policy(p) => &p.gain,
            Controller::Fitted(f) => &f.gains[t],
        }
    }
    fn bias(&self, t: usize) -> &Vector {
        match self {
            Controller::Policy(p) => &p.bias,
            Controller::Fitted(f) => &f.biases[t],
        }
    }
    fn covariance(&self, t: usize) -> Matrix {
        match self {
            Controller::Policy(p) => p.action_covariance(),
            Controller::Fitted(f) => f.covariances[t].clone(),
        }
    }
    fn horizon(&self) -> usize {
        match self {
            Controller::Policy(_) => usize::MAX,
            Controller::Fitted(f) => f.gains.len(),
        }
    }
}

/// A TVLG symbolic rollout `S_0^D … S_T^D`.
#[derive(Debug, Clone)]
pub struct TvlgRollout {
    /// `Z_t`, the zonotope of the means.
    pub zonotopes: Vec<Zonotope>,
    /// `Ω_t` (Eq. 4).
    pub omegas: Vec<Matrix>,
    /// `γ_I(Z_t)`, the interval hull of the means.
    pub mean_boxes: Vec<IntervalBox>,
    /// `sqrt(diag Ω_t)`.
    pub std: Vec<Vector>,
    /// `γ_I^n(S_t^D) = [l − n σ, u + n σ]`, what the loss and the accuracy count use.
    pub boxes: Vec<IntervalBox>,
    pub coverage: f64,
}

impl TvlgRollout {
    /// The sentence every report of a TVLG result carries.
    pub fn semantics(&self) -> String {
        semantics(self.coverage)
    }
}

/// "holds w.r.t. the learned TVLG model at coverage n = …".
pub fn semantics(coverage: f64) -> String {
    format!(
        "with respect to the learned TVLG model at coverage n = {coverage} (states within {coverage} standard deviations of their mean in every coordinate)"
    )
}

/// The symbolic rollout of `controller` on `model` from `s0` for `horizon` steps (at most the
/// model's and the controller's horizon).
///
/// Sound by construction even on bad numbers: a variance `Ω_t,ii` that is NaN (an overflow in
/// Eq. 4) gives σ = ∞, and a coverage that is negative or NaN widens every box to the whole
/// space, so neither can make a box smaller than the mean box widened by n·σ. (The CLI rejects
/// such a coverage before it gets here.)
pub fn symbolic_rollout(
    model: &Tvlg,
    controller: Controller<'_>,
    s0: &IntervalBox,
    coverage: f64,
    horizon: usize,
) -> TvlgRollout {
    let horizon = horizon.min(model.horizon()).min(controller.horizon());
    let n = model.state_dim;
    let mut zonotopes = Vec::with_capacity(horizon + 1);
    zonotopes.push(Zonotope::from_box(s0));
    let mut omegas = Vec::with_capacity(horizon + 1);
    omegas.push(Matrix::zeros(n, n));
    let column = |v: &Vector| Matrix::from_column_slice(v.len(), 1, v.as_slice());
    for t in 0..horizon {
        let step = &model.steps[t];
        let z = &zonotopes[t];
        // One map by the fused closed loop `M = A + BK`, `d = Bk + c` (with bounds on their f64
        // errors), not `A z + B (K z + k)`: the rounding term of the action would otherwise
        // propagate through `|B||K|` without the cancellation of `A + BK`, and grow
        // exponentially under a high-gain policy whose closed loop contracts.
        let (closed, closed_err) = Zonotope::fused_matrix(&step.a, &step.b, controller.gain(t));
        let (d, d_err) =
            Zonotope::fused_matrix(&column(&step.c), &step.b, &column(controller.bias(t)));
        let mut next = Zonotope::new(Vector::zeros(0), Matrix::zeros(0, 0));
        z.affine_map_uncertain_into(
            &closed,
            &closed_err,
            Some(&d.column(0).into_owned()),
            Some(&d_err.column(0).into_owned()),
            &mut next,
        );
        // The rounding term becomes fresh symbols when it is no longer negligible, so it
        // is carried by `M` with its cancellations (as `verify::closed_loop` does).
        super::step::symbolize_rounding(&mut next);
        zonotopes.push(next);
        let mut om = &step.sigma
            + &closed * &omegas[t] * closed.transpose()
            + &step.b * controller.covariance(t) * step.b.transpose();
        crate::dynamics::gmm::symmetrize(&mut om);
        omegas.push(om);
    }
    let mean_boxes: Vec<IntervalBox> = zonotopes.iter().map(Zonotope::concretize).collect();
    let std: Vec<Vector> = omegas
        .iter()
        .map(|o| {
            Vector::from_fn(n, |i, _| match o[(i, i)] {
                v if v.is_nan() => f64::INFINITY,
                v => v.max(0.0).sqrt(),
            })
        })
        .collect();
    let widening = if coverage >= 0.0 {
        coverage
    } else {
        f64::INFINITY
    };
    let boxes = mean_boxes
        .iter()
        .zip(&std)
        .map(|(b, s)| IntervalBox {
            lower: Vector::from_fn(n, |i, _| down(b.lower[i] - widen(widening, s[i]))),
            upper: Vector::from_fn(n, |i, _| up(b.upper[i] + widen(widening, s[i]))),
        })
        .collect();
    TvlgRollout {
        zonotopes,
        omegas,
        mean_boxes,
        std,
        boxes,
        coverage,
    }
}

/// `n·σ`, with `0·∞ = 0` (a deterministic coordinate at coverage 0 stays exact) and any
/// NaN read as ∞.
fn widen(coverage: f64, std: f64) -> f64 {
    if coverage == 0.0 || std == 0.0 {
        0.0
    } else {
        let w = coverage * std;
        if w.is_nan() {
            f64::INFINITY
        } else {
            w
        }
    }
}

/// The rollout loss of Def. 4.8 on the TVLG boxes (Sec. 4.2.3).
///
/// When the rollout is shorter than `horizon` (the model, or the fitted controller, covers
/// fewer steps: the fit stops at the first step with too few samples) and φ_reach was not met
/// within it, the steps beyond it are unknown, so the total is +∞: the policy is not verified.
/// The other fields still describe the covered steps.
pub fn tvlg_rollout_loss(
    rollout: &TvlgRollout,
    horizon: usize,
    safe: &Property,
    reach: Option<&Property>,
) -> RolloutLoss {
    let mut loss = rollout_loss(rollout.boxes.as_slice(), horizon, safe, reach);
    if uncovered(rollout, horizon, &loss) {
        loss.total = f64::INFINITY;
    }
    loss
}

/// Whether the rollout stops before `horizon` without having met φ_reach.
fn uncovered(rollout: &TvlgRollout, horizon: usize, loss: &RolloutLoss) -> bool {
    !loss.reached && rollout.boxes.len() <= horizon
}

/// `∂L/∂(K, k, log σ)` of the TVLG rollout loss.
#[derive(Debug, Clone, PartialEq)]
pub struct PolicyGradient {
    pub gain: Matrix,
    pub bias: Vector,
    pub log_std: Vector,
}

impl PolicyGradient {
    /// The gradient as one vector in the order `K` (row-major), `k`, `log σ`.
    pub fn flat(&self) -> Vector {
        let mut v: Vec<f64> =
            Vec::with_capacity(self.gain.len() + self.bias.len() + self.log_std.len());
        for i in 0..self.gain.nrows() {
            for j in 0..self.gain.ncols() {
                v.push(self.gain[(i, j)]);
            }
        }
        v.extend(self.bias.iter());
        v.extend(self.log_std.iter());
        Vector::from_vec(v)
    }
}

/// The loss of the TVLG symbolic rollout of `policy` and its gradient, by reverse mode through
/// the box widening (`σ = sqrt(diag Ω)`), Eq. 4 (`Ω_{t+1} = Σ_t + M Ω_t Mᵀ + B S Bᵀ`,
/// `M = A + B K`) and Eq. 5 (the zonotope affine maps). Backward of Eq. 4:
/// `Ω̄_t += Mᵀ Ω̄_{t+1} M`, `K̄ += Bᵀ (Ω̄ + Ω̄ᵀ) M Ω_t`, `S̄ = Bᵀ Ω̄_{t+1} B`,
/// `∂/∂log σ_j = 2 S_jj S̄_jj`.
pub fn rollout_loss_gradient(
    model: &Tvlg,
    policy: &LinearGaussianPolicy,
    s0: &IntervalBox,
    coverage: f64,
    horizon: usize,
    safe: &Property,
    reach: Option<&Property>,
) -> (TvlgRollout, RolloutLoss, PolicyGradient) {
    let ro = symbolic_rollout(model, Controller::Policy(policy), s0, coverage, horizon);
    let steps = ro.zonotopes.len() - 1;
    let mut grads = Vec::new();
    let reached_at = reach.and_then(|r| first_reach(ro.boxes.as_slice(), r));
    let mut loss = rollout_loss_grad(
        ro.boxes.as_slice(),
        reached_at,
        steps,
        safe,
        reach,
        &mut grads,
    );
    // The gradient is that of the covered steps' loss (a direction to improve them); the
    // total says the policy is not verified when steps are missing.
    if uncovered(&ro, horizon, &loss) {
        loss.total = f64::INFINITY;
    }
    let (n, m) = (model.state_dim, model.action_dim);
    let mut grad = PolicyGradient {
        gain: Matrix::zeros(m, n),
        bias: Vector::zeros(m),
        log_std: Vector::zeros(m),
    };
    // Adjoints of Z_t and Ω_t from the boxes.
    let mut z_adj: Vec<ZonotopeAdjoint> = ro
        .zonotopes
        .iter()
        .map(ZonotopeAdjoint::zeros_like)
        .collect();
    let mut om_adj: Vec<Matrix> = (0..=steps).map(|_| Matrix::zeros(n, n)).collect();
    for t in 0..=steps {
        let (dl, du) = &grads[t];
        ro.zonotopes[t].concretize_backward(dl, du, &mut z_adj[t]);
        for i in 0..n {
            let s = ro.std[t][i];
            if s > 0.0 {
                om_adj[t][(i, i)] += coverage * (du[i] - dl[i]) / (2.0 * s);
            }
        }
    }
    let cov = policy.action_covariance();
    for t in (0..steps).rev() {
        let step = &model.steps[t];
        let z = &ro.zonotopes[t];
        // The forward map is the fused `(A + BK) z + Bk + c`; its derivative is that of
        // `A z + B u` with `u = K z + k`, taken in that form. Generators added by
        // `symbolize_rounding` are constants (no adjoint flows into θ from them).
        let u = z.affine_map(&policy.gain, Some(&policy.bias));
        let mut u_adj = ZonotopeAdjoint::zeros_like(&u);
        let (before, after) = z_adj.split_at_mut(t + 1);
        let (zt_adj, next_adj) = (&mut before[t], &after[0]);
        z.affine_map_backward(&step.a, next_adj, Some(zt_adj), None, None);
        u.affine_map_backward(&step.b, next_adj, Some(&mut u_adj), None, None);
        z.affine_map_backward(
            &policy.gain,
            &u_adj,
            Some(zt_adj),
            Some(&mut grad.gain),
            Some(&mut grad.bias),
        );
        // Eq. 4 backward.
        let g = om_adj[t + 1].clone();
        let closed = &step.a + &step.b * &policy.gain;
        om_adj[t] += closed.transpose() * &g * &closed;
        let d_closed = (&g + g.transpose()) * &closed * &ro.omegas[t];
        grad.gain += step.b.transpose() * d_closed;
        let s_adj = step.b.transpose() * &g * &step.b;
        for j in 0..m {
            if cov[(j, j)] > 0.0 {
                grad.log_std[j] += 2.0 * cov[(j, j)] * s_adj[(j, j)];
            }
        }
    }
    (ro, loss, grad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::dynamics::tvlg::tests::{simulate, truth, Truth};
    use crate::dynamics::tvlg::{FitOptions, Trajectories};

    fn model_of(tr: &Truth) -> Tvlg {
        Tvlg {
            state_dim: tr.steps[0].a.nrows(),
            action_dim: tr.steps[0].b.ncols(),
            steps: tr.steps.clone(),
            fit: FitOptions::default(),
            controller: None,
            state_layout: None,
        }
    }

    fn policy_of(tr: &Truth) -> LinearGaussianPolicy {
        LinearGaussianPolicy {
            gain: tr.gain.clone(),
            bias: tr.bias.clone(),
            log_std: tr.action_std.map(f64::ln),
        }
    }

    fn cube(n: usize, r: f64) -> IntervalBox {
        IntervalBox {
            lower: Vector::from_element(n, -r),
            upper: Vector::from_element(n, r),
        }
    }

    /// Fraction of sampled states at steps 1..=T outside the rollout's boxes, per coordinate.
    fn outside_rate(ro: &TvlgRollout, states: &[f64], count: usize, n: usize) -> f64 {
        let horizon = ro.boxes.len() - 1;
        let mut out = 0usize;
        for i in 0..count {
            for t in 1..=horizon {
                let b = &ro.boxes[t];
                for j in 0..n {
                    let x = states[(i * (horizon + 1) + t) * n + j];
                    if x < b.lower[j] || x > b.upper[j] {
                        out += 1;
                    }
                }
            }
        }
        out as f64 / (count * horizon * n) as f64
    }

    #[test]
    fn tvlg_boxes_contain_sampled_rollouts_at_the_gaussian_rate() {
        let (n, m, horizon) = (3, 2, 12);
        let tr = truth(n, m, horizon, 21);
        let r = 0.2;
        let count = 4000;
        let (states, _) = simulate(&tr, count, r, 22);
        let model = model_of(&tr);
        let policy = policy_of(&tr);
        let s0 = cube(n, r);
        // Coverage 2: a coordinate leaves its box only if it deviates from its mean by more than
        // 2σ, which has probability 4.55 % (less when the mean is not at the box's edge).
        let ro2 = symbolic_rollout(&model, Controller::Policy(&policy), &s0, 2.0, horizon);
        let rate2 = outside_rate(&ro2, &states, count, n);
        let samples = (count * horizon * n) as f64;
        let bound = 0.0455 + 3.0 * (0.0455 * 0.9545 / samples).sqrt();
        assert!(rate2 <= bound, "rate at n = 2: {rate2} > {bound}");
        // Coverage 5: essentially nothing outside (expected 5.7e-7 per coordinate).
        let ro5 = symbolic_rollout(&model, Controller::Policy(&policy), &s0, 5.0, horizon);
        assert_eq!(outside_rate(&ro5, &states, count, n), 0.0);
        // Without the widening the mean boxes alone miss many samples: the n·σ term is doing work.
        let ro0 = symbolic_rollout(&model, Controller::Policy(&policy), &s0, 0.0, horizon);
        assert!(outside_rate(&ro0, &states, count, n) > 0.05);
    }

    #[test]
    fn tvlg_boxes_from_a_fitted_model_contain_fresh_rollouts() {
        let (n, m, horizon) = (3, 2, 12);
        let tr = truth(n, m, horizon, 23);
        let r = 0.2;
        let (fs, fa) = simulate(&tr, 50, r, 24);
        let data = Trajectories::new(50, horizon, n, m, &fs, &fa).unwrap();
        let model = Tvlg::fit(&data, &FitOptions::default()).unwrap();
        let policy = policy_of(&tr);
        let ro = symbolic_rollout(
            &model,
            Controller::Policy(&policy),
            &cube(n, r),
            3.0,
            horizon,
        );
        let (states, _) = simulate(&tr, 2000, r, 25);
        let rate = outside_rate(&ro, &states, 2000, n);
        // 0.27 % for the true model; a 50-rollout fit may be somewhat off.
        assert!(
            rate < 0.01,
            "fresh rollouts outside the fitted model's 3σ boxes: {rate}"
        );
    }

    #[test]
    fn tvlg_loss_gradient_matches_central_finite_differences() {
        let (n, m, horizon) = (3, 2, 10);
        let tr = truth(n, m, horizon, 31);
        let model = model_of(&tr);
        let mut policy = policy_of(&tr);
        policy.log_std = Vector::from_vec(vec![-1.2, -0.7]);
        let s0 = cube(n, 0.3);
        // Tight enough that most steps violate, so the loss has gradient everywhere.
        let safe = Property::from_box(&[-0.35, -0.3, -0.25], &[0.3, 0.35, 0.25]);
        let reach = Property::from_box(&[-0.05; 3], &[0.05; 3]);
        let coverage = 2.0;
        let (_, loss, grad) =
            rollout_loss_gradient(&model, &policy, &s0, coverage, horizon, &safe, Some(&reach));
        assert!(loss.total > 0.0);
        let eval = |p: &LinearGaussianPolicy| {
            let ro = symbolic_rollout(&model, Controller::Policy(p), &s0, coverage, horizon);
            tvlg_rollout_loss(&ro, horizon, &safe, Some(&reach)).total
        };
        let analytic = grad.flat();
        let h = 1e-6;
        let mut idx = 0;
        let mut check = |perturb: &dyn Fn(&mut LinearGaussianPolicy, f64)| {
            let mut plus = policy.clone();
            perturb(&mut plus, h);
            let mut minus = policy.clone();
            perturb(&mut minus, -h);
            let fd = (eval(&plus) - eval(&minus)) / (2.0 * h);
            let a = analytic[idx];
            assert!(
                (fd - a).abs() <= 1e-5 * (1.0 + fd.abs()),
                "parameter {idx}: analytic {a}, finite difference {fd}"
            );
            idx += 1;
        };
        for i in 0..m {
            for j in 0..n {
                check(&|p, d| p.gain[(i, j)] += d);
            }
        }
        for i in 0..m {
            check(&|p, d| p.bias[i] += d);
        }
        for i in 0..m {
            check(&|p, d| p.log_std[i] += d);
        }
        assert!(
            grad.log_std.iter().all(|g| *g > 0.0),
            "more noise must not lower the loss: {:?}",
            grad.log_std
        );
    }

    #[test]
    fn non_linear_policies_are_refused_with_a_reason() {
        let p = Policy::zero(3, 1);
        let e = LinearGaussianPolicy::from_policy(&p).unwrap_err();
        assert!(e.contains("linear policy"), "{e}");
    }

    /// `[-r, r]^n` as a property.
    fn safe_cube(n: usize, r: f64) -> Property {
        Property::from_box(&vec![-r; n], &vec![r; n])
    }

    #[test]
    fn an_overflowing_variance_widens_the_boxes_to_the_whole_space_instead_of_dropping_them() {
        let tr = truth(2, 1, 4, 3);
        let mut model = model_of(&tr);
        for s in &mut model.steps {
            s.b[(0, 0)] = 0.0;
        }
        // S = exp(800) = ∞, so B S Bᵀ has 0·∞ = NaN in coordinate 0 and ∞ in coordinate 1.
        let mut policy = policy_of(&tr);
        policy.log_std[0] = 400.0;
        let ro = symbolic_rollout(&model, Controller::Policy(&policy), &cube(2, 0.1), 5.0, 4);
        for t in 1..=4 {
            for i in 0..2 {
                assert_eq!(
                    ro.boxes[t].lower[i],
                    f64::NEG_INFINITY,
                    "step {t}: {:?}",
                    ro.std[t]
                );
                assert_eq!(
                    ro.boxes[t].upper[i],
                    f64::INFINITY,
                    "step {t}: {:?}",
                    ro.std[t]
                );
            }
        }
        let loss = tvlg_rollout_loss(&ro, 4, &safe_cube(2, 1e300), None);
        assert!(loss.total > 0.0, "{loss:?}");
    }

    #[test]
    fn an_action_noise_too_large_for_f64_is_refused() {
        let mut p = Policy::from_json_str(
            r#"{ "kind": "linear", "obs_dim": 2, "act_dim": 1, "gain": [[0, 0]], "bias": [0],
                 "log_std": [400] }"#,
            "p.json",
        )
        .unwrap();
        let e = LinearGaussianPolicy::from_policy(&p).unwrap_err();
        assert!(e.contains("log_std[0] = 400"), "{e}");
        p.log_std = Some(Vector::from_element(1, 1.0));
        assert!(LinearGaussianPolicy::from_policy(&p).is_ok());
    }

    #[test]
    fn a_negative_coverage_never_shrinks_the_boxes() {
        let tr = truth(2, 1, 3, 5);
        let model = model_of(&tr);
        let policy = policy_of(&tr);
        for bad in [-5.0, f64::NAN] {
            let ro = symbolic_rollout(&model, Controller::Policy(&policy), &cube(2, 0.1), bad, 3);
            for b in &ro.boxes[1..] {
                assert!(b.lower.iter().all(|l| *l == f64::NEG_INFINITY), "{b:?}");
                assert!(b.upper.iter().all(|u| *u == f64::INFINITY), "{b:?}");
            }
            let loss = tvlg_rollout_loss(&ro, 3, &safe_cube(2, 1e9), None);
            assert!(loss.total > 0.0, "coverage {bad}: {loss:?}");
        }
    }

    #[test]
    fn a_model_shorter_than_the_horizon_is_not_verified() {
        let tr = truth(2, 1, 3, 9);
        let model = model_of(&tr);
        let policy = policy_of(&tr);
        let safe = safe_cube(2, 1e9);
        let ro = symbolic_rollout(&model, Controller::Policy(&policy), &cube(2, 0.1), 5.0, 10);
        assert_eq!(ro.boxes.len(), 4);
        // Safe on the 3 covered steps, but steps 4..10 are unknown.
        assert_eq!(tvlg_rollout_loss(&ro, 3, &safe, None).total, 0.0);
        assert_eq!(tvlg_rollout_loss(&ro, 10, &safe, None).total, f64::INFINITY);
        let (_, loss, grad) =
            rollout_loss_gradient(&model, &policy, &cube(2, 0.1), 5.0, 10, &safe, None);
        assert_eq!(loss.total, f64::INFINITY);
        assert!(grad.flat().iter().all(|g| g.is_finite()));
    }
}
