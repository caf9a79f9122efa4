//! The `marvel` command line: parse, dispatch to `marvel::cli`, print one-line errors.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use marvel::cli;

/// marvel: verification-based safe policy synthesis on MuJoCo and native control tasks.
#[derive(Debug, Parser)]
#[command(name = "marvel", version, about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// List the MuJoCo tasks with observation, action and verification-state dimensions.
    Tasks(cli::tasks::Args),
    /// Sample rollouts of a policy in parallel and write them to an HDF5 file.
    Rollout(cli::rollout::Args),
    /// Render rollouts of a policy to a video, headless (OSMesa).
    Render(cli::render::Args),
    /// Benchmarks (speed ratios measured in the same run).
    Bench(cli::bench::Args),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Tasks(a) => cli::tasks::run(a),
        Command::Rollout(a) => cli::rollout::run(a),
        Command::Render(a) => cli::render::run(a),
        Command::Bench(a) => cli::bench::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            // One line: the error and its causes, joined by ": ".
            eprintln!("marvel: error: {}", format!("{e:#}").replace('\n', " "));
            ExitCode::FAILURE
        }
    }
}
