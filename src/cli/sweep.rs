//! `marvel sweep plan|run|submit|status|collect`: declarative, resumable benchmark sweeps that
//! run the same way on a workstation and as a Slurm job array (library: [`crate::sweep`]).

use std::path::PathBuf;
use std::sync::atomic::Ordering;

use anyhow::{bail, Context};
use clap::{Args as _, FromArgMatches};

use crate::sweep::manifest::{CommandSpec, OutputKind};
use crate::sweep::runner::{self, CellState, Event, RunOptions};
use crate::sweep::slurm::{self, SubmitOptions};
use crate::sweep::{collect, plan, Manifest, PlanOutcome};

use super::{Interrupted, Status};

/// The commands a sweep can run.
pub const COMMANDS: &[&str] = &["train", "accuracy", "rollout", "render"];

/// clap's definition of a command and the checks the command makes before it runs.
pub fn command_spec(name: &str) -> Option<CommandSpec> {
    let cmd = |n: &'static str| clap::Command::new(n).no_binary_name(false);
    Some(match name {
        "train" => CommandSpec {
            name: "train",
            clap: super::train::Args::augment_args(cmd("train")),
            output: OutputKind::RunDir,
            file_name: "",
            check: |m| {
                let a = super::train::Args::from_arg_matches(m).map_err(|e| e.to_string())?;
                super::train::check_args(&a).map_err(|e| format!("{e:#}"))
            },
        },
        "accuracy" => CommandSpec {
            name: "accuracy",
            clap: super::accuracy::Args::augment_args(cmd("accuracy")),
            output: OutputKind::File,
            file_name: "accuracy.h5",
            check: |m| {
                let a = super::accuracy::Args::from_arg_matches(m).map_err(|e| e.to_string())?;
                resolve_any(&a.bench)
            },
        },
        "rollout" => CommandSpec {
            name: "rollout",
            clap: super::rollout::Args::augment_args(cmd("rollout")),
            output: OutputKind::File,
            file_name: "rollouts.h5",
            check: |m| {
                let a = super::rollout::Args::from_arg_matches(m).map_err(|e| e.to_string())?;
                crate::env::tasks::find_task(&a.task)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            },
        },
        "render" => CommandSpec {
            name: "render",
            clap: super::render::Args::augment_args(cmd("render")),
            output: OutputKind::File,
            file_name: "video.mp4",
            check: |m| {
                let a = super::render::Args::from_arg_matches(m).map_err(|e| e.to_string())?;
                crate::env::tasks::find_task(&a.task)
                    .map(|_| ())
                    .map_err(|e| e.to_string())
            },
        },
        _ => return None,
    })
}

/// A benchmark name or file that one of the readers accepts.
fn resolve_any(name: &str) -> Result<(), String> {
    if crate::benchmark::mujoco::MujocoBenchmark::resolve(name).is_ok() {
        return Ok(());
    }
    match crate::learn::unknown::UnknownBenchmark::resolve(name) {
        Ok(Some(_)) => Ok(()),
        Ok(None) => Err(format!(
            "`{name}` is a known-dynamics benchmark; accuracy measures MuJoCo or unknown-dynamics benchmarks"
        )),
        Err(e) => Err(e.to_string()),
    }
}

#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// Check a sweep file and write DIR/manifest.json (every cell, its command line and output).
    Plan(PlanArgs),
    /// Run every cell of a planned sweep, or one (`--index`, what a Slurm array task runs).
    Run(RunArgs),
    /// Write DIR/sweep.sbatch (a job array, one cell per task) and submit it with a dependent
    /// collect job.
    Submit(SubmitArgs),
    /// Cells done, running, failed and pending.
    Status(StatusArgs),
    /// Write DIR/results.csv, DIR/results.md and DIR/plots/.
    Collect(CollectArgs),
}

#[derive(Debug, clap::Args)]
pub struct PlanArgs {
    /// The sweep file (TOML), or the name of an embedded one (see `marvel experiment --list`).
    pub file: String,
    /// The sweep directory.
    #[arg(long)]
    pub out: PathBuf,
    /// Replan a directory planned from a different file (outputs of changed cells are moved
    /// aside, never deleted).
    #[arg(long)]
    pub force: bool,
}

#[derive(Debug, clap::Args)]
pub struct RunArgs {
    pub dir: PathBuf,
    /// Run only this cell.
    #[arg(long)]
    pub index: Option<usize>,
    /// Cells at a time (default: the cores divided by --threads).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Threads per cell (default: SLURM_CPUS_PER_TASK where set; else all cores for one cell
    /// and 1 for many).
    #[arg(long)]
    pub threads: Option<usize>,
}

#[derive(Debug, clap::Args)]
pub struct SubmitArgs {
    pub dir: PathBuf,
    #[arg(long)]
    pub partition: Option<String>,
    /// Time limit per array task (Slurm's format, e.g. 2:00:00).
    #[arg(long)]
    pub time: Option<String>,
    #[arg(long, default_value_t = 1)]
    pub cpus_per_task: usize,
    /// Array tasks running at once.
    #[arg(long)]
    pub max_parallel: Option<usize>,
    /// Write the scripts and print the sbatch commands; submit nothing.
    #[arg(long)]
    pub dry_run: bool,
}

