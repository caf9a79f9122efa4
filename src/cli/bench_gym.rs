//! `marvel bench gym`: the whole `marvel rollout` process against gymnasium's Python loop on
//! the same task, in the same run, per thread.
//!
//! For each task both have (Hopper, Reacher, Pusher, the inverted double pendulum; gymnasium
//! has no Thrower among its v5 tasks), each round runs, one after the other:
//!
//! * **marvel**: `marvel rollout TASK --threads 1` as a child process, timed from spawn to exit
//!   (start-up, model load, sampling, and writing the HDF5 log): uniform random actions (no
//!   policy), episodes ended by the task's rule or its horizon;
//! * **gymnasium**: `.venv/bin/python` on the bundled script (`bench_gym.py`): the v5 task's
//!   loop for the same number of steps, uniform random actions, reset when the episode is
//!   terminated or truncated, observations, actions and rewards kept in lists; only the loop
//!   is timed (not the interpreter, imports or `gym.make`), which favours gymnasium;
//! * **bare physics** on both sides: the same number of environment steps of `frame_skip`
//!   `mj_step` calls with random controls, reset every (marvel's mean episode length) steps
//!   (marvel's MuJoCo 2.2 through the FFI here, reset as `marvel rollout` resets, with
//!   `Data::reset`; pip's MuJoCo and its `mj_resetData` in the Python process), so the physics
//!   and the wrapper cost separate.
//!
//! The best round of each counts. `--cpu N` pins this process and its children to one core.

use std::path::PathBuf;
use std::process::Command;
use std::time::Instant;

use rand::{Rng, SeedableRng};

use crate::env::mujoco::load_task_model;
use crate::env::MujocoEnv;
use crate::sim::ffi;

/// gymnasium's side of the comparison.
const GYM_SCRIPT: &str = include_str!("bench_gym.py");

/// The tasks gymnasium has, with its v5 id.
const GYM_TASKS: [(&str, &str); 4] = [
    ("hopper", "Hopper-v5"),
    ("reacher", "Reacher-v5"),
    ("pusher", "Pusher-v5"),
    ("double-pendulum", "InvertedDoublePendulum-v5"),
];

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Tasks (default: every task gymnasium also has: hopper, reacher, pusher,
    /// double-pendulum).
    pub tasks: Vec<String>,
    /// Environment steps per measurement (about; marvel samples whole rollouts and gymnasium
    /// then runs exactly as many steps).
    #[arg(long, default_value_t = 20_000)]
    pub steps: usize,
    /// Repetitions of each measurement (interleaved); the best counts.
    #[arg(long, default_value_t = 3)]
    pub rounds: usize,
    #[arg(long, default_value_t = 0)]
    pub seed: u64,
    /// Pin this process and its children to this core (as `taskset -c N`).
    #[arg(long)]
    pub cpu: Option<usize>,
    /// The Python with `gymnasium[mujoco]` (default: .venv/bin/python here, else in the source
    /// tree marvel was built from; `.ci/install-deps` makes it).
    #[arg(long)]
    pub python: Option<PathBuf>,
}

fn python_path(arg: Option<PathBuf>) -> anyhow::Result<PathBuf> {
    if let Some(p) = arg {
        return Ok(p);
    }
    let here = PathBuf::from(".venv/bin/python");
    if here.exists() {
        return Ok(here);
    }
    let built = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join(".venv/bin/python");
    anyhow::ensure!(
        built.exists(),
        "no .venv/bin/python here or in {}: run .ci/install-deps, or give --python",
        env!("CARGO_MANIFEST_DIR")
    );
    Ok(built)
}

/// Pins this process (and so every child it starts) to one core.
fn pin_to(cpu: usize) -> anyhow::Result<()> {
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET and sched_setaffinity get a valid
    // pointer to it and its size.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        anyhow::ensure!(
            cpu < 8 * std::mem::size_of::<libc::cpu_set_t>(),
            "--cpu {cpu}: no such core"
        );
        libc::CPU_SET(cpu, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            anyhow::bail!("--cpu {cpu}: {}", std::io::Error::last_os_error());
        }
    }
    Ok(())
}

/// Wall-clock and CPU seconds of one measurement.
#[derive(Debug, Clone, Copy)]
struct Secs {
    wall: f64,
    cpu: f64,
}

impl Secs {
    const NONE: Secs = Secs {
        wall: f64::INFINITY,
        cpu: f64::INFINITY,
    };
    fn best(self, o: Secs) -> Secs {
        Secs {
            wall: self.wall.min(o.wall),
            cpu: self.cpu.min(o.cpu),
        }
    }
}

