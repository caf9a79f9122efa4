//! `marvel bench ...`: speed measurements, each against a baseline measured in the same run.

/// Benchmarks.
#[derive(Debug, clap::Args)]
pub struct Args {
    #[command(subcommand)]
    pub what: What,
}

#[derive(Debug, clap::Subcommand)]
pub enum What {
    /// Symbolic rollout + loss, and + gradient, on the linearized cart-pole (release build).
    Verify(super::bench_verify::Args),
}

pub fn run(args: Args) -> anyhow::Result<()> {
    match args.what {
        What::Verify(a) => super::bench_verify::run(a),
    }
}
