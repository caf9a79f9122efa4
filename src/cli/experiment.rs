//! `marvel experiment NAME`: one of the paper's experiments, which are sweep files
//! (`experiments/NAME.toml`, embedded in the binary): plans it into `results/NAME` (or `--out`),
//! runs every cell locally and collects `results.csv`, `results.md` and `plots/`. The same as
//! `marvel sweep plan NAME --out DIR && marvel sweep run DIR && marvel sweep collect DIR`;
//! re-running it reuses finished cells and resumes interrupted ones.

use std::path::PathBuf;

use anyhow::bail;

use super::sweep::{collect_cmd, plan_cmd, run_cmd, CollectArgs, PlanArgs, RunArgs};
use super::Status;

#[derive(Debug, clap::Args)]
pub struct Args {
    /// The experiment: table1, acc, cartpole, accuracy or unknown.
    #[arg(required_unless_present = "list")]
    pub name: Option<String>,
    /// List the experiments and the sweep file of each.
    #[arg(long)]
    pub list: bool,
    /// The sweep directory (default: results/NAME).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Cells at a time (default: the cores divided by --threads).
    #[arg(long)]
    pub jobs: Option<usize>,
    /// Threads per cell (default 1, or SLURM_CPUS_PER_TASK where set).
    #[arg(long)]
    pub threads: Option<usize>,
}

pub fn run(args: Args) -> anyhow::Result<Status> {
    if args.list {
        for (name, text) in crate::sweep::experiments::EMBEDDED {
            let about = crate::sweep::SweepFile::parse(text, name)
                .ok()
                .and_then(|f| f.description)
                .unwrap_or_default();
            println!("{name:<10} experiments/{name}.toml  {about}");
        }
        return Ok(Status::Done);
    }
    let Some(name) = args.name else {
        bail!("name an experiment, or give --list");
    };
    if crate::sweep::experiments::find(&name).is_none() {
        bail!(
            "no experiment `{name}`; the experiments are {}",
            crate::sweep::experiments::names().join(", ")
        );
    }
    let dir = args
        .out
        .unwrap_or_else(|| PathBuf::from("results").join(&name));
    plan_cmd(PlanArgs {
        file: name,
        out: dir.clone(),
        force: false,
    })?;
    // Collected whatever happened to the cells, so the table shows every finished one.
    let ran = run_cmd(RunArgs {
        dir: dir.clone(),
        index: None,
        jobs: args.jobs,
        threads: args.threads,
    });
    collect_cmd(CollectArgs { dir })?;
    ran
}