/// CPU seconds (user + system) of the waited-for children of this process.
fn children_cpu() -> f64 {
    // SAFETY: a zeroed rusage is a valid out-parameter.
    let mut u: libc::rusage = unsafe { std::mem::zeroed() };
    // SAFETY: a valid pointer to it.
    unsafe { libc::getrusage(libc::RUSAGE_CHILDREN, &mut u) };
    let t = |v: libc::timeval| v.tv_sec as f64 + v.tv_usec as f64 * 1e-6;
    t(u.ru_utime) + t(u.ru_stime)
}

/// CPU seconds of the calling thread.
fn thread_cpu() -> f64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: a valid timespec out-pointer; the clock always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_THREAD_CPUTIME_ID, &mut ts) };
    ts.tv_sec as f64 + ts.tv_nsec as f64 * 1e-9
}

/// One `marvel rollout` process: its wall and CPU time (the whole process, spawn to exit)
/// and the environment steps it sampled.
fn marvel_rollout(
    task: &str,
    n: usize,
    seed: u64,
    out: &std::path::Path,
) -> anyhow::Result<(Secs, usize)> {
    let exe = std::env::current_exe()?;
    let cpu = children_cpu();
    let start = Instant::now();
    let o = Command::new(exe)
        .args(["rollout", task, "--threads", "1", "--json"])
        .args(["--n", &n.to_string(), "--seed", &seed.to_string()])
        .arg("--out")
        .arg(out)
        .output()?;
    let secs = Secs {
        wall: start.elapsed().as_secs_f64(),
        cpu: children_cpu() - cpu,
    };
    anyhow::ensure!(
        o.status.success(),
        "marvel rollout {task} failed: {}",
        String::from_utf8_lossy(&o.stderr)
    );
    let v: serde_json::Value = serde_json::from_slice(&o.stdout)?;
    let steps = v["env_steps"]
        .as_u64()
        .ok_or_else(|| anyhow::anyhow!("marvel rollout --json printed no env_steps"))?;
    Ok((secs, steps as usize))
}

/// gymnasium's loop and bare loop in one Python process.
fn gym_side(
    python: &PathBuf,
    gym_id: &str,
    steps: usize,
    seed: u64,
    reset_every: usize,
) -> anyhow::Result<serde_json::Value> {
    let o = Command::new(python)
        .args(["-W", "ignore", "-c", GYM_SCRIPT, gym_id])
        .args([steps.to_string(), seed.to_string(), reset_every.to_string()])
        .output()
        .map_err(|e| anyhow::anyhow!("{}: {e} (run .ci/install-deps)", python.display()))?;
    anyhow::ensure!(
        o.status.success(),
        "{} on {gym_id} failed: {}",
        python.display(),
        String::from_utf8_lossy(&o.stderr)
    );
    Ok(serde_json::from_slice(&o.stdout)?)
}

/// marvel's bare loop: `steps` environment steps of `frame_skip` `mj_step` calls with uniform
/// random controls drawn beforehand, reset to the initial state every `reset_every` steps;
/// returns the time taken.
fn marvel_bare(task: &str, steps: usize, seed: u64, reset_every: usize) -> anyhow::Result<Secs> {
    let (info, model) = load_task_model(task, None)?;
    let range = model.ctrl_range();
    let mut env = MujocoEnv::new(info, model.clone())?;
    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(seed);
    let nu = range.len();
    let controls: Vec<f64> = (0..steps * nu)
        .map(|k| {
            let (lo, hi) = range[k % nu];
            let (lo, hi) = if lo.is_finite() && hi.is_finite() {
                (lo, hi)
            } else {
                (-1.0, 1.0)
            };
            rng.gen_range(lo..=hi)
        })
        .collect();
    let m = env.data().model().raw();
    let d = env.data_mut().raw();
    let (start, cpu) = (Instant::now(), thread_cpu());
    for t in 0..steps {
        if t % reset_every == 0 {
            env.data_mut().reset()?;
        }
        // SAFETY: a valid model/data pair; `ctrl` has `nu` entries and each row of `controls`
        // has `nu`.
        unsafe {
            std::ptr::copy_nonoverlapping(controls[t * nu..].as_ptr(), (*d).ctrl, nu);
            for _ in 0..info.frame_skip {
                ffi::mj_step(m, d);
            }
        }
    }
    Ok(Secs {
        wall: start.elapsed().as_secs_f64(),
        cpu: thread_cpu() - cpu,
    })
}

