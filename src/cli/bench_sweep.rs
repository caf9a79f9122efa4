//! `marvel bench sweep`: the sweep runner's own cost, measured against the same cells run as
//! plain `marvel train` processes in the same run, and how well a local sweep of one-thread
//! cells keeps the cores busy.
//!
//! * **overhead**: N cells (the NPG baseline for a fixed number of iterations, so every cell
//!   does the same work) run one at a time, first as N direct `marvel train` processes, then as
//!   `sweep run --jobs 1`; the difference per cell is what the runner adds (locks, status
//!   files, logs, process start-up is in both). Each measurement is repeated `--rounds` times,
//!   alternating, and the best counts.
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
    /// Repetitions; the best counts.
    #[arg(long, default_value_t = 3)]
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
    let quiet = |_: &crate::sweep::Manifest, _: runner::Event| {};
    let cores = super::cores();
    let (mut direct_best, mut sweep_best, mut parallel_best) =
        (f64::INFINITY, f64::INFINITY, None::<(f64, f64)>);
    for round in 0..args.rounds {
        // Direct: the cells' own command lines, one process after another.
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
        direct_best = direct_best.min(clock.elapsed().as_secs_f64());

        // The runner, one cell at a time.
        let dir = fresh_sweep(tmp, &format!("sweep{round}"), args)?;
        let opts = RunOptions {
            index: None,
            jobs: 1,
            threads: 1,
            exe: exe.to_path_buf(),
        };
        let r = runner::run(&dir, &spec, &opts, &stop, &quiet)?;
        ensure!(
            r.done == args.cells,
            "the sweep ran {} of {} cells",
            r.done,
            args.cells
        );
        sweep_best = sweep_best.min(r.seconds);

        // The runner with every core busy.
        let dir = fresh_sweep(tmp, &format!("parallel{round}"), args)?;
        let opts = RunOptions {
            index: None,
            jobs: cores,
            threads: 1,
            exe: exe.to_path_buf(),
        };
        let r = runner::run(&dir, &spec, &opts, &stop, &quiet)?;
        ensure!(
            r.done == args.cells,
            "the sweep ran {} of {} cells",
            r.done,
            args.cells
        );
        let better = parallel_best.is_none_or(|(w, c)| r.seconds / r.cell_seconds < w / c);
        if better {
            parallel_best = Some((r.seconds, r.cell_seconds));
        }
    }
    let n = args.cells as f64;
    let parallel_best = parallel_best.context("no round ran")?;
    println!(
        "{} cells of `marvel train magnetic-sup --method npg --iters {}`, best of {} rounds, {} cores",
        args.cells, args.iters, args.rounds, cores
    );
    println!(
        "  direct processes, one at a time: {:.3} s ({:.1} ms per cell)",
        direct_best,
        1e3 * direct_best / n
    );
    println!(
        "  sweep run --jobs 1:              {:.3} s ({:.1} ms per cell); ratio {:.3}",
        sweep_best,
        1e3 * sweep_best / n,
        sweep_best / direct_best
    );
    println!(
        "  runner overhead per cell:        {:.1} ms (goal < 50 ms)",
        1e3 * (sweep_best - direct_best) / n
    );
    println!(
        "  sweep run --jobs {cores} --threads 1:   {:.3} s wall, {:.3} s in cells; wall / sum = {:.3} (goal <= 0.55 on 2 cores)",
        parallel_best.0,
        parallel_best.1,
        parallel_best.0 / parallel_best.1
    );
    Ok(())
}