#[derive(Debug, clap::Args)]
pub struct StatusArgs {
    pub dir: PathBuf,
    /// Print one JSON object.
    #[arg(long)]
    pub json: bool,
}

#[derive(Debug, clap::Args)]
pub struct CollectArgs {
    pub dir: PathBuf,
}

/// Exit status: 0 when every cell ran (verified or not: that is in the results), 1 when a cell
/// failed or on an error, 128 + N when stopped by signal N.
pub fn run(args: Args) -> anyhow::Result<Status> {
    match args.what {
        What::Plan(a) => plan_cmd(a).map(|_| Status::Done),
        What::Run(a) => run_cmd(a),
        What::Submit(a) => submit_cmd(a).map(|_| Status::Done),
        What::Status(a) => status_cmd(a).map(|_| Status::Done),
        What::Collect(a) => collect_cmd(a).map(|_| Status::Done),
    }
}

/// The sweep file named on the command line: a path, or an embedded experiment's name.
fn sweep_source(file: &str) -> anyhow::Result<(PathBuf, Option<tempfile_like::Guard>)> {
    let path = PathBuf::from(file);
    if path.exists() {
        return Ok((path, None));
    }
    if let Some((name, text)) = crate::sweep::experiments::find(file) {
        let guard = tempfile_like::Guard::write(name, text)?;
        return Ok((guard.path.clone(), Some(guard)));
    }
    bail!(
        "{file}: no such sweep file, and not an embedded experiment ({})",
        crate::sweep::experiments::names().join(", ")
    )
}

/// An embedded sweep file written to a temporary path for the planner, removed when dropped.
mod tempfile_like {
    use std::path::PathBuf;

    pub struct Guard {
        pub path: PathBuf,
        dir: PathBuf,
    }

    impl Guard {
        pub fn write(name: &str, text: &str) -> anyhow::Result<Guard> {
            let dir = std::env::temp_dir().join(format!(
                "marvel-experiment-{}-{}",
                std::process::id(),
                name
            ));
            std::fs::create_dir_all(&dir)?;
            let path = dir.join(format!("{name}.toml"));
            std::fs::write(&path, text)?;
            Ok(Guard { path, dir })
        }
    }

