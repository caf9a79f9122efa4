//! Parallel, seeded sampling of rollouts into a [`Batch`].
//!
//! Rollout `i` of a batch with seed `s` draws all its randomness (reset noise and action
//! noise) from one ChaCha8 generator seeded with `s` on stream `i`. Rollouts are independent
//! and each writes only its own rows of the batch, so the batch is bit-identical whatever the
//! number of threads and however rayon splits the work.

pub mod dataset;
pub mod replay;

use std::sync::atomic::{AtomicBool, Ordering};

use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use rayon::prelude::*;

use crate::dynamics::tvlg::Trajectories;
use crate::env::{Env, EnvError};
use crate::policy::Policy;

pub mod hdf5_log;

/// How many rollouts to sample, how long, from which seed, on how many threads.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct RolloutConfig {
    pub n: usize,
    /// Maximum environment steps per rollout (T).
    pub horizon: usize,
    pub seed: u64,
    pub threads: usize,
    /// Keep stepping to the horizon after the task's termination rule fires (fixed-horizon
    /// rollouts, as the verifier's model fitting uses). `terminated` then records whether the
    /// rule fired at any step. Divergence always ends a rollout.
    pub ignore_termination: bool,
}

/// The random-number generator of rollout `index` in a batch seeded with `seed`.
pub fn rollout_rng(seed: u64, index: usize) -> ChaCha8Rng {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    rng.set_stream(index as u64);
    rng
}

/// N rollouts of horizon T. Arrays are flat and row-major with the shapes given on each
/// field. Entries past a rollout's length are zero.
#[derive(Debug, Clone, PartialEq)]
pub struct Batch {
    pub task: String,
    pub n: usize,
    pub horizon: usize,
    pub seed: u64,
    /// Verification-state dimension.
    pub state_dim: usize,
    pub obs_dim: usize,
    pub act_dim: usize,
    /// Verification states `[n, T+1, state_dim]`: state `t` is the one the action `t` was
    /// taken in; state `lengths[i]` is the final one.
    pub states: Vec<f64>,
    /// gym observations `[n, T+1, obs_dim]` (what the policy saw), aligned with `states`.
    pub observations: Vec<f64>,
    /// Actions as sampled by the policy (before MuJoCo's control clamping) `[n, T, act_dim]`.
    pub actions: Vec<f64>,
    /// Rewards `[n, T]`.
    pub rewards: Vec<f64>,
    /// Environment steps taken by each rollout (`<= T`).
    pub lengths: Vec<usize>,
    /// The task's termination rule ended the rollout.
    pub terminated: Vec<bool>,
    /// The simulation diverged (MuJoCo warning or non-finite action); the rollout ends at
    /// the diverging step, whose resulting state is not meaningful.
    pub diverged: Vec<bool>,
}

/// The fit's view of a batch lives with the batch, so that `dynamics` (below `rollout`) knows
/// nothing of rollouts: [`Trajectories`] is plain arrays of states and actions.
impl<'a> Trajectories<'a> {
    /// The verification states and actions of a rollout batch. A diverged rollout's last
    /// transition is left out.
    pub fn from_batch(batch: &'a Batch) -> Trajectories<'a> {
        let lengths = batch
            .lengths
            .iter()
            .zip(&batch.diverged)
            .map(|(&l, &d)| if d { l.saturating_sub(1) } else { l })
            .collect();
        Trajectories {
            n: batch.n,
            horizon: batch.horizon,
            state_dim: batch.state_dim,
            action_dim: batch.act_dim,
            states: &batch.states,
            actions: &batch.actions,
            lengths,
        }
    }
}

impl Batch {
    /// Verification state `t` of rollout `i`.
    pub fn state(&self, i: usize, t: usize) -> &[f64] {
        let off = (i * (self.horizon + 1) + t) * self.state_dim;
        &self.states[off..off + self.state_dim]
    }
    /// Observation `t` of rollout `i`.
    pub fn observation(&self, i: usize, t: usize) -> &[f64] {
        let off = (i * (self.horizon + 1) + t) * self.obs_dim;
        &self.observations[off..off + self.obs_dim]
    }
    /// Action `t` of rollout `i`.
    pub fn action(&self, i: usize, t: usize) -> &[f64] {
        let off = (i * self.horizon + t) * self.act_dim;
        &self.actions[off..off + self.act_dim]
    }
    /// Reward `t` of rollout `i`.
    pub fn reward(&self, i: usize, t: usize) -> f64 {
        self.rewards[i * self.horizon + t]
    }
    /// Total number of environment steps in the batch.
    pub fn total_steps(&self) -> usize {
        self.lengths.iter().sum()
    }
    /// Undiscounted return of rollout `i`.
    pub fn episode_return(&self, i: usize) -> f64 {
        self.rewards[i * self.horizon..i * self.horizon + self.lengths[i]]
            .iter()
            .sum()
    }
}

/// One rollout's rows of the batch.
struct RolloutRows<'a> {
    states: &'a mut [f64],
    observations: &'a mut [f64],
    actions: &'a mut [f64],
    rewards: &'a mut [f64],
}

