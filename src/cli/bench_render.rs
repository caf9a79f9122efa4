//! `marvel bench render TASK`: off-screen rendering speed (OSMesa, software OpenGL).
//!
//! One renderer for the task's model at the given size; an episode of `--frames` steps with
//! actions at the center of the control range. Each step's physics runs untimed; what is
//! timed is `Renderer::render` (MuJoCo's scene update, its OpenGL drawing through OSMesa and
//! the read-back of the RGB rows). Repeated `--rounds` times; the best round counts (filters
//! interference from other processes on a shared machine). Reported: frames per second, and
//! the process CPU time per frame (which other processes cannot inflate).

use std::time::Instant;

use rand::SeedableRng;

use crate::env::{Env, MujocoEnv};
use crate::sim::render::{RenderOptions, Renderer};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Task name (see `marvel tasks`).
    #[arg(default_value = "hopper")]
    pub task: String,
    /// Frames per round.
    #[arg(long, default_value_t = 200)]
    pub frames: usize,
    /// Repetitions; the best counts.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    /// Image width in pixels.
    #[arg(long, default_value_t = 640)]
    pub width: usize,
    /// Image height in pixels.
    #[arg(long, default_value_t = 480)]
    pub height: usize,
    /// Turn on shadows and reflections.
    #[arg(long)]
    pub shadows: bool,
}

/// Process CPU seconds (all threads).
fn process_cpu_seconds() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec out-pointer; CLOCK_PROCESS_CPUTIME_ID always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_PROCESS_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

pub fn run(a: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        a.frames >= 1 && a.rounds >= 1,
        "--frames and --rounds must be at least 1"
    );
    let mut env = MujocoEnv::make(&a.task, None)?;
    let options = RenderOptions {
        width: a.width,
        height: a.height,
        shadows: a.shadows,
        reflection: a.shadows,
    };
    let model = env.data().model().clone();
    let mut renderer = Renderer::new(&model, &options, &env.info().camera)?;
    let action: Vec<f64> = model
        .ctrl_range()
        .iter()
        .map(|r| 0.5 * (r.0 + r.1))
        .collect();
    let (mut best_wall, mut best_cpu) = (f64::INFINITY, f64::INFINITY);
    let mut checksum = 0u64;
    for _ in 0..a.rounds {
        env.reset(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0))?;
        renderer.center_on_tracked_body(env.data_mut())?;
        let (mut wall, mut cpu) = (0.0, 0.0);
        for _ in 0..a.frames {
            let tr = env.step(&action)?;
            if tr.terminated || tr.diverged {
                env.reset(&mut rand_chacha::ChaCha8Rng::seed_from_u64(0))?;
            }
            let (start, c0) = (Instant::now(), process_cpu_seconds());
            let rgb = renderer.render(env.data_mut())?;
            wall += start.elapsed().as_secs_f64();
            cpu += process_cpu_seconds() - c0;
            checksum = checksum.wrapping_add(rgb.iter().map(|&b| u64::from(b)).sum::<u64>());
        }
        best_wall = best_wall.min(wall);
        best_cpu = best_cpu.min(cpu);
    }
    println!(
        "bench render: {}, {}x{}{}, {} frames, best of {} rounds",
        a.task,
        a.width,
        a.height,
        if a.shadows { ", shadows" } else { "" },
        a.frames,
        a.rounds
    );
    println!(
        "  {:.1} frames/s   ({:.2} ms wall, {:.2} ms CPU per frame; pixel sum {checksum})",
        a.frames as f64 / best_wall,
        1e3 * best_wall / a.frames as f64,
        1e3 * best_cpu / a.frames as f64
    );
    Ok(())
}
