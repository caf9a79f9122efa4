//! Replaying a batch's controls with raw `mj_step` calls: the plain loop that `marvel bench
//! rollout` times marvel's sampling against. Only the physics runs: no policy, reward,
//! termination or divergence check, nothing recorded. From the same initial state with the same
//! controls, the replay must end in the batch's final state bit for bit, which shows that both
//! did the same physics work.

use crate::env::{Env, EnvError, MujocoEnv};
use crate::rollout::{rollout_rng, Batch};
use crate::sim::ffi;

/// The rollouts of `batch` replayed on `env`, one at a time: [`RawReplay::reset`] puts the
/// environment into rollout `i`'s initial state (untimed), [`RawReplay::step`] runs its controls
/// (what a benchmark times), [`RawReplay::ends_as_recorded`] compares its final state.
pub struct RawReplay<'a> {
    env: &'a mut MujocoEnv,
    batch: &'a Batch,
    frame_skip: usize,
    state: Vec<f64>,
}

impl<'a> RawReplay<'a> {
    /// A replay of `batch`, sampled on `env`'s task, with `frame_skip` physics steps per
    /// environment step. Refuses a batch whose action or state dimension is not the model's.
    pub fn new(
        env: &'a mut MujocoEnv,
        batch: &'a Batch,
        frame_skip: usize,
    ) -> Result<RawReplay<'a>, String> {
        let nu = env.data().model().nu();
        if batch.act_dim != nu {
            return Err(format!(
                "the batch has {} actions, the model {nu} controls",
                batch.act_dim
            ));
        }
        if batch.state_dim != env.info().verif_dim {
            return Err(format!(
                "the batch has {} state coordinates, the task {}",
                batch.state_dim,
                env.info().verif_dim
            ));
        }
        Ok(RawReplay {
            env,
            batch,
            frame_skip,
            state: vec![0.0; batch.state_dim],
        })
    }

    /// Resets the environment as rollout `i` of the batch was reset (its stream of the seed).
    pub fn reset(&mut self, i: usize) -> Result<(), EnvError> {
        self.env.reset(&mut rollout_rng(self.batch.seed, i))
    }

    /// Runs rollout `i`'s controls: per environment step, the recorded action is copied into
    /// `ctrl` and `mj_step` called `frame_skip` times.
    pub fn step(&mut self, i: usize) {
        let m = self.env.data().model().raw();
        let d = self.env.data_mut().raw();
        for t in 0..self.batch.lengths[i] {
            let a = self.batch.action(i, t);
            // SAFETY: a valid model/data pair; `ctrl` has `nu` entries and `a` has
            // `act_dim == nu` (checked in `new`).
            unsafe {
                std::ptr::copy_nonoverlapping(a.as_ptr(), (*d).ctrl, a.len());
                for _ in 0..self.frame_skip {
                    ffi::mj_step(m, d);
                }
            }
        }
    }

    /// Whether the environment's verification state is rollout `i`'s final recorded state, bit
    /// for bit.
    pub fn ends_as_recorded(&mut self, i: usize) -> bool {
        self.env.verification_state(&mut self.state);
        self.state.as_slice() == self.batch.state(i, self.batch.lengths[i])
    }
}