pub fn run(args: Args) -> anyhow::Result<()> {
    anyhow::ensure!(
        args.steps >= 1 && args.rounds >= 1,
        "--steps and --rounds must be at least 1"
    );
    if let Some(cpu) = args.cpu {
        pin_to(cpu)?;
    }
    let python = python_path(args.python.clone())?;
    let tasks: Vec<(String, &str)> = if args.tasks.is_empty() {
        GYM_TASKS.iter().map(|(t, g)| (t.to_string(), *g)).collect()
    } else {
        args.tasks
            .iter()
            .map(|t| {
                GYM_TASKS
                    .iter()
                    .find(|(name, _)| name == t)
                    .map(|(_, g)| (t.clone(), *g))
                    .ok_or_else(|| {
                        anyhow::anyhow!(
                            "task `{t}`: gymnasium has no v5 twin of it (it has hopper, reacher, pusher, double-pendulum; no Thrower)"
                        )
                    })
            })
            .collect::<anyhow::Result<_>>()?
    };
    let dir = tempfile_dir()?;
    let load_before = super::bench::load_average();
    println!(
        "bench gym: marvel rollout (whole process, 1 thread, HDF5 log) vs gymnasium's Python loop, \
         uniform random actions, best of {} interleaved rounds, cores {}, pinned to {}",
        args.rounds,
        super::cores(),
        args.cpu.map_or("none".to_string(), |c| format!("core {c}"))
    );
    println!(
        "  {:<16} {:>6} {:>9} {:>9} {:>12} {:>9} {:>9} {:>12} {:>10} {:>10}",
        "", "", "marvel", "gym", "ratio", "mj 2.2", "mj pip", "physics", "marvel", "gym"
    );
    println!(
        "  {:<16} {:>6} {:>9} {:>9} {:>12} {:>9} {:>9} {:>12} {:>10} {:>10}",
        "task",
        "steps",
        "steps/s",
        "steps/s",
        "wall (CPU)",
        "steps/s",
        "steps/s",
        "wall (CPU)",
        "µs/step",
        "µs/step"
    );
    let mut versions = String::new();
    for (task, gym_id) in &tasks {
        let out = dir.join(format!("{task}.h5"));
        // Warm-up, and the rollout count that gives about --steps steps.
        let (_, probe_steps) = marvel_rollout(task, 50, args.seed, &out)?;
        let n = (args.steps as f64 * 50.0 / probe_steps.max(1) as f64)
            .ceil()
            .max(1.0) as usize;
        let (mut marvel, mut gym, mut bare_m, mut bare_g) =
            (Secs::NONE, Secs::NONE, Secs::NONE, Secs::NONE);
        let mut steps = 0;
        for _ in 0..args.rounds {
            let (secs, s) = marvel_rollout(task, n, args.seed, &out)?;
            steps = s;
            let reset_every = steps.div_ceil(n).max(1);
            marvel = marvel.best(secs);
            let g = gym_side(&python, gym_id, steps, args.seed, reset_every)?;
            let f = |k: &str| g[k].as_f64().unwrap_or(f64::INFINITY);
            gym = gym.best(Secs {
                wall: f("env_seconds"),
                cpu: f("env_cpu"),
            });
            bare_g = bare_g.best(Secs {
                wall: f("bare_seconds"),
                cpu: f("bare_cpu"),
            });
            bare_m = bare_m.best(marvel_bare(task, steps, args.seed, reset_every)?);
            versions = format!(
                "gymnasium {}, its MuJoCo {}",
                g["gymnasium_version"].as_str().unwrap_or("?"),
                g["mujoco_version"].as_str().unwrap_or("?")
            );
        }
        let rate = |secs: f64| steps as f64 / secs;
        let us = |secs: f64| secs / steps as f64 * 1e6;
        let ratio = |a: Secs, b: Secs| format!("{:.2} ({:.2})", a.wall / b.wall, a.cpu / b.cpu);
        println!(
            "  {:<16} {:>6} {:>9.0} {:>9.0} {:>12} {:>9.0} {:>9.0} {:>12} {:>10.1} {:>10.1}",
            task,
            steps,
            rate(marvel.wall),
            rate(gym.wall),
            ratio(gym, marvel),
            rate(bare_m.wall),
            rate(bare_g.wall),
            ratio(bare_g, bare_m),
            us(marvel.cpu - bare_m.cpu),
            us(gym.cpu - bare_g.cpu),
        );
    }
    println!(
        "  ratio: marvel's env steps per second over gymnasium's (wall clock, and in brackets per"
    );
    println!(
        "  CPU second, which other processes on the machine cannot inflate); physics: the bare"
    );
    println!(
        "  mj_step loops, MuJoCo 2.2 over pip's; µs/step: CPU time per step beyond the bare loop"
    );
    println!(
        "  (marvel: start-up, resets, observations, rewards, the HDF5 log; gym: its Python loop)"
    );
    println!(
        "  {versions}; 1-minute load average before/after: {load_before} / {}",
        super::bench::load_average()
    );
    let _ = std::fs::remove_dir_all(&dir);
    Ok(())
}

/// A fresh directory for the logs the benchmark writes.
fn tempfile_dir() -> anyhow::Result<PathBuf> {
    let dir = std::env::temp_dir().join(format!("marvel-bench-gym.{}", std::process::id()));
    std::fs::create_dir_all(&dir)?;
    Ok(dir)
}
