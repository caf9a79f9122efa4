//! The black-box gradient estimate of Sec. 4.1.3: two-sided random search over the policy
//! parameters, for abstract transformers that are not differentiable.
//!
//! The paper writes the estimate for one direction δ as `(L(θ + νδ) − L(θ − νδ)) / ν`. We use the
//! standard unbiased form of that two-sided finite difference (Mania et al. 2018, the paper's
//! ref. \[29\]): averaged over `N` Gaussian directions δ_k ~ N(0, I),
//!
//! `ĝ = 1/N Σ_k (L(θ + νδ_k) − L(θ − νδ_k)) / (2ν) · δ_k`,
//!
//! whose expectation is ∇L(θ) for a linear L and approaches it as ν → 0 for smooth L. Without the
//! factor δ_k the paper's scalar would not be a vector in parameter space.

use rand::Rng;
use rand_distr::StandardNormal;

/// Estimates `∇θ L` from `2 · directions` evaluations of `loss`. Errors from `loss` are passed
/// through (a perturbed policy whose abstraction fails is not silently skipped).
pub fn random_search_gradient<R, E>(
    theta: &[f64],
    nu: f64,
    directions: usize,
    rng: &mut R,
    mut loss: impl FnMut(&[f64]) -> Result<f64, E>,
) -> Result<Vec<f64>, E>
where
    R: Rng + ?Sized,
{
    let p = theta.len();
    let mut grad = vec![0.0; p];
    let mut plus = vec![0.0; p];
    let mut minus = vec![0.0; p];
    for _ in 0..directions {
        let delta: Vec<f64> = (0..p).map(|_| rng.sample(StandardNormal)).collect();
        for i in 0..p {
            plus[i] = theta[i] + nu * delta[i];
            minus[i] = theta[i] - nu * delta[i];
        }
        let slope = (loss(&plus)? - loss(&minus)?) / (2.0 * nu);
        for i in 0..p {
            grad[i] += slope * delta[i];
        }
    }
    if directions > 0 {
        grad.iter_mut().for_each(|g| *g /= directions as f64);
    }
    Ok(grad)
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn estimate_converges_to_the_gradient_of_a_smooth_loss() {
        // L(θ) = Σ w_i θ_i² / 2 + sin(θ_0): ∇L = w ⊙ θ + (cos θ_0, 0, ...).
        let w = [1.0, 2.0, 0.5, 3.0];
        let theta = [0.3, -0.2, 0.7, 0.1];
        let loss = |t: &[f64]| -> Result<f64, ()> {
            Ok(t.iter().zip(&w).map(|(x, w)| 0.5 * w * x * x).sum::<f64>() + t[0].sin())
        };
        let mut rng = ChaCha8Rng::seed_from_u64(3);
        let g = random_search_gradient(&theta, 1e-3, 20000, &mut rng, loss).unwrap();
        let exact: Vec<f64> = (0..4)
            .map(|i| w[i] * theta[i] + if i == 0 { theta[0].cos() } else { 0.0 })
            .collect();
        let err: f64 = g
            .iter()
            .zip(&exact)
            .map(|(a, b)| (a - b).powi(2))
            .sum::<f64>()
            .sqrt();
        let norm: f64 = exact.iter().map(|v| v * v).sum::<f64>().sqrt();
        assert!(err < 0.05 * norm, "estimate {g:?} vs {exact:?}");
    }

    #[test]
    fn errors_of_the_loss_are_passed_through() {
        let mut rng = ChaCha8Rng::seed_from_u64(1);
        let r = random_search_gradient(&[1.0], 0.1, 3, &mut rng, |_| Err("bad"));
        assert_eq!(r, Err("bad"));
    }
}