    impl Drop for Guard {
        fn drop(&mut self) {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

pub fn plan_cmd(a: PlanArgs) -> anyhow::Result<Manifest> {
    let (path, _guard) = sweep_source(&a.file)?;
    let (m, outcome) = plan(&path, &a.out, a.force, &command_spec, COMMANDS)?;
    match outcome {
        PlanOutcome::Created => println!(
            "planned {} cells of `marvel {}` into {}",
            m.cells.len(),
            m.command,
            Manifest::path(&a.out).display()
        ),
        PlanOutcome::Unchanged => println!(
            "{} is already planned from this file ({} cells); nothing changed",
            a.out.display(),
            m.cells.len()
        ),
        PlanOutcome::Replanned { moved } => {
            println!(
                "replanned {} cells into {}",
                m.cells.len(),
                Manifest::path(&a.out).display()
            );
            for (from, to) in moved {
                println!("  moved aside {} -> {}", from.display(), to.display());
            }
        }
    }
    Ok(m)
}

/// The thread count from Slurm's allocation, where a job runs under Slurm.
pub fn slurm_cpus_per_task() -> Option<usize> {
    std::env::var("SLURM_CPUS_PER_TASK")
        .ok()?
        .trim()
        .parse()
        .ok()
        .filter(|&n| n >= 1)
}

pub fn run_cmd(a: RunArgs) -> anyhow::Result<Status> {
    let m = Manifest::read(&a.dir)?;
    let spec = command_spec(&m.command).with_context(|| {
        format!(
            "the manifest runs `{}`, which this marvel does not know",
            m.command
        )
    })?;
    if a.jobs == Some(0) || a.threads == Some(0) {
        bail!("--jobs and --threads must be at least 1");
    }
    let cores = super::cores();
    let threads =
        a.threads
            .or_else(slurm_cpus_per_task)
            .unwrap_or_else(|| match (a.index, a.jobs) {
                (Some(_), _) => cores,
                (None, Some(j)) => (cores / j).max(1),
                (None, None) => 1,
            });
    let jobs = a.jobs.unwrap_or((cores / threads).max(1));
    let exe = std::env::current_exe().context("cannot find the marvel executable")?;
    let opts = RunOptions {
        index: a.index,
        jobs,
        threads,
        exe,
    };
    let stop = super::train::interrupt_flag();
    let total = match a.index {
        Some(_) => 1,
        None => m.cells.len(),
    };
    let finished = std::sync::atomic::AtomicUsize::new(0);
    eprintln!(
        "sweep {}: {} cells of `marvel {}`, {jobs} at a time, {threads} thread(s) each",
        m.name, total, m.command
    );
    let report = runner::run(&a.dir, &spec, &opts, stop, &|m, e| match e {
        Event::Started { cell, resumed } => eprintln!(
            "  start  {}{}",
            m.cells[cell].name,
            if resumed { " (resumed)" } else { "" }
        ),
        Event::Finished {
            cell,
            state,
            seconds,
            note,
        } => {
            let k = finished.fetch_add(1, Ordering::SeqCst) + 1;
            eprintln!(
                "  [{k}/{total}] {} {} in {seconds:.1} s{}",
                state.name(),
                m.cells[cell].name,
                if note.is_empty() {
                    String::new()
                } else {
                    format!(": {note}")
                }
            );
        }
        Event::Reused { cell } => {
            let k = finished.fetch_add(1, Ordering::SeqCst) + 1;
            eprintln!(
                "  [{k}/{total}] done {} (finished before)",
                m.cells[cell].name
            );
        }
        Event::Skipped { cell, why } => {
            eprintln!("  skip   {}: {why}", m.cells[cell].name)
        }
    })?;
    println!(
        "sweep {}: {} done ({} reused), {} failed, {} interrupted, {} skipped; {:.1} s wall, {:.1} s in cells",
        m.name,
        report.done,
        report.reused,
        report.failed,
        report.interrupted,
        report.skipped,
        report.seconds,
        report.cell_seconds
    );
    if report.interrupted > 0 || stop.load(Ordering::SeqCst) {
        let how = format!(
            "continue with: marvel sweep run {}{}",
            a.dir.display(),
            a.index.map_or(String::new(), |i| format!(" --index {i}"))
        );
        println!("interrupted; {how}");
        return Err(Interrupted::now(&how).into());
    }
    if report.failed > 0 {
        bail!(
            "{} of {} cells failed; their errors: marvel sweep status {} (a later `sweep run` tries them again)",
            report.failed,
            total,
            a.dir.display()
        );
    }
    Ok(Status::Done)
}

pub fn submit_cmd(a: SubmitArgs) -> anyhow::Result<()> {
    let exe = std::env::current_exe().context("cannot find the marvel executable")?;
    let opts = SubmitOptions {
        partition: a.partition,
        time: a.time,
        cpus_per_task: a.cpus_per_task,
        max_parallel: a.max_parallel,
        dry_run: a.dry_run,
        exe,
        max_array_size: None,
    };
    let s = slurm::submit(&a.dir, &opts)?;
    println!(
        "wrote {} and {}",
        s.script.display(),
        s.collect_script.display()
    );
    if a.dry_run {
        for c in &s.array_commands {
            println!("sbatch {}", c.join(" "));
        }
        println!("sbatch {}", s.collect_command.join(" "));
        return Ok(());
    }
    println!("array job(s): {}", s.array_jobs.join(" "));
    if let Some(c) = &s.collect_job {
        println!("collect job: {c}");
    }
    Ok(())
}

pub fn status_cmd(a: StatusArgs) -> anyhow::Result<()> {
    let m = Manifest::read(&a.dir)?;
    let mut counts = [0usize; 5];
    let mut lines = Vec::new();
    let mut cells_json = Vec::new();
    for cell in &m.cells {
        let (state, _, note) = runner::cell_state(&m, &a.dir, cell)?;
        let k = match state {
            CellState::Done => 0,
            CellState::Running => 1,
            CellState::Failed => 2,
            CellState::Interrupted => 3,
            CellState::Pending => 4,
        };
        counts[k] += 1;
        if matches!(
            state,
            CellState::Running | CellState::Failed | CellState::Interrupted
        ) {
            lines.push(format!("  {:<11} {}  {note}", state.name(), cell.name));
        }
        cells_json.push(serde_json::json!({
            "index": cell.index, "cell": cell.name, "state": state.name(), "note": note
        }));
    }
    if a.json {
        println!(
            "{}",
            serde_json::json!({
                "sweep": m.name, "cells": m.cells.len(), "done": counts[0], "running": counts[1],
                "failed": counts[2], "interrupted": counts[3], "pending": counts[4],
                "per_cell": cells_json
            })
        );
        return Ok(());
    }
    println!(
        "sweep {} ({} cells): {} done, {} running, {} failed, {} interrupted, {} pending",
        m.name,
        m.cells.len(),
        counts[0],
        counts[1],
        counts[2],
        counts[3],
        counts[4]
    );
    for l in lines {
        println!("{l}");
    }
    Ok(())
}

pub fn collect_cmd(a: CollectArgs) -> anyhow::Result<()> {
    let c = collect::collect(&a.dir)?;
    let done = c.rows.iter().filter(|r| r.state == CellState::Done).count();
    println!(
        "collected {} cells ({} done): wrote {}, {} and {} plots",
        c.rows.len(),
        done,
        c.csv.display(),
        c.markdown.display(),
        c.plots.len()
    );
    Ok(())
}
