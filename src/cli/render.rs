//! `marvel render`: a headless video of a policy on a MuJoCo task.
//!
//! The video shows rollouts 0, 1, 2, ... of the given seed, exactly as `marvel rollout` with
//! the same seed samples them, one after another until `--steps` environment steps have been
//! shown (an episode that terminates is followed by the next one, as in a gym viewer loop).
//! Frames are taken at the video's frame rate in simulated time ([`FrameClock`]), so the video
//! plays in real time for every task, also where a control step is longer than a frame (its
//! state is then shown for as many frames as it lasts); the first state of every episode is
//! always shown, with a tracking camera centered on its body.

use std::path::PathBuf;

use anyhow::Context;

use crate::env::mujoco::load_task_model;
use crate::env::{Env, MujocoEnv};
use crate::rollout::rollout_rng;
use crate::sim::render::{RenderOptions, Renderer};
use crate::video::frame_clock::FrameClock;
use crate::video::{write_png, VideoWriter};

/// Render a policy's rollouts on a MuJoCo task to a video (MP4 with ffmpeg, else GIF).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task name (see `marvel tasks`).
    pub task: String,
    /// Policy JSON file; without it actions are uniform over the action range.
    #[arg(long)]
    pub policy: Option<PathBuf>,
    /// Output video: `.mp4` (needs ffmpeg; falls back to `.gif` without it) or `.gif`.
    #[arg(long)]
    pub out: PathBuf,
    /// Seed (rollout i of the video is rollout i of `marvel rollout --seed S`).
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Environment steps to show (default: the task's episode length).
    #[arg(long, value_parser = super::flags::at_least_one)]
    pub steps: Option<usize>,
    /// Image width in pixels.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 640)]
    pub width: usize,
    /// Image height in pixels.
    #[arg(long, value_parser = super::flags::at_least_one, default_value_t = 480)]
    pub height: usize,
    /// Frames per second (of simulated time).
    #[arg(long, value_parser = super::flags::positive, default_value_t = 30.0)]
    pub fps: f64,
    /// Also write every frame as a PNG into this directory (created if missing).
    #[arg(long)]
    pub frames: Option<PathBuf>,
    /// Turn on shadows and reflections (slower with software rendering).
    #[arg(long)]
    pub shadows: bool,
    /// Use this MJCF file instead of the built-in model of the task.
    #[arg(long)]
    pub model: Option<PathBuf>,
    /// Print one JSON object instead of the summary line.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let (info, model) = load_task_model(&args.task, args.model.as_deref())?;
    let (policy, _, _) = super::load_policy(args.policy.as_deref(), info, &model.ctrl_range())?;
    anyhow::ensure!(
        args.fps.is_finite() && args.fps > 0.0,
        "--fps must be a positive number, got {}",
        args.fps
    );
    let steps = args.steps.unwrap_or(info.max_episode_steps);
    anyhow::ensure!(steps >= 1, "--steps must be at least 1");
    let options = RenderOptions {
        width: args.width,
        height: args.height,
        shadows: args.shadows,
        reflection: args.shadows,
    };
    let mut renderer = Renderer::new(&model, &options, &info.camera)?;
    if let Some(dir) = &args.frames {
        std::fs::create_dir_all(dir)
            .with_context(|| format!("cannot create frame directory {}", dir.display()))?;
    }
    let (mut video, target) = VideoWriter::create(&args.out, args.width, args.height, args.fps)?;
    let mut env = MujocoEnv::new(info, model.clone())?;
    let mut clock = FrameClock::new(args.fps);
    let mut obs = vec![0.0; info.obs_dim];
    let mut action = vec![0.0; info.act_dim];
    let bar = super::progress(steps as u64, "steps");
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
            if let Some(dir) = &args.frames {
                write_png(
                    &dir.join(format!("frame_{frame_index:05}.png")),
                    args.width,
                    args.height,
                    rgb,
                )?;
            }
            video.push(rgb)?;
            frame_index += 1;
        }
        Ok(())
    };
    while shown < steps {
        let mut rng = rollout_rng(args.seed, episode);
        env.reset(&mut rng)?;
        renderer.center_on_tracked_body(env.data_mut())?;
        emit(&mut renderer, &mut env, &mut video, clock.start_episode())?;
        loop {
            env.observation(&mut obs);
            policy.sample_action(&obs, &mut rng, &mut action);
            let tr = env.step(&action)?;
            shown += 1;
            bar.inc(1);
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
    bar.finish_and_clear();
    let frames = video.frames();
    video.finish()?;
    if args.json {
        println!(
            "{}",
            serde_json::json!({
                "task": info.name,
                "frames": frames,
                "width": args.width,
                "height": args.height,
                "fps": args.fps,
                "episodes": episode,
                "env_steps": shown,
                "output": target.display().to_string(),
            })
        );
        return Ok(());
    }
    println!(
        "{}: {} frames ({}x{}, {} fps) of {} episode(s), {} env steps; wrote {}",
        info.name,
        frames,
        args.width,
        args.height,
        args.fps,
        episode,
        shown,
        target.display()
    );
    Ok(())
}