/// Outcome flags of one rollout.
#[derive(Debug, Clone, Copy, Default)]
struct RolloutEnd {
    length: usize,
    terminated: bool,
    diverged: bool,
}

/// Runs one rollout into its rows. No allocation per step.
fn run_rollout<E: Env>(
    env: &mut E,
    policy: &Policy,
    rng: &mut ChaCha8Rng,
    horizon: usize,
    ignore_termination: bool,
    rows: RolloutRows<'_>,
) -> Result<RolloutEnd, EnvError> {
    let info = env.info();
    let (sd, od, ad) = (info.verif_dim, info.obs_dim, info.act_dim);
    env.reset(rng)?;
    env.observation(&mut rows.observations[..od]);
    env.verification_state(&mut rows.states[..sd]);
    let mut end = RolloutEnd::default();
    for t in 0..horizon {
        let obs = &rows.observations[t * od..(t + 1) * od];
        let action = &mut rows.actions[t * ad..(t + 1) * ad];
        policy.sample_action(obs, rng, action);
        let tr = env.step(action)?;
        rows.rewards[t] = tr.reward;
        env.observation(&mut rows.observations[(t + 1) * od..(t + 2) * od]);
        env.verification_state(&mut rows.states[(t + 1) * sd..(t + 2) * sd]);
        end.length = t + 1;
        if tr.diverged {
            end.diverged = true;
            break;
        }
        if tr.terminated {
            end.terminated = true;
            if !ignore_termination {
                break;
            }
        }
    }
    Ok(end)
}

