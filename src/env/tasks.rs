//! The registry of MuJoCo tasks: names, gym dimensions, verification-state dimensions and
//! their coordinates, model files, render cameras.

use crate::sim::render::CameraSpec;

/// Which task-specific rules an environment follows.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TaskKind {
    Hopper,
    Reacher,
    Pusher,
    Thrower,
    DoublePendulum,
}

/// Everything about a task that does not depend on a loaded model.
#[derive(Debug, Clone, PartialEq)]
pub struct TaskInfo {
    /// marvel's name (what the CLI takes).
    pub name: &'static str,
    pub kind: TaskKind,
    /// The gym task it models.
    pub gym_id: &'static str,
    /// File name under `models/` (the text is also built into the binary).
    pub model_file: &'static str,
    pub model_xml: &'static str,
    /// gym observation dimension.
    pub obs_dim: usize,
    /// Action dimension (number of actuators).
    pub act_dim: usize,
    /// Verification-state dimension (the paper's dimensions for Hopper, Reacher, Pusher,
    /// Thrower).
    pub verif_dim: usize,
    /// What each verification-state coordinate is.
    pub verif_coords: &'static [&'static str],
    /// Version of the verification-state layout (what each coordinate means), raised whenever
    /// `verif_coords` changes meaning. Files whose meaning depends on it (TVLG models, Marvel-loop
    /// runs, policies over the verification state) record `"<name>/<version>"` in their
    /// `state_layout` field ([`crate::benchmark::layout`]).
    pub layout_version: u32,
    /// Physics steps per environment step.
    pub frame_skip: usize,
    /// gym's `max_episode_steps` (the default rollout horizon).
    pub max_episode_steps: usize,
    /// Expected `nq`, `nv`, `nu` of the model (checked when a model file is loaded).
    pub nq: usize,
    pub nv: usize,
    pub nu: usize,
    pub camera: CameraSpec,
}

const PUSHER_COORDS: [&str; 20] = [
    "qpos r_shoulder_pan",
    "qpos r_shoulder_lift",
    "qpos r_upper_arm_roll",
    "qpos r_elbow_flex",
    "qpos r_forearm_roll",
    "qpos r_wrist_flex",
    "qpos r_wrist_roll",
    "qvel r_shoulder_pan",
    "qvel r_shoulder_lift",
    "qvel r_upper_arm_roll",
    "qvel r_elbow_flex",
    "qvel r_forearm_roll",
    "qvel r_wrist_flex",
    "qvel r_wrist_roll",
    "tips_arm x",
    "tips_arm y",
    "tips_arm z",
    "object x",
    "object y",
    "object z",
];
const THROWER_COORDS: [&str; 19] = [
    "qpos r_shoulder_pan",
    "qpos r_shoulder_lift",
    "qpos r_upper_arm_roll",
    "qpos r_elbow_flex",
    "qpos r_forearm_roll",
    "qpos r_wrist_flex",
    "qpos r_wrist_roll",
    "qvel r_shoulder_pan",
    "qvel r_shoulder_lift",
    "qvel r_upper_arm_roll",
    "qvel r_elbow_flex",
    "qvel r_forearm_roll",
    "qvel r_wrist_flex",
    "qvel r_wrist_roll",
    "ball - goal x",
    "ball - goal y",
    "ball z",
    "goal x",
    "goal y",
];

