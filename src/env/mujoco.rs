//! The MuJoCo tasks: gym's reset noise, observation, reward and termination rules on top of a
//! shared [`Model`] and a per-environment [`Data`].
//!
//! Rules follow gym's v2 tasks (see `models/*.xml` for the models): rewards of Reacher,
//! Pusher and Thrower use the state *before* the step, as gym computes them; Hopper and the
//! double pendulum use the state after it. Actions are passed to the controls unclipped
//! (MuJoCo clamps them to the control range) and the control cost uses the raw action, as in
//! gym. Body positions are body frame origins (`xpos`, what gym's `get_body_com` returns).
//!
//! **Body positions lag the joints after a step, as in gym.** `step` runs `frame_skip`
//! `mj_step`s and no `mj_forward` after them, as gym's `do_simulation` does, so the body
//! positions in the verification state (Reacher's fingertip − target, Pusher's `tips_arm` and
//! object, Thrower's ball − goal, ball height and goal) are those of MuJoCo's last kinematics
//! pass, while `qpos`/`qvel` are the step's end. With the Euler integrator (Pusher, Thrower)
//! that pass is at the start of the last substep: the bodies are where the joints were one
//! `timestep` (0.01 s) earlier. With RK4 (Reacher) it is the last substep's fourth stage, at its
//! start plus one substep along the third stage's velocity: within O(h³) of the step's end
//! (measured 8.4e-7 m, against 1.5e-3 m for one substep). We keep gym's timing so that states,
//! rewards and observations match gym's. The lagged body coordinates are still a fixed function
//! of the previous state and the action, so a TVLG model regresses them like the rest of the
//! dynamics (whether it fits one timing better than the other is not measured). After a reset
//! or `set_verification_state` (which run `mj_forward`) the bodies and the joints agree. The
//! test `body_positions_after_a_step_lag_the_joints_as_in_gym` checks the lag of each task, and
//! that a reset and `set_verification_state` leave nothing for `mj_forward` to move.

use std::path::Path;
use std::sync::Arc;

use rand::{Rng, RngCore};
use rand_distr::StandardNormal;

use super::tasks::{find_task, TaskInfo, TaskKind};
use super::{Env, EnvError, Transition};
use crate::sim::{Data, Model, ObjKind, StepStatus};

/// Loads the model of task `name`: the built-in MJCF text, or the file `model_path` when
/// given (which must have the task's joints, actuators and named bodies).
pub fn load_task_model(
    name: &str,
    model_path: Option<&Path>,
) -> Result<(&'static TaskInfo, Arc<Model>), EnvError> {
    let info = find_task(name)?;
    let model = match model_path {
        Some(p) => Model::load(p)?,
        None => Model::load_from_str(&format!("models/{}", info.model_file), info.model_xml)?,
    };
    check_model(info, &model)?;
    Ok((info, model))
}

fn check_model(info: &TaskInfo, model: &Model) -> Result<(), EnvError> {
    let mismatch = |reason: String| EnvError::ModelMismatch {
        path: model.path().display().to_string(),
        task: info.name.to_string(),
        reason,
    };
    let got = (model.nq(), model.nv(), model.nu());
    if got != (info.nq, info.nv, info.nu) {
        return Err(mismatch(format!(
            "expected nq={} nv={} nu={}, the model has nq={} nv={} nu={}",
            info.nq, info.nv, info.nu, got.0, got.1, got.2
        )));
    }
    Ids::lookup(info.kind, model).map_err(|e| mismatch(e.to_string()))?;
    Ok(())
}

/// Ids of the named bodies and sites a task's rules use.
#[derive(Debug, Clone, Copy, Default)]
struct Ids {
    a: usize,
    b: usize,
    c: usize,
}

impl Ids {
    fn lookup(kind: TaskKind, m: &Model) -> Result<Ids, crate::sim::SimError> {
        Ok(match kind {
            TaskKind::Hopper => Ids::default(),
            TaskKind::Reacher => Ids {
                a: m.id(ObjKind::Body, "fingertip")?,
                b: m.id(ObjKind::Body, "target")?,
                c: 0,
            },
            TaskKind::Pusher => Ids {
                a: m.id(ObjKind::Body, "tips_arm")?,
                b: m.id(ObjKind::Body, "object")?,
                c: m.id(ObjKind::Body, "goal")?,
            },
            TaskKind::Thrower => Ids {
                a: m.id(ObjKind::Body, "r_wrist_roll_link")?,
                b: m.id(ObjKind::Body, "ball")?,
                c: m.id(ObjKind::Body, "goal")?,
            },
            TaskKind::DoublePendulum => Ids {
                a: m.id(ObjKind::Site, "tip")?,
                b: 0,
                c: 0,
            },
        })
    }
}

/// A MuJoCo task as an [`Env`].
pub struct MujocoEnv {
    info: &'static TaskInfo,
    data: Data,
    ids: Ids,
    /// Environment step length in seconds (`timestep * frame_skip`).
    dt: f64,
    steps: usize,
    /// Thrower: where the ball first dropped below z = -0.25 (gym's `ball_hit_location`).
    ball_landing: Option<[f64; 3]>,
}

