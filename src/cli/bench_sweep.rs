//! `marvel bench sweep`: the sweep runner's own cost, measured against the same cells run as
//! plain `marvel train` processes in the same run, and how well a local sweep of one-thread
//! cells keeps the cores busy.
//!
//! * **overhead**: N cells (the NPG baseline for a fixed number of iterations, so every cell
//!   does the same work) run one at a time, first as N direct `marvel train` processes, then as
//!   `sweep run --jobs 1`; the difference per cell is what the runner adds (locks, status
//!   files, logs, process start-up is in both). Each measurement is repeated `--rounds` times,
//!   the two sides alternating which goes first, and the median counts. The runner's own
//!   bookkeeping (time outside the cells' processes) is also read off the same run.
//! * **parallel**: the same cells with `--jobs` equal to the cores and one thread each; the
//!   wall time over the sum of the cells' own wall times (1/cores is perfect).

use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::time::Instant;

use anyhow::{ensure, Context};

use crate::sweep::runner::{self, RunOptions};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// Cells per measurement.
    #[arg(long, default_value_t = 8)]
    pub cells: usize,
    /// NPG iterations per cell (the cell's length).
    #[arg(long, default_value_t = 20)]
    pub iters: usize,
    /// Repetitions; the median counts.
    #[arg(long, default_value_t = 5)]
    pub rounds: usize,
}

fn sweep_text(cells: usize, iters: usize) -> String {
    let seeds: Vec<String> = (0..cells).map(|s| s.to_string()).collect();
    format!(
        "name = \"bench\"\ncommand = \"train\"\n[grid]\nseed = [{}]\n[options]\nbench = \"magnetic-sup\"\nmethod = \"npg\"\niters = {iters}\n",
        seeds.join(", ")
    )
}

fn fresh_sweep(root: &Path, name: &str, args: &Args) -> anyhow::Result<std::path::PathBuf> {
    let file = root.join(format!("{name}.toml"));
    std::fs::write(&file, sweep_text(args.cells, args.iters))?;
    let dir = root.join(name);
    if dir.exists() {
        std::fs::remove_dir_all(&dir)?;
    }
    crate::sweep::plan(
        &file,
        &dir,
        false,
        &super::sweep::command_spec,
        super::sweep::COMMANDS,
    )?;
    Ok(dir)
}

pub fn run(args: Args) -> anyhow::Result<()> {
    ensure!(
        args.cells >= 1 && args.iters >= 1 && args.rounds >= 1,
        "--cells, --iters and --rounds must be at least 1"
    );
    let exe = std::env::current_exe().context("cannot find the marvel executable")?;
    let tmp = std::env::temp_dir().join(format!("marvel-bench-sweep-{}", std::process::id()));
    std::fs::create_dir_all(&tmp)?;
    let result = measure(&args, &exe, &tmp);
    let _ = std::fs::remove_dir_all(&tmp);
    result
}

fn measure(args: &Args, exe: &Path, tmp: &Path) -> anyhow::Result<()> {
    let spec = super::sweep::command_spec("train").context("train is a sweep command")?;
    let stop = AtomicBool::new(false);
    let cores = super::cores();
    let mut rounds = Vec::with_capacity(args.rounds);
    for round in 0..args.rounds {
        // The two sides alternate which goes first, so a load that rises or falls during the
        // run weighs on both alike.
        let (direct, sweep) = if round % 2 == 0 {
            let d = direct_cells(args, exe, tmp, &spec, round)?;
            (d, sweep_cells(args, exe, tmp, &spec, &stop, round, 1)?)
        } else {
            let s = sweep_cells(args, exe, tmp, &spec, &stop, round, 1)?;
            (direct_cells(args, exe, tmp, &spec, round)?, s)
        };
        let parallel = sweep_cells(args, exe, tmp, &spec, &stop, round, cores)?;
        rounds.push(Round {
            direct,
            sweep,
            parallel,
        });
    }
    let n = args.cells as f64;
    let median = |f: &dyn Fn(&Round) -> f64| {
        let mut v: Vec<f64> = rounds.iter().map(f).collect();
        v.sort_by(f64::total_cmp);
        v[v.len() / 2]
    };
    let direct = median(&|r| r.direct);
    let sweep = median(&|r| r.sweep.seconds);
    let paired = median(&|r| (r.sweep.seconds - r.direct) / n);
    let bookkeeping = median(&|r| (r.sweep.seconds - r.sweep.cell_seconds) / n);
    let wall_over_sum = median(&|r| r.parallel.seconds / r.parallel.cell_seconds);
    println!(
        "{} cells of `marvel train magnetic-sup --method npg --iters {}`, median of {} rounds, {} cores",
        args.cells, args.iters, args.rounds, cores
    );
    println!(
        "  direct processes, one at a time: {:.3} s ({:.1} ms per cell)",
        direct,
        1e3 * direct / n
    );
    println!(
        "  sweep run --jobs 1:              {:.3} s ({:.1} ms per cell); ratio {:.3}",
        sweep,
        1e3 * sweep / n,
        sweep / direct
    );
    println!(
        "  runner overhead per cell:        {:.1} ms against direct processes (paired by round), {:.1} ms outside the cells' processes (goal < 50 ms)",
        1e3 * paired,
        1e3 * bookkeeping
    );
    println!(
        "  sweep run --jobs {cores} --threads 1:   wall / sum of the cells' times = {:.3} (goal <= 0.55 on 2 cores)",
        wall_over_sum
    );
    Ok(())
}

/// One round's measurements.
struct Round {
    /// Wall time of the cells run as direct processes, one after another.
    direct: f64,
    /// The runner with one job.
    sweep: runner::RunReport,
    /// The runner with a job per core.
    parallel: runner::RunReport,
}

/// The cells' own command lines, one process after another; the wall time.
fn direct_cells(
    args: &Args,
    exe: &Path,
    tmp: &Path,
    spec: &crate::sweep::CommandSpec,
    round: usize,
) -> anyhow::Result<f64> {
    let dir = fresh_sweep(tmp, &format!("direct{round}"), args)?;
    let m = crate::sweep::Manifest::read(&dir)?;
    let clock = Instant::now();
    for cell in &m.cells {
        let full = crate::sweep::manifest::with_runner_args(
            &cell.argv,
            spec.runner_args(&dir.join(&cell.output), Some(1)),
        );
        let status = Command::new(exe)
            .args(&full)
            .env("RAYON_NUM_THREADS", "1")
            .stdin(Stdio::null())
            .stdout(Stdio::null())
            .stderr(Stdio::null())
            .status()?;
        ensure!(
            status.success() || status.code() == Some(2),
            "a direct cell failed: {status}"
        );
    }
    Ok(clock.elapsed().as_secs_f64())
}

/// The same cells through the runner with `jobs` workers of one thread each.
fn sweep_cells(
    args: &Args,
    exe: &Path,
    tmp: &Path,
    spec: &crate::sweep::CommandSpec,
    stop: &AtomicBool,
    round: usize,
    jobs: usize,
) -> anyhow::Result<runner::RunReport> {
    let dir = fresh_sweep(tmp, &format!("sweep{round}-{jobs}"), args)?;
    let opts = RunOptions {
        index: None,
        jobs,
        threads: 1,
        exe: exe.to_path_buf(),
    };
    let quiet = |_: &crate::sweep::Manifest, _: runner::Event| {};
    let r = runner::run(&dir, spec, &opts, stop, &quiet)?;
    ensure!(
        r.done == args.cells,
        "the sweep ran {} of {} cells",
        r.done,
        args.cells
    );
    Ok(r)
}