/// All tasks, in the order `marvel tasks` lists them.
pub static TASKS: [TaskInfo; 5] = [
    TaskInfo {
        name: "hopper",
        kind: TaskKind::Hopper,
        gym_id: "Hopper-v2",
        model_file: "hopper.xml",
        model_xml: include_str!("../../models/hopper.xml"),
        obs_dim: 11,
        act_dim: 3,
        verif_dim: 11,
        verif_coords: &[
            "qpos rootz (height)",
            "qpos rooty (torso angle)",
            "qpos thigh_joint",
            "qpos leg_joint",
            "qpos foot_joint",
            "qvel rootx",
            "qvel rootz",
            "qvel rooty",
            "qvel thigh_joint",
            "qvel leg_joint",
            "qvel foot_joint",
        ],
        layout_version: 1,
        frame_skip: 4,
        max_episode_steps: 1000,
        nq: 6,
        nv: 6,
        nu: 3,
        // gym's Hopper camera (hopper_v3.py DEFAULT_CAMERA_CONFIG: distance 3, look-at height
        // 1.15, elevation -20), tracking the torso from the side.
        camera: CameraSpec {
            track_body: Some("torso"),
            lookat: [0.0, 0.0, 1.15],
            distance: 3.0,
            azimuth: 90.0,
            elevation: -20.0,
        },
    },
    TaskInfo {
        name: "reacher",
        kind: TaskKind::Reacher,
        gym_id: "Reacher-v2",
        model_file: "reacher.xml",
        model_xml: include_str!("../../models/reacher.xml"),
        obs_dim: 11,
        act_dim: 2,
        // gym's 11 observation coordinates carry each joint angle as its cos and sin; here the
        // angles themselves (and the target, constant in an episode), 9 coordinates as in the
        // paper. A TVLG model is linear in the state: the angle advances linearly with its
        // velocity, while cos q near q = 0 is quadratic in q, so a Gaussian band around a linear
        // prediction of cos q misses its one-sided tail once the angles spread (0.55 % of the
        // states outside at coverage 5 with cos/sin; 0 with angles, `marvel experiment accuracy`).
        verif_dim: 9,
        verif_coords: &[
            "qpos joint0",
            "qpos joint1",
            "target x",
            "target y",
            "qvel joint0",
            "qvel joint1",
            "fingertip - target x",
            "fingertip - target y",
            "fingertip - target z",
        ],
        layout_version: 1,
        frame_skip: 2,
        max_episode_steps: 50,
        nq: 4,
        nv: 4,
        nu: 2,
        camera: CameraSpec {
            track_body: None,
            lookat: [0.0, 0.0, 0.0],
            distance: 0.9,
            azimuth: 90.0,
            elevation: -60.0,
        },
    },
    TaskInfo {
        name: "pusher",
        kind: TaskKind::Pusher,
        gym_id: "Pusher-v2",
        model_file: "pusher.xml",
        model_xml: include_str!("../../models/pusher.xml"),
        obs_dim: 23,
        act_dim: 7,
        verif_dim: 20,
        verif_coords: &PUSHER_COORDS,
        layout_version: 1,
        frame_skip: 5,
        max_episode_steps: 100,
        nq: 11,
        nv: 11,
        nu: 7,
        camera: CameraSpec {
            track_body: None,
            lookat: [0.2, -0.2, -0.2],
            distance: 2.2,
            azimuth: 135.0,
            elevation: -35.0,
        },
    },
    TaskInfo {
        name: "thrower",
        kind: TaskKind::Thrower,
        gym_id: "Thrower-v2",
        model_file: "thrower.xml",
        model_xml: include_str!("../../models/thrower.xml"),
        obs_dim: 23,
        act_dim: 7,
        // The ball's offset from the goal in x-y (as Reacher's fingertip − target), the ball's
        // height, and the goal's x-y (its height is constant). The reach property relates ball
        // and goal; with both as separate coordinates its atom `ball_x − goal_x` would be
        // evaluated on a box whose goal side alone spans the random goal's 0.61, so no policy
        // could verify. The offset is a coordinate, so the box of the offset itself is what
        // φ_reach checks. The map from (ball, goal) is linear and invertible: a linear policy
        // of this state is a linear policy of the (ball, goal) state.
        verif_dim: 19,
        verif_coords: &THROWER_COORDS,
        layout_version: 2,
        frame_skip: 5,
        max_episode_steps: 100,
        nq: 16,
        nv: 15,
        nu: 7,
        camera: CameraSpec {
            track_body: None,
            lookat: [0.3, 0.0, -0.2],
            distance: 2.8,
            azimuth: 135.0,
            elevation: -30.0,
        },
    },
    TaskInfo {
        name: "double-pendulum",
        kind: TaskKind::DoublePendulum,
        gym_id: "InvertedDoublePendulum-v2",
        model_file: "double_pendulum.xml",
        model_xml: include_str!("../../models/double_pendulum.xml"),
        obs_dim: 11,
        act_dim: 1,
        verif_dim: 6,
        verif_coords: &[
            "qpos slider (cart x)",
            "qpos hinge (lower pole angle)",
            "qpos hinge2 (upper pole angle, relative)",
            "qvel slider",
            "qvel hinge",
            "qvel hinge2",
        ],
        layout_version: 1,
        frame_skip: 5,
        max_episode_steps: 1000,
        nq: 3,
        nv: 3,
        nu: 1,
        camera: CameraSpec {
            track_body: None,
            lookat: [0.0, 0.0, 0.6],
            distance: 4.0,
            azimuth: 90.0,
            elevation: -10.0,
        },
    },
];

