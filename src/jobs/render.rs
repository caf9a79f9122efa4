//! A headless video of a policy on a MuJoCo task (`marvel render`).
//!
//! The video shows rollouts 0, 1, 2, ... of the given seed, exactly as `marvel rollout` with
//! the same seed samples them, one after another until `steps` environment steps have been
//! shown (an episode that terminates is followed by the next one, as in a gym viewer loop).
//! Frames are taken at the video's frame rate in simulated time ([`FrameClock`]), so the video
//! plays in real time for every task, also where a control step is longer than a frame (its
//! state is then shown for as many frames as it lasts); the first state of every episode is
//! always shown, with a tracking camera centered on its body.

use std::path::PathBuf;

use anyhow::Context;
use serde::Serialize;

use super::{load_policy, Progress};
use crate::env::mujoco::load_task_model;
use crate::env::{Env, MujocoEnv};
use crate::rollout::rollout_rng;
use crate::sim::render::{RenderOptions, Renderer};
use crate::video::frame_clock::FrameClock;
use crate::video::{write_png, VideoWriter};

/// One video to render.
#[derive(Debug, Clone)]
pub struct RenderJob {
    /// Task name.
    pub task: String,
    /// Policy file; `None`: actions uniform over the action range.
    pub policy: Option<PathBuf>,
    /// The video: `.mp4` (needs ffmpeg; a `.gif` beside it without) or `.gif`.
    pub out: PathBuf,
    /// Rollout i of the video is rollout i of this seed.
    pub seed: u64,
    /// Environment steps to show; `None`: the task's episode length.
    pub steps: Option<usize>,
    pub width: usize,
    pub height: usize,
    /// Frames per second of simulated time.
    pub fps: f64,
    /// A directory to write every frame into as a PNG (created if missing).
    pub frames: Option<PathBuf>,
    /// Shadows and reflections.
    pub shadows: bool,
    /// An MJCF file in place of the task's built-in model.
    pub model: Option<PathBuf>,
}

/// What was rendered: the fields of `marvel render --json`.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct RenderSummary {
    pub task: String,
    pub frames: usize,
    pub width: usize,
    pub height: usize,
    pub fps: f64,
    pub episodes: usize,
    pub env_steps: usize,
    /// The video written (a `.gif` where ffmpeg was missing for an `.mp4`).
    pub output: String,
}

/// Renders the video.
pub fn run(job: &RenderJob, progress: &dyn Progress) -> anyhow::Result<RenderSummary> {
    let (info, model) = load_task_model(&job.task, job.model.as_deref())?;
    let (policy, _, _) = load_policy(job.policy.as_deref(), info, &model.ctrl_range())?;
    anyhow::ensure!(
        job.fps.is_finite() && job.fps > 0.0,
        "--fps must be a positive number, got {}",
        job.fps
    );
    let steps = job.steps.unwrap_or(info.max_episode_steps);
    anyhow::ensure!(steps >= 1, "--steps must be at least 1");
    let options = RenderOptions {
        width: job.width,
        height: job.height,
        shadows: job.shadows,
        reflection: job.shadows,
    };
    let mut renderer = Renderer::new(&model, &options, &info.camera)?;
    if let Some(dir) = &job.frames {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create frame directory {}", dir.display()))?;
    }
    let (mut video, target) = VideoWriter::create(&job.out, job.width, job.height, job.fps)?;
    let mut env = MujocoEnv::new(info, model.clone())?;
    let mut clock = FrameClock::new(job.fps);
    let mut obs = vec![0.0; info.obs_dim];
    let mut action = vec![0.0; info.act_dim];
    progress.begin("steps", steps as u64);
    let (mut shown, mut episode, mut frame_index) = (0usize, 0usize, 0usize);
    // Renders the current state once and shows it for `count` frames.
    let mut emit = |renderer: &mut Renderer,
                    env: &mut MujocoEnv,
                    video: &mut VideoWriter,
                    count: usize|
     -> anyhow::Result<()> {
        if count == 0 {
            return Ok(());
        }
        let rgb = renderer.render(env.data_mut())?;
        for _ in 0..count {
            if let Some(dir) = &job.frames {
                write_png(
                    &dir.join(format!("frame_{frame_index:05}.png")),
                    job.width,
                    job.height,
                    rgb,
                )?;
            }
            video.push(rgb)?;
            frame_index += 1;
        }
        Ok(())
    };
    while shown < steps {
        let mut rng = rollout_rng(job.seed, episode);
        env.reset(&mut rng)?;
        renderer.center_on_tracked_body(env.data_mut())?;
        emit(&mut renderer, &mut env, &mut video, clock.start_episode())?;
        loop {
            env.observation(&mut obs);
            policy.sample_action(&obs, &mut rng, &mut action);
            let tr = env.step(&action)?;
            shown += 1;
            progress.step();
            let t = env.steps() as f64 * env.dt();
            emit(&mut renderer, &mut env, &mut video, clock.frames_at(t))?;
            if tr.terminated
                || tr.diverged
                || shown >= steps
                || env.steps() >= info.max_episode_steps
            {
                break;
            }
        }
        episode += 1;
    }
    progress.end();
    let frames = video.frames();
    video.finish()?;
    Ok(RenderSummary {
        task: info.name.to_string(),
        frames,
        width: job.width,
        height: job.height,
        fps: job.fps,
        episodes: episode,
        env_steps: shown,
        output: target.display().to_string(),
    })
}
