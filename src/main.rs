//! The `marvel` command line: parse, dispatch to `marvel::cli`, print one-line errors.

use std::process::ExitCode;

use clap::{Parser, Subcommand};
use marvel::cli;
use marvel::cli::Status;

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
    /// Write a policy in another format (ONNX) for deployment.
    Export(cli::export::Args),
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

/// Exit status (docs/exit-codes.md): 0 done (and verified, for a command that verifies), 2 ran
/// but not verified, 1 an error (a bad command line included), 128 + N stopped by signal N.
fn main() -> ExitCode {
    restore_default_sigpipe();
    limit_threads_to_slurm_allocation();
    let cli = match Cli::try_parse() {
        Ok(cli) => cli,
        // clap exits 2 on a usage error; 2 means "not verified" here, so marvel exits 1, with
        // clap's first line (which names the flag and the problem) as its one-line error.
        Err(e) if e.use_stderr() => {
            let text = e.to_string();
            let line = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
            eprintln!(
                "marvel: error: {} (see --help)",
                line.strip_prefix("error: ").unwrap_or(line)
            );
            return ExitCode::FAILURE;
        }
        Err(e) => {
            // --help, --version.
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    let done = |r: anyhow::Result<()>| r.map(|()| Status::Done);
    let result = match cli.command {
        Command::Tasks(a) => done(cli::tasks::run(a)),
        Command::Rollout(a) => done(cli::rollout::run(a)),
        Command::Render(a) => done(cli::render::run(a)),
        Command::Verify(a) => cli::verify::run(a),
        Command::CheckCertificate(a) => cli::check_certificate::run(a),
        Command::Train(a) => cli::train::run(a),
        Command::Benchmarks(a) => done(cli::benchmarks::run(a)),
        Command::Bench(a) => done(cli::bench::run(a)),
        Command::Accuracy(a) => done(cli::accuracy::run(a)),
        Command::Experiment(a) => cli::experiment::run(a),
        Command::Export(a) => done(cli::export::run(a)),
        Command::Sweep(a) => cli::sweep::run(a),
        Command::Breakdown(a) => done(cli::breakdown::run(a)),
        Command::Plot(a) => done(cli::plot::run(a)),
    };
    match result {
        Ok(status) => ExitCode::from(status.exit_code()),
        Err(e) => match e.downcast_ref::<cli::Interrupted>() {
            Some(i) => {
                eprintln!("marvel: {i}");
                ExitCode::from(Status::Interrupted(i.signal).exit_code())
            }
            None => {
                eprintln!("marvel: error: {}", one_line(&e));
                ExitCode::FAILURE
            }
        },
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