/// The task called `name`, or an error listing the known names.
pub fn find_task(name: &str) -> Result<&'static TaskInfo, super::EnvError> {
    TASKS
        .iter()
        .find(|t| t.name == name)
        .ok_or_else(|| super::EnvError::UnknownTask {
            name: name.to_string(),
            known: TASKS.iter().map(|t| t.name).collect::<Vec<_>>().join(", "),
        })
}

#[cfg(test)]
mod gym_physics {
    use super::TASKS;
    use crate::sim::model::{Integrator, Model};

    /// gym's physics options per model file: `(file, integrator, timestep, gravity, solver
    /// iterations, frame_skip)`. From gym's assets (openai/gym gym/envs/mujoco/assets: hopper.xml,
    /// reacher.xml, pusher.xml, thrower.xml up to gym 0.22; inverted_double_pendulum.xml as in
    /// Gymnasium) and the env classes' frame_skip. Where an XML leaves an option out, MuJoCo's
    /// default applies: gravity (0, 0, -9.81), 100 solver iterations.
    /// `(file, integrator, timestep, gravity, solver iterations, frame_skip)`.
    type GymPhysics = (&'static str, Integrator, f64, [f64; 3], usize, usize);

    const GYM: [GymPhysics; 5] = [
        (
            "hopper.xml",
            Integrator::Rk4,
            0.002,
            [0.0, 0.0, -9.81],
            100,
            4,
        ),
        (
            "reacher.xml",
            Integrator::Rk4,
            0.01,
            [0.0, 0.0, -9.81],
            100,
            2,
        ),
        (
            "pusher.xml",
            Integrator::Euler,
            0.01,
            [0.0, 0.0, 0.0],
            20,
            5,
        ),
        (
            "thrower.xml",
            Integrator::Euler,
            0.01,
            [0.0, 0.0, -9.81],
            20,
            5,
        ),
        (
            "double_pendulum.xml",
            Integrator::Rk4,
            0.01,
            [1e-5, 0.0, -9.81],
            100,
            5,
        ),
    ];

    #[test]
    fn every_model_file_has_gyms_integrator_timestep_gravity_iterations_and_frame_skip() {
        let dir = std::path::Path::new(env!("CARGO_MANIFEST_DIR")).join("models");
        let mut files: Vec<String> = std::fs::read_dir(&dir)
            .unwrap()
            .filter_map(|e| e.ok())
            .map(|e| e.file_name().to_string_lossy().into_owned())
            .filter(|n| n.ends_with(".xml"))
            .collect();
        files.sort();
        let mut listed: Vec<String> = GYM.iter().map(|g| g.0.to_string()).collect();
        listed.sort();
        assert_eq!(
            files, listed,
            "every model in models/ needs a row of gym's values"
        );
        for (file, integrator, timestep, gravity, iterations, frame_skip) in GYM {
            let model = Model::load(&dir.join(file)).unwrap();
            let o = model.physics_options();
            assert_eq!(o.integrator, integrator, "{file}: integrator");
            assert_eq!(o.timestep, timestep, "{file}: timestep");
            assert_eq!(o.gravity, gravity, "{file}: gravity");
            assert_eq!(o.iterations, iterations, "{file}: solver iterations");
            let task = TASKS.iter().find(|t| t.model_file == file).unwrap();
            assert_eq!(task.frame_skip, frame_skip, "{file}: frame_skip");
            // The text built into the binary is the file's.
            assert_eq!(
                task.model_xml,
                std::fs::read_to_string(dir.join(file)).unwrap(),
                "{file}"
            );
        }
    }
}