/// Samples `config.n` rollouts of `policy` in environments made by `make_env` (called once
/// per worker task, so each thread has its own `Data`), on a pool of `config.threads`
/// threads. `on_rollout_done` is called after each rollout (for a progress bar).
pub fn sample<E, F>(
    make_env: F,
    policy: &Policy,
    config: RolloutConfig,
    on_rollout_done: &(dyn Fn() + Sync),
) -> Result<Batch, EnvError>
where
    E: Env,
    F: Fn() -> Result<E, EnvError> + Sync,
{
    let probe = make_env()?;
    let info = probe.info();
    drop(probe);
    policy
        .check_dims(info.obs_dim, info.act_dim)
        .map_err(|e| EnvError::Sim(crate::sim::SimError::Invalid(e.to_string())))?;
    let RolloutConfig {
        n,
        horizon,
        seed,
        threads,
        ignore_termination,
    } = config;
    let (sd, od, ad) = (info.verif_dim, info.obs_dim, info.act_dim);
    let mut batch = Batch {
        task: info.name.to_string(),
        n,
        horizon,
        seed,
        state_dim: sd,
        obs_dim: od,
        act_dim: ad,
        states: vec![0.0; n * (horizon + 1) * sd],
        observations: vec![0.0; n * (horizon + 1) * od],
        actions: vec![0.0; n * horizon * ad],
        rewards: vec![0.0; n * horizon],
        lengths: vec![0; n],
        terminated: vec![false; n],
        diverged: vec![false; n],
    };
    let mut ends = vec![RolloutEnd::default(); n];
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads.max(1))
        .build()
        .map_err(|e| {
            EnvError::Sim(crate::sim::SimError::Invalid(format!(
                "cannot start {threads} threads: {e}"
            )))
        })?;
    let failed = AtomicBool::new(false);
    let result: Result<(), EnvError> = pool.install(|| {
        batch
            .states
            .par_chunks_mut(((horizon + 1) * sd).max(1))
            .zip(
                batch
                    .observations
                    .par_chunks_mut(((horizon + 1) * od).max(1)),
            )
            .zip(batch.actions.par_chunks_mut((horizon * ad).max(1)))
            .zip(batch.rewards.par_chunks_mut(horizon.max(1)))
            .zip(ends.par_iter_mut())
            .enumerate()
            .try_for_each_init(
                &make_env,
                |env, (i, ((((states, observations), actions), rewards), end))| {
                    if failed.load(Ordering::Relaxed) {
                        return Ok(());
                    }
                    let env = match env {
                        Ok(env) => env,
                        Err(e) => {
                            failed.store(true, Ordering::Relaxed);
                            return Err(e.clone());
                        }
                    };
                    let mut rng = rollout_rng(seed, i);
                    let rows = RolloutRows {
                        states,
                        observations,
                        actions,
                        rewards,
                    };
                    *end = run_rollout(env, policy, &mut rng, horizon, ignore_termination, rows)
                        .inspect_err(|_| failed.store(true, Ordering::Relaxed))?;
                    on_rollout_done();
                    Ok(())
                },
            )
    });
    result?;
    for (i, end) in ends.iter().enumerate() {
        batch.lengths[i] = end.length;
        batch.terminated[i] = end.terminated;
        batch.diverged[i] = end.diverged;
    }
    Ok(batch)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::mujoco::load_task_model;
    use crate::env::{MujocoEnv, TaskInfo};
    use crate::linalg::{Matrix, Vector};

    /// A linear-Gaussian policy for Hopper: a weak stabilising gain plus noise, so rollouts
    /// differ and last a while.
    fn hopper_policy() -> Policy {
        let mut gain = Matrix::zeros(3, 11);
        gain[(0, 1)] = -1.0;
        gain[(1, 1)] = -1.0;
        gain[(2, 1)] = -0.5;
        let mut p = Policy::linear(gain, Vector::zeros(3));
        p.log_std = Some(Vector::from_element(3, (0.3f64).ln()));
        p
    }

    fn load(name: &str) -> (&'static TaskInfo, std::sync::Arc<crate::sim::Model>) {
        load_task_model(name, None).unwrap()
    }

    fn sample_hopper(n: usize, horizon: usize, seed: u64, threads: usize) -> Batch {
        let (info, model) = load("hopper");
        sample(
            || MujocoEnv::new(info, model.clone()),
            &hopper_policy(),
            RolloutConfig {
                n,
                horizon,
                seed,
                threads,
                ignore_termination: false,
            },
            &|| {},
        )
        .unwrap()
    }

    #[test]
    fn same_seed_gives_bit_identical_batches_with_1_2_and_4_threads() {
        let one = sample_hopper(16, 200, 42, 1);
        let two = sample_hopper(16, 200, 42, 2);
        let four = sample_hopper(16, 200, 42, 4);
        let bits = |b: &Batch| {
            b.states
                .iter()
                .chain(&b.actions)
                .chain(&b.rewards)
                .map(|x| x.to_bits())
                .collect::<Vec<_>>()
        };
        assert_eq!(bits(&one), bits(&two));
        assert_eq!(bits(&one), bits(&four));
        assert_eq!(one, two);
        assert_eq!(one, four);
        // The rollouts really differ from each other (the seeding is per rollout).
        assert_ne!(one.state(0, 1), one.state(1, 1));
        assert!(one.total_steps() > 16 * 5);
    }

    #[test]
    fn another_seed_gives_another_batch() {
        assert_ne!(
            sample_hopper(4, 50, 1, 1).states,
            sample_hopper(4, 50, 2, 1).states
        );
    }

    #[test]
    fn batch_rows_are_consistent_with_lengths_and_flags() {
        let b = sample_hopper(8, 300, 9, 2);
        for i in 0..b.n {
            let len = b.lengths[i];
            assert!(len >= 1 && len <= b.horizon);
            // A Hopper rollout ends early only by termination (it never diverges here).
            assert!(!b.diverged[i]);
            if len < b.horizon {
                assert!(
                    b.terminated[i],
                    "rollout {i} ended at {len} without terminating"
                );
                let s = b.state(i, len);
                assert!(
                    s[0] <= 0.7 || s[1].abs() >= 0.2,
                    "final state is unhealthy: {s:?}"
                );
                assert!(
                    b.state(i, len + 1).iter().all(|&x| x == 0.0),
                    "padding is zero"
                );
                assert_eq!(b.reward(i, len), 0.0);
            }
            // The first state is the reset state: qpos0 + noise.
            let s0 = b.state(i, 0);
            assert!((s0[0] - 1.25).abs() <= 0.005);
            // Observation = verification state with clipped velocities.
            for t in 0..=len {
                let (s, o) = (b.state(i, t), b.observation(i, t));
                for k in 0..11 {
                    let want = if k >= 5 {
                        s[k].clamp(-10.0, 10.0)
                    } else {
                        s[k]
                    };
                    assert_eq!(o[k], want);
                }
            }
        }
    }

    #[test]
    fn ignoring_termination_runs_every_rollout_to_the_horizon() {
        let (info, model) = load("hopper");
        let config = RolloutConfig {
            n: 4,
            horizon: 150,
            seed: 3,
            threads: 2,
            ignore_termination: true,
        };
        let b = sample(
            || MujocoEnv::new(info, model.clone()),
            &hopper_policy(),
            config,
            &|| {},
        )
        .unwrap();
        assert_eq!(b.lengths, vec![150; 4]);
        // The termination rule fires at the same steps as in a normal batch, and the flag says so.
        let stopped = sample_hopper(4, 150, 3, 2);
        assert_eq!(b.terminated, stopped.terminated);
        assert!(
            b.terminated.iter().any(|&t| t),
            "some hopper falls within 150 steps"
        );
        for i in 0..4 {
            let l = stopped.lengths[i];
            assert_eq!(
                b.state(i, l),
                stopped.state(i, l),
                "identical up to the end of the normal rollout"
            );
        }
    }

    #[test]
    fn rollouts_whose_simulation_blows_up_are_marked_diverged_and_stop() {
        // Hopper with absurd motor gears: MuJoCo's bad-qacc/qvel warnings fire within a few
        // steps; the per-data warning counters mark the rollout diverged.
        let info = crate::env::find_task("hopper").unwrap();
        let xml = info.model_xml.replace("gear=\"200\"", "gear=\"1e200\"");
        let model = crate::sim::Model::load_from_str("exploding_hopper.xml", &xml).unwrap();
        let mut policy = Policy::zero(11, 3);
        policy.kind = crate::policy::PolicyKind::Linear {
            gain: Matrix::zeros(3, 11),
            bias: Vector::from_element(3, 1.0),
        };
        let config = RolloutConfig {
            n: 3,
            horizon: 100,
            seed: 0,
            threads: 2,
            ignore_termination: true,
        };
        let b = sample(
            || MujocoEnv::new(info, model.clone()),
            &policy,
            config,
            &|| {},
        )
        .unwrap();
        assert_eq!(b.diverged, vec![true; 3]);
        assert!(b.lengths.iter().all(|&l| l < 100), "{:?}", b.lengths);
    }

    #[test]
    fn non_finite_actions_mark_the_rollout_diverged() {
        let (info, model) = load("hopper");
        let mut gain = Matrix::zeros(3, 11);
        gain[(0, 0)] = f64::MAX; // times the height 1.25: +inf
        let mut policy = Policy::linear(gain, Vector::zeros(3));
        policy.log_std = None;
        let config = RolloutConfig {
            n: 2,
            horizon: 10,
            seed: 0,
            threads: 1,
            ignore_termination: false,
        };
        let b = sample(
            || MujocoEnv::new(info, model.clone()),
            &policy,
            config,
            &|| {},
        )
        .unwrap();
        assert_eq!(b.diverged, vec![true, true]);
        assert_eq!(b.lengths, vec![1, 1]);
        assert_eq!(b.terminated, vec![false, false]);
    }

    #[test]
    fn policy_of_the_wrong_shape_is_refused_before_sampling() {
        let (info, model) = load("hopper");
        let p = Policy::zero(5, 3);
        let err = sample(
            || MujocoEnv::new(info, model.clone()),
            &p,
            RolloutConfig {
                n: 2,
                horizon: 3,
                seed: 0,
                threads: 1,
                ignore_termination: false,
            },
            &|| {},
        )
        .unwrap_err()
        .to_string();
        assert!(err.contains("dimension 5") && err.contains("11"), "{err}");
    }
}
