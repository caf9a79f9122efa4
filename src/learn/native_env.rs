//! A benchmark's known dynamics as an episodic environment: reset uniformly in S0, step with the
//! actuator limits applied, the shaped reward of [`RewardSpec`], termination on leaving φ_safe.
//!
//! Why not `env::Env`: that trait returns a `&'static TaskInfo` describing a MuJoCo task (model
//! file, camera, `nq`/`nv`), which a benchmark read at run time does not have. The sampler here
//! follows the same seeding rule as `rollout::sample` (rollout `i` of a batch draws from
//! `rollout_rng(seed, i)`), so batches are bit-identical whatever the number of threads.

use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::benchmark::Benchmark;
use crate::dynamics::Dynamics;
use crate::learn::training::RewardSpec;
use crate::policy::Policy;
use crate::rollout::rollout_rng;

/// A benchmark seen as an RL environment.
#[derive(Debug, Clone)]
pub struct BenchmarkEnv<'a> {
    pub benchmark: &'a Benchmark,
    pub reward: &'a RewardSpec,
    /// Steps per episode.
    pub episode_steps: usize,
}

/// One episode: states `s_0 … s_len`, actions and rewards `0 … len-1`.
#[derive(Debug, Clone, PartialEq)]
pub struct Episode {
    pub states: Vec<Vec<f64>>,
    pub actions: Vec<Vec<f64>>,
    pub rewards: Vec<f64>,
    /// The episode ended by leaving φ_safe (not by the step limit).
    pub terminated: bool,
}

impl Episode {
    pub fn len(&self) -> usize {
        self.rewards.len()
    }
    pub fn is_empty(&self) -> bool {
        self.rewards.is_empty()
    }
    pub fn total_reward(&self) -> f64 {
        self.rewards.iter().sum()
    }
}

impl BenchmarkEnv<'_> {
    /// A uniform draw from S0.
    pub fn reset(&self, rng: &mut ChaCha8Rng) -> Vec<f64> {
        let (lo, hi) = &self.benchmark.s0;
        lo.iter()
            .zip(hi)
            .map(|(&l, &h)| if h > l { rng.gen_range(l..=h) } else { l })
            .collect()
    }

    /// The action the dynamics receive: clipped to the actuator limits.
    pub fn applied_action(&self, action: &[f64]) -> Vec<f64> {
        match &self.benchmark.action_bounds {
            Some((lo, hi)) => action
                .iter()
                .enumerate()
                .map(|(j, a)| a.clamp(lo[j], hi[j]))
                .collect(),
            None => action.to_vec(),
        }
    }

    /// One step: the next state, the reward, whether the episode ends here.
    pub fn step(&self, state: &[f64], action: &[f64]) -> (Vec<f64>, f64, bool) {
        self.step_disturbed(state, action, None)
    }

    /// [`Self::step`] with `disturbance` added to the next state before the reward and the
    /// safety check see it (the process noise of an unknown-dynamics environment).
    pub fn step_disturbed(
        &self,
        state: &[f64],
        action: &[f64],
        disturbance: Option<&[f64]>,
    ) -> (Vec<f64>, f64, bool) {
        let u = self.applied_action(action);
        let mut next = vec![0.0; state.len()];
        self.benchmark.dynamics.step(state, &u, &mut next);
        if let Some(d) = disturbance {
            next.iter_mut().zip(d).for_each(|(x, d)| *x += d);
        }
        let r = self.reward;
        let violation = self.benchmark.safe.loss(&next);
        let unsafe_ =
            !violation.is_finite() || violation > 0.0 || next.iter().any(|x| !x.is_finite());
        let mut reward = r.alive;
        for (i, s) in next.iter().enumerate() {
            reward -= r.state_weights[i] * (s - r.target[i]).abs();
        }
        for (j, a) in u.iter().enumerate() {
            reward -= r.action_weights[j] * a.abs();
        }
        if unsafe_ {
            reward -= r.unsafe_penalty + r.safety_weight * violation.min(1e6);
        }
        if !reward.is_finite() {
            reward = -1e9;
        }
        (next, reward, unsafe_ && r.terminate_unsafe)
    }

    /// One episode of `policy` (its Gaussian noise when `log_std` is set) from a draw of S0.
    pub fn episode(&self, policy: &Policy, rng: &mut ChaCha8Rng) -> Episode {
        let mut s = self.reset(rng);
        let mut ep = Episode {
            states: vec![s.clone()],
            actions: Vec::with_capacity(self.episode_steps),
            rewards: Vec::with_capacity(self.episode_steps),
            terminated: false,
        };
        let mut a = vec![0.0; policy.act_dim];
        for _ in 0..self.episode_steps {
            policy.sample_action(&s, rng, &mut a);
            let (next, r, done) = self.step(&s, &a);
            ep.actions.push(a.clone());
            ep.rewards.push(r);
            ep.states.push(next.clone());
            s = next;
            if done {
                ep.terminated = true;
                break;
            }
        }
        ep
    }

    /// `n` episodes in parallel; episode `i` draws from `rollout_rng(seed, i)`.
    pub fn sample(&self, policy: &Policy, n: usize, seed: u64) -> Vec<Episode> {
        (0..n)
            .into_par_iter()
            .map(|i| self.episode(policy, &mut rollout_rng(seed, i)))
            .collect()
    }

    /// Mean undiscounted return of the policy's mean action over `n` episodes.
    pub fn mean_return(&self, policy: &Policy, n: usize, seed: u64) -> f64 {
        let mut det = policy.clone();
        det.log_std = None;
        let eps = self.sample(&det, n, seed);
        eps.iter().map(Episode::total_reward).sum::<f64>() / n.max(1) as f64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::learn::training::TrainingSpec;
    use crate::linalg::{Matrix, Vector};

    #[test]
    fn sampling_is_deterministic_and_leaving_safe_ends_the_episode() {
        let b = Benchmark::resolve("satellite").unwrap();
        let t = TrainingSpec::of(&b).unwrap();
        let env = BenchmarkEnv {
            benchmark: &b,
            reward: &t.reward,
            episode_steps: 30,
        };
        // The zero policy lets the unstable satellite drift out of the safe box.
        let zero = Policy::linear(Matrix::zeros(1, 2), Vector::zeros(1));
        let a = env.sample(&zero, 8, 3);
        let b2 = env.sample(&zero, 8, 3);
        assert_eq!(a, b2);
        assert!(a.iter().any(|e| e.terminated && e.len() < 30));
        for e in &a {
            if e.terminated {
                assert!(*e.rewards.last().unwrap() <= -100.0);
            }
        }
        // The deadbeat gain u = -(2 x1 - x2) / 2 maps S0 into S0 and never terminates.
        let deadbeat = Policy::linear(Matrix::from_row_slice(1, 2, &[-1.0, 0.5]), Vector::zeros(1));
        assert!(env
            .sample(&deadbeat, 8, 3)
            .iter()
            .all(|e| !e.terminated && e.len() == 30));
    }
}
