//! `marvel render`: a headless video of a policy on a MuJoCo task (the job, and what the video
//! shows: [`crate::jobs::render`]).

use std::path::PathBuf;

use crate::jobs::render::RenderJob;

/// Render a policy's rollouts on a MuJoCo task to a video (MP4 with ffmpeg, else GIF).
#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task name (see `marvel tasks`).
    pub task: String,
    /// Policy file (JSON or ONNX); without it actions are uniform over the action range.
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
    let job = RenderJob {
        task: args.task,
        policy: args.policy,
        out: args.out,
        seed: args.seed,
        steps: args.steps,
        width: args.width,
        height: args.height,
        fps: args.fps,
        frames: args.frames,
        shadows: args.shadows,
        model: args.model,
    };
    let r = crate::jobs::render::run(&job, &super::Bars::default())?;
    if args.json {
        return super::print_json(&r);
    }
    println!(
        "{}: {} frames ({}x{}, {} fps) of {} episode(s), {} env steps; wrote {}",
        r.task, r.frames, r.width, r.height, r.fps, r.episodes, r.env_steps, r.output
    );
    Ok(())
}