fn norm(v: &[f64]) -> f64 {
    v.iter().map(|x| x * x).sum::<f64>().sqrt()
}
fn sub3(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn sq_norm(a: &[f64]) -> f64 {
    a.iter().map(|x| x * x).sum()
}
fn uniform(rng: &mut dyn RngCore, low: f64, high: f64) -> f64 {
    low + (high - low) * rng.gen::<f64>()
}

impl MujocoEnv {
    /// A fresh environment of task `info` on `model` (already checked by `load_task_model`).
    pub fn new(info: &'static TaskInfo, model: Arc<Model>) -> Result<MujocoEnv, EnvError> {
        check_model(info, &model)?;
        let ids = Ids::lookup(info.kind, &model)?;
        let dt = model.timestep() * info.frame_skip as f64;
        let data = Data::new(model)?;
        Ok(MujocoEnv {
            info,
            data,
            ids,
            dt,
            steps: 0,
            ball_landing: None,
        })
    }

    /// Loads task `name` (built-in model, or `model_path`) and makes one environment.
    pub fn make(name: &str, model_path: Option<&Path>) -> Result<MujocoEnv, EnvError> {
        let (info, model) = load_task_model(name, model_path)?;
        MujocoEnv::new(info, model)
    }

    /// The simulation state (for rendering and for tests).
    pub fn data(&self) -> &Data {
        &self.data
    }
    /// Mutable simulation state (for rendering, which updates MuJoCo's scene from it).
    pub fn data_mut(&mut self) -> &mut Data {
        &mut self.data
    }
    /// Environment step length in seconds.
    pub fn dt(&self) -> f64 {
        self.dt
    }

    /// Sets the simulator to the state whose verification state is `state`, for the tasks whose
    /// verification state determines it: the double pendulum (`qpos ⊕ qvel`), Hopper
    /// (`qpos[1..] ⊕ qvel`; its forward position `qpos[0]` is kept, nothing depends on it) and
    /// Reacher (joint angles and target as `qpos`, joint velocities as `qvel`, the target at
    /// rest as in gym's reset; the given fingertip − target is *not* used, it follows from the
    /// rest, so the state read back differs there unless `state` was consistent) and Pusher
    /// (the arm's `qpos` and `qvel`, the object's x-y through its slides, at rest; the tip and
    /// the object's height follow). Thrower's verification state holds the flying ball's
    /// position, which no state maps back from: `None`, and the state is left unchanged. Used to start rollouts
    /// uniformly in a benchmark's S0 (`learn::unknown`, `reset = "s0"`).
    pub fn set_verification_state(&mut self, state: &[f64]) -> Option<Result<(), EnvError>> {
        if state.len() != self.info.verif_dim {
            return None;
        }
        let nq = self.data.qpos().len();
        let qpos_from = match self.info.kind {
            TaskKind::DoublePendulum => 0,
            TaskKind::Hopper => 1,
            TaskKind::Reacher => {
                self.data.qpos_mut().copy_from_slice(&state[..4]);
                let qvel = self.data.qvel_mut();
                qvel[..2].copy_from_slice(&state[4..6]);
                qvel[2..].fill(0.0);
                return Some(self.data.forward().map_err(EnvError::from));
            }
            // Pusher: the arm's qpos and qvel, and the object's x-y through its slides (the
            // object at rest, the goal at its reset place); the tip and the object's height
            // follow.
            TaskKind::Pusher => {
                let qpos = self.data.qpos_mut();
                qpos[..7].copy_from_slice(&state[..7]);
                qpos[7..].fill(0.0);
                let qvel = self.data.qvel_mut();
                qvel[..7].copy_from_slice(&state[7..14]);
                qvel[7..].fill(0.0);
                if let Err(e) = self.data.forward() {
                    return Some(Err(e.into()));
                }
                let base = self.data.xpos(self.ids.b);
                // gym's slide order (y, x), as in the reset.
                self.data.qpos_mut()[7] = state[18] - base[1];
                self.data.qpos_mut()[8] = state[17] - base[0];
                return Some(self.data.forward().map_err(EnvError::from));
            }
            TaskKind::Thrower => return None,
        };
        let split = nq - qpos_from;
        self.data.qpos_mut()[qpos_from..].copy_from_slice(&state[..split]);
        self.data.qvel_mut().copy_from_slice(&state[split..]);
        Some(self.data.forward().map_err(EnvError::from))
    }

    /// Hopper-v2's healthy rule, as a termination test on the current state.
    fn hopper_terminated(&self) -> bool {
        let (qpos, qvel) = (self.data.qpos(), self.data.qvel());
        let finite = qpos.iter().chain(qvel).all(|x| x.is_finite());
        let bounded = qpos[2..].iter().chain(qvel).all(|x| x.abs() < 100.0);
        let (height, angle) = (qpos[1], qpos[2]);
        !(finite && bounded && height > 0.7 && angle.abs() < 0.2)
    }

    /// Pre-step reward of Reacher, Pusher and Thrower (gym computes these before stepping).
    fn pre_step_reward(&mut self, action: &[f64]) -> f64 {
        let d = &self.data;
        let ctrl_cost = sq_norm(action);
        match self.info.kind {
            TaskKind::Reacher => {
                let v = sub3(d.xpos(self.ids.a), d.xpos(self.ids.b));
                -norm(&v) - ctrl_cost
            }
            TaskKind::Pusher => {
                let (tip, obj, goal) = (d.xpos(self.ids.a), d.xpos(self.ids.b), d.xpos(self.ids.c));
                let near = -norm(&sub3(obj, tip));
                let dist = -norm(&sub3(obj, goal));
                dist + 0.1 * (-ctrl_cost) + 0.5 * near
            }
            TaskKind::Thrower => {
                let (ball, goal) = (d.xpos(self.ids.b), d.xpos(self.ids.c));
                if self.ball_landing.is_none() && ball[2] < -0.25 {
                    self.ball_landing = Some(ball);
                }
                let at = self.ball_landing.unwrap_or(ball);
                let dist = -norm(&[at[0] - goal[0], at[1] - goal[1]]);
                dist - 0.002 * ctrl_cost
            }
            TaskKind::Hopper | TaskKind::DoublePendulum => 0.0,
        }
    }
}

impl Env for MujocoEnv {
    fn info(&self) -> &'static TaskInfo {
        self.info
    }

    fn reset(&mut self, rng: &mut dyn RngCore) -> Result<(), EnvError> {
        self.data.reset()?;
        self.steps = 0;
        self.ball_landing = None;
        let qpos0: Vec<f64> = self.data.model().qpos0().to_vec();
        let nv = self.data.model().nv();
        match self.info.kind {
            TaskKind::Hopper => {
                for (q, q0) in self.data.qpos_mut().iter_mut().zip(&qpos0) {
                    *q = q0 + uniform(rng, -0.005, 0.005);
                }
                for v in self.data.qvel_mut() {
                    *v = uniform(rng, -0.005, 0.005);
                }
            }
            TaskKind::Reacher => {
                let goal = loop {
                    let g = [uniform(rng, -0.2, 0.2), uniform(rng, -0.2, 0.2)];
                    if norm(&g) < 0.2 {
                        break g;
                    }
                };
                let qpos = self.data.qpos_mut();
                for (q, q0) in qpos.iter_mut().zip(&qpos0) {
                    *q = q0 + uniform(rng, -0.1, 0.1);
                }
                qpos[2] = goal[0];
                qpos[3] = goal[1];
                let qvel = self.data.qvel_mut();
                for v in qvel.iter_mut() {
                    *v = uniform(rng, -0.005, 0.005);
                }
                qvel[2] = 0.0;
                qvel[3] = 0.0;
            }
            TaskKind::Pusher => {
                let goal = [0.0, 0.0];
                let cylinder = loop {
                    let c = [uniform(rng, -0.3, 0.0), uniform(rng, -0.2, 0.2)];
                    if norm(&[c[0] - goal[0], c[1] - goal[1]]) > 0.17 {
                        break c;
                    }
                };
                let qpos = self.data.qpos_mut();
                qpos.copy_from_slice(&qpos0);
                // gym writes these into the object's and goal's slides in XML order (y, x).
                qpos[7] = cylinder[0];
                qpos[8] = cylinder[1];
                qpos[9] = goal[0];
                qpos[10] = goal[1];
                let qvel = self.data.qvel_mut();
                for v in qvel.iter_mut() {
                    *v = uniform(rng, -0.005, 0.005);
                }
                qvel[nv - 4..].iter_mut().for_each(|v| *v = 0.0);
            }
            TaskKind::Thrower => {
                let goal = [uniform(rng, -0.3, 0.3), uniform(rng, -0.3, 0.3)];
                let qpos = self.data.qpos_mut();
                qpos.copy_from_slice(&qpos0);
                qpos[7] = goal[0];
                qpos[8] = goal[1];
                let qvel = self.data.qvel_mut();
                for v in qvel.iter_mut() {
                    *v = uniform(rng, -0.005, 0.005);
                }
                qvel[7..].iter_mut().for_each(|v| *v = 0.0);
            }
            TaskKind::DoublePendulum => {
                for (q, q0) in self.data.qpos_mut().iter_mut().zip(&qpos0) {
                    *q = q0 + uniform(rng, -0.1, 0.1);
                }
                for v in self.data.qvel_mut() {
                    let z: f64 = rng.sample(StandardNormal);
                    *v = 0.1 * z;
                }
            }
        }
        self.data.forward()?;
        Ok(())
    }

    fn observation(&self, out: &mut [f64]) {
        assert_eq!(out.len(), self.info.obs_dim, "observation buffer length");
        let d = &self.data;
        let (qpos, qvel) = (d.qpos(), d.qvel());
        match self.info.kind {
            TaskKind::Hopper => {
                out[..5].copy_from_slice(&qpos[1..]);
                for (o, v) in out[5..].iter_mut().zip(qvel) {
                    *o = v.clamp(-10.0, 10.0);
                }
            }
            TaskKind::Reacher => {
                out[0] = qpos[0].cos();
                out[1] = qpos[1].cos();
                out[2] = qpos[0].sin();
                out[3] = qpos[1].sin();
                out[4..6].copy_from_slice(&qpos[2..4]);
                out[6..8].copy_from_slice(&qvel[..2]);
                out[8..11].copy_from_slice(&sub3(d.xpos(self.ids.a), d.xpos(self.ids.b)));
            }
            TaskKind::Pusher | TaskKind::Thrower => {
                out[..7].copy_from_slice(&qpos[..7]);
                out[7..14].copy_from_slice(&qvel[..7]);
                out[14..17].copy_from_slice(&d.xpos(self.ids.a));
                out[17..20].copy_from_slice(&d.xpos(self.ids.b));
                out[20..23].copy_from_slice(&d.xpos(self.ids.c));
            }
            TaskKind::DoublePendulum => {
                out[0] = qpos[0];
                out[1] = qpos[1].sin();
                out[2] = qpos[2].sin();
                out[3] = qpos[1].cos();
                out[4] = qpos[2].cos();
                for (o, v) in out[5..8].iter_mut().zip(qvel) {
                    *o = v.clamp(-10.0, 10.0);
                }
                for (o, f) in out[8..11].iter_mut().zip(d.qfrc_constraint()) {
                    *o = f.clamp(-10.0, 10.0);
                }
            }
        }
    }

    fn verification_state(&self, out: &mut [f64]) {
        assert_eq!(
            out.len(),
            self.info.verif_dim,
            "verification state buffer length"
        );
        let d = &self.data;
        let (qpos, qvel) = (d.qpos(), d.qvel());
        match self.info.kind {
            // The observation without gym's velocity clipping: the verifier needs the physical
            // state, and the clip is an observation artefact.
            TaskKind::Hopper => {
                out[..5].copy_from_slice(&qpos[1..]);
                out[5..].copy_from_slice(qvel);
            }
            // gym's observation with the joint angles themselves in place of their cos and sin
            // (see `TaskInfo::verif_coords` in `tasks.rs` for why).
            TaskKind::Reacher => {
                out[..2].copy_from_slice(&qpos[..2]);
                out[2..4].copy_from_slice(&qpos[2..4]);
                out[4..6].copy_from_slice(&qvel[..2]);
                out[6..9].copy_from_slice(&sub3(d.xpos(self.ids.a), d.xpos(self.ids.b)));
            }
            // The observation without the goal position, which never moves in Pusher.
            TaskKind::Pusher => {
                out[..7].copy_from_slice(&qpos[..7]);
                out[7..14].copy_from_slice(&qvel[..7]);
                out[14..17].copy_from_slice(&d.xpos(self.ids.a));
                out[17..20].copy_from_slice(&d.xpos(self.ids.b));
            }
            // Arm joints, the ball's x-y offset from the goal and its height, the goal's x-y
            // (its height is constant; see `TaskInfo::verif_coords` in `tasks.rs` for why the
            // offset).
            TaskKind::Thrower => {
                out[..7].copy_from_slice(&qpos[..7]);
                out[7..14].copy_from_slice(&qvel[..7]);
                let (ball, goal) = (d.xpos(self.ids.b), d.xpos(self.ids.c));
                out[14] = ball[0] - goal[0];
                out[15] = ball[1] - goal[1];
                out[16] = ball[2];
                out[17] = goal[0];
                out[18] = goal[1];
            }
            TaskKind::DoublePendulum => {
                out[..3].copy_from_slice(qpos);
                out[3..].copy_from_slice(qvel);
            }
        }
    }

    fn step(&mut self, action: &[f64]) -> Result<Transition, EnvError> {
        if action.len() != self.info.act_dim {
            return Err(EnvError::ActionShape {
                task: self.info.name.to_string(),
                got: action.len(),
                expected: self.info.act_dim,
            });
        }
        if action.iter().any(|a| !a.is_finite()) {
            return Ok(Transition {
                reward: 0.0,
                terminated: false,
                diverged: true,
            });
        }
        let pre_reward = self.pre_step_reward(action);
        let x_before = self.data.qpos()[0];
        self.data.set_ctrl(action)?;
        let status = self.data.step_n(self.info.frame_skip)?;
        self.steps += 1;
        let diverged = matches!(status, StepStatus::Diverged { .. });
        let (reward, terminated) = match self.info.kind {
            TaskKind::Hopper => {
                let x_after = self.data.qpos()[0];
                let reward = (x_after - x_before) / self.dt + 1.0 - 1e-3 * sq_norm(action);
                (reward, self.hopper_terminated())
            }
            TaskKind::DoublePendulum => {
                let tip = self.data.site_xpos(self.ids.a);
                let (x, y) = (tip[0], tip[2]);
                let qvel = self.data.qvel();
                let dist_penalty = 0.01 * x * x + (y - 2.0) * (y - 2.0);
                let vel_penalty = 1e-3 * qvel[1] * qvel[1] + 5e-3 * qvel[2] * qvel[2];
                (10.0 - dist_penalty - vel_penalty, y <= 1.0)
            }
            TaskKind::Reacher | TaskKind::Pusher | TaskKind::Thrower => (pre_reward, false),
        };
        Ok(Transition {
            reward,
            terminated,
            diverged,
        })
    }

    fn steps(&self) -> usize {
        self.steps
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::env::TASKS;
    use rand::SeedableRng;
    use rand_chacha::ChaCha8Rng;

    #[test]
    fn every_task_has_gym_dimensions_and_the_papers_verification_dims() {
        let expected = [
            ("hopper", 11, 3, 11),
            ("reacher", 11, 2, 9),
            ("pusher", 23, 7, 20),
            ("thrower", 23, 7, 19),
            ("double-pendulum", 11, 1, 6),
        ];
        assert_eq!(TASKS.len(), expected.len());
        for (name, obs, act, verif) in expected {
            let mut env = MujocoEnv::make(name, None).unwrap();
            let info = env.info();
            assert_eq!(
                (info.obs_dim, info.act_dim, info.verif_dim),
                (obs, act, verif),
                "{name}"
            );
            assert_eq!(
                info.verif_coords.len(),
                verif,
                "{name} documents each coordinate"
            );
            assert_eq!(env.data().model().nu(), act, "{name}: actuators");
            let mut rng = ChaCha8Rng::seed_from_u64(1);
            env.reset(&mut rng).unwrap();
            let mut o = vec![f64::NAN; obs];
            env.observation(&mut o);
            assert!(o.iter().all(|x| x.is_finite()), "{name}: {o:?}");
            let mut v = vec![f64::NAN; verif];
            env.verification_state(&mut v);
            assert!(v.iter().all(|x| x.is_finite()), "{name}: {v:?}");
            let t = env.step(&vec![0.0; act]).unwrap();
            assert!(t.reward.is_finite() && !t.diverged, "{name}: {t:?}");
        }
    }

    #[test]
    fn action_ranges_match_gym() {
        let range = |name: &str| {
            MujocoEnv::make(name, None)
                .unwrap()
                .data()
                .model()
                .ctrl_range()
        };
        assert_eq!(range("hopper"), vec![(-1.0, 1.0); 3]);
        assert_eq!(range("reacher"), vec![(-1.0, 1.0); 2]);
        assert_eq!(range("pusher"), vec![(-2.0, 2.0); 7]);
        let thrower = range("thrower");
        assert_eq!(&thrower[..4], &[(-10.0, 10.0); 4]);
        assert_eq!(&thrower[4..], &[(-15.0, 15.0); 3]);
        assert_eq!(range("double-pendulum"), vec![(-1.0, 1.0)]);
    }

    #[test]
    fn hopper_reset_is_qpos0_plus_small_noise_and_healthy() {
        let mut env = MujocoEnv::make("hopper", None).unwrap();
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        env.reset(&mut rng).unwrap();
        let qpos = env.data().qpos().to_vec();
        let q0 = [0.0, 1.25, 0.0, 0.0, 0.0, 0.0];
        for (q, r) in qpos.iter().zip(q0) {
            assert!((q - r).abs() <= 0.005, "{qpos:?}");
        }
        assert!(env.data().qvel().iter().all(|v| v.abs() <= 0.005));
        assert!(!env.hopper_terminated());
    }

    #[test]
    fn hopper_terminates_when_too_low_or_tilted_or_unbounded() {
        let mut env = MujocoEnv::make("hopper", None).unwrap();
        env.reset(&mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        let healthy = env.data().qpos().to_vec();
        let mut check = |edit: &dyn Fn(&mut [f64], &mut [f64]), want: bool| {
            env.data_mut().qpos_mut().copy_from_slice(&healthy);
            env.data_mut().qvel_mut().iter_mut().for_each(|v| *v = 0.0);
            let (q, v) = {
                let d = env.data_mut();
                let mut q = d.qpos().to_vec();
                let mut v = d.qvel().to_vec();
                edit(&mut q, &mut v);
                (q, v)
            };
            env.data_mut().qpos_mut().copy_from_slice(&q);
            env.data_mut().qvel_mut().copy_from_slice(&v);
            assert_eq!(env.hopper_terminated(), want, "qpos {q:?} qvel {v:?}");
        };
        check(&|_, _| {}, false);
        check(&|q, _| q[1] = 0.7, true); // height must be strictly above 0.7
        check(&|q, _| q[1] = 0.71, false);
        check(&|q, _| q[2] = 0.2, true); // |angle| < 0.2
        check(&|q, _| q[2] = -0.21, true);
        check(&|q, _| q[2] = 0.19, false);
        check(&|_, v| v[3] = 100.0, true); // |state[2:]| < 100
        check(&|_, v| v[0] = 99.0, false);
        check(&|q, _| q[0] = 1000.0, false); // rootx is not bounded
        check(&|_, v| v[1] = f64::NAN, true);
    }

    #[test]
    fn hopper_with_zero_action_eventually_falls_and_terminates() {
        let mut env = MujocoEnv::make("hopper", None).unwrap();
        env.reset(&mut ChaCha8Rng::seed_from_u64(0)).unwrap();
        let mut terminated_at = None;
        for t in 0..1000 {
            let tr = env.step(&[0.0; 3]).unwrap();
            assert!(!tr.diverged);
            if tr.terminated {
                terminated_at = Some(t);
                break;
            }
        }
        let t = terminated_at.expect("an unactuated hopper falls over");
        assert!(t > 5, "it does not fall instantly (t = {t})");
        let height = env.data().qpos()[1];
        let angle = env.data().qpos()[2];
        assert!(height <= 0.7 || angle.abs() >= 0.2);
    }

    #[test]
    fn hopper_reward_is_forward_velocity_plus_alive_bonus_minus_control_cost() {
        let mut env = MujocoEnv::make("hopper", None).unwrap();
        env.reset(&mut ChaCha8Rng::seed_from_u64(5)).unwrap();
        let x0 = env.data().qpos()[0];
        let a = [0.5, -0.3, 0.1];
        let t = env.step(&a).unwrap();
        let x1 = env.data().qpos()[0];
        let want = (x1 - x0) / 0.008 + 1.0 - 1e-3 * (0.25 + 0.09 + 0.01);
        assert!((t.reward - want).abs() < 1e-12, "{} vs {want}", t.reward);
        assert_eq!(env.steps(), 1);
        assert!(
            (env.data().time() - 0.008).abs() < 1e-12,
            "frame skip 4 x 0.002 s"
        );
    }

    #[test]
    fn reacher_goal_is_inside_the_disc_and_target_velocity_is_zero() {
        let mut env = MujocoEnv::make("reacher", None).unwrap();
        for seed in 0..50 {
            env.reset(&mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
            let q = env.data().qpos();
            assert!((q[2] * q[2] + q[3] * q[3]).sqrt() < 0.2);
            assert_eq!(&env.data().qvel()[2..], &[0.0, 0.0]);
        }
    }

    #[test]
    fn reacher_verification_state_is_the_observation_with_angles_for_cos_and_sin() {
        let mut env = MujocoEnv::make("reacher", None).unwrap();
        env.reset(&mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        env.step(&[0.5, -0.5]).unwrap();
        let (mut obs, mut v) = (vec![0.0; 11], vec![0.0; 9]);
        env.observation(&mut obs);
        env.verification_state(&mut v);
        let q = env.data().qpos();
        assert_eq!(&v[..4], &q[..4], "angles, then the target");
        for j in 0..2 {
            assert!((obs[j] - v[j].cos()).abs() < 1e-12 && (obs[2 + j] - v[j].sin()).abs() < 1e-12);
        }
        assert_eq!(
            &v[4..],
            &obs[6..],
            "joint velocities and fingertip − target as in gym"
        );
    }

    /// One step of `task` from a seeded reset with `action`: the verification state after it as
    /// `step` leaves it, the same step's state with the kinematics of the joints before its last
    /// substep (`mj_forward` there), and after `mj_forward` at the step's end.
    fn body_position_timings(task: &str, action: &[f64]) -> [Vec<f64>; 3] {
        let mut env = MujocoEnv::make(task, None).unwrap();
        env.reset(&mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        let mut manual = MujocoEnv::make(task, None).unwrap();
        manual.reset(&mut ChaCha8Rng::seed_from_u64(3)).unwrap();
        env.step(action).unwrap();
        let n = env.info.verif_dim;
        let mut after = vec![0.0; n];
        env.verification_state(&mut after);
        let skip = manual.info.frame_skip;
        manual.data_mut().set_ctrl(action).unwrap();
        manual.data_mut().step_n(skip - 1).unwrap();
        manual.data_mut().forward().unwrap();
        let mut before_last = vec![0.0; n];
        manual.verification_state(&mut before_last);
        manual.data_mut().step_n(1).unwrap();
        // The same step, up to the rounding the extra `mj_forward` brings into the solver's
        // warm start.
        for (a, b) in manual.data().qpos().iter().zip(env.data().qpos()) {
            assert!((a - b).abs() < 1e-12, "{task}: the same step");
        }
        env.data_mut().forward().unwrap();
        let mut fresh = vec![0.0; n];
        env.verification_state(&mut fresh);
        [after, before_last, fresh]
    }

    #[test]
    fn body_positions_after_a_step_lag_the_joints_as_in_gym() {
        // gym reads `get_body_com` after `do_simulation` without `mj_forward`; so do we. With
        // the Euler integrator (Pusher, Thrower) `mj_step` computes the kinematics before it
        // integrates: the bodies are where the joints were one substep earlier.
        for (task, bodies) in [("pusher", 14..20), ("thrower", 14..19)] {
            let [after, before_last, fresh] = body_position_timings(task, &[2.0; 7]);
            for i in bodies.clone() {
                assert!(
                    (after[i] - before_last[i]).abs() < 1e-10,
                    "{task} coordinate {i}: {after:?} {before_last:?}"
                );
            }
            let moved: f64 = bodies.map(|i| (fresh[i] - after[i]).abs()).sum();
            assert!(
                moved > 1e-6,
                "{task}: mj_forward moves the bodies by {moved}"
            );
            assert_eq!(&fresh[..14], &after[..14], "{task}: the joints");
        }
        // With RK4 (Reacher) the last kinematics are those of the last substep's fourth stage,
        // at the start plus one substep along the third stage's velocity: near the step's end,
        // not one substep behind.
        let [after, before_last, fresh] = body_position_timings("reacher", &[0.5, -0.5]);
        let gap = |a: &[f64], b: &[f64]| (6..8).map(|i| (a[i] - b[i]).abs()).sum::<f64>();
        assert!(gap(&after, &fresh) > 0.0);
        // Measured: 8.4e-7 m from the end, 1.5e-3 m from the joints one substep earlier.
        assert!(gap(&after, &fresh) < 1e-2 * gap(&after, &before_last));
        assert_eq!(&fresh[..6], &after[..6]);

        // After a reset, and after `set_verification_state` where it exists, the bodies are
        // where the joints are: `mj_forward` moves nothing.
        for task in ["reacher", "pusher", "thrower"] {
            let mut env = MujocoEnv::make(task, None).unwrap();
            let n = env.info.verif_dim;
            let read_then_forward = |env: &mut MujocoEnv| {
                let (mut before, mut after) = (vec![0.0; n], vec![0.0; n]);
                env.verification_state(&mut before);
                env.data_mut().forward().unwrap();
                env.verification_state(&mut after);
                (before, after)
            };
            env.reset(&mut ChaCha8Rng::seed_from_u64(4)).unwrap();
            let (reset, forwarded) = read_then_forward(&mut env);
            assert_eq!(reset, forwarded, "{task}: after a reset");
            // From a state one step on (whose bodies lagged), set back as a start.
            env.step(&vec![0.5; env.info.act_dim]).unwrap();
            let mut stepped = vec![0.0; n];
            env.verification_state(&mut stepped);
            if let Some(r) = env.set_verification_state(&stepped) {
                r.unwrap();
                let (set, forwarded) = read_then_forward(&mut env);
                assert_eq!(set, forwarded, "{task}: after set_verification_state");
            }
        }
    }

    #[test]
    fn thrower_verification_state_holds_ball_minus_goal_in_x_y() {
        let mut env = MujocoEnv::make("thrower", None).unwrap();
        for seed in 0..5 {
            env.reset(&mut ChaCha8Rng::seed_from_u64(seed)).unwrap();
            // Swing the arm for a while so that the ball moves (and the goal was random).
            for t in 0..30 {
                let a = if t < 15 { 5.0 } else { -5.0 };
                env.step(&[a, -a, 0.5 * a, a, 0.0, -a, a]).unwrap();
            }
            let (mut obs, mut v) = (vec![0.0; 23], vec![0.0; 19]);
            env.observation(&mut obs);
            env.verification_state(&mut v);
            let (ball, goal) = (&obs[17..20], &obs[20..23]);
            let d = env.data();
            assert_eq!(ball, d.xpos(env.ids.b), "gym's observation holds the ball");
            assert_eq!(goal, d.xpos(env.ids.c), "and the goal");
            assert_eq!(&v[..14], &obs[..14], "arm qpos and qvel");
            assert_eq!(v[14], ball[0] - goal[0], "seed {seed}");
            assert_eq!(v[15], ball[1] - goal[1], "seed {seed}");
            assert_eq!(v[16], ball[2]);
            assert_eq!(&v[17..], &goal[..2]);
            let q = d.qpos();
            // The goal body sits at (0.575, 0.5) plus its slides (qpos[8] is x, qpos[7] is y).
            assert!((v[17] - (0.575 + q[8])).abs() < 1e-12, "{v:?} {q:?}");
            assert!((v[18] - (0.5 + q[7])).abs() < 1e-12, "{v:?} {q:?}");
        }
    }

    #[test]
    fn set_verification_state_is_the_inverse_of_verification_state_where_it_exists() {
        for (task, n) in [("double-pendulum", 6), ("hopper", 11)] {
            let mut env = MujocoEnv::make(task, None).unwrap();
            env.reset(&mut ChaCha8Rng::seed_from_u64(5)).unwrap();
            let want: Vec<f64> = (0..n).map(|i| 0.01 * (i as f64 + 1.0)).collect();
            env.set_verification_state(&want).unwrap().unwrap();
            let mut got = vec![0.0; n];
            env.verification_state(&mut got);
            assert_eq!(got, want, "{task}");
        }
        // Reacher: the angles, target and joint velocities are set; fingertip − target follows.
        let mut env = MujocoEnv::make("reacher", None).unwrap();
        env.reset(&mut ChaCha8Rng::seed_from_u64(5)).unwrap();
        let want = [0.3, -0.4, 0.12, -0.05, 0.5, -0.6, 9.0, 9.0, 9.0];
        env.set_verification_state(&want).unwrap().unwrap();
        let mut got = [0.0; 9];
        env.verification_state(&mut got);
        assert_eq!(&got[..6], &want[..6]);
        assert_eq!(&env.data().qvel()[2..], &[0.0, 0.0]);
        // The fingertip of a (0.1, 0.11) arm at those angles, minus the target.
        let (q0, q1) = (want[0], want[1]);
        let tip = [
            0.1 * f64::cos(q0) + 0.11 * f64::cos(q0 + q1),
            0.1 * f64::sin(q0) + 0.11 * f64::sin(q0 + q1),
        ];
        assert!((got[6] - (tip[0] - want[2])).abs() < 1e-9, "{got:?}");
        assert!((got[7] - (tip[1] - want[3])).abs() < 1e-9, "{got:?}");
        // Pusher: the arm and the object's x-y are set; the tip and the object's height follow.
        let mut env = MujocoEnv::make("pusher", None).unwrap();
        env.reset(&mut ChaCha8Rng::seed_from_u64(5)).unwrap();
        let mut want = [0.0; 20];
        for (i, w) in want.iter_mut().enumerate().take(14) {
            *w = 0.01 * (i as f64 + 1.0);
        }
        want[17] = 0.55;
        want[18] = -0.22;
        env.set_verification_state(&want).unwrap().unwrap();
        let mut got = [0.0; 20];
        env.verification_state(&mut got);
        assert_eq!(&got[..14], &want[..14]);
        assert!(
            (got[17] - 0.55).abs() < 1e-12 && (got[18] + 0.22).abs() < 1e-12,
            "{got:?}"
        );
        assert!(
            (got[19] + 0.275).abs() < 1e-9,
            "the object rests on the table: {got:?}"
        );
        // Thrower's flying ball has no inverse map.
        let mut env = MujocoEnv::make("thrower", None).unwrap();
        let n = env.info().verif_dim;
        assert!(env.set_verification_state(&vec![0.0; n]).is_none());
    }

    #[test]
    fn resets_give_the_trajectories_of_mj_reset_data_on_every_task() {
        // `fast` resets only with `Data::reset`; `full` clears its data with `mj_resetData`
        // before each reset (so its reset starts from mj_resetData's buffer). Same seeds,
        // same actions: every step must agree bit for bit, over episodes that terminate,
        // diverge and run to the end.
        for info in TASKS.iter() {
            let mut fast = MujocoEnv::make(info.name, None).unwrap();
            let mut full = MujocoEnv::make(info.name, None).unwrap();
            let (mut rng_fast, mut rng_full) =
                (ChaCha8Rng::seed_from_u64(21), ChaCha8Rng::seed_from_u64(21));
            let mut actions = ChaCha8Rng::seed_from_u64(22);
            let range = fast.data().model().ctrl_range();
            let (od, sd) = (info.obs_dim, info.verif_dim);
            let bits = |v: &[f64]| v.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            let (mut ended_by_rule, mut diverged) = (0, 0);
            for episode in 0..6 {
                full.data_mut().reset_full().unwrap();
                fast.reset(&mut rng_fast).unwrap();
                full.reset(&mut rng_full).unwrap();
                for t in 0..info.max_episode_steps.min(200) {
                    if episode == 3 && t == 2 {
                        fast.data_mut().qvel_mut()[0] = 1e300;
                        full.data_mut().qvel_mut()[0] = 1e300;
                    }
                    let a: Vec<f64> = range
                        .iter()
                        .map(|&(lo, hi)| actions.gen_range(lo..=hi))
                        .collect();
                    let (x, y) = (fast.step(&a).unwrap(), full.step(&a).unwrap());
                    let label = format!("{} episode {episode} step {t}", info.name);
                    assert_eq!(x.reward.to_bits(), y.reward.to_bits(), "{label}");
                    assert_eq!(
                        (x.terminated, x.diverged),
                        (y.terminated, y.diverged),
                        "{label}"
                    );
                    assert_eq!(
                        bits(fast.data().qpos()),
                        bits(full.data().qpos()),
                        "{label}"
                    );
                    assert_eq!(
                        bits(fast.data().qvel()),
                        bits(full.data().qvel()),
                        "{label}"
                    );
                    let (mut o1, mut o2, mut s1, mut s2) =
                        (vec![0.0; od], vec![0.0; od], vec![0.0; sd], vec![0.0; sd]);
                    fast.observation(&mut o1);
                    full.observation(&mut o2);
                    fast.verification_state(&mut s1);
                    full.verification_state(&mut s2);
                    assert_eq!(bits(&o1), bits(&o2), "{label}");
                    assert_eq!(bits(&s1), bits(&s2), "{label}");
                    if x.diverged {
                        diverged += 1;
                        break;
                    }
                    if x.terminated {
                        ended_by_rule += 1;
                        break;
                    }
                }
            }
            assert_eq!(diverged, 1, "{}: the blown-up episode diverged", info.name);
            if matches!(info.kind, TaskKind::Hopper | TaskKind::DoublePendulum) {
                assert!(ended_by_rule > 0, "{}: some episode terminated", info.name);
            }
        }
    }

    #[test]
    fn non_finite_action_marks_the_step_diverged() {
        let mut env = MujocoEnv::make("hopper", None).unwrap();
        env.reset(&mut ChaCha8Rng::seed_from_u64(0)).unwrap();
        let t = env.step(&[f64::NAN, 0.0, 0.0]).unwrap();
        assert!(t.diverged);
    }

    #[test]
    fn exploding_simulation_is_reported_as_diverged() {
        let mut env = MujocoEnv::make("double-pendulum", None).unwrap();
        env.reset(&mut ChaCha8Rng::seed_from_u64(0)).unwrap();
        env.data_mut().qvel_mut()[1] = 1e300;
        let t = env.step(&[0.0]).unwrap();
        assert!(t.diverged, "{t:?}");
    }

    #[test]
    fn wrong_model_for_task_is_rejected_with_dimensions() {
        let dir = tempfile::tempdir().unwrap();
        let p = dir.path().join("reacher_as_hopper.xml");
        std::fs::write(&p, TASKS[1].model_xml).unwrap();
        let err = match MujocoEnv::make("hopper", Some(&p)) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("a reacher model must not pass as hopper"),
        };
        assert!(
            err.contains("reacher_as_hopper.xml") && err.contains("nq=6"),
            "{err}"
        );
    }
}

/// The renderer on the tasks' models and cameras (`sim::render` sits below the tasks).
#[cfg(test)]
mod render_tests {
    use super::*;
    use crate::sim::render::{RenderOptions, Renderer};
    use rand::SeedableRng;

    /// Number of distinct colours and the fraction of pixels that differ from the most
    /// common colour.
    fn colour_stats(rgb: &[u8]) -> (usize, f64) {
        let mut counts = std::collections::HashMap::new();
        for px in rgb.chunks_exact(3) {
            *counts.entry([px[0], px[1], px[2]]).or_insert(0usize) += 1;
        }
        let top = counts.values().copied().max().unwrap_or(0);
        let total = rgb.len() / 3;
        (counts.len(), 1.0 - top as f64 / total as f64)
    }

    #[test]
    fn rendered_hopper_frame_is_not_blank_and_follows_the_robot() {
        let mut env = MujocoEnv::make("hopper", None).unwrap();
        env.reset(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0))
            .unwrap();
        let opts = RenderOptions {
            width: 160,
            height: 120,
            ..RenderOptions::default()
        };
        let model = env.data().model().clone();
        let mut r = Renderer::new(&model, &opts, &env.info().camera).unwrap();
        let first = r.render(env.data_mut()).unwrap().to_vec();
        assert_eq!(first.len(), 160 * 120 * 3);
        let (colours, off_background) = colour_stats(&first);
        assert!(colours > 50, "a real scene has many colours, got {colours}");
        assert!(
            off_background > 0.2,
            "only {off_background} of the image differs from one colour"
        );

        // Bend the thigh: the tracked robot's picture must change.
        env.data_mut().qpos_mut()[3] = -1.2;
        env.data_mut().forward().unwrap();
        let bent = r.render(env.data_mut()).unwrap().to_vec();
        let changed = first.iter().zip(&bent).filter(|(a, b)| a != b).count();
        assert!(changed > 300, "only {changed} bytes changed");
    }

    #[test]
    fn absurd_image_size_is_refused() {
        let env = MujocoEnv::make("reacher", None).unwrap();
        let opts = RenderOptions {
            width: 0,
            height: 10,
            ..RenderOptions::default()
        };
        let err = Renderer::new(env.data().model(), &opts, &env.info().camera)
            .err()
            .unwrap();
        assert!(err.to_string().contains("0x10"), "{err}");
    }
}
