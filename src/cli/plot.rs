//! `marvel plot (--run DIR | --log FILE.h5)`: the TVLG symbolic rollout's per-step bounds
//! against real rollouts as a PNG (the job: [`crate::jobs::plot`]); with `--json`, what was drawn
//! as one JSON object.

use std::path::PathBuf;

use crate::jobs::plot::{PlotJob, PlotSource};

#[derive(Debug, clap::Args)]
pub struct Args {
    /// A Marvel-loop run directory (from `marvel train` on an unknown-dynamics benchmark).
    #[arg(long, conflicts_with = "log", required_unless_present = "log")]
    pub run: Option<PathBuf>,
    /// With --run: the safe policy of this iteration (default: the first one).
    #[arg(long, requires = "run")]
    pub safe_iteration: Option<usize>,
    /// An accuracy log (HDF5) written by `marvel accuracy`.
    #[arg(long)]
    pub log: Option<PathBuf>,
    /// Real rollouts to draw (and, with --run, to sample).
    #[arg(long, default_value_t = 30)]
    pub rollouts: usize,
    /// Only these dimensions (comma-separated indices; default: all).
    #[arg(long, value_delimiter = ',')]
    pub dims: Option<Vec<usize>>,
    /// Seed of the sampled rollouts (with --run).
    #[arg(long, default_value_t = 12345)]
    pub seed: u64,
    /// The PNG to write (default: RUN_DIR/plots/abstraction.png, or the log's name with .png).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// Print one JSON object (the title, the PNG written) instead of two lines.
    #[arg(long)]
    pub json: bool,
}

pub fn run(args: Args) -> anyhow::Result<()> {
    let source = match (args.run, args.log) {
        (Some(dir), _) => PlotSource::Run {
            dir,
            safe_iteration: args.safe_iteration,
        },
        (None, Some(log)) => PlotSource::Log(log),
        (None, None) => anyhow::bail!("give --run RUN_DIR or --log ACCURACY.h5"),
    };
    let summary = crate::jobs::plot::run(&PlotJob {
        source,
        rollouts: args.rollouts,
        dims: args.dims,
        seed: args.seed,
        out: args.out,
    })?;
    if args.json {
        return super::print_json(&summary);
    }
    println!("{}", summary.title);
    println!("wrote {}", summary.out);
    Ok(())
}
