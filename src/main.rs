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
    /// Verify a policy on a known-dynamics benchmark; print the verdict and write a certificate.
    Verify(cli::verify::Args),
    /// Recompute a verification certificate from itself and confirm or refute it.
    CheckCertificate(cli::check_certificate::Args),
    /// Train a verified policy (Marvel) or the NPG baseline into a run directory.
    Train(cli::train::Args),
    /// List the embedded benchmark files.
    Benchmarks(cli::benchmarks::Args),
    /// Benchmarks (speed ratios measured in the same run).
    Bench(cli::bench::Args),
    /// Accuracy of a learned TVLG model on fresh rollouts of the real environment.
    Accuracy(cli::accuracy::Args),
    /// A paper experiment (a sweep file embedded in marvel): plan, run and collect it.
    Experiment(cli::experiment::Args),
    /// Split a TVLG abstract safety loss into the mean boxes, the fitted noise and the policy
    /// noise, per variable, and run the policy in the real environment.
    Breakdown(cli::breakdown::Args),
    /// Plot a TVLG symbolic rollout's bounds against real rollouts, per dimension (PNG).
    Plot(cli::plot::Args),
    /// Benchmark sweeps from a sweep file: plan, run (locally or as a Slurm job array), status,
    /// collect.
    Sweep(cli::sweep::Args),
}

fn main() -> ExitCode {
    restore_default_sigpipe();
    limit_threads_to_slurm_allocation();
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Sweep(a) => return sweep_exit(cli::sweep::run(a)),
        Command::Experiment(a) => return sweep_exit(cli::experiment::run(a)),
        Command::Tasks(a) => cli::tasks::run(a),
        Command::Rollout(a) => cli::rollout::run(a),
        Command::Render(a) => cli::render::run(a),
        Command::Verify(a) => cli::verify::run(a),
        Command::CheckCertificate(a) => cli::check_certificate::run(a),
        Command::Train(a) => cli::train::run(a),
        Command::Benchmarks(a) => cli::benchmarks::run(a),
        Command::Bench(a) => cli::bench::run(a),
        Command::Accuracy(a) => cli::accuracy::run(a),
        Command::Breakdown(a) => cli::breakdown::run(a),
        Command::Plot(a) => cli::plot::run(a),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("marvel: error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// The exit code of a sweep: 0 when every cell ran, 1 when one failed (or on an error), 130
/// when interrupted.
fn sweep_exit(result: anyhow::Result<cli::sweep::RunEnd>) -> ExitCode {
    match result {
        Ok(cli::sweep::RunEnd::Done) => ExitCode::SUCCESS,
        Ok(cli::sweep::RunEnd::SomeFailed) => ExitCode::FAILURE,
        Ok(cli::sweep::RunEnd::Interrupted) => ExitCode::from(130),
        Err(e) => {
            eprintln!("marvel: error: {}", one_line(&e));
            ExitCode::FAILURE
        }
    }
}

/// Inside a Slurm job a process may see every core of a shared node: the global thread pool
/// then has `SLURM_CPUS_PER_TASK` threads, unless `RAYON_NUM_THREADS` says otherwise.
fn limit_threads_to_slurm_allocation() {
    if std::env::var_os("RAYON_NUM_THREADS").is_some() {
        return;
    }
    if let Some(n) = cli::sweep::slurm_cpus_per_task() {
        let _ = rayon::ThreadPoolBuilder::new()
            .num_threads(n)
            .build_global();
    }
}

/// Rust ignores SIGPIPE, so `println!` into a closed pipe (`marvel check-certificate C | head -1`)
/// panics with "Broken pipe". A command-line tool should end quietly there, as `cat` does: the
/// default action ends the process. Run directories stay consistent, because every output file
/// is written to a temporary name and renamed when complete.
fn restore_default_sigpipe() {
    // SAFETY: setting a signal's disposition to SIG_DFL at start-up, before any thread exists.
    unsafe {
        libc::signal(libc::SIGPIPE, libc::SIG_DFL);
    }
}

/// The error and its causes on one line, joined by ": ", leaving out a cause whose text the
/// message already contains (errors that embed their source would otherwise repeat it).
fn one_line(e: &anyhow::Error) -> String {
    let mut text = String::new();
    for cause in e.chain() {
        let part = cause.to_string();
        if !text.contains(&part) {
            if !text.is_empty() {
                text.push_str(": ");
            }
            text.push_str(&part);
        }
    }
    text.replace('\n', " ")
}
