//! Environments with gym semantics: seeded reset (with the task's reset noise), `step` with
//! frame skip, observation, reward, termination, episode length; plus each task's
//! *verification state*, the state vector the verifier reasons about.
//!
//! The MuJoCo tasks live in [`mujoco`]; [`tasks`] is the registry that names them. After a step,
//! the body positions in a verification state lag its joints, as in gym: by one physics substep
//! with the Euler integrator (Pusher, Thrower), by a fraction of a micrometre with RK4 (Reacher;
//! [`mujoco`]'s module docs say why). Each task's verification state has a versioned layout
//! ([`TaskInfo::layout_version`], `crate::benchmark::layout`) that files over it record.

pub mod mujoco;
pub mod tasks;

pub use mujoco::MujocoEnv;
pub use tasks::{find_task, TaskInfo, TASKS};

use rand::RngCore;

use crate::sim::SimError;

/// Errors from building or stepping an environment.
#[derive(Debug, Clone, thiserror::Error)]
pub enum EnvError {
    /// No task has this name.
    #[error("unknown task {name:?}; known tasks: {known}")]
    UnknownTask { name: String, known: String },
    /// The model file does not fit the task (wrong number of joints, actuators, missing body).
    #[error("model {path} does not fit task {task}: {reason}")]
    ModelMismatch {
        path: String,
        task: String,
        reason: String,
    },
    /// An action of the wrong length.
    #[error("action has {got} values, task {task} expects {expected}")]
    ActionShape {
        task: String,
        got: usize,
        expected: usize,
    },
    /// `reset = "s0"`: uniform draws from a benchmark's S0 box whose derived coordinates
    /// (Reacher's fingertip − target, read back from the simulator) too rarely or never landed
    /// inside the box. `detail` names the benchmark variable that fell outside most often, its
    /// task coordinate, the range it read back and S0's range for it.
    #[error("{file}: field `s0`: {detail}")]
    StartOutsideS0 { file: String, detail: String },
    #[error(transparent)]
    Sim(#[from] SimError),
}

/// What one environment step produced.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Transition {
    /// gym's reward for this step.
    pub reward: f64,
    /// The task's termination rule fired (e.g. Hopper fell); the episode is over.
    pub terminated: bool,
    /// The simulation diverged (MuJoCo warned, e.g. bad qacc, or the action was not finite);
    /// the episode is over and its last state is not meaningful.
    pub diverged: bool,
}

/// An environment: one episode at a time, reset from a random-number generator so that a
/// seeded generator gives a reproducible episode.
pub trait Env: Send {
    /// The task's dimensions and constants.
    fn info(&self) -> &'static TaskInfo;
    /// Starts a new episode, drawing the task's reset noise from `rng`.
    fn reset(&mut self, rng: &mut dyn RngCore) -> Result<(), EnvError>;
    /// gym's observation of the current state (`info().obs_dim` values).
    fn observation(&self, out: &mut [f64]);
    /// The verification state of the current state (`info().verif_dim` values).
    fn verification_state(&self, out: &mut [f64]);
    /// Applies `action` for one environment step (`frame_skip` physics steps).
    fn step(&mut self, action: &[f64]) -> Result<Transition, EnvError>;
    /// Environment steps taken since the last reset.
    fn steps(&self) -> usize;
}
